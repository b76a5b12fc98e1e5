"""Behaviour unchanged? This checkout's HTTP API against an earlier revision's, request by request.

Runs, in this checkout and in a git worktree of ``--against REV`` (each in its own process, the
same interpreter, ``PYTHONPATH`` at that tree), the service's app in process: ``service.app.
create_app(service.settings.Settings(...), worker_processes=False)`` (the online twin on a thread
of that process, as the in-process tests run it) on a temporary SQLite file, a fixed admin token,
no rate limits (a second, small app has tight ones: the 429s and 413s), ``estimation_share`` 1
(no estimation slot depends on wall time), the NMPC's default solver (``rti``), behind FastAPI's
TestClient. Each side drives its app with the same scripted sequence of requests (every route of
API v1, good and bad: health, readiness, metrics, vessels, routes and origins, gateway and
read-only tokens, telemetry in and out, AIS targets, the twin with its ETag, its history,
weights, predictions, what-if replays, the WebSocket stream; 401/403/404/405/409/413/415/422/429)
on fixed, deterministic inputs, waiting (polled, with a deadline) for the twin passes that run
in the background before it reads the twin (one vessel's telemetry at a time, each left to
settle). Every request is recorded as (method, path, request summary, status, the headers that
matter: content-type, etag, retry-after, www-authenticate (and the WebSocket's subprotocol),
JSON body) and compared as data, to the last digit. The OpenAPI documents are compared too: the
operations (path, method, status codes), the parameters and the request body schemas (``$ref``
resolved); a response schema this checkout has where the other revision had none (or an untyped
one: ``{}``, a bare object) is reported as added (the restructuring gives handlers response
models on purpose), one that differs otherwise or went away is a difference. The routes of
``app.routes`` (through the included routers) are compared as a set.

    .venv/bin/python benchmarks/api_equivalence.py --against 584f8ff
    .venv/bin/python benchmarks/api_equivalence.py --against HEAD   # the self-check: no differences

Normalised before the comparison (what legitimately varies from run to run), and nothing else:

* keys whose values are wall time or elapsed time (:data:`VARYING_KEYS`: ``updated_at``,
  ``created_at``, ``ready_after_s``, ``waiting_s``, ``last_pass_s``): the value becomes its type
  (``"<float>"``; null stays null);
* random secrets and ids (:data:`SECRET_KEYS`: ``token``, ``gateway_token``, ``token_id``): each
  value becomes ``<secret:N>`` (N in order of first appearance), wherever it appears later, in
  paths and messages too;
* the replica's name (``<host>-<pid>``: ``worker.replica``, anywhere in a string) becomes
  ``<replica>``, the temporary directory ``<tmp>``;
* wall-clock figures inside messages (:data:`VARYING_TEXT`): a rate limit's ``retry in N s``
  (the ``Retry-After`` header itself is compared) and the service's clock in the 422 of a sample
  from the future (``the allowed skew, N)``);
* ``/metrics``: only the metric names are compared, not the values; ``/docs``, ``/redoc``: the
  page's SHA-1; ``/openapi.json``: its status and content type here, its content separately.

Not covered (no deterministic way to provoke them from the API): the 503s before ready (a
``worker_processes=False`` app is ready when it starts), with every request slot busy, and when
the store refuses a write; the 409 of lat/lon samples while the origin keeps moving; the 409
naming ``twin`` (a stored revision that is no valid twin: only by writing the store directly).
The passes see 30 s or less of each vessel: they track and observe, but identify no hull (60 s
at least).

Exit status 1 if anything differs (2 if a side did not finish).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _revisions import ROOT, run_side, worktree

#: the admin token of both apps
ADMIN = "adm_api-equivalence-admin-token"
#: keys whose values are wall time or elapsed time (their type is compared, not their value)
VARYING_KEYS = ("updated_at", "created_at", "ready_after_s", "waiting_s", "last_pass_s")
#: keys whose values are random secrets or ids (replaced by ``<secret:N>`` wherever they appear)
SECRET_KEYS = ("token", "gateway_token", "token_id")
#: wall-time figures inside messages: (pattern, replacement)
VARYING_TEXT = (
    (re.compile(r"retry in \d+(?:\.\d+)? s"), "retry in <s> s"),  # (a rate limit's wait)
    (re.compile(r"the allowed skew, \d+\)"), "the allowed skew, <unix s>)"),  # (the service's clock)
)
#: the response headers compared
HEADERS = ("content-type", "etag", "retry-after", "www-authenticate")
#: how long the child waits for the twin passes it needs (s), and how long the parent waits for the child
PASS_DEADLINE_S = 120.0
CHILD_TIMEOUT_S = 300.0
#: the vessels' origin (beta's, then where it moves)
ORIGIN = {"lat": 59.9, "lon": 10.7}
MOVED = {"lat": 59.901, "lon": 10.7}
M_PER_DEG_LAT = 111_000.0


# --- the inputs (fixed) ----------------------------------------------------------------------
def sample(t: float, **over: Any) -> dict[str, Any]:
    """A sample at 5 m/s north along x = 5 t (m), heading 0, a surge force of 3 kN (as the tests')."""
    s: dict[str, Any] = {
        "t": t,
        "x": 5.0 * t,
        "y": 0.0,
        "psi": 0.0,
        "u": 5.0,
        "v": 0.0,
        "r": 0.0,
        "tau_u": 3000.0,
        "tau_r": 0.0,
    }
    s.update(over)
    return s


def samples(n: int, t0: float = 0.0, dt: float = 0.1) -> list[dict[str, Any]]:
    return [sample(round(t0 + k * dt, 6)) for k in range(n)]


def latlon_samples(n: int, t0: float = 0.0, dt: float = 0.1) -> list[dict[str, Any]]:
    """:func:`samples` with lat/lon about :data:`ORIGIN` instead of x/y (and a speed log, a wind)."""
    out = []
    for s in samples(n, t0, dt):
        x = s.pop("x")
        s.pop("y")
        out.append(
            {
                **s,
                "lat": round(ORIGIN["lat"] + x / M_PER_DEG_LAT, 9),
                "lon": ORIGIN["lon"],
                "u_w": 4.8,
                "wind_speed_mps": 6.0,
                "wind_angle_rad": 0.5,
            }
        )
    return out


# --- one side: the app, driven -----------------------------------------------------------------
class Normaliser:
    """What legitimately varies, made comparable (the module docstring's list)."""

    def __init__(self, tmp: str) -> None:
        self.secrets: dict[str, str] = {}
        self.replica: str | None = None
        self.tmp = tmp

    def secret(self, value: str) -> str:
        if value not in self.secrets:
            self.secrets[value] = f"<secret:{len(self.secrets) + 1}>"
        return self.secrets[value]

    def text(self, s: str) -> str:
        for raw, placeholder in self.secrets.items():
            if raw:
                s = s.replace(raw, placeholder)
        if self.replica:
            s = s.replace(self.replica, "<replica>")
        for pattern, replacement in VARYING_TEXT:
            s = pattern.sub(replacement, s)
        return s.replace(self.tmp, "<tmp>")

    def __call__(self, obj: Any, key: str | None = None) -> Any:
        if isinstance(obj, dict):
            for k, v in obj.items():  # (secrets first: a message beside them may name them)
                if k in SECRET_KEYS and isinstance(v, str):
                    self.secret(v)
                if k == "replica" and isinstance(v, str):
                    self.replica = v
            return {k: self(v, k) for k, v in obj.items()}
        if isinstance(obj, list):
            return [self(v, key) for v in obj]
        if key in VARYING_KEYS and obj is not None:
            return f"<{type(obj).__name__}>"
        if isinstance(obj, str):
            return self.text(obj)
        return obj


def metric_names(text: str) -> list[str]:
    """The metric names of a Prometheus exposition (values and labels left out)."""
    names = set()
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            names.add(re.split(r"[{\s]", line, maxsplit=1)[0])
    return sorted(names)


class Driver:
    """Requests to one app, each recorded (normalised) in :attr:`records`; ``tokens`` by label."""

    def __init__(self, client: Any, norm: Normaliser, tokens: dict[str, str | None]) -> None:
        self.client = client
        self.norm = norm
        self.tokens = tokens
        self.records: list[dict[str, Any]] = []

    def _headers(self, auth: str | None, extra: dict[str, str] | None) -> dict[str, str]:
        token = self.tokens[auth] if auth is not None else None
        return {**({"Authorization": f"Bearer {token}"} if token is not None else {}), **(extra or {})}

    def raw(self, method: str, path: str, auth: str | None = "admin", **kw: Any) -> Any:
        """A request, not recorded (polls)."""
        headers = self._headers(auth, kw.pop("headers", None))
        return self.client.request(method, path, headers=headers, **kw)

    def call(
        self,
        method: str,
        path: str,
        note: str,
        auth: str | None = "admin",
        json_body: Any = None,
        content: bytes | str | None = None,
        headers: dict[str, str] | None = None,
        params: dict[str, Any] | None = None,
    ) -> Any:
        """One recorded request: ``auth`` names the token (in :attr:`tokens`; None: no header)."""
        kw: dict[str, Any] = {"params": params}
        if json_body is not None:
            kw["json"] = json_body
        if content is not None:
            kw["content"] = content
        r = self.raw(method, path, auth, headers=headers, **kw)
        body_sent = json.dumps(json_body, sort_keys=True) if json_body is not None else content
        ctype = r.headers.get("content-type", "")
        if path == "/metrics" and r.status_code == 200:
            body: Any = {"metric_names": metric_names(r.text)}
        elif "json" in ctype and path != "/openapi.json":
            body = r.json()
        elif path == "/openapi.json":
            body = "<compared separately>"
        elif r.content:
            body = {"text_sha1": hashlib.sha1(r.content).hexdigest()}
        else:
            body = None
        body = self.norm(body)  # (first: the secrets it holds are known before the path is)
        self.records.append(
            {
                "method": method,
                "path": self.norm.text(path),
                "request": {
                    "note": note,
                    "auth": auth,
                    "params": self.norm(params),
                    "headers": self.norm(headers),
                    "body_sha1": None
                    if body_sent is None
                    else hashlib.sha1(body_sent.encode() if isinstance(body_sent, str) else body_sent).hexdigest()[:12],
                },
                "status": r.status_code,
                "headers": {h: self.norm.text(r.headers[h]) for h in HEADERS if h in r.headers},
                "body": body,
            }
        )
        return r

    def stream(
        self,
        path: str,
        note: str,
        auth: str | None = "admin",
        subprotocols: list[str] | None = None,
        send: list[str] | None = None,
        expect: int = 0,
    ) -> None:
        """One recorded WebSocket session: connect, then for each text of ``send`` send it and read
        ``expect`` messages (the first text: ``expect``, the others one each), or read the close."""
        messages: list[Any] = []
        status: Any = "accepted"
        headers: dict[str, str] = {}
        with self.client.websocket_connect(
            path, headers=self._headers(auth, None), subprotocols=subprotocols or []
        ) as ws:
            if ws.accepted_subprotocol is not None:
                headers["sec-websocket-protocol"] = ws.accepted_subprotocol
            if not send:
                msg = ws.receive()
                if msg["type"] == "websocket.close":
                    status = {"close": msg.get("code"), "reason": msg.get("reason")}
                else:
                    messages.append(msg)
            for k, text in enumerate(send or []):
                ws.send_text(text)
                for _ in range(expect if k == 0 else 1):
                    messages.append(ws.receive_json())
        self.records.append(
            {
                "method": "WS",
                "path": self.norm.text(path),
                "request": {"note": note, "auth": auth, "subprotocols": self.norm(subprotocols), "sent": send},
                "status": self.norm(status),
                "headers": self.norm(headers),
                "body": self.norm(messages),
            }
        )


def _wait(what: str, check: Callable[[], bool], deadline_s: float = PASS_DEADLINE_S) -> None:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if check():
            return
        time.sleep(0.2)
    raise TimeoutError(f"waited {deadline_s:.0f} s for {what}")


def _settle(d: Driver, vessel_id: str) -> None:
    """Wait (not recorded) until the vessel's passes are done: a revision past the registered
    one, no pass in flight, no lag, no estimation put off, and so for longer than the
    scheduler's stall time (2 s: after it whatever is unprocessed would be due)."""
    state: dict[str, Any] = {"last": None, "since": 0.0}

    def quiet() -> bool:
        r = d.raw("GET", f"/v1/vessels/{vessel_id}/twin")
        if r.status_code != 200:
            return False
        body = r.json()
        w = body.get("worker") or {}
        now = (body["revision"], w.get("passes"), w.get("in_flight"), w.get("lag_s"), w.get("estimations_deferred"))
        idle = body["revision"] >= 2 and not w.get("in_flight") and w.get("lag_s") == 0.0
        idle = idle and not w.get("estimations_deferred")
        if not idle or now != state["last"]:
            state["last"], state["since"] = now, time.monotonic()
            return False
        return time.monotonic() - state["since"] > 2.5

    _wait(f"the passes of {vessel_id}", quiet)


def _main_sequence(d: Driver) -> None:
    """The scripted sequence on the main app (every route; good and bad requests)."""
    # --- ops ---
    d.call("GET", "/healthz", "liveness", auth=None)
    d.call("GET", "/readyz", "readiness (ready at start: in-process worker)", auth=None)
    d.call("GET", "/metrics", "no token: 401", auth=None)
    d.call("GET", "/metrics", "wrong token: 401", auth="bogus")
    d.call("GET", "/metrics", "admin: metric names")
    d.call("GET", "/openapi.json", "the document (compared separately)", auth=None)
    d.call("GET", "/docs", "swagger page", auth=None)
    d.call("GET", "/docs/oauth2-redirect", "oauth2 redirect page", auth=None)
    d.call("GET", "/redoc", "redoc page", auth=None)

    # --- vessels ---
    r = d.call("POST", "/v1/vessels", "register alpha", json_body={"vessel_id": "alpha", "name": "Alpha"})
    d.tokens["gw_alpha"] = r.json().get("gateway_token")
    d.call("POST", "/v1/vessels", "duplicate alpha: 409", json_body={"vessel_id": "alpha"})
    r = d.call("POST", "/v1/vessels", "register beta with origin", json_body={"vessel_id": "beta", "origin": ORIGIN})
    d.tokens["gw_beta"] = r.json().get("gateway_token")
    r = d.call(
        "POST", "/v1/vessels", "register gamma with params", json_body={"vessel_id": "gamma", "params": {"m11": 4200.0}}
    )
    d.tokens["gw_gamma"] = r.json().get("gateway_token")
    d.call("POST", "/v1/vessels", "register delta (no telemetry)", json_body={"vessel_id": "delta"})
    d.call("POST", "/v1/vessels", "bad id: 422", json_body={"vessel_id": "-bad"})
    d.call("POST", "/v1/vessels", "id too long: 422", json_body={"vessel_id": "x" * 65})
    d.call("POST", "/v1/vessels", "unknown param: 422", json_body={"vessel_id": "p1", "params": {"nope": 1.0}})
    d.call("POST", "/v1/vessels", "invalid model: 422 params", json_body={"vessel_id": "p2", "params": {"m11": -1.0}})
    d.call("POST", "/v1/vessels", "extra field: 422", json_body={"vessel_id": "p3", "colour": "red"})
    d.call("POST", "/v1/vessels", "bad origin: 422", json_body={"vessel_id": "p4", "origin": {"lat": 91.0, "lon": 0.0}})
    d.call("POST", "/v1/vessels", "unknown model: 422", json_body={"vessel_id": "p5", "model": "titanic"})
    d.call("POST", "/v1/vessels", "no body: 422", content=b"", headers={"Content-Type": "application/json"})
    d.call("POST", "/v1/vessels", "no token: 401", auth=None, json_body={"vessel_id": "p6"})
    d.call("POST", "/v1/vessels", "gateway token: 403", auth="gw_alpha", json_body={"vessel_id": "p7"})

    # --- tokens ---
    r = d.call("POST", "/v1/tokens", "read token for alpha", json_body={"vessel_id": "alpha", "label": "ops"})
    d.tokens["read_alpha"] = r.json().get("token")
    r = d.call("POST", "/v1/tokens", "fleet read token", json_body={})
    d.tokens["read_fleet"] = r.json().get("token")
    r = d.call("POST", "/v1/tokens", "read token to revoke", json_body={"vessel_id": "beta", "label": "temp"})
    d.tokens["read_revoked"] = r.json().get("token")
    revoke_id = r.json().get("token_id")
    d.call("POST", "/v1/tokens", "unknown vessel: 404", json_body={"vessel_id": "nope"})
    d.call("POST", "/v1/tokens", "bad vessel id: 422", json_body={"vessel_id": "-x"})
    d.call("POST", "/v1/tokens", "label too long: 422", json_body={"label": "l" * 201})
    d.call("POST", "/v1/tokens", "gateway: 403", auth="gw_alpha", json_body={})
    d.call("POST", "/v1/tokens", "read token: 403", auth="read_fleet", json_body={})
    d.call("GET", "/v1/tokens", "list")
    d.call("GET", "/v1/tokens", "list, read token: 403", auth="read_fleet")
    d.call("GET", "/v1/vessels/beta", "revocable token reads beta", auth="read_revoked")
    d.call("DELETE", f"/v1/tokens/{revoke_id}", "revoke")
    d.call("DELETE", f"/v1/tokens/{revoke_id}", "revoke again: 404")
    d.call("DELETE", "/v1/tokens/not-an-id", "bad token id: 422")
    d.call("DELETE", f"/v1/tokens/{'0' * 32}", "gateway: 403", auth="gw_alpha")
    d.call("GET", "/v1/vessels/beta", "revoked token: 401", auth="read_revoked")
    d.call("GET", "/v1/tokens", "list after revoke")
    old = d.tokens["gw_gamma"]
    r = d.call("POST", "/v1/vessels/gamma/token", "rotate gamma's gateway token (admin)")
    d.tokens["gw_gamma"] = r.json().get("gateway_token")
    d.tokens["gw_gamma_old"] = old
    d.call("GET", "/v1/vessels/gamma", "old gateway token: 401", auth="gw_gamma_old")
    r = d.call("POST", "/v1/vessels/gamma/token", "rotate by the gateway itself", auth="gw_gamma")
    d.tokens["gw_gamma"] = r.json().get("gateway_token")
    d.call("GET", "/v1/vessels/gamma", "new gateway token", auth="gw_gamma")
    d.call("POST", "/v1/vessels/alpha/token", "rotate, read token: 403", auth="read_alpha")
    d.call("POST", "/v1/vessels/alpha/token", "rotate, other gateway: 403", auth="gw_beta")
    d.call("POST", "/v1/vessels/nope/token", "rotate unknown: 404")
    d.call("POST", "/v1/vessels/alpha/token", "rotate, no token: 401", auth=None)

    # --- listing, getting ---
    d.call("GET", "/v1/vessels", "list (admin)")
    d.call("GET", "/v1/vessels", "list (alpha's read token)", auth="read_alpha")
    d.call("GET", "/v1/vessels", "list (beta's gateway)", auth="gw_beta")
    d.call("GET", "/v1/vessels", "list, no token: 401", auth=None)
    d.call("GET", "/v1/vessels/alpha", "get alpha")
    d.call("GET", "/v1/vessels/alpha", "get alpha, read token", auth="read_alpha")
    d.call("GET", "/v1/vessels/beta", "get beta, alpha's read token: 403", auth="read_alpha")
    d.call("GET", "/v1/vessels/beta", "get beta, alpha's gateway: 403", auth="gw_alpha")
    d.call("GET", "/v1/vessels/nope", "unknown: 404")
    d.call("GET", "/v1/vessels/-x", "bad id: 422")
    d.call("GET", "/v1/vessels/a/b/c", "no such endpoint: 404 path")
    d.call("PATCH", "/v1/vessels/alpha", "method not allowed: 405")

    # --- routes and origins (before telemetry: the passes use them) ---
    route = {"waypoints": [[0.0, 0.0], [400.0, 0.0], [400.0, 300.0]], "speeds": [5.0, 4.0]}
    d.call("PUT", "/v1/vessels/alpha/route", "route in m", json_body=route)
    d.call("PUT", "/v1/vessels/alpha/route", "route by its gateway", auth="gw_alpha", json_body=route)
    d.call("PUT", "/v1/vessels/alpha/route", "route, read token: 403", auth="read_alpha", json_body=route)
    d.call("PUT", "/v1/vessels/alpha/route", "route, other gateway: 403", auth="gw_beta", json_body=route)
    d.call("PUT", "/v1/vessels/alpha/route", "speeds per leg: 422", json_body={**route, "speeds": [5.0]})
    d.call("PUT", "/v1/vessels/alpha/route", "speed 0: 422", json_body={**route, "speeds": [5.0, 0.0]})
    d.call(
        "PUT",
        "/v1/vessels/alpha/route",
        "both forms: 422",
        json_body={**route, "waypoints_latlon": [[59.9, 10.7], [59.91, 10.7], [59.91, 10.71]]},
    )
    d.call("PUT", "/v1/vessels/alpha/route", "one waypoint: 422", json_body={"waypoints": [[0.0, 0.0]], "speeds": []})
    d.call(
        "PUT",
        "/v1/vessels/alpha/route",
        "waypoint out of range: 422",
        json_body={"waypoints": [[0.0, 0.0], [2.0e7, 0.0]], "speeds": [5.0]},
    )
    d.call(
        "PUT",
        "/v1/vessels/alpha/route",
        "repeated waypoint (twin_core refuses): 422",
        json_body={"waypoints": [[0.0, 0.0], [0.0, 0.0]], "speeds": [5.0]},
    )
    latlon_route = {"waypoints_latlon": [[59.9, 10.7], [59.904, 10.7], [59.904, 10.705]], "speeds": [5.0, 4.0]}
    d.call("PUT", "/v1/vessels/alpha/route", "lat/lon without origin: 422", json_body=latlon_route)
    d.call("PUT", "/v1/vessels/beta/route", "route in lat/lon", json_body=latlon_route)
    d.call("PUT", "/v1/vessels/nope/route", "unknown vessel: 404", json_body=route)
    d.call("PUT", "/v1/vessels/gamma/origin", "origin for gamma (none before)", json_body={"lat": 10.0, "lon": 20.0})
    d.call(
        "PUT",
        "/v1/vessels/gamma/origin",
        "origin by its gateway",
        auth="gw_gamma",
        json_body={"lat": 10.0, "lon": 20.0},
    )
    d.call("PUT", "/v1/vessels/gamma/origin", "origin, lat 91: 422", json_body={"lat": 91.0, "lon": 0.0})
    d.call("PUT", "/v1/vessels/gamma/origin", "origin, string: 422", json_body={"lat": "10", "lon": 20.0})
    d.call("PUT", "/v1/vessels/gamma/origin", "origin, missing lon: 422", json_body={"lat": 10.0})
    d.call("PUT", "/v1/vessels/gamma/origin", "origin, fleet read token: 403", auth="read_fleet", json_body=ORIGIN)
    d.call("PUT", "/v1/vessels/nope/origin", "origin, unknown: 404", json_body=ORIGIN)

    # --- AIS targets (before telemetry: the passes' predictions keep clear of them) ---
    target = {"target_id": "257", "t": 4.9, "x": 300.0, "y": 0.0, "sog_mps": 1.0, "cog_rad": 0.0}
    d.call("POST", "/v1/vessels/alpha/targets", "a target in m", json_body={"targets": [target]})
    d.call(
        "POST", "/v1/vessels/alpha/targets", "the same report: stale", auth="gw_alpha", json_body={"targets": [target]}
    )
    d.call(
        "POST",
        "/v1/vessels/beta/targets",
        "a target in lat/lon",
        json_body={
            "targets": [
                {
                    "target_id": "258",
                    "t": 10.0,
                    "lat": 59.903,
                    "lon": 10.7001,
                    "sog_mps": 2.0,
                    "cog_rad": 3.1,
                    "name": "B",
                }
            ]
        },
    )
    d.call(
        "POST",
        "/v1/vessels/alpha/targets",
        "lat/lon without origin: 422",
        json_body={"targets": [{**{k: v for k, v in target.items() if k not in ("x", "y")}, "lat": 1.0, "lon": 1.0}]},
    )
    d.call("POST", "/v1/vessels/alpha/targets", "sog < 0: 422", json_body={"targets": [{**target, "sog_mps": -1.0}]})
    d.call(
        "POST",
        "/v1/vessels/alpha/targets",
        "bad target id: 422",
        json_body={"targets": [{**target, "target_id": "a b"}]},
    )
    d.call("POST", "/v1/vessels/alpha/targets", "no targets: 422", json_body={"targets": []})
    d.call("POST", "/v1/vessels/alpha/targets", "missing y: 422", json_body={"targets": [{**target, "y": None}]})
    d.call("POST", "/v1/vessels/alpha/targets", "read token: 403", auth="read_alpha", json_body={"targets": [target]})
    d.call("POST", "/v1/vessels/nope/targets", "unknown: 404", json_body={"targets": [target]})
    d.call("GET", "/v1/vessels/alpha/targets", "targets before telemetry")
    d.call("GET", "/v1/vessels/delta/targets", "no targets")

    # --- telemetry: bad batches first (nothing stored), then one good batch per vessel ---
    def batch(vid: str, body: Any, note: str, auth: str | None = "admin", ctype: str = "application/json") -> Any:
        raw = body if isinstance(body, str | bytes) else json.dumps(body)
        return d.call(
            "POST", f"/v1/vessels/{vid}/telemetry", note, auth=auth, content=raw, headers={"Content-Type": ctype}
        )

    good = samples(300)  # 30 s at 10 Hz within one update interval (60 s): one pass
    batch("alpha", {"samples": [*good[:3], sample(0.3, u=99.0)]}, "u out of range: 422 samples[3].u")
    batch("alpha", {"samples": [sample(0.0, psi=7.0)]}, "psi out of range: 422")
    batch("alpha", {"samples": [sample(0.0, tau_u=None)]}, "tau_u null: 422")
    batch("alpha", {"samples": [sample(0.0, heading_from_cog="yes")]}, "flag not a bool: 422")
    batch("alpha", {"samples": [sample(1.0), sample(0.5)]}, "t not increasing: 422")
    batch("alpha", {"samples": [sample(9.0e9, x=0.0)]}, "t in the future (the year 2255): 422")
    batch("alpha", {"samples": [{k: v for k, v in sample(0.0).items() if k != "y"}]}, "missing y: 422")
    batch("alpha", {"samples": [sample(0.0, v_w=0.1)]}, "v_w without u_w: 422")
    batch("alpha", {"samples": [sample(0.0, wind_speed_mps=3.0)]}, "wind speed without angle: 422")
    batch("alpha", {"samples": [sample(0.0, extra=1.0)]}, "extra field: 422")
    batch("alpha", {"samples": []}, "empty batch: 422")
    batch("alpha", "{not json", "invalid JSON: 422")
    batch("alpha", {"samples": good[:3]}, "text/plain: 415", ctype="text/plain")
    batch("alpha", latlon_samples(3), "lat/lon list without the batch object: 422")
    batch("alpha", {"samples": latlon_samples(3)}, "lat/lon without origin: 422")
    batch("alpha", {"samples": good[:3]}, "read token: 403", auth="read_alpha")
    batch("alpha", {"samples": good[:3]}, "other gateway: 403", auth="gw_beta")
    batch("alpha", {"samples": good[:3]}, "no token: 401", auth=None)
    batch("nope", {"samples": good[:3]}, "unknown vessel: 404")
    batch("-x", {"samples": good[:3]}, "bad vessel id: 422")
    # one vessel at a time, each left to settle (its passes done) before the next one's data
    # come: which pass gets the estimation slot never depends on how fast the passes run
    batch("alpha", {"samples": good}, "30 s of samples (gateway)", auth="gw_alpha")
    batch("alpha", {"samples": good[-50:]}, "the last 5 s again: duplicates", auth="gw_alpha")
    _settle(d, "alpha")
    batch("beta", {"samples": latlon_samples(300)}, "30 s in lat/lon with log and wind (gateway)", auth="gw_beta")
    _settle(d, "beta")
    batch("gamma", {"samples": samples(50, t0=100.0)}, "5 s (gamma)")
    _settle(d, "gamma")

    d.call("GET", "/v1/vessels/alpha/telemetry", "page of 5", params={"limit": 5})
    d.call("GET", "/v1/vessels/alpha/telemetry", "since/until", params={"since": 10.0, "until": 10.5})
    d.call("GET", "/v1/vessels/alpha/telemetry", "the last page", params={"since": 29.5})
    d.call("GET", "/v1/vessels/alpha/telemetry", "all, read token", auth="read_alpha")
    d.call("GET", "/v1/vessels/beta/telemetry", "lat/lon and sensors", params={"limit": 3})
    d.call("GET", "/v1/vessels/alpha/telemetry", "limit 0: 422", params={"limit": 0})
    d.call("GET", "/v1/vessels/alpha/telemetry", "limit 10001: 422", params={"limit": 10_001})
    d.call("GET", "/v1/vessels/alpha/telemetry", "since nan: 422", params={"since": "nan"})
    d.call("GET", "/v1/vessels/alpha/telemetry", "since not a number: 422", params={"since": "soon"})
    d.call("GET", "/v1/vessels/alpha/telemetry", "beta's token: 403", auth="gw_beta")
    d.call("GET", "/v1/vessels/nope/telemetry", "unknown: 404")
    d.call("GET", "/v1/vessels/alpha/targets", "targets, ages at the latest sample")
    d.call("GET", "/v1/vessels/beta/targets", "targets with lat/lon", auth="read_fleet")
    d.call("GET", "/v1/vessels/alpha/targets", "other gateway: 403", auth="gw_beta")
    d.call("GET", "/v1/vessels/nope/targets", "unknown: 404")

    # --- the twin ---
    r = d.call("GET", "/v1/vessels/alpha/twin", "latest (revision 2)")
    etag = r.headers.get("etag", '"?"')
    d.call("GET", "/v1/vessels/alpha/twin", "If-None-Match current: 304", headers={"If-None-Match": etag})
    d.call("GET", "/v1/vessels/alpha/twin", "If-None-Match list: 304", headers={"If-None-Match": f'"7", {etag}'})
    d.call("GET", "/v1/vessels/alpha/twin", "If-None-Match *: 304", headers={"If-None-Match": "*"})
    d.call("GET", "/v1/vessels/alpha/twin", "If-None-Match old: 200", headers={"If-None-Match": '"1"'})
    d.call("GET", "/v1/vessels/beta/twin", "latest with lat/lon", auth="read_fleet")
    d.call("GET", "/v1/vessels/gamma/twin", "latest (own params)", auth="gw_gamma")
    d.call("GET", "/v1/vessels/delta/twin", "registered model only (revision 1)")
    d.call("GET", "/v1/vessels/alpha/twin", "no token: 401", auth=None)
    d.call("GET", "/v1/vessels/beta/twin", "other gateway: 403", auth="gw_alpha")
    d.call("GET", "/v1/vessels/nope/twin", "unknown: 404")
    d.call("GET", "/v1/vessels/-x/twin", "bad id: 422")
    d.call("GET", "/v1/vessels/alpha/twin/history", "history")
    d.call("GET", "/v1/vessels/alpha/twin/history", "history, limit 1", params={"limit": 1})
    d.call("GET", "/v1/vessels/alpha/twin/history", "history since 1", params={"since": 1})
    d.call("GET", "/v1/vessels/beta/twin/history", "history with lat/lon", auth="read_fleet")
    d.call("GET", "/v1/vessels/alpha/twin/history", "limit 1001: 422", params={"limit": 1001})
    d.call("GET", "/v1/vessels/alpha/twin/history", "since -1: 422", params={"since": -1})
    d.call("GET", "/v1/vessels/alpha/twin/history", "other gateway: 403", auth="gw_beta")
    d.call("GET", "/v1/vessels/nope/twin/history", "unknown: 404")
    d.call("GET", "/v1/vessels/alpha/weights", "weights")
    d.call("GET", "/v1/vessels/delta/weights", "weights of the registered model")
    d.call("GET", "/v1/vessels/alpha/weights", "no token: 401", auth=None)
    d.call("GET", "/v1/vessels/nope/weights", "unknown: 404")

    # --- predictions ---
    d.call("GET", "/v1/vessels/alpha/prediction", "horizon 5 (a target in m, a route)", params={"horizon": 5})
    d.call(
        "GET", "/v1/vessels/beta/prediction", "horizon 3 (lat/lon, a target)", params={"horizon": 3}, auth="read_fleet"
    )
    d.call("GET", "/v1/vessels/gamma/prediction", "default horizon", auth="gw_gamma")
    d.call("GET", "/v1/vessels/delta/prediction", "no telemetry: 409")
    d.call("GET", "/v1/vessels/alpha/prediction", "horizon 0: 422", params={"horizon": 0})
    d.call("GET", "/v1/vessels/alpha/prediction", "horizon 601: 422 (over the cap)", params={"horizon": 601})
    d.call("GET", "/v1/vessels/alpha/prediction", "horizon not a number: 422", params={"horizon": "far"})
    d.call("GET", "/v1/vessels/alpha/prediction", "other gateway: 403", auth="gw_beta")
    d.call("GET", "/v1/vessels/nope/prediction", "unknown: 404")

    # --- what-if ---
    sim = "/v1/vessels/alpha/simulate"
    inputs = [[3000.0, 0.0], [4000.0, 200.0], [20000.0, -5000.0]]
    d.call("POST", sim, "from the latest sample", json_body={"inputs": inputs})
    d.call(
        "POST",
        sim,
        "from a state, dt 2, a wind, a current",
        auth="read_alpha",
        json_body={
            "state": {"x": 10.0, "y": -5.0, "psi": 0.3, "u": 4.0, "v": 0.1, "r": 0.01},
            "inputs": inputs,
            "dt": 2.0,
            "wind": {"speed_mps": 8.0, "from_rad": 6.0},
            "current": {"north_mps": 0.3, "east_mps": -0.2},
        },
    )
    d.call(
        "POST",
        sim,
        "a wind per input row",
        json_body={"inputs": inputs, "wind": [{"speed_mps": float(k + 1), "from_rad": 0.1 * k} for k in range(3)]},
    )
    d.call(
        "POST",
        "/v1/vessels/beta/simulate",
        "beta from a lat/lon state",
        json_body={
            "state": {"lat": 59.9002, "lon": 10.7001, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0},
            "inputs": inputs,
        },
    )
    d.call("POST", "/v1/vessels/beta/simulate", "beta from its latest sample", json_body={"inputs": inputs})
    d.call("POST", sim, "no inputs: 422", json_body={"inputs": []})
    d.call("POST", sim, "an input row of 3: 422", json_body={"inputs": [[1.0, 2.0, 3.0]]})
    d.call("POST", sim, "tau as a string: 422", json_body={"inputs": [["1", 2.0]]})
    d.call("POST", sim, "dt 0: 422", json_body={"inputs": inputs, "dt": 0.0})
    d.call("POST", sim, "601 s of vessel time: 422 inputs", json_body={"inputs": [[0.0, 0.0]] * 601})
    d.call(
        "POST",
        sim,
        "winds of a wrong count: 422",
        json_body={"inputs": inputs, "wind": [{"speed_mps": 1.0, "from_rad": 0.0}]},
    )
    d.call(
        "POST", sim, "wind speed < 0: 422", json_body={"inputs": inputs, "wind": {"speed_mps": -1.0, "from_rad": 0.0}}
    )
    d.call(
        "POST",
        sim,
        "wind[1] bad: 422",
        json_body={"inputs": inputs[:2], "wind": [{"speed_mps": 1.0, "from_rad": 0.0}, {"speed_mps": 1.0}]},
    )
    d.call("POST", sim, "wind not an object: 422", json_body={"inputs": inputs, "wind": 3})
    d.call(
        "POST",
        sim,
        "current too strong: 422",
        json_body={"inputs": inputs, "current": {"north_mps": 99.0, "east_mps": 0.0}},
    )
    d.call(
        "POST",
        sim,
        "state lat/lon without origin: 422 state.lat",
        json_body={"state": {"lat": 1.0, "lon": 1.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0}, "inputs": inputs},
    )
    d.call(
        "POST",
        sim,
        "state x without y: 422",
        json_body={"state": {"x": 1.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0}, "inputs": inputs},
    )
    d.call("POST", sim, "extra field: 422", json_body={"inputs": inputs, "seed": 1})
    d.call("POST", "/v1/vessels/delta/simulate", "no state and no telemetry: 409 state", json_body={"inputs": inputs})
    d.call("POST", sim, "no token: 401", auth=None, json_body={"inputs": inputs})
    d.call("POST", sim, "other gateway: 403", auth="gw_beta", json_body={"inputs": inputs})
    d.call("POST", "/v1/vessels/nope/simulate", "unknown: 404", json_body={"inputs": inputs})

    # --- the stream (WebSocket) ---
    stream = "/v1/vessels/alpha/stream"
    d.stream(stream, "no token: close 4401", auth=None)
    d.stream(stream, "wrong token: close 4401", auth="bogus")
    d.stream(stream, "other gateway: close 4403", auth="gw_beta")
    d.stream("/v1/vessels/nope/stream", "unknown: close 4404")
    d.stream("/v1/vessels/-x/stream", "bad id: close 4422")
    d.stream(stream, "replay since 0, then a bad message", send=['{"since": 0}', "nope", '{"since": -1}'], expect=2)
    d.stream(
        "/v1/vessels/beta/stream",
        "token in the subprotocol, replay since 1",
        auth=None,
        subprotocols=["asv-twin", f"bearer.{d.tokens['read_fleet']}"],
        send=['{"since": 1}'],
        expect=1,
    )
    d.stream(
        f"/v1/vessels/alpha/stream?token={d.tokens['read_alpha']}",
        "token in the query",
        auth=None,
        send=['{"since": 1}'],
        expect=1,
    )

    # --- moves, late reports, deletions ---
    d.call("PUT", "/v1/vessels/beta/origin", "move beta's origin (re-expressed)", auth="gw_beta", json_body=MOVED)
    d.call("PUT", "/v1/vessels/beta/origin", "the same origin again", json_body=MOVED)
    d.call("GET", "/v1/vessels/beta", "beta after the move")
    d.call("GET", "/v1/vessels/beta/twin", "beta's twin in the new frame")
    d.call("GET", "/v1/vessels/beta/telemetry", "beta's samples in the new frame", params={"limit": 2})
    d.call("GET", "/v1/vessels/beta/targets", "beta's targets in the new frame")
    d.call(
        "POST",
        "/v1/vessels/alpha/targets",
        "a newer report and a new target",
        json_body={"targets": [{**target, "t": 29.0, "x": 310.0}, {**target, "target_id": "259", "t": 0.0}]},
    )
    d.call("GET", "/v1/vessels/alpha/targets", "alpha's targets now")
    d.call("DELETE", "/v1/vessels/delta", "delete, gateway: 403", auth="gw_alpha")
    d.call("DELETE", "/v1/vessels/delta", "delete, read token: 403", auth="read_fleet")
    d.call("DELETE", "/v1/vessels/delta", "delete delta")
    d.call("DELETE", "/v1/vessels/delta", "delete again: 404")
    d.call("DELETE", "/v1/vessels/-x", "delete, bad id: 422")
    d.call("GET", "/v1/vessels/delta", "deleted: 404")
    d.call("GET", "/v1/vessels/delta/twin", "deleted twin: 404")
    d.call("GET", "/v1/vessels", "list after the deletion")

    # --- metrics by token ---
    d.call("GET", "/metrics", "fleet read token: names", auth="read_fleet")
    d.call("GET", "/metrics", "vessel read token: 403", auth="read_alpha")
    d.call("GET", "/metrics", "gateway: 403", auth="gw_alpha")
    d.call("GET", "/metrics", "admin: names at the end")


def _limits_sequence(d: Driver) -> None:
    """The small app with tight limits: rate limits (429 with Retry-After), batch and body sizes (413)."""
    # (the admin's burst back to back: Retry-After is the refill time less the time they took)
    r = d.call("POST", "/v1/vessels", "register (1 of the burst of 4)", json_body={"vessel_id": "lim"})
    d.tokens["gw_lim"] = r.json().get("gateway_token")
    d.call("GET", "/v1/vessels/lim", "admin (2 of 4)")
    d.call("GET", "/v1/vessels/lim", "admin (3 of 4)")
    d.call("GET", "/v1/vessels/lim", "admin (4 of 4)")
    d.call("GET", "/v1/vessels/lim", "admin over its rate: 429 with Retry-After")
    d.call("GET", "/v1/vessels/lim", "the gateway has its own bucket", auth="gw_lim")
    d.call(
        "POST", "/v1/vessels/lim/telemetry", "6 samples: 413 samples", auth="gw_lim", json_body={"samples": samples(6)}
    )
    d.call(
        "POST",
        "/v1/vessels/lim/telemetry",
        "body over 4 KiB: 413 body",
        auth="gw_lim",
        json_body={"samples": samples(200)},
    )
    d.call("GET", "/healthz", "liveness is not limited", auth=None)
    for k in range(3):
        d.call("GET", "/v1/vessels", f"wrong token {k + 1}: 401, then 429", auth="bogus")


def _routes(app: Any) -> list[list[str]]:
    """[method, path] of every route of the app (WS for a WebSocket), through included routers."""

    def walk(routes: Any) -> Iterator[list[str]]:
        for r in routes:
            if hasattr(r, "original_router"):  # (FastAPI's included router)
                yield from walk(r.original_router.routes)
            elif hasattr(r, "path"):
                methods = sorted(getattr(r, "methods", None) or []) or ["WS"]
                for m in methods:
                    if m != "HEAD":
                        yield [m, r.path]
            elif hasattr(r, "routes"):
                yield from walk(r.routes)

    return sorted(walk(app.routes))


def _run_here(out: str) -> None:
    import warnings

    warnings.filterwarnings("ignore", message=".*httpx.*")  # (starlette's TestClient on httpx)
    from fastapi.testclient import TestClient

    import service
    from service.app import create_app
    from service.settings import Settings

    with tempfile.TemporaryDirectory(prefix="api-equivalence-") as tmp:
        base: dict[str, Any] = {
            "admin_token": ADMIN,
            "rerun": "off",
            "rate_limit_per_s": 0.0,
            "auth_failures_per_s": 0.0,
            "min_pass_gap_s": 0.0,
            "update_interval_s": 60.0,
            "estimation_share": 1.0,  # (no pause after an estimation: no slot depends on wall time)
            "nmpc_solver": "rti",  # (the default; named, so that both sides use the same)
        }
        started = time.perf_counter()
        norm = Normaliser(tmp)
        main_app = create_app(Settings(**base, data_dir=Path(tmp) / "main"), worker_processes=False)
        with TestClient(main_app) as client:
            d = Driver(client, norm, {"admin": ADMIN, "bogus": "adm_not-the-token"})
            _main_sequence(d)
            openapi = client.get("/openapi.json").json()
            routes = _routes(main_app)
        limits = {
            **base,
            "rate_limit_per_s": 0.01,
            "rate_limit_burst": 4,
            "auth_failures_per_s": 0.01,
            "auth_failures_burst": 2,
            "max_batch_samples": 5,
            "max_body_bytes": 4096,
        }
        with TestClient(
            create_app(Settings(**limits, data_dir=Path(tmp) / "limits"), worker_processes=False)
        ) as client:
            d2 = Driver(client, norm, {"admin": ADMIN, "bogus": "adm_not-the-token"})
            _limits_sequence(d2)
        elapsed = time.perf_counter() - started
    code = str(Path(service.__file__).resolve().parent)
    data = {
        "code": code,
        "elapsed_s": elapsed,
        "records": d.records + [{**r, "app": "limits"} for r in d2.records],
        "openapi": openapi,
        "routes": routes,
    }
    Path(out).write_text(json.dumps(data, default=float))


def _in(tree: Path, out: Path) -> dict[str, Any]:
    """The sequence run in the checkout at ``tree``, read back (the settings are the script's:
    none from this environment)."""
    return run_side(str(Path(__file__).resolve()), tree, out, CHILD_TIMEOUT_S, drop_prefix="ASV_TWIN_")


# --- comparing ---------------------------------------------------------------------------------
def _differences(a: Any, b: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    """(where, theirs, ours) of every leaf that differs."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k in a and k in b:
                out += _differences(a[k], b[k], f"{path}.{k}")
            else:
                out.append((f"{path}.{k}", a.get(k, "<absent>"), b.get(k, "<absent>")))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _differences(x, y, f"{path}[{i}]")]
    return [] if a == b and type(a) is type(b) else [(path or ".", a, b)]


def _short(v: Any, n: int = 300) -> str:
    s = json.dumps(v, sort_keys=True, default=str) if not isinstance(v, str) else repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def _resolve(schema: Any, components: dict[str, Any], depth: int = 0) -> Any:
    """``schema`` with every ``$ref`` into components/schemas replaced by what it names."""
    if depth > 40:
        return "<deep>"
    if isinstance(schema, dict):
        ref = schema.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/components/schemas/"):
            target = components.get(ref.rsplit("/", 1)[1], {"<missing>": ref})
            rest = {k: v for k, v in schema.items() if k != "$ref"}
            return _resolve({**target, **rest}, components, depth + 1)
        return {k: _resolve(v, components, depth + 1) for k, v in schema.items()}
    if isinstance(schema, list):
        return [_resolve(v, components, depth + 1) for v in schema]
    return schema


def _untyped(schema: Any) -> bool:
    """A schema that says nothing of the body's fields (``{}``, or FastAPI's ``object`` with any
    properties for a handler typed ``dict[str, Any]``): a response model in its place is added."""
    if not isinstance(schema, dict):
        return False
    shaped = ("properties", "items", "prefixItems", "anyOf", "oneOf", "allOf", "enum", "const", "$ref")
    extra = schema.get("additionalProperties", True)
    return not any(k in schema for k in shaped) and schema.get("type", "object") == "object" and extra in (True, {})


def _openapi_facts(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per kind (operations, parameters, request bodies, response schemas), keyed by operation."""
    components = doc.get("components", {}).get("schemas", {})
    facts: dict[str, dict[str, Any]] = {"operation": {}, "parameters": {}, "request body": {}, "response schema": {}}
    for path, item in sorted(doc.get("paths", {}).items()):
        for method, op in sorted(item.items()):
            if not isinstance(op, dict) or "responses" not in op:
                continue
            key = f"{method.upper()} {path}"
            facts["operation"][key] = sorted(op["responses"])
            params = {f"{p.get('in')}:{p.get('name')}": _resolve(p, components) for p in op.get("parameters", [])}
            facts["parameters"][key] = params
            facts["request body"][key] = _resolve(op.get("requestBody"), components)
            for status, resp in sorted(op["responses"].items()):
                for ctype, content in sorted((resp.get("content") or {}).items()):
                    if "schema" in content:
                        facts["response schema"][f"{key} {status} {ctype}"] = _resolve(content["schema"], components)
    return facts


def _compare_openapi(theirs: dict[str, Any], ours: dict[str, Any]) -> tuple[int, int, list[str], list[str]]:
    """(facts compared, identical, differences, added response schemas: one where the other
    revision had none, or an untyped one, :func:`_untyped`)."""
    a, b = _openapi_facts(theirs), _openapi_facts(ours)
    compared = identical = 0
    diffs: list[str] = []
    added: list[str] = []
    for kind in a:
        for key in sorted(set(a[kind]) | set(b[kind])):
            compared += 1
            if key not in b[kind]:
                diffs.append(f"openapi {kind} {key}: only in the other revision")
            elif key not in a[kind]:
                if kind == "response schema":
                    added.append(f"{key}: {_short(b[kind][key], 160)}")
                else:
                    diffs.append(f"openapi {kind} {key}: only in this checkout")
            elif a[kind][key] == b[kind][key]:
                identical += 1
            elif kind == "response schema" and _untyped(a[kind][key]) and not _untyped(b[kind][key]):
                added.append(f"{key} (was {_short(a[kind][key], 80)}): {_short(b[kind][key], 160)}")
            else:
                lines = [f"openapi {kind} {key}:"]
                for where, x, y in _differences(a[kind][key], b[kind][key])[:8]:
                    lines.append(f"    {where or '.'}\n      theirs: {_short(x)}\n      ours:   {_short(y)}")
                diffs.append("\n".join(lines))
    return compared, identical, diffs, added


def _covered(routes: list[list[str]], records: list[dict[str, Any]]) -> list[str]:
    """The routes of the app that no recorded request matched (by method and path template)."""
    seen = {(r["method"], r["path"].split("?")[0]) for r in records}
    missing = []
    for method, template in routes:
        pattern = "^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)) + "$"
        if not any(m == method and re.match(pattern, p) for m, p in seen):
            missing.append(f"{method} {template}")
    return missing


def _record_key(r: dict[str, Any]) -> str:
    where = f" [{r['app']}]" if "app" in r else ""
    return f"{r['method']} {r['path']}{where} ({r['request']['note']})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", default="HEAD", help="the git revision to compare with (default HEAD)")
    ap.add_argument("--run", default=None, help=argparse.SUPPRESS)  # (one side, into this JSON file)
    ap.add_argument("--keep", default=None, help="also write both sides' records to this directory")
    args = ap.parse_args()
    if args.run:
        _run_here(args.run)
        return 0
    with worktree(args.against) as other:
        try:
            theirs = _in(other, other.parent / "theirs.json")
            ours = _in(ROOT, other.parent / "ours.json")
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
            print(f"a side did not finish: {exc}", file=sys.stderr)
            return 2
    if args.keep:
        Path(args.keep).mkdir(parents=True, exist_ok=True)
        for name, side in (("theirs", theirs), ("ours", ours)):
            (Path(args.keep) / f"{name}.json").write_text(json.dumps(side, indent=1, sort_keys=True))
    print(
        f"compared: {theirs['code']} ({args.against}, {theirs['elapsed_s']:.0f} s) and "
        f"{ours['code']} (this checkout, {ours['elapsed_s']:.0f} s)"
    )

    differences: list[str] = []
    ta, oa = theirs["records"], ours["records"]
    same = 0
    for k in range(max(len(ta), len(oa))):
        a = ta[k] if k < len(ta) else None
        b = oa[k] if k < len(oa) else None
        if a is None or b is None:
            differences.append(f"request {k}: only {'here' if a is None else 'there'}: {_record_key(a or b)}")  # type: ignore[arg-type]
            continue
        diffs = _differences(a, b)
        if not diffs:
            same += 1
            continue
        lines = [f"request {k}: {_record_key(b)}"]
        for where, x, y in diffs[:10]:
            lines.append(f"    {where}\n      theirs: {_short(x)}\n      ours:   {_short(y)}")
        if len(diffs) > 10:
            lines.append(f"    ... and {len(diffs) - 10} more")
        differences.append("\n".join(lines))
    n_requests = max(len(ta), len(oa))

    route_diffs = sorted({tuple(r) for r in theirs["routes"]} ^ {tuple(r) for r in ours["routes"]})
    for method, path in route_diffs:
        where = "this checkout" if [method, path] in ours["routes"] else "the other revision"
        differences.append(f"route {method} {path}: only in {where}")

    o_compared, o_same, o_diffs, o_added = _compare_openapi(theirs["openapi"], ours["openapi"])
    differences += o_diffs

    print()
    print(f"{'':22}{'requests':>10}{'openapi facts':>15}{'routes':>8}")
    n_routes = len({tuple(r) for r in theirs["routes"]} | {tuple(r) for r in ours["routes"]})
    print(f"{'compared':22}{n_requests:>10}{o_compared:>15}{n_routes:>8}")
    print(f"{'identical':22}{same:>10}{o_same:>15}{n_routes - len(route_diffs):>8}")
    print(f"{'different':22}{n_requests - same:>10}{len(o_diffs):>15}{len(route_diffs):>8}")
    print(f"{'added (resp. schema)':22}{'-':>10}{len(o_added):>15}{'-':>8}")
    statuses: dict[int, int] = {}
    for r in oa:
        if isinstance(r["status"], int):
            statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    print("statuses exercised (this checkout): " + ", ".join(f"{s} x{n}" for s, n in sorted(statuses.items())))
    print(f"WebSocket sessions: {sum(r['method'] == 'WS' for r in oa)}")
    missing = _covered(ours["routes"], oa)
    print(f"routes not requested: {', '.join(missing) if missing else 'none'}")
    if o_added:
        print(f"\nresponse schemas added in this checkout ({len(o_added)}):")
        print("\n".join(f"  + {a}" for a in o_added))
    if differences:
        print(
            f"\n{len(differences)} differences against {args.against} (theirs = {args.against}, ours = this checkout):"
        )
        print("\n".join(differences[:60]))
        if len(differences) > 60:
            print(f"... and {len(differences) - 60} more")
        return 1
    print(f"\nthe API behaves identically to {args.against}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
