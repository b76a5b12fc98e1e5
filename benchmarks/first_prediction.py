"""The first prediction a new user gets: a fresh service on an empty solver cache, then restarted.

Starts the service (SQLite, default settings) with ``ASV_TWIN_CACHE_DIR`` an empty temporary
directory and measures: the time to ``/healthz`` (live) and to ``/readyz`` (its prediction process
has compiled the NMPC and the replay kernel), that a prediction asked before ready is refused at
once (503, Retry-After: the request's own time is printed), then registers a vessel, sends 10 s of
telemetry, waits for its first twin revision (the worker's pass) and times the first and the next
``--repeats`` predictions. Then it restarts the
service on the same cache and measures the time to ready again (the solvers loaded, not built).

    .venv/bin/python benchmarks/first_prediction.py [--repeats 5]

Target (issue 27): the first prediction after /readyz on a fresh cache <= 1 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients.local_service import LocalService, wait_ready


def _telemetry(n: int = 100) -> dict:
    sample = {"y": 0.0, "psi": 0.0, "u": 3.0, "v": 0.0, "r": 0.0, "tau_u": 400.0, "tau_r": 0.0}
    return {"samples": [{"t": 0.1 * k, "x": 0.3 * k, **sample} for k in range(n)]}


def _timed_get(url: str, headers: dict[str, str]) -> tuple[float, int]:
    started = time.perf_counter()
    r = httpx.get(url, headers=headers, timeout=600)
    elapsed = time.perf_counter() - started
    if r.status_code != 200:
        print(f"GET {url}: HTTP {r.status_code} {r.text[:300]}")
    return elapsed, r.status_code


def _wait_twin(url: str, headers: dict[str, str], timeout_s: float = 120.0) -> float:
    """Poll the vessel's twin until its first revision is there (a prediction starts from it);
    the time it came."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if httpx.get(url, headers=headers, timeout=10).status_code == 200:
            return time.perf_counter()
        time.sleep(0.1)
    raise TimeoutError(f"no twin revision at {url} within {timeout_s} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="predictions after the first")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="asv-first-") as tmp:
        cache, data = Path(tmp) / "cache", Path(tmp) / "data"
        cache.mkdir()
        svc = LocalService(data, env={"ASV_TWIN_CACHE_DIR": str(cache)})
        try:
            started = time.perf_counter()
            svc.start(ready=False)
            live_s = time.perf_counter() - started
            auth = {"Authorization": f"Bearer {svc.admin_token}"}
            httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": "first-1"}, headers=auth).raise_for_status()
            httpx.post(f"{svc.url}/v1/vessels/first-1/telemetry", json=_telemetry(), headers=auth).raise_for_status()
            prediction = f"{svc.url}/v1/vessels/first-1/prediction"
            refused_s, refused_status = _timed_get(prediction, auth)
            wait_ready(svc.url, proc=svc.proc)
            ready_s = time.perf_counter() - started
            twin_s = _wait_twin(f"{svc.url}/v1/vessels/first-1/twin", auth) - started
            first_s, first_status = _timed_get(prediction, auth)
            next_s = [_timed_get(prediction, auth)[0] for _ in range(args.repeats)]
            svc.stop()
            started = time.perf_counter()
            svc.start()
            restart_ready_s = time.perf_counter() - started
            files = sorted(p.name for p in cache.glob("*.casadi"))
        finally:
            svc.stop()
    print(f"fresh cache: live after {live_s:.1f} s, ready after {ready_s:.1f} s ({len(files)} compiled files: {files})")
    print(f"a prediction before ready: HTTP {refused_status} in {1e3 * refused_s:.0f} ms")
    print(f"its first twin revision after {twin_s:.1f} s")
    print(f"first prediction after ready: HTTP {first_status} in {1e3 * first_s:.0f} ms (target <= 1000 ms)")
    print(f"next {args.repeats}: median {1e3 * statistics.median(next_s):.0f} ms")
    print(f"restart on the same cache: ready after {restart_ready_s:.1f} s")
    return 0 if first_status == 200 and first_s <= 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
