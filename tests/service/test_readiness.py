"""Readiness in process: /readyz, and predictions and what-if replays refused with 503 and
Retry-After while the worker's warm-up has not ended (a warm-up held on an event here; the
service's own builds the solvers: tests/e2e/test_readiness.py), served once it has."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

from service.compute.readiness import BUILDING_RETRY_AFTER_S, Readiness
from tests.service.conftest import Api, refused, samples

SIMULATE = {"state": {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 2.0, "v": 0.0, "r": 0.0}, "inputs": [[100.0, 0.0]] * 5}


def _held(api: Api) -> tuple[threading.Event, ThreadPoolExecutor]:
    """A warm-up that ends when the event is set, in place of the app's (which has ended)."""
    gate, pool = threading.Event(), ThreadPoolExecutor(1)

    def held() -> bool:
        if not gate.wait(60.0):
            raise TimeoutError("the test never let the warm-up end")
        return True

    readiness = Readiness()
    readiness.start(pool, held)
    api.services.worker.readiness = readiness
    return gate, pool


def test_an_in_process_app_is_ready_when_it_starts(api: Api):
    r = api.get("/readyz", token=None)
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "ready" and r.json()["ready_after_s"] >= 0.0


def test_before_ready_costly_requests_get_503_with_retry_after_then_are_served(api: Api):
    api.register("ship-1")
    assert api.telemetry("ship-1", samples(50)).status_code == 202
    gate, pool = _held(api)
    try:
        r = api.get("/readyz", token=None)
        assert r.status_code == 503 and r.headers["Retry-After"] == str(BUILDING_RETRY_AFTER_S)
        assert r.json()["status"] == "starting" and "ASV_TWIN_CACHE_DIR" in r.json()["detail"]
        assert api.get("/healthz", token=None).status_code == 200  # liveness is not readiness
        for r, kind in (
            (api.get("/v1/vessels/ship-1/prediction"), "prediction"),
            (api.post("/v1/vessels/ship-1/simulate", SIMULATE), "simulate"),
        ):
            body = refused(r, 503, kind)
            assert r.headers["Retry-After"] == str(BUILDING_RETRY_AFTER_S)
            assert "not ready (starting)" in body["message"]
        # the rest of the API is served meanwhile
        assert api.get("/v1/vessels/ship-1/twin").status_code in (200, 409)
        gate.set()
        assert api.services.worker.readiness.wait(60.0)
        assert api.get("/readyz", token=None).json()["status"] == "ready"
        assert api.post("/v1/vessels/ship-1/simulate", SIMULATE).status_code == 200
    finally:
        gate.set()
        pool.shutdown()


def test_a_failed_warm_up_says_why_and_stays_not_ready(api: Api):
    def broken() -> bool:
        raise OSError("no space left on device")

    readiness, pool = Readiness(), ThreadPoolExecutor(1)
    readiness.start(pool, broken)
    api.services.worker.readiness = readiness
    assert not readiness.wait(60.0)
    pool.shutdown()
    r = api.get("/readyz", token=None)
    assert r.status_code == 503 and r.json()["status"] == "failed"
    assert "OSError: no space left on device" in r.json()["detail"]
    refused(api.get("/v1/vessels/ship-1/prediction"), 503, "prediction")


def test_ready_with_the_requests_pool_the_passes_warm_ups_not_awaited():
    """Readiness is the requests pool's; the passes' pools are sent their warm-ups at once (from
    the caller's thread) and not waited for."""
    requests = ThreadPoolExecutor(1, thread_name_prefix="requests")
    passes = ThreadPoolExecutor(2, thread_name_prefix="passes")
    gate, started = threading.Event(), []

    def warm() -> bool:
        name = threading.current_thread().name.split("_")[0]
        started.append(name)
        if name == "passes" and not gate.wait(60.0):
            raise TimeoutError("the test never let the passes' warm-ups end")
        return True

    readiness = Readiness()
    try:
        readiness.start(requests, warm, passes, 2, wait=True)
        assert readiness.ready and "requests" in started  # while the passes' still wait
    finally:
        gate.set()
        requests.shutdown()
        passes.shutdown()
    assert started.count("passes") == 2
