"""What the e2e tests say to a running service (clients.local_service.LocalService) over plain
httpx: the admin's or a token's header, registering a vessel, posting a telemetry body, reading
the twin, its history, the stored sample times and a /metrics series. (The waiting is
tests.support.wait_until; the services come from the ``service_factory`` fixture.)"""

from __future__ import annotations

from typing import Any

import httpx
from websockets.typing import Subprotocol

from clients.local_service import LocalService


def head(token: str) -> dict[str, str]:
    """The Authorization header of ``token``."""
    return {"Authorization": f"Bearer {token}"}


def register(svc: LocalService, vessel_id: str, **extra: Any) -> str:
    """Register ``vessel_id`` (``extra``: more of the body); its gateway token."""
    r = httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": vessel_id, **extra}, headers=head(svc.admin_token))
    assert r.status_code == 201, r.text
    token: str = r.json()["gateway_token"]
    return token


def post(svc: LocalService, vessel_id: str, token: str, body: bytes, timeout: float = 30.0) -> httpx.Response:
    """POST a telemetry body (JSON bytes, e.g. clients.synthetic_track.Track.next_body)."""
    return httpx.post(
        f"{svc.url}/v1/vessels/{vessel_id}/telemetry",
        content=body,
        timeout=timeout,
        headers={**head(token), "Content-Type": "application/json"},
    )


def stored_t(svc: LocalService, vessel_id: str) -> list[float]:
    """Every stored sample's t, oldest first (paged through)."""
    out: list[float] = []
    since = None
    with httpx.Client(base_url=svc.url, headers=head(svc.admin_token), timeout=60.0) as c:
        while True:
            params = {"limit": 10_000, **({"since": since} if since is not None else {})}
            page = c.get(f"/v1/vessels/{vessel_id}/telemetry", params=params).json()
            out += [s["t"] for s in page["items"]]
            if page["next_since"] is None:
                return out
            since = page["next_since"]


def twin(svc: LocalService, vessel_id: str) -> dict[str, Any]:
    """GET .../twin (asserted 200)."""
    r = httpx.get(f"{svc.url}/v1/vessels/{vessel_id}/twin", headers=head(svc.admin_token), timeout=30.0)
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


def history(svc: LocalService, vessel_id: str) -> list[dict[str, Any]]:
    """The first 1000 revisions."""
    r = httpx.get(
        f"{svc.url}/v1/vessels/{vessel_id}/twin/history",
        params={"limit": 1000},
        headers=head(svc.admin_token),
        timeout=30.0,
    )
    assert r.status_code == 200, r.text
    items: list[dict[str, Any]] = r.json()["items"]
    return items


def metric(svc: LocalService, line_start: str) -> float:
    """The sum of the /metrics series whose lines start with ``line_start``."""
    text = httpx.get(f"{svc.url}/metrics", headers=head(svc.admin_token), timeout=30.0).text
    return sum(float(x.rsplit(" ", 1)[1]) for x in text.splitlines() if x.startswith(line_start))


# --- several replicas (tests/e2e/test_replicas.py) ------------------------------------------------
# (imported here: this part was appended to the module)
import json  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402


def status(url: str, path: str, token: str, method: str = "GET", timeout: float = 30.0, **kwargs: Any) -> int:
    """The HTTP status of one request to ``url + path`` with ``token``."""
    return httpx.request(method, f"{url}{path}", headers=head(token), timeout=timeout, **kwargs).status_code


def seconds_until(
    predicate: Callable[[], object], timeout_s: float, what: str, step_s: float = 0.02
) -> tuple[float, float]:
    """When ``predicate`` first returned something truthy, in s (wall) from the call: the start
    and the end of that look (the look before it, if any, had not seen it: it happened after
    that one's start, and before this one's end; a look is a request, slow on a loaded machine).
    Fails the test after ``timeout_s`` naming ``what``. For latencies a test reports or checks
    against a target: the timeout only bounds a hang."""
    started = time.monotonic()
    while True:
        look = time.monotonic()
        if predicate():
            return look - started, time.monotonic() - started
        if time.monotonic() - started >= timeout_s:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(step_s)


class StreamRecorder:
    """A vessel's WebSocket stream (``/v1/vessels/{id}/stream``) at ``url`` (http:// or ws://)
    with ``token``, its JSON messages appended to :attr:`messages` by a thread; a context manager
    (connected on entry, closed on exit)."""

    def __init__(self, url: str, vessel_id: str, token: str) -> None:
        base = url.replace("http://", "ws://", 1)
        self.address = f"{base}/v1/vessels/{vessel_id}/stream"
        # the token in a subprotocol, not in the URL (service.api.routes.stream)
        self.subprotocols = [Subprotocol("asv-twin"), Subprotocol(f"bearer.{token}")]
        self.messages: list[dict[str, Any]] = []
        self.error: BaseException | None = None
        self._ws: Any = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> StreamRecorder:
        from websockets.sync.client import connect

        # (closed by __exit__)
        self._ws = connect(self.address, subprotocols=self.subprotocols, open_timeout=30).__enter__()
        self._thread = threading.Thread(target=self._listen, name="stream-recorder", daemon=True)
        self._thread.start()
        return self

    def _listen(self) -> None:
        from websockets.exceptions import ConnectionClosedOK

        try:
            while True:
                self.messages.append(json.loads(self._ws.recv(timeout=600)))
        except ConnectionClosedOK:
            return
        except Exception as exc:  # noqa: BLE001 - kept for the test to show (a close by the client ends here too)
            self.error = exc

    def of_type(self, kind: str) -> list[dict[str, Any]]:
        """The messages of ``type`` ``kind`` so far, in order."""
        return [m for m in list(self.messages) if m.get("type") == kind]

    def revisions(self, kind: str = "twin") -> list[int]:
        """The ``revision`` of each message of type ``kind`` so far, in order."""
        return [int(m["revision"]) for m in self.of_type(kind)]

    def __exit__(self, *exc: object) -> None:
        if self._ws is not None:
            self._ws.__exit__(None, None, None)
        if self._thread is not None:
            self._thread.join(timeout=10)
