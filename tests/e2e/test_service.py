"""The service against a real uvicorn on loopback, through httpx (and a WebSocket client)."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import threading
import time

import httpx
import numpy as np
import pytest

from clients.local_service import LocalService
from clients.service_client import ServiceClient, ServiceError
from clients.simulated_vessel import (
    FoulingSchedule,
    RecordingClient,
    SimulatedVessel,
    SimulatedVesselConfig,
    run_vessel,
    samples_to_arrays,
)
from tests.support import wait_until
from twin_core.identification import damping_force_error, open_loop_error
from twin_core.rl.actions import WeightBounds
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import VesselParams

pytestmark = pytest.mark.slow

FAST_TWIN = {"ASV_TWIN_UPDATE_INTERVAL_S": "10", "ASV_TWIN_ESTIMATION_INTERVAL_S": "30", "ASV_TWIN_WINDOW_S": "300"}


@pytest.fixture(scope="module")
def service(module_service_factory, store_env):
    return module_service_factory(env={**FAST_TWIN, **store_env}, name="service")


def sample(t: float, **over) -> dict:
    s = {"t": t, "x": 1.0 * t, "y": 0.0, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
    s.update(over)
    return s


def new_vessel(admin: ServiceClient, vessel_id: str) -> ServiceClient:
    created = admin.register(vessel_id)
    assert created["vessel_id"] == vessel_id and created["revision"] == 1
    assert created["gateway_token"].startswith("gw_")
    return admin.with_token(created["gateway_token"])


# --- registration and auth -----------------------------------------------------------------------
def test_register_conflict_and_token_shown_once(service, admin):
    gw = new_vessel(admin, "reg-1")
    with pytest.raises(ServiceError) as exc:
        admin.register("reg-1")
    assert exc.value.status == 409 and "already exists" in exc.value.message
    v = gw.get_vessel("reg-1")
    assert "gateway_token" not in v and v["telemetry_count"] == 0 and v["params"]["m11"] == pytest.approx(3980.0)
    # the gateway sees only its own vessel in the list; the admin sees all
    assert [x["vessel_id"] for x in gw.list_vessels()] == ["reg-1"]
    assert "reg-1" in [x["vessel_id"] for x in admin.list_vessels()]


def test_telemetry_idempotent_paged_and_heading_wrapped(service, admin):
    gw = new_vessel(admin, "tel-1")
    first = [sample(0.1 * k) for k in range(250)]
    assert gw.post_telemetry("tel-1", first)["accepted"] == 250
    again = [sample(0.1 * k) for k in range(200, 300)]  # 50 resent, 50 new
    ack = gw.post_telemetry("tel-1", again)
    assert ack["accepted"] == 50 and ack["duplicates"] == 50 and ack["last_t"] == pytest.approx(29.9)
    wrapped = gw.post_telemetry("tel-1", [sample(100.0, psi=4.0)])
    assert wrapped["accepted"] == 1
    v = gw.get_vessel("tel-1")
    assert v["telemetry_count"] == 301 and v["last_t"] == pytest.approx(100.0)
    page = gw.get_telemetry("tel-1", limit=120)
    assert len(page["items"]) == 120 and page["items"][0]["t"] == 0.0
    ts = [s["t"] for s in gw.all_telemetry("tel-1", page=120)]
    assert len(ts) == 301 and all(b > a for a, b in itertools.pairwise(ts))
    last = gw.get_telemetry("tel-1", since=99.0)["items"]
    assert len(last) == 1 and last[0]["psi"] == pytest.approx(4.0 - 2 * math.pi)
    window = gw.get_telemetry("tel-1", since=1.0, until=2.0)["items"]
    assert [round(s["t"], 1) for s in window] == [1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0]


# --- the twin end to end -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drift_service(module_service_factory):
    """The drift test's own service, on SQLite: the twin's learning does not depend on the store,
    and its store's parts (revisions, the stream, a restart) run on PostgreSQL in
    tests/e2e/test_replicas.py and the kill -9 test of test_faults (the suite's time budget)."""
    return module_service_factory(env=FAST_TWIN, name="drift")


@pytest.fixture(scope="module")
def drift_admin(drift_service):
    with ServiceClient(drift_service.url, drift_service.admin_token, retry=None) as client:
        yield client


def test_twin_corrects_drift_serves_weights_predictions_stream_and_survives_restart(drift_service, drift_admin):
    from websockets.sync.client import connect

    service, admin = drift_service, drift_admin

    vid = "drift-1"
    gw = new_vessel(admin, vid)
    token = gw._http.headers["authorization"].split()[1]
    messages: list[dict] = []
    stack = contextlib.ExitStack()
    ws = stack.enter_context(
        connect(service.url.replace("http://", "ws://") + f"/v1/vessels/{vid}/stream?token={token}", open_timeout=10)
    )

    def listen() -> None:
        try:
            while True:
                messages.append(json.loads(ws.recv(timeout=300)))
        except Exception:  # noqa: BLE001 - closed at the end of the test
            return

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()

    # a hull 30% fouled from the start; the twin starts from the clean-hull model
    sim = SimulatedVessel(
        SimulatedVesselConfig(seed=5, disturbances="off", fouling=FoulingSchedule(steps=((0.0, 0.3),)))
    )
    gw.put_route(vid, sim.route.waypoints, sim.route.speeds)
    recorder = RecordingClient(gw)
    sent = recorder.sent

    def caught_up(extra=lambda twin: True, what: str = "the twin caught up", timeout_s: float = 240.0) -> dict:
        def ready() -> dict | None:
            twin = gw.get_twin(vid)
            done = twin["t_s"] is not None and twin["t_s"] >= sent[-1]["t"] - 1e-6 and extra(twin)
            return twin if done else None

        return wait_until(ready, timeout_s, what, step_s=0.5)

    # 4 minutes as fast as the vessel computes, then (the worker caught up: a proposal waits for
    # newer data to be judged on) 2 more
    run_vessel(recorder, vid, sim, duration_s=240.0, speedup=0.0, follow_twin=False)
    caught_up()
    run_vessel(recorder, vid, sim, duration_s=360.0, speedup=0.0, follow_twin=False)
    last_t = sent[-1]["t"]
    twin = caught_up(lambda twin: twin["estimator"] != "nominal", "a model estimated from the fouled hull's data")
    assert twin["estimator"] in ("least_squares", "sea", "drl"), twin
    assert twin["t_s"] == pytest.approx(last_t)

    # the damping moved toward the truth, and the twin predicts the last 2 minutes better
    est = VesselParams.from_grouped(twin["params"])
    truth = sim.true_params()
    t, X, U = samples_to_arrays(sent[-1200:])
    force_twin = damping_force_error(est, truth, X[:, 3:])
    force_stale = damping_force_error(sim.nominal, truth, X[:, 3:])
    assert force_twin[0] < 0.5 * force_stale[0] and force_twin[1] < 0.5 * force_stale[1], (force_twin, force_stale)
    window = TelemetryWindow(t, X, U)
    err_twin = open_loop_error(est, window).mean()
    err_stale = open_loop_error(sim.nominal, window).mean()
    assert err_twin < 0.5 * err_stale, (err_twin, err_stale)
    assert twin["prediction_error"]["model_m"] < err_stale
    assert twin["uncertainty"] is not None and set(twin["uncertainty"]["identified"]) >= {"d_l_u", "m11"}
    assert len(twin["disturbance_estimate"]) == 3 and twin["worker"]["faults"] == 0

    # ETag / If-None-Match
    assert gw.get_twin(vid, etag=str(twin["revision"])) is None
    r = httpx.get(f"{service.url}/v1/vessels/{vid}/twin", headers={"Authorization": f"Bearer {token}"})
    assert r.headers["etag"] == f'"{twin["revision"]}"'

    # history: revisions in order, the first one the clean hull
    hist = gw.twin_history(vid, limit=1000)["items"]
    revs = [h["revision"] for h in hist]
    assert revs == sorted(revs) and revs[0] == 1 and revs[-1] == twin["revision"]
    assert hist[0]["params"]["d_l"] == pytest.approx(VesselParams.telemetron().to_grouped()["d_l"])

    # weights: within the policy's bounds (eq. 17-19); zero rows stay zero
    w = gw.get_weights(vid)
    assert len(w["Q"]) == 6 and len(w["R"]) == 2 and len(w["W"]) == 6 and w["revision"] == twin["revision"]
    bounds = WeightBounds()
    acted = [w["Q"][2], w["Q"][3], w["Q"][5], w["R"][0], w["R"][1], w["W"][2], w["W"][3], w["W"][5]]
    assert all(lo - 1e-9 <= a <= hi + 1e-9 for a, lo, hi in zip(acted, bounds.lower, bounds.upper, strict=True)), acted

    # prediction: from the latest sample, 1 s steps, the plan within the NMPC horizon or the loop beyond
    for horizon in (10, 25):
        p = gw.get_prediction(vid, horizon=horizon)
        assert len(p["states"]) == horizon + 1 and len(p["inputs"]) == horizon
        assert p["t"][0] == pytest.approx(last_t) and np.allclose(np.diff(p["t"]), 1.0)
        assert p["states"][0][:2] == pytest.approx([sent[-1]["x"], sent[-1]["y"]])
        assert p["solver_failures"] == 0 and not p["solver_status"].startswith("failed")
        speed = np.hypot(*np.diff(np.array(p["states"])[:, :2], axis=0).T)
        assert np.all(speed < 9.0) and np.all(speed > 1.0)  # m per 1 s step: it sails on
    with pytest.raises(ServiceError) as exc:
        gw.get_prediction(vid, horizon=0)
    assert exc.value.status == 422 and "horizon" in exc.value.message

    # the stream carried the new revisions and predictions
    wait_until(lambda: any(m["type"] == "prediction" for m in messages), 30, "a prediction on the stream")
    twin_msgs = [m for m in messages if m["type"] == "twin"]
    assert twin_msgs and max(m["revision"] for m in twin_msgs) >= 2
    assert any(m["type"] == "prediction" and len(m["states"]) == 11 for m in messages)
    # replay on request
    ws.send(json.dumps({"since": twin["revision"] - 1}))
    wait_until(
        lambda: any(m["type"] == "twin" and m["revision"] == twin["revision"] for m in messages[len(twin_msgs) :]),
        30,
        "the replayed revision on the stream",
    )
    stack.close()

    # metrics (the admin's: they name every vessel)
    text = admin.metrics()
    ingested = [line for line in text.splitlines() if line.startswith("asv_twin_samples_ingested_total")]
    assert ingested and float(ingested[0].split()[-1]) >= len(sent)
    assert "asv_twin_worker_passes_total" in text and "asv_twin_worker_lag_seconds" in text

    # restart: the same revision and every sample
    service.stop()
    service.start()
    again = gw.get_twin(vid)
    assert again["revision"] == twin["revision"] and again["params"] == twin["params"]
    stored = gw.all_telemetry(vid, page=10_000)
    assert len(stored) == len(sent)
    assert np.allclose([s["t"] for s in stored], [s["t"] for s in sent])
    assert np.allclose([s["tau_u"] for s in stored], [s["tau_u"] for s in sent])


def test_delete_vessel(service, admin):
    gw = new_vessel(admin, "del-1")
    gw.post_telemetry("del-1", [sample(0.0), sample(1.0)])
    with pytest.raises(ServiceError) as exc:
        gw.delete_vessel("del-1")
    assert exc.value.status == 403
    admin.delete_vessel("del-1")
    with pytest.raises(ServiceError) as exc:
        admin.get_vessel("del-1")
    assert exc.value.status == 404
    # its token is gone with it
    with pytest.raises(ServiceError) as exc:
        gw.get_twin("del-1")
    assert exc.value.status == 401


def test_rerun_fleet_recording(tmp_path):
    """ASV_TWIN_RERUN=save: the whole fleet in one .rrd (recording id "fleet") that the rerun CLI
    verifies, with the vessel's map (NED and, as it has an origin, lat/lon), cross-track error,
    parameter, prediction-error and disturbance entities in it."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    svc = LocalService(tmp_path / "svc", env={**FAST_TWIN, "ASV_TWIN_RERUN": "save"})
    with svc:
        admin = ServiceClient(svc.url, svc.admin_token)
        gw = admin.with_token(admin.register("rr-1", origin=(63.43, 10.39))["gateway_token"])
        sim = SimulatedVessel(SimulatedVesselConfig(seed=8, disturbances="off"))
        gw.put_route("rr-1", sim.route.waypoints, sim.route.speeds)
        run_vessel(gw, "rr-1", sim, duration_s=40.0, speedup=0.0, follow_twin=False)
        wait_until(lambda: (gw.get_twin("rr-1")["t_s"] or 0.0) >= 39.0, 60, "a revision of the whole run")
        assert gw.get_twin("rr-1")["revision"] >= 2
        admin.close()
    rrd = tmp_path / "svc" / "rerun" / "fleet.rrd"
    assert rrd.exists() and rrd.stat().st_size > 1000
    assert sorted(p.name for p in rrd.parent.glob("*.rrd")) == ["fleet.rrd"]
    rerun_cli = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert rerun_cli is not None
    out = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    printed = subprocess.run([rerun_cli, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120).stdout
    assert '"fleet"' in printed  # the recording id
    for entity in (
        "/map/rr-1/path/0",
        "/map/rr-1/prediction",
        "/map/rr-1/route",
        "/map/rr-1/vessel",
        "/geo/rr-1/route",
        "/geo/rr-1/path/0",
        "/geo/rr-1/prediction",
        "/cte/rr-1",
        "/params/rr-1/d_l_u",
        "/prediction_error/rr-1/model_m",
        "/disturbance/rr-1/x_n",
        "/events/rr-1",
    ):
        assert entity in printed, entity


def test_a_failing_vessel_never_stops_the_others(service, admin):
    """A vessel whose stored twin state is corrupt (a negative mass, written behind the service's
    back): its passes fail, are counted and shown in its status; the other vessel goes on."""
    from sqlalchemy import create_engine, text

    bad, good = new_vessel(admin, "fault-bad"), new_vessel(admin, "fault-good")
    body = admin.twin_history("fault-bad")["items"][0]
    url = service.env.get("ASV_TWIN_DATABASE_URL") or f"sqlite:///{service.data_dir / 'asv-twin.db'}"
    db = create_engine(url)
    with db.begin() as conn:
        q = "SELECT body FROM twin_revisions WHERE vessel_id = 'fault-bad' AND revision = 1"
        stored = conn.execute(text(q)).scalar_one()
        stored = json.loads(stored) if isinstance(stored, str) else stored
        stored["params"]["m11"] = -1.0
        conn.execute(
            text(
                "INSERT INTO twin_revisions (vessel_id, revision, updated_at, t_s, body) "
                "VALUES ('fault-bad', 2, :u, NULL, :b)"
            ),
            {"u": time.time(), "b": json.dumps(stored)},
        )
    db.dispose()
    assert body["revision"] == 1
    for client, vid in ((bad, "fault-bad"), (good, "fault-good")):
        sim = SimulatedVessel(SimulatedVesselConfig(seed=9, disturbances="off"))
        run_vessel(client, vid, sim, duration_s=30.0, speedup=0.0, follow_twin=False)

    def both_seen() -> dict | None:
        status = httpx.get(
            f"{service.url}/v1/vessels/fault-good/twin", headers={"Authorization": f"Bearer {service.admin_token}"}
        ).json()
        faults = admin.metrics()
        done = (status["t_s"] or 0.0) >= 29.0 and 'asv_twin_worker_faults_total{vessel="fault-bad"}' in faults
        return status if done else None

    status = wait_until(both_seen, 60, "the good vessel revised and the bad one's fault counted", step_s=0.5)
    assert status["revision"] >= 2 and status["worker"]["faults"] == 0
    line = [x for x in admin.metrics().splitlines() if x.startswith('asv_twin_worker_faults_total{vessel="fault-bad"}')]
    assert line and float(line[0].split()[-1]) >= 1
    r = httpx.get(
        f"{service.url}/v1/vessels/fault-bad/twin", headers={"Authorization": f"Bearer {service.admin_token}"}
    )
    assert r.status_code == 200 and r.json()["worker"]["faults"] >= 1 and "m11" in r.json()["worker"]["last_error"]
    r = httpx.get(
        f"{service.url}/v1/vessels/fault-bad/prediction", headers={"Authorization": f"Bearer {service.admin_token}"}
    )
    assert r.status_code == 409 and "m11" in r.json()["message"]
    assert admin.healthz()["status"] == "ok"


def test_async_client_and_openapi(service, admin):
    import asyncio

    from clients.service_client import AsyncServiceClient

    async def run() -> tuple[dict, dict, dict]:
        async with AsyncServiceClient(service.url, service.admin_token) as a:
            created = await a.register("async-1")
        async with AsyncServiceClient(service.url, created["gateway_token"], batch_size=40) as g:
            ack = await g.post_telemetry("async-1", [sample(0.1 * k) for k in range(100)])  # 3 requests
            page = await g.get_telemetry("async-1", limit=1000)
            twin = await g.get_twin("async-1")
        return ack, page, twin

    ack, page, twin = asyncio.run(run())
    assert ack == {"accepted": 100, "duplicates": 0, "last_t": pytest.approx(9.9)}
    assert len(page["items"]) == 100 and twin["vessel_id"] == "async-1" and twin["revision"] >= 1
    spec = httpx.get(f"{service.url}/openapi.json").json()
    paths = spec["paths"]
    for path, method in (
        ("/v1/vessels", "post"),
        ("/v1/vessels/{vessel_id}/telemetry", "post"),
        ("/v1/vessels/{vessel_id}/twin", "get"),
        ("/v1/vessels/{vessel_id}/twin/history", "get"),
        ("/v1/vessels/{vessel_id}/weights", "get"),
        ("/v1/vessels/{vessel_id}/prediction", "get"),
        ("/v1/vessels/{vessel_id}/route", "put"),
        ("/healthz", "get"),
        ("/metrics", "get"),
    ):
        assert method in paths[path], (path, method)
    body = paths["/v1/vessels/{vessel_id}/telemetry"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body["properties"]["samples"]["items"]["$ref"] == "#/components/schemas/Sample"
    sample_schema = spec["components"]["schemas"]["Sample"]
    assert set(sample_schema["required"]) == {"t", "psi", "u", "v", "r"}  # (tau_u, tau_r: when reported)
    assert {"tau_u", "tau_r", "heading_from_cog"} <= set(sample_schema["properties"])
    assert sample_schema["oneOf"] == [{"required": ["x", "y"]}, {"required": ["lat", "lon"]}]  # the position
    assert httpx.get(f"{service.url}/docs").status_code == 200


def test_service_client_retries_then_reports():
    """The retry policy, against a transport that answers 503 (Retry-After 0) twice, then 202;
    and a 422 that is not retried but raised with the service's message."""
    calls = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request.url.path)
        if len(calls) <= 2:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"detail": "busy", "message": "busy"})
        if json.loads(request.content)["samples"][0]["t"] < 0:
            return httpx.Response(422, json={"detail": [], "message": "samples[0].t: Input should be >= 0"})
        return httpx.Response(202, json={"accepted": 1, "duplicates": 0, "last_t": 1.0})

    from clients.service_client import RetryPolicy

    with ServiceClient(
        "http://127.0.0.1:9",
        "tok",
        retry=RetryPolicy(attempts=4, backoff_s=0.0),
        transport=httpx.MockTransport(handler),
    ) as c:
        assert c.post_telemetry("v", [sample(1.0)]) == {"accepted": 1, "duplicates": 0, "last_t": 1.0}
        assert len(calls) == 3
        with pytest.raises(ServiceError) as exc:
            c.post_telemetry("v", [sample(-1.0)])
        assert exc.value.status == 422 and "samples[0].t" in exc.value.message and len(calls) == 4
