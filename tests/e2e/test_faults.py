"""Faults, made for real against a real service: kill -9 during heavy ingestion, a locked database,
a full disk, a vessel whose model blows up, a failing estimator and a failing NMPC (injected), slow
and vanished WebSocket clients, a Rerun viewer that goes away. Each stays with its vessel or its
request; the service stays up and loses nothing it acknowledged."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from clients.local_service import LocalService, free_port
from clients.synthetic_track import Track

FAST = {
    "ASV_TWIN_UPDATE_INTERVAL_S": "5",
    "ASV_TWIN_ESTIMATION_INTERVAL_S": "30",
    "ASV_TWIN_MIN_PASS_GAP_S": "0.2",
    "ASV_TWIN_RATE_LIMIT_PER_S": "0",
}


def head(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def register(svc: LocalService, vessel_id: str, **extra) -> str:
    r = httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": vessel_id, **extra}, headers=head(svc.admin_token))
    assert r.status_code == 201, r.text
    return r.json()["gateway_token"]


def post(svc: LocalService, vessel_id: str, token: str, body: bytes, timeout: float = 30.0) -> httpx.Response:
    return httpx.post(
        f"{svc.url}/v1/vessels/{vessel_id}/telemetry",
        content=body,
        timeout=timeout,
        headers={**head(token), "Content-Type": "application/json"},
    )


def stored_t(svc: LocalService, vessel_id: str) -> list[float]:
    out, since = [], None
    with httpx.Client(base_url=svc.url, headers=head(svc.admin_token), timeout=60.0) as c:
        while True:
            params = {"limit": 10_000, **({"since": since} if since is not None else {})}
            page = c.get(f"/v1/vessels/{vessel_id}/telemetry", params=params).json()
            out += [s["t"] for s in page["items"]]
            if page["next_since"] is None:
                return out
            since = page["next_since"]


def twin(svc: LocalService, vessel_id: str) -> dict:
    r = httpx.get(f"{svc.url}/v1/vessels/{vessel_id}/twin", headers=head(svc.admin_token), timeout=30.0)
    assert r.status_code == 200, r.text
    return r.json()


def history(svc: LocalService, vessel_id: str) -> list[dict]:
    r = httpx.get(
        f"{svc.url}/v1/vessels/{vessel_id}/twin/history",
        params={"limit": 1000},
        headers=head(svc.admin_token),
        timeout=30.0,
    )
    return r.json()["items"]


def metric(svc: LocalService, line_start: str) -> float:
    text = httpx.get(f"{svc.url}/metrics", headers=head(svc.admin_token), timeout=30.0).text
    return sum(float(x.rsplit(" ", 1)[1]) for x in text.splitlines() if x.startswith(line_start))


def wait_for(predicate, timeout_s: float, what: str, step_s: float = 0.3):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step_s)
    raise AssertionError(f"not within {timeout_s} s: {what}")


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# --- kill -9 ---------------------------------------------------------------------------------------
def test_kill_9_during_heavy_ingestion_loses_nothing_acknowledged(tmp_path):
    svc = LocalService(tmp_path / "svc", env=FAST, log_path=tmp_path / "service.log")
    svc.start()
    vessels = [f"kill-{i}" for i in range(4)]
    tokens = {v: register(svc, v) for v in vessels}
    tracks = {v: Track(seed=i + 1, rate_hz=10.0) for i, v in enumerate(vessels)}
    acked: dict[str, list[float]] = {v: [] for v in vessels}
    # a first minute of telemetry, and the worker's revisions of it
    for v in vessels:
        for _ in range(6):
            assert post(svc, v, tokens[v], tracks[v].next_body(100)).status_code == 202
        acked[v] += [tracks[v].t0 + k * tracks[v].dt for k in range(600)]
    wait_for(lambda: all(twin(svc, v)["revision"] >= 2 for v in vessels), 120, "a revision for every vessel")
    before = {v: history(svc, v) for v in vessels}
    workers = children(svc.proc.pid)
    assert workers, "the service has its worker processes"

    # heavy ingestion from 4 threads; kill -9 in the middle of it
    stop = threading.Event()

    def stream(v: str) -> None:
        with httpx.Client(timeout=10.0) as c:
            while not stop.is_set():
                k0 = tracks[v].k
                body = tracks[v].next_body(200)
                try:
                    r = c.post(
                        f"{svc.url}/v1/vessels/{v}/telemetry",
                        content=body,
                        headers={**head(tokens[v]), "Content-Type": "application/json"},
                    )
                except httpx.TransportError:
                    return  # the service is gone: this batch was not acknowledged
                if r.status_code == 202:
                    acked[v] += [tracks[v].t0 + k * tracks[v].dt for k in range(k0, k0 + 200)]

    threads = [threading.Thread(target=stream, args=(v,)) for v in vessels]
    for th in threads:
        th.start()
    time.sleep(3.0)
    n_before_kill = sum(len(a) for a in acked.values())
    os.kill(svc.proc.pid, signal.SIGKILL)
    svc.proc.wait(timeout=10)
    stop.set()
    for th in threads:
        th.join(timeout=30)
    assert n_before_kill > 4 * 600 + 1000  # it was ingesting when killed
    # the worker processes went with it
    wait_for(lambda: not any(alive(p) for p in workers), 15, "the worker processes end with the service")
    svc.proc = None

    svc.start()
    try:
        for v in vessels:
            stored = stored_t(svc, v)
            assert len(stored) == len(set(stored))
            missing = set(round(t, 3) for t in acked[v]) - set(round(t, 3) for t in stored)
            assert not missing, f"{v}: {len(missing)} acknowledged samples lost"
            # the revisions stored before the kill are there, unchanged, numbered without gaps
            after = history(svc, v)
            assert [r["revision"] for r in after] == list(range(1, len(after) + 1))
            assert after[: len(before[v])] == before[v]
        # the worker resumes: new telemetry gives new revisions
        last = {v: history(svc, v)[-1]["revision"] for v in vessels}
        for v in vessels:
            for _ in range(2):
                assert post(svc, v, tokens[v], tracks[v].next_body(100)).status_code == 202
        wait_for(lambda: all(twin(svc, v)["revision"] > last[v] for v in vessels), 120, "new revisions after restart")
    finally:
        svc.stop()


# --- the store -------------------------------------------------------------------------------------
def test_locked_database_gives_503_then_recovers(tmp_path):
    svc = LocalService(tmp_path / "svc", env={**FAST, "ASV_TWIN_SQLITE_BUSY_TIMEOUT_S": "0.5"})
    with svc:
        token = register(svc, "lock-1")
        tr = Track(seed=3)
        assert post(svc, "lock-1", token, tr.next_body(50)).status_code == 202
        body = tr.next_body(50)
        # another process takes the write lock and holds it
        other = sqlite3.connect(svc.data_dir / "asv-twin.db", timeout=5.0, isolation_level=None)
        other.execute("BEGIN IMMEDIATE")
        try:
            r = post(svc, "lock-1", token, body)
            assert r.status_code == 503, r.text
            assert r.headers["retry-after"] == "1"
            assert r.json()["field"] == "store" and "locked" in r.json()["message"]
            # so do the other writes of a gateway: a 503 naming the store, never a 500
            headers = {"Authorization": f"Bearer {token}"}
            for method, path, json_body in (
                ("PUT", "origin", {"lat": 63.4, "lon": 10.4}),
                ("PUT", "route", {"waypoints": [[0, 0], [100, 0]], "speeds": [2.0]}),
                (
                    "POST",
                    "targets",
                    {"targets": [{"target_id": "1", "t": 1.0, "x": 0.0, "y": 0.0, "sog_mps": 0.0, "cog_rad": 0.0}]},
                ),
            ):
                w = httpx.request(
                    method, f"{svc.url}/v1/vessels/lock-1/{path}", json=json_body, headers=headers, timeout=30.0
                )
                assert w.status_code == 503 and w.json()["field"] == "store", (path, w.text)
                assert "locked" in w.json()["message"] and w.headers["retry-after"] == "1"
            # reads go on: the twin from memory, the telemetry from the WAL snapshot
            assert twin(svc, "lock-1")["revision"] >= 1
            assert httpx.get(f"{svc.url}/healthz").status_code == 200
            assert len(stored_t(svc, "lock-1")) == 50
        finally:
            other.rollback()
            other.close()
        # nothing of the refused batch was stored: sent again, all of it is accepted
        r = post(svc, "lock-1", token, body)
        assert r.status_code == 202 and r.json()["accepted"] == 50 and r.json()["duplicates"] == 0
        vessel = httpx.get(f"{svc.url}/v1/vessels/lock-1", headers={"Authorization": f"Bearer {token}"}).json()
        assert vessel["origin"] is None and vessel["route"] is None  # the refused writes left nothing
        assert metric(svc, 'asv_twin_store_errors_total{reason="locked"}') >= 1


def _fill_until_refused(svc: LocalService, vessel_id: str, token: str, limit: int = 400) -> tuple[int, httpx.Response]:
    tr = Track(seed=5)
    acked = 0
    for _ in range(limit):
        r = post(svc, vessel_id, token, tr.next_body(500))
        if r.status_code != 202:
            return acked, r
        acked += r.json()["accepted"]
    raise AssertionError("the store never filled up")


def test_full_store_quota_refuses_with_503_and_keeps_what_it_acknowledged(tmp_path):
    """SQLite's max_page_count (ASV_TWIN_SQLITE_MAX_BYTES) fails writes with SQLITE_FULL, the
    error a full disk gives."""
    data = tmp_path / "svc"
    svc = LocalService(data, env={**FAST, "ASV_TWIN_SQLITE_MAX_BYTES": str(2 * 1024 * 1024)})
    with svc:
        token = register(svc, "full-1")
        acked, r = _fill_until_refused(svc, "full-1", token)
        assert r.status_code == 503 and r.json()["field"] == "store" and "full" in r.json()["message"], r.text
        assert acked > 1000
        assert len(stored_t(svc, "full-1")) == acked
        assert twin(svc, "full-1")["revision"] >= 1 and httpx.get(f"{svc.url}/healthz").status_code == 200
        assert metric(svc, 'asv_twin_store_errors_total{reason="full"}') >= 1
    # more room: the same store takes telemetry again
    svc.env["ASV_TWIN_SQLITE_MAX_BYTES"] = str(64 * 1024 * 1024)
    with svc:
        assert len(stored_t(svc, "full-1")) == acked
        assert post(svc, "full-1", token, Track(seed=5, t0=1.0e5).next_body(100)).status_code == 202


def test_full_disk(tmp_path):
    """A real full file system (a 3 MB tmpfs; needs the right to mount, else skipped)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        svc = LocalService(mnt / "svc", env=FAST, log_path=tmp_path / "service.log")
        with svc:
            token = register(svc, "disk-1")
            acked, r = _fill_until_refused(svc, "disk-1", token)
            assert r.status_code == 503 and r.json()["field"] == "store", r.text
            assert acked > 500
            assert len(stored_t(svc, "disk-1")) == acked
            assert twin(svc, "disk-1")["revision"] >= 1
            assert httpx.get(f"{svc.url}/healthz").status_code == 200
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


# --- a vessel's own faults -------------------------------------------------------------------------
def test_model_nan_estimator_and_nmpc_faults_stay_with_their_vessel(tmp_path):
    env = {**FAST, "ASV_TWIN_FAULTS": "estimator:f-est,nmpc:f-nmpc"}
    with LocalService(tmp_path / "svc", env=env) as svc:
        route = {"waypoints": [[0.0, 0.0], [0.0, -5000.0]], "speeds": [5.0]}
        tokens = {}
        for v, extra in (
            ("f-ok", {}),
            ("f-est", {}),
            ("f-nmpc", {}),
            # a model that blows up: surge time constant m11 / d_l_u = 10 ns
            ("f-nan", {"params": {"m11": 1e-3, "d_l_u": 1e5}}),
        ):
            tokens[v] = register(svc, v, **extra)
            assert httpx.put(f"{svc.url}/v1/vessels/{v}/route", json=route, headers=head(tokens[v])).status_code == 200
        tracks = {v: Track(seed=i + 2) for i, v in enumerate(tokens)}
        for _ in range(8):  # 80 s each: an estimation (after 60 s) for every vessel
            for v in tokens:
                assert post(svc, v, tokens[v], tracks[v].next_body(100)).status_code == 202

        def estimated(v: str) -> bool:
            return any((r["last_estimation_t_s"] or 0.0) >= 60.0 for r in history(svc, v))

        wait_for(lambda: all(estimated(v) for v in ("f-ok", "f-est", "f-nmpc")), 180, "passes past the estimation")
        ok, est, nmpc = twin(svc, "f-ok"), twin(svc, "f-est"), twin(svc, "f-nmpc")
        assert ok["worker"]["faults"] == 0 and ok["estimator_errors"] == {}
        # the estimator's failure is reported; the least-squares estimators still competed
        assert any(
            "injected fault: estimator" in (r["estimator_errors"] or {}).get("drl", "") for r in history(svc, "f-est")
        )
        assert est["worker"]["faults"] == 0 and est["revision"] > 1
        # the NMPC's: passes publish without a prediction, requests get a 409
        assert nmpc["revision"] > 1 and "injected fault: nmpc" in nmpc["worker"]["prediction_error"]
        r = httpx.get(f"{svc.url}/v1/vessels/f-nmpc/prediction", headers=head(tokens["f-nmpc"]), timeout=60)
        assert r.status_code == 409 and r.json()["field"] == "twin" and "nmpc" in r.json()["message"]
        assert (
            httpx.get(f"{svc.url}/v1/vessels/f-ok/prediction", headers=head(tokens["f-ok"]), timeout=60).status_code
            == 200
        )
        # the model that blows up: no non-finite revision is stored or served; it is reported
        wait_for(
            lambda: twin(svc, "f-nan")["worker"]["faults"] >= 1 or twin(svc, "f-nan")["revision"] > 1,
            60,
            "the blown-up model's pass is refused or replaced",
        )
        nan = twin(svc, "f-nan")
        assert nan["worker"]["faults"] >= 1 or nan["estimator"] != "nominal"
        if nan["worker"]["faults"]:
            assert "non-finite" in nan["worker"]["last_error"]
        for r in history(svc, "f-nan"):  # every stored revision serialises (finite)
            assert r["prediction_error"].get("position_m") is None or r["prediction_error"]["position_m"] >= 0
        r = httpx.get(f"{svc.url}/v1/vessels/f-nan/prediction", headers=head(tokens["f-nan"]), timeout=60)
        assert r.status_code in (200, 409) and (r.status_code == 200 or r.json()["field"] == "twin")
        assert metric(svc, 'asv_twin_estimator_errors_total{estimator="drl"}') >= 1
        assert metric(svc, 'asv_twin_prediction_faults_total{vessel="f-nmpc"}') >= 1
        assert httpx.get(f"{svc.url}/healthz").status_code == 200


# --- slow consumers --------------------------------------------------------------------------------
def test_stream_hub_drops_the_oldest_for_a_client_that_does_not_keep_up():
    import asyncio

    from service.metrics import Metrics
    from service.stream import StreamHub

    async def scenario() -> tuple[list[int], float]:
        metrics = Metrics()
        hub = StreamHub(asyncio.get_running_loop(), metrics, queue_size=4)
        q = hub.subscribe("v")
        other = hub.subscribe("w")
        publisher = threading.Thread(target=lambda: [hub.publish_threadsafe("v", {"n": n}) for n in range(100)])
        publisher.start()
        publisher.join()
        await asyncio.sleep(0.05)
        got = [q.get_nowait()["n"] for _ in range(q.qsize())]
        assert other.empty()
        return got, metrics.get("asv_twin_stream_messages_dropped_total")

    got, dropped = asyncio.run(scenario())
    assert got == [96, 97, 98, 99] and dropped == 96


def _raw_websocket(url: str, path: str) -> socket.socket:
    """A WebSocket handshake on a bare socket, which then never reads (a stalled client)."""
    import base64

    host, port = url.split("//")[1].split(":")
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    s.connect((host, int(port)))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    reply = b""
    while b"\r\n\r\n" not in reply:
        reply += s.recv(1)
    assert reply.startswith(b"HTTP/1.1 101"), reply
    return s


def test_slow_and_vanished_stream_clients_never_block_ingestion(tmp_path):
    env = {**FAST, "ASV_TWIN_STREAM_QUEUE_SIZE": "4", "ASV_TWIN_UPDATE_INTERVAL_S": "1", "ASV_TWIN_MIN_PASS_GAP_S": "0"}
    with LocalService(tmp_path / "svc", env=env) as svc:
        token = register(svc, "ws-slow")
        path = f"/v1/vessels/ws-slow/stream?token={token}"
        stalled = [_raw_websocket(svc.url, path) for _ in range(3)]
        gone = _raw_websocket(svc.url, path)
        gone.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        gone.close()  # a reset, no close frame
        wait_for(lambda: metric(svc, "asv_twin_stream_clients") >= 3, 30, "the stalled clients are subscribed")
        tr = Track(seed=7)
        for _ in range(60):  # 60 s of vessel time, a revision and a prediction about every second
            # (a blocked ingestion would show as the client's 10 s timeout)
            assert post(svc, "ws-slow", token, tr.next_body(10), timeout=10.0).status_code == 202
            time.sleep(0.15)
        wait_for(lambda: twin(svc, "ws-slow")["revision"] >= 10, 60, "revisions while clients do not read")
        assert len(stored_t(svc, "ws-slow")) == 600
        assert httpx.get(f"{svc.url}/healthz", timeout=5).status_code == 200
        for s in stalled:
            s.close()


def test_a_rerun_viewer_that_goes_away_blocks_nothing(tmp_path):
    port = free_port()
    viewer = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import time, rerun as rr\n"
                f"rr.init('viewer-stand-in'); rr.serve_grpc(grpc_port={port}, server_memory_limit='10MB')\n"
                "time.sleep(600)\n"
            ),
        ]
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        env = {**FAST, "ASV_TWIN_RERUN": f"rerun+http://127.0.0.1:{port}/proxy", "ASV_TWIN_UPDATE_INTERVAL_S": "2"}
        svc = LocalService(tmp_path / "svc", env=env)
        svc.start()
        token = register(svc, "rr-gone")
        tr = Track(seed=9)
        for _ in range(5):
            assert post(svc, "rr-gone", token, tr.next_body(50)).status_code == 202
        wait_for(lambda: twin(svc, "rr-gone")["revision"] >= 2, 60, "revisions while the viewer is there")
        viewer.kill()
        viewer.wait(timeout=10)
        rev = twin(svc, "rr-gone")["revision"]
        for _ in range(10):
            assert post(svc, "rr-gone", token, tr.next_body(50), timeout=10.0).status_code == 202
        wait_for(lambda: twin(svc, "rr-gone")["revision"] > rev, 60, "revisions after the viewer went away")
        started = time.monotonic()
        svc.stop()  # a graceful stop does not hang on the vanished viewer
        assert time.monotonic() - started < 28.0  # (LocalService kills after 30 s)
    finally:
        viewer.kill()
