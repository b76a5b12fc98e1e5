"""Readiness of a real service: on a cache without the replay kernel, the service is live
(/healthz) but not ready while its prediction process compiles it: /readyz and a prediction get
503 with Retry-After (the request waits for no compile); once ready, the kernel is in the cache,
predictions are served, and a restart on the same cache loads what is there (no file rewritten)."""

from __future__ import annotations

import shutil
from pathlib import Path

import httpx

from clients.local_service import LocalService, wait_ready
from service.compute.readiness import BUILDING_RETRY_AFTER_S
from twin_core.compiled import CompileConfig
from twin_core.nmpc import NMPCConfig, get_shift, get_solver, shift_cache_path, solver_cache_path


def _seeded_cache(cache: Path) -> list[Path]:
    """A cache holding what the service's NMPC (the RTI's) compiles (built into the default cache
    first if it is not there yet: the other tests use it too), and no replay kernel; the files
    copied."""
    cfg = NMPCConfig.of_solver("rti")
    retry = cfg.retry_config()
    assert retry is not None
    get_solver(cfg), get_solver(retry), get_shift(cfg)  # (compiled into the default cache, or loaded)
    copied = []
    for source in (solver_cache_path(cfg), solver_cache_path(retry), shift_cache_path(cfg)):
        assert source.parent == CompileConfig().cache_dir and source.exists()
        copied.append(Path(shutil.copy2(source, cache / source.name)))
    return copied


def test_not_ready_until_the_solvers_are_built_then_served_and_the_cache_survives_a_restart(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    seeded = _seeded_cache(cache)
    svc = LocalService(tmp_path / "svc", env={"ASV_TWIN_CACHE_DIR": str(cache)})
    try:
        svc.start(ready=False)  # live: /healthz answers
        r = httpx.get(f"{svc.url}/readyz", timeout=10)
        assert r.status_code == 503, r.text
        assert r.headers["Retry-After"] == str(BUILDING_RETRY_AFTER_S) and r.json()["status"] == "starting"
        auth = {"Authorization": f"Bearer {svc.admin_token}"}
        assert httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": "ready-1"}, headers=auth).status_code == 201
        sample = {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 2.0, "v": 0.0, "r": 0.0, "tau_u": 300.0, "tau_r": 0.0}
        batch = {"samples": [{"t": 0.1 * k, **sample, "x": 0.2 * k} for k in range(50)]}
        assert httpx.post(f"{svc.url}/v1/vessels/ready-1/telemetry", json=batch, headers=auth).status_code == 202
        r = httpx.get(f"{svc.url}/v1/vessels/ready-1/prediction", headers=auth, timeout=10)
        assert r.status_code == 503 and r.json()["field"] == "prediction", r.text
        assert r.headers["Retry-After"] == str(BUILDING_RETRY_AFTER_S)

        wait_ready(svc.url, proc=svc.proc)
        assert httpx.get(f"{svc.url}/readyz", timeout=10).json()["status"] == "ready"
        kernels = sorted(cache.glob("replay-*.casadi"))
        assert len(kernels) == 1
        r = httpx.get(f"{svc.url}/v1/vessels/ready-1/prediction", headers=auth, timeout=60)
        assert r.status_code == 200, r.text
        assert len(r.json()["states"]) > 1

        files = {p.name: p.stat().st_mtime_ns for p in cache.glob("*.casadi")}
        assert files.keys() == {p.name for p in [*seeded, *kernels]}
        svc.stop()
        svc.start()  # (ready: loaded from the cache)
        assert {p.name: p.stat().st_mtime_ns for p in cache.glob("*.casadi")} == files
    finally:
        svc.stop()
