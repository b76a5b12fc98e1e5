"""Access control against a real service: who may call what (every endpoint of the OpenAPI
document, and the WebSocket), read-only tokens, token rotation and revocation, rate limits; the
WebSocket's token in a subprotocol, and no token in the service's log at any level."""

from __future__ import annotations

import contextlib
import os
import secrets
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from clients.local_service import LocalService, free_port, wait_healthy
from clients.service_client import ServiceClient
from service.api.auth import hash_token
from tests.support import wait_until

NO_LIMITS = {"ASV_TWIN_RATE_LIMIT_PER_S": "0", "ASV_TWIN_AUTH_FAILURES_PER_S": "0"}
ADMIN_ONLY = {
    ("post", "/v1/vessels"),
    ("delete", "/v1/vessels/{vessel_id}"),
    ("post", "/v1/tokens"),
    ("get", "/v1/tokens"),
    ("delete", "/v1/tokens/{token_id}"),
}
WRITES = {
    ("post", "/v1/vessels/{vessel_id}/telemetry"),
    ("put", "/v1/vessels/{vessel_id}/route"),
    ("post", "/v1/vessels/{vessel_id}/token"),
    ("put", "/v1/vessels/{vessel_id}/origin"),
    ("post", "/v1/vessels/{vessel_id}/targets"),
}
OPEN = {("get", "/healthz"), ("get", "/readyz")}
BODIES = {
    "/v1/vessels": {"vessel_id": "sec-new"},
    "/v1/vessels/{vessel_id}/telemetry": {
        "samples": [
            {"t": 1.0, "x": 0.0, "y": 0.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0, "tau_u": 100.0, "tau_r": 0.0}
        ]
    },
    "/v1/vessels/{vessel_id}/route": {"waypoints": [[0, 0], [100, 0]], "speeds": [2.0]},
    "/v1/tokens": {"label": "x"},
    "/v1/vessels/{vessel_id}/origin": {"lat": 63.43, "lon": 10.39},
    "/v1/vessels/{vessel_id}/targets": {
        "targets": [{"target_id": "257000001", "t": 1.0, "x": 50.0, "y": 0.0, "sog_mps": 1.0, "cog_rad": 0.0}]
    },
}


@pytest.fixture(scope="module")
def service(module_service_factory, store_env):
    return module_service_factory(env={**NO_LIMITS, **store_env}, name="security")


@pytest.fixture(scope="module")
def fleet(service):
    """Vessels sec-a and sec-b with their gateway tokens, a reader of sec-a, a fleet reader."""
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        tokens = {v: admin.register(v)["gateway_token"] for v in ("sec-a", "sec-b")}
        tokens["reader-a"] = admin.create_read_token("sec-a", "dashboard a")["token"]
        tokens["reader-fleet"] = admin.create_read_token(None, "prometheus")["token"]
    tokens["admin"] = service.admin_token
    return tokens


def operations(service) -> list[tuple[str, str]]:
    spec = httpx.get(f"{service.url}/openapi.json").json()
    return [(method, path) for path, item in spec["paths"].items() for method in item]


def call(service, method: str, path: str, vessel: str, token: str | None) -> httpx.Response:
    url = service.url + path.replace("{vessel_id}", vessel).replace("{token_id}", "0" * 32)
    headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
    return httpx.request(method.upper(), url, json=BODIES.get(path), headers=headers, timeout=60.0)


def test_every_endpoint_refuses_missing_and_wrong_tokens(service, fleet):
    ops = operations(service)
    assert len(ops) >= 15
    for method, path in ops:
        if (method, path) in OPEN:
            continue
        for token in (None, "nope", "gw_" + "A" * 43, fleet["admin"] + "x"):
            r = call(service, method, path, "sec-a", token)
            assert r.status_code == 401, (method, path, token, r.status_code, r.text)
            assert r.json()["field"] == "authorization" and r.headers["www-authenticate"] == "Bearer"
    assert httpx.get(f"{service.url}/healthz").json() == {"status": "ok"}


@pytest.mark.parametrize("who", ["sec-a", "reader-a", "reader-fleet"])
def test_each_token_reaches_only_what_it_may(service, fleet, who):
    """403 (never 401, never the data) for another vessel, for admin operations and, for a reader,
    for writes; /metrics for the admin and a fleet reader only."""
    token = fleet[who]
    for method, path in operations(service):
        if (method, path) in OPEN:
            continue
        for vessel in ("sec-a", "sec-b", "not-registered"):
            own = vessel == "sec-a" or who == "reader-fleet"
            if path == "/metrics":
                allowed = who == "reader-fleet"
            elif "{vessel_id}" not in path:
                allowed = (method, path) not in ADMIN_ONLY  # GET /v1/vessels: filtered (below)
            else:
                allowed = (method, path) not in ADMIN_ONLY and own and ((method, path) not in WRITES or who == "sec-a")
            if (method, path) == ("post", "/v1/vessels/{vessel_id}/token") and allowed:
                continue  # rotation is tested below (it would invalidate this token)
            r = call(service, method, path, vessel, token)
            if allowed:
                assert r.status_code not in (401, 403), (who, method, path, vessel, r.status_code, r.text)
            else:
                assert r.status_code == 403, (who, method, path, vessel, r.status_code, r.text)
                assert r.json()["message"].startswith("authorization: ")
    listed = [
        v["vessel_id"]
        for v in httpx.get(f"{service.url}/v1/vessels", headers={"Authorization": f"Bearer {token}"}).json()
    ]
    assert listed == (["sec-a", "sec-b"] if who == "reader-fleet" else ["sec-a"])


def test_websocket_refusals_and_reader_access(service, fleet):
    ws = service.url.replace("http://", "ws://")
    for path, code in (
        ("/v1/vessels/sec-a/stream", 4401),
        ("/v1/vessels/sec-a/stream?token=nope", 4401),
        (f"/v1/vessels/sec-b/stream?token={fleet['sec-a']}", 4403),
        (f"/v1/vessels/sec-b/stream?token={fleet['reader-a']}", 4403),
        (f"/v1/vessels/nobody/stream?token={fleet['admin']}", 4404),
        (f"/v1/vessels/%C3%BC-boat/stream?token={fleet['admin']}", 4422),
    ):
        with pytest.raises(ConnectionClosed) as exc, connect(ws + path, open_timeout=10) as conn:
            conn.recv(timeout=10)
        assert exc.value.rcvd is not None and exc.value.rcvd.code == code, path
    # a reader may listen: it gets the stored revisions it asks for
    with connect(ws + f"/v1/vessels/sec-a/stream?token={fleet['reader-a']}", open_timeout=10) as conn:
        conn.send('{"since": 0}')
        assert '"revision":1' in conn.recv(timeout=10).replace(" ", "")


def test_rotation_and_revocation_take_effect_at_once(service, fleet):
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        old = admin.register("sec-rot")["gateway_token"]
        reader = admin.create_read_token("sec-rot", "to revoke")
    head = lambda t: {"Authorization": f"Bearer {t}"}  # noqa: E731
    url = f"{service.url}/v1/vessels/sec-rot"
    assert httpx.get(url, headers=head(old)).status_code == 200
    # the gateway rotates its own token
    r = httpx.post(f"{url}/token", headers=head(old))
    assert r.status_code == 200
    new = r.json()["gateway_token"]
    assert new.startswith("gw_") and new != old
    assert httpx.get(url, headers=head(old)).status_code == 401
    assert httpx.get(url, headers=head(new)).status_code == 200
    # the admin rotates it again
    newer = httpx.post(f"{url}/token", headers=head(service.admin_token)).json()["gateway_token"]
    assert httpx.get(url, headers=head(new)).status_code == 401
    assert (
        httpx.post(
            f"{url}/telemetry", json=BODIES["/v1/vessels/{vessel_id}/telemetry"], headers=head(newer)
        ).status_code
        == 202
    )
    # a reader cannot rotate; revoked, it is refused
    assert httpx.post(f"{url}/token", headers=head(reader["token"])).status_code == 403
    listed = httpx.get(f"{service.url}/v1/tokens", headers=head(service.admin_token)).json()
    assert reader["token_id"] in [t["token_id"] for t in listed] and all("token" not in t for t in listed)
    assert httpx.get(url, headers=head(reader["token"])).status_code == 200
    assert (
        httpx.delete(f"{service.url}/v1/tokens/{reader['token_id']}", headers=head(service.admin_token)).status_code
        == 204
    )
    assert httpx.get(url, headers=head(reader["token"])).status_code == 401
    assert (
        httpx.delete(f"{service.url}/v1/tokens/{reader['token_id']}", headers=head(service.admin_token)).status_code
        == 404
    )
    # deleting the vessel ends its gateway token
    assert httpx.delete(url, headers=head(service.admin_token)).status_code == 204
    assert httpx.get(url, headers=head(newer)).status_code == 401


def test_tokens_are_stored_hashed(service, fleet):
    url = service.env.get("ASV_TWIN_DATABASE_URL")
    if url is not None:  # PostgreSQL: every token column as the server has it
        from sqlalchemy import create_engine, text

        engine = create_engine(url)
        with engine.connect() as conn:
            stored = [
                str(row)
                for q in ("SELECT * FROM vessels", "SELECT * FROM read_tokens")
                for row in conn.execute(text(q))
            ]
        engine.dispose()
        raw = "\n".join(stored).encode()
        assert hash_token(fleet["sec-a"]).encode() in raw
    else:
        raw = (service.data_dir / "asv-twin.db").read_bytes()
        wal = service.data_dir / "asv-twin.db-wal"
        raw += wal.read_bytes() if wal.exists() else b""
    for token in (fleet["sec-a"], fleet["reader-a"], fleet["reader-fleet"]):
        assert token.encode() not in raw


def test_rate_limits_answer_429_with_retry_after(service_factory):
    # slow refills (a token every 10 s, 20 s), so that no machine refills a bucket between the
    # requests that empty it and the ones that must find it empty; the refill is waited for
    # (a refused request takes no token). The arithmetic itself: tests/service/test_ratelimit.py
    env = {
        "ASV_TWIN_RATE_LIMIT_PER_S": "0.1",
        "ASV_TWIN_RATE_LIMIT_BURST": "5",
        "ASV_TWIN_AUTH_FAILURES_PER_S": "0.05",
        "ASV_TWIN_AUTH_FAILURES_BURST": "3",
    }
    svc = service_factory(env=env)
    admin = {"Authorization": f"Bearer {svc.admin_token}"}
    token = httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": "rl-a"}, headers=admin).json()["gateway_token"]
    gw = {"Authorization": f"Bearer {token}"}
    codes = [httpx.get(f"{svc.url}/v1/vessels/rl-a", headers=gw).status_code for _ in range(8)]
    assert codes == [200] * 5 + [429] * 3
    r = httpx.get(f"{svc.url}/v1/vessels/rl-a/twin", headers=gw)
    assert r.status_code == 429 and r.json()["message"].startswith("authorization: rate limit")
    wait = int(r.headers["retry-after"])
    assert 1 <= wait <= 10
    # another token has its own bucket
    assert httpx.get(f"{svc.url}/v1/vessels/rl-a", headers=admin).status_code == 200
    # the stream is limited by the same bucket
    with (
        pytest.raises(ConnectionClosed) as exc,
        connect(
            svc.url.replace("http://", "ws://") + f"/v1/vessels/rl-a/stream?token={token}", open_timeout=10
        ) as conn,
    ):
        conn.recv(timeout=10)
    assert exc.value.rcvd.code == 4429
    wait_until(
        lambda: httpx.get(f"{svc.url}/v1/vessels/rl-a", headers=gw).status_code == 200,
        120,
        "a token back in the bucket",
        step_s=1.0,
    )
    # guessing tokens: 401 three times, then 429 for that address
    codes = [
        httpx.get(f"{svc.url}/v1/vessels/rl-a", headers={"Authorization": f"Bearer guess{i}"}).status_code
        for i in range(5)
    ]
    assert codes[:3] == [401] * 3 and codes[3:] == [429, 429]
    # a valid token from that address still works
    assert httpx.get(f"{svc.url}/v1/vessels/rl-a", headers=admin).status_code == 200
    metrics = httpx.get(f"{svc.url}/metrics", headers=admin).text
    assert 'asv_twin_rate_limited_total{kind="token"}' in metrics
    assert 'asv_twin_rate_limited_total{kind="auth_failures"}' in metrics


# --- no secret in any log ------------------------------------------------------------------------
def subprotocols(token: str) -> list[Subprotocol]:
    """The stream's subprotocols that carry a token (service.api.routes.stream)."""
    return [Subprotocol("asv-twin"), Subprotocol(f"bearer.{token}")]


def test_a_websocket_client_authenticates_by_subprotocol_without_the_token_in_the_url(service, fleet):
    ws = service.url.replace("http://", "ws://")
    with connect(ws + "/v1/vessels/sec-a/stream", subprotocols=subprotocols(fleet["reader-a"]), open_timeout=10) as c:
        assert c.subprotocol == "asv-twin"  # (the token's own subprotocol is never echoed)
        c.send('{"since": 0}')
        assert '"revision":1' in c.recv(timeout=10).replace(" ", "")
    for token, code in (("nope", 4401), (fleet["reader-a"], 4403)):
        with (
            pytest.raises(ConnectionClosed) as exc,
            connect(ws + "/v1/vessels/sec-b/stream", subprotocols=subprotocols(token), open_timeout=10) as c,
        ):
            c.recv(timeout=10)
        assert exc.value.rcvd is not None and exc.value.rcvd.code == code


def _calls_with_every_token(url: str, tokens: dict[str, str]) -> None:
    """HTTP and WebSocket calls with each token in a header, in the query and in the subprotocol,
    accepted and refused ones."""
    ws = url.replace("http://", "ws://")
    for name, token in tokens.items():
        vid = "sec-b" if name == "sec-b" else "sec-a"
        httpx.get(f"{url}/v1/vessels/{vid}/twin", headers={"Authorization": f"Bearer {token}"}, timeout=30)
        httpx.get(f"{url}/v1/vessels/{vid}/twin", params={"token": token}, timeout=30)
        httpx.get(f"{url}/v1/vessels/{vid}/twin?x=1&access_token={token}", timeout=30)
        httpx.get(f"{url}/v1/vessels/sec-b/weights", headers={"Authorization": f"bearer {token}"}, timeout=30)
        for path, kwargs in (
            (f"/v1/vessels/{vid}/stream?token={token}", {}),
            (f"/v1/vessels/{vid}/stream", {"subprotocols": subprotocols(token)}),
            (f"/v1/vessels/{vid}/stream", {"additional_headers": {"Authorization": f"Bearer {token}"}}),
            (f"/v1/vessels/nobody/stream?token={token}", {}),
        ):
            with contextlib.suppress(ConnectionClosed), connect(ws + path, open_timeout=10, **kwargs) as c:
                c.send('{"since": 0}')
                c.recv(timeout=10)


@pytest.mark.parametrize("launch", ["uvicorn", "asv-twin serve"])
def test_no_token_in_the_log_at_any_level(tmp_path, launch):
    """The service at uvicorn's most verbose level (trace: the access log, the WebSocket lines and
    every ASGI scope with its headers) after calls with tokens in headers, queries and
    subprotocols: the log names none of them, and says what it redacted."""
    admin_token = "my-own-admin-secret-" + secrets.token_hex(8)  # (a token of the user's choosing)
    log_path = tmp_path / "service.log"
    if launch == "uvicorn":
        svc = LocalService(tmp_path / "svc", env=NO_LIMITS, admin_token=admin_token, log_level="trace")
        svc.start()
        stop = svc.stop
        url = svc.url
        log_path = svc.log_path
    else:
        port = free_port()
        env = {**os.environ, **NO_LIMITS, "ASV_TWIN_ADMIN_TOKEN": admin_token, "ASV_TWIN_RERUN": "off"}
        env["ASV_TWIN_DATA_DIR"] = str(tmp_path / "svc")
        with open(log_path, "w") as out:
            proc = subprocess.Popen(
                [str(Path(sys.executable).parent / "asv-twin"), "serve", "--port", str(port), "--log-level", "trace"],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        url = f"http://127.0.0.1:{port}"

        def stop() -> None:
            proc.terminate()
            proc.wait(timeout=60)

        wait_healthy(url, 180, proc)
    try:
        with ServiceClient(url, admin_token, retry=None) as admin:
            tokens = {v: admin.register(v)["gateway_token"] for v in ("sec-a", "sec-b")}
            tokens["reader-a"] = admin.create_read_token("sec-a", "dashboard a")["token"]
        tokens["admin"] = admin_token
        tokens["wrong"] = "gw_" + secrets.token_urlsafe(32)
        _calls_with_every_token(url, tokens)
    finally:
        stop()
    log = log_path.read_text()
    assert "WebSocket /v1/vessels/sec-a/stream?token=[redacted]" in log  # (the access log ran, scrubbed)
    assert "GET /v1/vessels/sec-a/twin?token=[redacted]" in log
    assert "ASGI [" in log and "[redacted]" in log  # (the trace level ran)
    leaked = {name: log.count(token) for name, token in tokens.items() if token in log}
    assert leaked == {}, f"tokens in the log: {leaked}"
    for token in tokens.values():  # (not even a part long enough to mean anything)
        assert token[-20:] not in log
