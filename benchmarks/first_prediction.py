"""The first prediction a new user gets: a fresh service on an empty solver cache, then restarted.

Starts the service (SQLite, default settings) with ``ASV_TWIN_CACHE_DIR`` an empty temporary
directory and measures: the time to ``/healthz`` (live) and to ``/readyz`` (its prediction process
has compiled the NMPC and the replay kernel), that a prediction asked before ready is refused at
once (503, Retry-After: the request's own time is printed), then registers a vessel, sends 10 s of
telemetry and times the first and the next ``--repeats`` predictions. Then it restarts the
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
    return time.perf_counter() - started, r.status_code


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
            first_s, first_status = _timed_get(prediction, auth)
            next_s = [_timed_get(prediction, auth)[0] for _ in range(args.repeats)]
            svc.stop()
            started = time.perf_counter()
            svc.start()
            restart_ready_s = time.perf_counter() - started
            files = sorted(p.name for p in cache.iterdir())
        finally:
            svc.stop()
    print(f"fresh cache: live after {live_s:.1f} s, ready after {ready_s:.1f} s ({len(files)} compiled files: {files})")
    print(f"a prediction before ready: HTTP {refused_status} in {1e3 * refused_s:.0f} ms")
    print(f"first prediction after ready: HTTP {first_status} in {1e3 * first_s:.0f} ms (target <= 1000 ms)")
    print(f"next {args.repeats}: median {1e3 * statistics.median(next_s):.0f} ms")
    print(f"restart on the same cache: ready after {restart_ready_s:.1f} s")
    return 0 if first_status == 200 and first_s <= 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
