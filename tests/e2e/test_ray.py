"""The service's passes on a real Ray cluster (``ray start --head`` on this host, clients.local_ray;
the service connects to it by address, as replicas on several hosts would): revisions, on-demand
predictions and /metrics labelled ``executor="ray"``; a Ray worker killed -9 in the middle of a
pass: the pass runs again (counted), nothing acknowledged is lost, no pass fails, and the vessel is
revised again at its next interval. Ray's tokens: a cluster started on a machine with none in
``~/.ray``, the CLI's exit 2 and a service's failed start without the cluster's token. A cluster
of two CPUs under the service's default four actors: the twin learns a fouled hull, no stall."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from clients import fleet, local_ray
from clients.local_ray import RayCluster
from clients.local_service import LocalService
from clients.service_client import ServiceClient
from clients.simulated_vessel import (
    FoulingSchedule,
    RecordingClient,
    SimulatedVessel,
    SimulatedVesselConfig,
    run_vessel,
    samples_to_arrays,
)
from tests.e2e.helpers import head, history, metric, register
from tests.support import wait_until
from twin_core.identification import damping_force_error
from twin_core.vessel import VesselParams

pytestmark = pytest.mark.slow

FAST_TWIN = {"ASV_TWIN_UPDATE_INTERVAL_S": "10", "ASV_TWIN_ESTIMATION_INTERVAL_S": "30", "ASV_TWIN_WINDOW_S": "300"}


@pytest.fixture(scope="module")
def service(module_service_factory: Any, ray_head: RayCluster) -> LocalService:
    env = {
        **FAST_TWIN,
        **ray_head.env(),
        "ASV_TWIN_EXECUTOR": "ray",
        "ASV_TWIN_RAY_ADDRESS": ray_head.address,
        "ASV_TWIN_WORKERS": "1",
    }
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


# --- tokens ------------------------------------------------------------------------------------
def without_ray_token() -> dict[str, str]:
    """This process's environment without any Ray token (what a new machine has)."""
    return {k: v for k, v in os.environ.items() if k not in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")}


def test_a_cluster_starts_with_a_token_of_its_own_on_a_machine_that_has_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))  # (no ~/.ray/auth_token)
    for var in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        monkeypatch.delenv(var, raising=False)
    with local_ray.cluster(num_cpus=1) as head:
        assert len(head.token) == 64 and int(head.token, 16) >= 0  # (256 random bits, hex)
        assert head.env() == {"RAY_AUTH_TOKEN": head.token}
        joined = subprocess.run(
            [sys.executable, "-c", f"from twin_core.ray_cluster import connect; print(connect({head.address!r}))"],
            env={**without_ray_token(), "HOME": str(home), **head.env()},
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert joined.returncode == 0 and joined.stdout.strip() == head.address, joined.stderr[-2000:]
    assert not (home / ".ray").exists()  # nothing written to HOME
    # a token given to it is the one it takes: RAY_AUTH_TOKEN, else RAY_AUTH_TOKEN_PATH's file
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(tmp_path / "token"))
    (tmp_path / "token").write_text("a" * 64 + "\n")
    assert local_ray.cluster_token() == "a" * 64
    monkeypatch.setenv("RAY_AUTH_TOKEN", "b" * 64)
    assert local_ray.cluster_token() == "b" * 64


@pytest.mark.parametrize(
    ("command", "token"),
    [(["evaluate", "--episodes", "1"], None), (["train", "--timesteps", "64", "--envs", "1"], "0" * 64)],
    ids=["evaluate-no-token", "train-wrong-token"],
)
def test_the_cli_refuses_a_cluster_without_its_token_with_exit_2(
    ray_head: RayCluster, command: list[str], token: str | None, tmp_path: Path
):
    env = without_ray_token() | ({} if token is None else {"RAY_AUTH_TOKEN": token})
    cli = Path(sys.executable).parent / "asv-twin"
    started = time.monotonic()
    r = subprocess.run(
        [str(cli), *command, "--ray", ray_head.address, "--out", str(tmp_path / command[0])],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, (command, r.returncode, r.stderr[-2000:])
    assert "RAY_AUTH_TOKEN" in r.stderr and "refused this process's token" in r.stderr, r.stderr[-2000:]
    print(f"{command[0]} without the cluster's token: exit 2 after {time.monotonic() - started:.1f} s")


def test_a_service_with_a_wrong_token_fails_to_start_and_says_why(
    service_factory: Any, ray_head: RayCluster, tmp_path: Path
):
    env = {"ASV_TWIN_EXECUTOR": "ray", "ASV_TWIN_RAY_ADDRESS": ray_head.address, "RAY_AUTH_TOKEN": "1" * 64}
    svc = LocalService(tmp_path / "svc", env=env)
    with pytest.raises(RuntimeError, match="the service exited"):
        svc.start(timeout_s=180)
    log = svc.log_path.read_text()
    assert "RAY_AUTH_TOKEN" in log and "refused this process's token" in log, log[-3000:]
    assert "1" * 64 not in log  # (the token itself is not logged)


# --- a cluster smaller than the actors ---------------------------------------------------------
@pytest.fixture(scope="module")
def small_head() -> Iterator[RayCluster]:
    """A ``ray start`` cluster of two CPUs: fewer than the service's default actors (3 + 1)."""
    with local_ray.cluster(num_cpus=2) as head:
        yield head


def test_the_default_service_on_a_two_cpu_cluster_learns_a_fouled_hull(
    module_service_factory: Any, small_head: RayCluster
):
    env = {"ASV_TWIN_EXECUTOR": "ray", "ASV_TWIN_RAY_ADDRESS": small_head.address, **small_head.env()}
    svc: LocalService = module_service_factory(env=env, name="small-ray")  # default workers: 3
    vid = "small-1"
    with ServiceClient(svc.url, svc.admin_token, retry=None) as admin:
        gw = admin.with_token(fleet.register(admin, vid))
        sim = SimulatedVessel(
            SimulatedVesselConfig(seed=5, disturbances="off", fouling=FoulingSchedule(steps=((0.0, 0.3),)))
        )
        gw.put_route(vid, sim.route.waypoints, sim.route.speeds)
        recorder = RecordingClient(gw)

        def caught_up() -> dict[str, Any] | None:
            twin = gw.get_twin(vid)
            done = twin["t_s"] is not None and twin["t_s"] >= recorder.sent[-1]["t"] - 1e-6
            return twin if done else None

        revisions = []
        for until_s in (150.0, 300.0):  # 2 x 150 s of the vessel, each caught up by the twin
            run_vessel(recorder, vid, sim, duration_s=until_s, speedup=0.0, follow_twin=False)
            twin = wait_until(caught_up, 300, "the twin caught up with the vessel", step_s=0.5)
            revisions.append(twin["revision"])
    assert revisions == sorted(revisions) and revisions[-1] >= revisions[0] + 5, revisions  # (no stall)
    compute = twin["worker"]["compute"]
    assert compute["executor"] == "ray" and compute["cpus_per_actor"] == 0.5, compute  # (2 CPUs, 4 actors)
    assert compute["passes"] == {"up": 3, "pending": 0} and compute["predictions"] == {"up": 1, "pending": 0}
    assert twin["estimator"] != "nominal" and twin["worker"]["faults"] == 0, twin
    est, truth = VesselParams.from_grouped(twin["params"]), sim.true_params()
    X = samples_to_arrays(recorder.sent[-1200:])[1]
    force_twin = damping_force_error(est, truth, X[:, 3:])
    force_stale = damping_force_error(sim.nominal, truth, X[:, 3:])
    print(f"revisions {revisions}; damping-force error twin {force_twin}, stale {force_stale}; compute {compute}")
    assert force_twin[0] < 0.5 * force_stale[0] and force_twin[1] < 0.5 * force_stale[1], (force_twin, force_stale)
    assert metric(svc, 'asv_twin_worker_actors{executor="ray",pool="passes",state="up"}') == 3
    assert metric(svc, 'asv_twin_worker_actors{executor="ray",pool="passes",state="pending"}') == 0
