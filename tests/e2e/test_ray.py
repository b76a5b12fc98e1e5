"""The service's passes on a real Ray cluster (``ray start --head`` on this host, clients.local_ray;
the service connects to it by address, as replicas on several hosts would): revisions, on-demand
predictions and /metrics labelled ``executor="ray"``; and a Ray worker killed -9 in the middle of a
pass: the pass runs again (counted), nothing acknowledged is lost, no pass fails, and the vessel is
revised again at its next interval."""

from __future__ import annotations

import os
import signal
import threading
from typing import Any

import httpx
import pytest

from clients.local_ray import RayCluster
from clients.local_service import LocalService
from tests.e2e.helpers import head, history, metric, register
from tests.support import wait_until

pytestmark = pytest.mark.slow

FAST_TWIN = {"ASV_TWIN_UPDATE_INTERVAL_S": "10", "ASV_TWIN_ESTIMATION_INTERVAL_S": "30", "ASV_TWIN_WINDOW_S": "300"}


@pytest.fixture(scope="module")
def service(module_service_factory: Any, ray_head: RayCluster) -> LocalService:
    env = {**FAST_TWIN, "ASV_TWIN_EXECUTOR": "ray", "ASV_TWIN_RAY_ADDRESS": ray_head.address, "ASV_TWIN_WORKERS": "1"}
    svc: LocalService = module_service_factory(env=env, name="ray")
    return svc


def samples(t0: float, n: int) -> list[dict[str, float]]:
    """``n`` samples at 10 Hz from ``t0``: 5 m/s north, heading 0, 3 kN of surge force."""
    out = []
    for k in range(n):
        t = round(t0 + 0.1 * k, 1)
        out.append(
            {"t": t, "x": 5.0 * t, "y": 0.0, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
        )
    return out


class Feeder:
    """Posts the vessel's stream (1 s of vessel time every ``step_s`` of wall time) on a thread;
    counts the samples acknowledged."""

    def __init__(self, svc: LocalService, vessel_id: str, token: str, t0: float = 0.0, step_s: float = 0.1) -> None:
        self.url = f"{svc.url}/v1/vessels/{vessel_id}/telemetry"
        self.headers = head(token)
        self.t = t0
        self.step_s = step_s
        self.acknowledged = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def post(self, n: int) -> None:
        r = httpx.post(self.url, json={"samples": samples(self.t, n)}, headers=self.headers, timeout=60.0)
        assert r.status_code == 202, r.text
        self.acknowledged += r.json()["accepted"]
        self.t = round(self.t + 0.1 * n, 1)

    def _run(self) -> None:
        while not self._stop.wait(self.step_s):
            self.post(10)

    def __enter__(self) -> Feeder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=60)


def test_passes_and_predictions_run_on_the_ray_cluster(service: LocalService):
    token = register(service, "ray-1")
    feeder = Feeder(service, "ray-1", token)
    feeder.post(400)  # 40 s at once: due at once
    wait_until(lambda: len(history(service, "ray-1")) >= 2, timeout_s=240, what="a revision made on Ray")
    assert metric(service, 'asv_twin_worker_passes_total{executor="ray"}') >= 1
    assert metric(service, 'asv_twin_worker_passes_total{executor="local"}') == 0
    r = httpx.get(f"{service.url}/v1/vessels/ray-1/prediction", params={"horizon": 5}, headers=head(token), timeout=120)
    assert r.status_code == 200, r.text
    assert len(r.json()["states"]) == 6


def test_a_ray_worker_killed_mid_pass_reruns_the_pass_and_loses_nothing(service: LocalService, ray_head: RayCluster):
    token = register(service, "ray-kill")
    with Feeder(service, "ray-kill", token) as feeder:
        wait_until(lambda: len(history(service, "ray-kill")) >= 2, timeout_s=240, what="the first revision")
        # the pass actor's process while it runs a pass (Ray titles it ray::ComputeActor.call then)
        busy: list[int] = []
        wait_until(
            lambda: busy.extend(ray_head.worker_pids("ray::ComputeActor.call")) or busy,
            timeout_s=240,
            step_s=0.01,
            what="a pass running on the Ray actor",
        )
        os.kill(busy[0], signal.SIGKILL)
        revisions_at_kill = len(history(service, "ray-kill"))
        wait_until(
            lambda: metric(service, "asv_twin_worker_pass_retries_total") >= 1, timeout_s=240, what="the retry counted"
        )
        # revised again after the kill: the pass that ran again, then the next interval's
        wait_until(
            lambda: len(history(service, "ray-kill")) >= revisions_at_kill + 2,
            timeout_s=300,
            what="revisions after the kill",
        )
    # no pass failed, and every acknowledged sample is stored
    assert metric(service, "asv_twin_worker_faults_total") == 0
    r = httpx.get(f"{service.url}/v1/vessels/ray-kill", headers=head(service.admin_token), timeout=30)
    assert r.json()["telemetry_count"] == feeder.acknowledged
    twin = httpx.get(f"{service.url}/v1/vessels/ray-kill/twin", headers=head(token), timeout=30).json()
    assert twin["worker"]["faults"] == 0 and twin["worker"]["last_error"] is None
