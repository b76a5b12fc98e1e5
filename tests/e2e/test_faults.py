"""Faults, made for real against a real service: kill -9 during heavy ingestion, a locked database,
a full disk, a vessel whose model blows up, a failing estimator and a failing NMPC (injected), slow
and vanished WebSocket clients, a Rerun viewer that goes away. Each stays with its vessel or its
request; the service stays up and loses nothing it acknowledged."""

from __future__ import annotations

import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from clients.local_service import LocalService, free_port
from clients.synthetic_track import Track
from tests.e2e.helpers import head, history, metric, post, register, stored_t, twin
from tests.support import wait_until

FAST = {
    "ASV_TWIN_UPDATE_INTERVAL_S": "5",
    "ASV_TWIN_ESTIMATION_INTERVAL_S": "30",
    "ASV_TWIN_MIN_PASS_GAP_S": "0.2",
    "ASV_TWIN_RATE_LIMIT_PER_S": "0",
}


def numbers(value: Any) -> list[float]:
    """Every number in a JSON value."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return []
    if isinstance(value, (int, float)):
        return [float(value)]
    items = value.values() if isinstance(value, dict) else value
    return [x for v in items for x in numbers(v)]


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
def test_kill_9_during_heavy_ingestion_loses_nothing_acknowledged(tmp_path, service_factory, store_env):
    svc = service_factory(env={**FAST, **store_env}, log_path=tmp_path / "service.log")
    vessels = [f"kill-{i}" for i in range(4)]
    tokens = {v: register(svc, v) for v in vessels}
    tracks = {v: Track(seed=i + 1, rate_hz=10.0) for i, v in enumerate(vessels)}
    acked: dict[str, list[float]] = {v: [] for v in vessels}
    # a first minute of telemetry, and the worker's revisions of it
    for v in vessels:
        for _ in range(6):
            assert post(svc, v, tokens[v], tracks[v].next_body(100)).status_code == 202
        acked[v] += [tracks[v].t0 + k * tracks[v].dt for k in range(600)]
    wait_until(lambda: all(twin(svc, v)["revision"] >= 2 for v in vessels), 120, "a revision for every vessel")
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
    # killed while it ingests: once a thousand samples more than the first minute's are acknowledged
    wait_until(lambda: sum(len(a) for a in acked.values()) > 4 * 600 + 1000, 120, "heavy ingestion under way")
    os.kill(svc.proc.pid, signal.SIGKILL)
    svc.proc.wait(timeout=10)
    stop.set()
    for th in threads:
        th.join(timeout=30)
    # the worker processes went with it
    wait_until(lambda: not any(alive(p) for p in workers), 15, "the worker processes end with the service")
    svc.proc = None

    svc.start()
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
    wait_until(lambda: all(twin(svc, v)["revision"] > last[v] for v in vessels), 120, "new revisions after restart")


# --- the store -------------------------------------------------------------------------------------
def test_locked_database_gives_503_then_recovers(service_factory):
    svc = service_factory(env={**FAST, "ASV_TWIN_SQLITE_BUSY_TIMEOUT_S": "0.5"})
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


def test_full_store_quota_refuses_with_503_and_keeps_what_it_acknowledged(service_factory):
    """SQLite's max_page_count (ASV_TWIN_SQLITE_MAX_BYTES) fails writes with SQLITE_FULL, the
    error a full disk gives."""
    svc = service_factory(env={**FAST, "ASV_TWIN_SQLITE_MAX_BYTES": str(2 * 1024 * 1024)})
    token = register(svc, "full-1")
    acked, r = _fill_until_refused(svc, "full-1", token)
    assert r.status_code == 503 and r.json()["field"] == "store" and "full" in r.json()["message"], r.text
    assert acked > 1000
    assert len(stored_t(svc, "full-1")) == acked
    assert twin(svc, "full-1")["revision"] >= 1 and httpx.get(f"{svc.url}/healthz").status_code == 200
    assert metric(svc, 'asv_twin_store_errors_total{reason="full"}') >= 1
    # more room: the same store takes telemetry again
    svc.stop()
    svc.env["ASV_TWIN_SQLITE_MAX_BYTES"] = str(64 * 1024 * 1024)
    svc.start()
    assert len(stored_t(svc, "full-1")) == acked
    assert post(svc, "full-1", token, Track(seed=5, t0=1.0e5).next_body(100)).status_code == 202


def test_full_disk(tmp_path, service_factory):
    """A real full file system (a 3 MB tmpfs; needs the right to mount, else skipped)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        svc = service_factory(env=FAST, name="small/svc", log_path=tmp_path / "service.log")
        token = register(svc, "disk-1")
        acked, r = _fill_until_refused(svc, "disk-1", token)
        assert r.status_code == 503 and r.json()["field"] == "store", r.text
        assert acked > 500
        assert len(stored_t(svc, "disk-1")) == acked
        assert twin(svc, "disk-1")["revision"] >= 1
        assert httpx.get(f"{svc.url}/healthz").status_code == 200
        svc.stop()  # (before the file system goes)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


# --- a vessel's own faults -------------------------------------------------------------------------
def test_model_nan_estimator_and_nmpc_faults_stay_with_their_vessel(service_factory):
    svc = service_factory(env={**FAST, "ASV_TWIN_FAULTS": "estimator:f-est,nmpc:f-nmpc"})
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
    for k in range(8):  # 80 s each: an estimation (after 60 s) for every vessel; the blown-up one 40 s
        for v in tokens:
            if v != "f-nan" or k < 4:
                assert post(svc, v, tokens[v], tracks[v].next_body(100)).status_code == 202

    def estimated(v: str) -> bool:
        return any((r["last_estimation_t_s"] or 0.0) >= 60.0 for r in history(svc, v))

    wait_until(lambda: all(estimated(v) for v in ("f-ok", "f-est", "f-nmpc")), 180, "passes past the estimation")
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
        httpx.get(f"{svc.url}/v1/vessels/f-ok/prediction", headers=head(tokens["f-ok"]), timeout=60).status_code == 200
    )

    # the model that blows up, on 40 s of telemetry: a pass over 30 s or more of it replays the
    # model for 30 s (its prediction error), which is not finite, so that pass is refused and
    # counted; too little for an estimation (60 s), so nothing replaces the model. The revisions it
    # has are the registered model's and those of passes over less than 30 s (no replay: no error)
    wait_until(lambda: twin(svc, "f-nan")["worker"]["faults"] >= 1, 120, "the blown-up model's pass is refused")
    nan = twin(svc, "f-nan")
    assert nan["worker"]["last_error"].startswith("FloatingPointError: the pass gave non-finite values (")
    assert "prediction_error.model_m" in nan["worker"]["last_error"]
    revisions = history(svc, "f-nan")
    assert revisions[-1]["revision"] == nan["revision"]
    for rev in revisions:
        assert all(math.isfinite(x) for x in numbers(rev)), rev  # nothing non-finite is stored or served
        assert rev["estimator"] == "nominal" and rev["last_estimation_t_s"] is None
        assert rev["params"]["m11"] == 1e-3 and rev["params"]["d_l"][0] == 1e5
        error = rev["prediction_error"]
        assert [error.get(k) for k in ("position_m", "model_m", "with_disturbance_m", "reference_m")] == [None] * 4
        assert rev["t_s"] is None or rev["t_s"] < tracks["f-nan"].t0 + 30.0
    # a prediction from the latest sample with that model: whether the NMPC finds a trajectory
    # depends on the weights its last published pass recommended; either it does, finite, or the
    # request is refused naming the twin (never a 5xx, never a non-finite number)
    r = httpx.get(f"{svc.url}/v1/vessels/f-nan/prediction", headers=head(tokens["f-nan"]), timeout=60)
    if r.status_code == 200:
        p = r.json()
        assert all(math.isfinite(x) for x in numbers(p)) and len(p["states"]) == 11
        last_t = stored_t(svc, "f-nan")[-1]
        (last,) = httpx.get(
            f"{svc.url}/v1/vessels/f-nan/telemetry", params={"since": last_t - 0.05}, headers=head(svc.admin_token)
        ).json()["items"]
        assert p["t"][0] == last_t and p["states"][0][:2] == pytest.approx([last["x"], last["y"]])
    else:
        assert r.status_code == 409 and r.json()["field"] == "twin", r.text
        assert "cannot predict" in r.json()["message"]
    assert metric(svc, 'asv_twin_worker_faults_total{vessel="f-nan"}') == nan["worker"]["faults"]
    assert metric(svc, 'asv_twin_estimator_errors_total{estimator="drl"}') >= 1
    assert metric(svc, 'asv_twin_prediction_faults_total{vessel="f-nmpc"}') >= 1
    assert httpx.get(f"{svc.url}/healthz").status_code == 200


# --- slow consumers --------------------------------------------------------------------------------
def test_stream_hub_drops_the_oldest_for_a_client_that_does_not_keep_up():
    import asyncio

    from service.views.fanout import StreamHub
    from service.views.prometheus import Metrics

    async def scenario() -> tuple[list[int], float]:
        metrics = Metrics()
        hub = StreamHub(asyncio.get_running_loop(), metrics, queue_size=4)
        q = hub.subscribe("v")
        other = hub.subscribe("w")
        loop = asyncio.get_running_loop()
        handed: asyncio.Future[None] = loop.create_future()

        def publish() -> None:
            for n in range(100):
                hub.publish_threadsafe("v", {"n": n})
            # (the loop runs what a thread hands it in order: once this has run, so have the 100)
            loop.call_soon_threadsafe(handed.set_result, None)

        publisher = threading.Thread(target=publish)
        publisher.start()
        publisher.join()
        await handed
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


def _send_text(sock: socket.socket, text: str) -> None:
    """One masked text frame from a raw WebSocket client (RFC 6455: a client masks its frames)."""
    payload = text.encode()
    assert len(payload) < 126
    key = os.urandom(4)
    sock.sendall(bytes([0x81, 0x80 | len(payload)]) + key + bytes(b ^ key[i % 4] for i, b in enumerate(payload)))


def test_slow_and_vanished_stream_clients_never_block_ingestion(service_factory):
    """Three clients that never read and one that vanished (a reset, no close frame) hold neither
    ingestion nor the twin up: their oldest messages are dropped (counted). Counted in events the
    test itself causes, not per second: each batch below is one update interval (1 s) of vessel
    time, so it makes exactly one pass, one revision and its prediction, each waited for. The
    stalled clients ask for every stored revision again and again (``{"since": 0}``) and never
    read the answers, until their connections' buffers are full; then batches go on until the
    stream's queues overflow (messages dropped), and ten more each make their revision too."""
    env = {
        **FAST,
        "ASV_TWIN_STREAM_QUEUE_SIZE": "4",
        "ASV_TWIN_UPDATE_INTERVAL_S": "1",
        "ASV_TWIN_MIN_PASS_GAP_S": "0",
        "ASV_TWIN_ESTIMATION_INTERVAL_S": "3600",  # (one estimation, after 60 s: the passes stay light)
    }
    svc = service_factory(env=env)
    token = register(svc, "ws-slow")
    path = f"/v1/vessels/ws-slow/stream?token={token}"
    stalled = [_raw_websocket(svc.url, path) for _ in range(3)]
    gone = _raw_websocket(svc.url, path)
    gone.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    gone.close()  # a reset, no close frame
    wait_until(lambda: metric(svc, "asv_twin_stream_clients") >= 3, 30, "the stalled clients are subscribed")
    tr = Track(seed=7)
    batches = 0

    def one_batch_one_revision() -> None:
        nonlocal batches
        # (a blocked ingestion would show as the client's 10 s timeout)
        assert post(svc, "ws-slow", token, tr.next_body(10), timeout=10.0).status_code == 202
        batches += 1
        wait_until(lambda: twin(svc, "ws-slow")["revision"] >= 1 + batches, 60, f"the revision of batch {batches}")

    for _ in range(20):
        one_batch_one_revision()
    # 300 replays of the 21 revisions (about 1.5 kB each) to each: more than a socket's buffers
    # (4 MB at most here) and the server's write buffer hold
    for sock in stalled:
        for _ in range(300):
            _send_text(sock, '{"since": 0}')
    # (the server writes the replays while the batches go on: how many batches pass before the
    # buffers are full depends on the machine's speed, so the bound is a generous time, not a count)
    deadline = time.monotonic() + 900.0
    while metric(svc, "asv_twin_stream_messages_dropped_total") == 0:
        assert time.monotonic() < deadline, f"the queues of clients that never read did not overflow ({batches})"
        one_batch_one_revision()
    for _ in range(10):
        one_batch_one_revision()
    final = twin(svc, "ws-slow")
    assert final["revision"] == 1 + batches and final["worker"]["faults"] == 0
    assert metric(svc, "asv_twin_revisions_total") == batches
    assert len(stored_t(svc, "ws-slow")) == 10 * batches
    assert metric(svc, "asv_twin_stream_clients") == 3  # the vanished one was let go
    assert httpx.get(f"{svc.url}/healthz", timeout=5).status_code == 200
    for sock in stalled:
        sock.close()


def test_a_rerun_viewer_that_goes_away_blocks_nothing(service_factory):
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

    def listening() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    try:
        wait_until(listening, 60, "the stand-in viewer listens", step_s=0.2)
        env = {**FAST, "ASV_TWIN_RERUN": f"rerun+http://127.0.0.1:{port}/proxy", "ASV_TWIN_UPDATE_INTERVAL_S": "2"}
        svc = service_factory(env=env)
        token = register(svc, "rr-gone")
        tr = Track(seed=9)
        for _ in range(5):
            assert post(svc, "rr-gone", token, tr.next_body(50)).status_code == 202
        wait_until(lambda: twin(svc, "rr-gone")["revision"] >= 2, 60, "revisions while the viewer is there")
        viewer.kill()
        viewer.wait(timeout=10)
        rev = twin(svc, "rr-gone")["revision"]
        for _ in range(10):
            assert post(svc, "rr-gone", token, tr.next_body(50), timeout=10.0).status_code == 202
        wait_until(lambda: twin(svc, "rr-gone")["revision"] > rev, 60, "revisions after the viewer went away")
        proc = svc.proc
        svc.stop(timeout_s=120.0)  # SIGTERM; only a service that does not end by itself is killed
        # uvicorn ends a graceful shutdown by re-raising the SIGTERM (a kill would be -SIGKILL)
        assert proc is not None and proc.returncode == -signal.SIGTERM, "the stop hung on the vanished viewer"
    finally:
        viewer.kill()
