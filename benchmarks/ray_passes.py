"""Twin passes on the local process pool against Ray actors, and what a fleet would need.

The same online-twin passes (:func:`service.compute.passes.twin_pass`: a 300 s window of a simulated
vessel under light disturbances at 10 Hz, the shipped policies) run on the two executors the
service has, each with ``--workers`` warm processes, on this host:

* ``local``: the worker's ProcessPoolExecutor (spawned processes, :func:`service.compute.passes.init_process`);
* ``ray``: :class:`service.compute.ray_executor.RayExecutor` on a Ray of this process's own (``ray.init``
  on loopback with ``--workers`` CPUs; ``--address`` joins a running cluster instead).

Per executor: the **overhead per pass**, submit to result minus the pass's own compute time
(``PassResult.elapsed_s``), one pass at a time (median, p90 of ``--single`` passes); and the
**throughput**, ``--burst`` light passes submitted at once (passes/s). Then the cost of a light
pass and of an estimation pass (the median compute time of each), and from them and the service's
defaults (a light pass per vessel every 10 s, an estimation every 60 s) a **projection** of the
cores that 1,000 and 10,000 vessels need; and, from the cost of one env step with the NMPC in the
loop (``--env-steps`` of :class:`twin_core.rl.env.TwinEnv`), the cores of 64-env training. The
projection is arithmetic on costs measured here, not a measurement of a cluster.

    .venv/bin/python benchmarks/ray_passes.py [--workers 2] [--single 100] [--burst 200]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from service.compute import passes
from service.compute.jobs import PassJob
from service.settings import Settings

#: the service's defaults the projection assumes (s of vessel time between passes)
LIGHT_INTERVAL_S = 10.0
ESTIMATION_INTERVAL_S = 60.0


def simulated_window(window_s: float = 300.0, seed: int = 3) -> np.ndarray:
    """A ``window_s`` window of a simulated vessel (light disturbances, 10 Hz) as SAMPLE_COLUMNS rows."""
    from clients.simulated_vessel import SimulatedVessel, SimulatedVesselConfig, samples_to_arrays, samples_to_sensors

    vessel = SimulatedVessel(SimulatedVesselConfig(seed=seed, disturbances="light"))
    samples: list[dict[str, float]] = []
    while vessel.t_s < window_s:
        samples += vessel.step()
    t, x, u = samples_to_arrays(samples)
    return np.column_stack([t, x, u, samples_to_sensors(samples)])


def jobs(samples: np.ndarray, n: int, estimate: bool) -> list[PassJob]:
    """``n`` passes of ``samples`` from the initial revision (light: estimation not allowed)."""
    from twin_core.twin import TwinConfig, TwinRevision
    from twin_core.vessel import VesselParams

    config = TwinConfig(window_s=300.0, estimation_interval_s=ESTIMATION_INTERVAL_S)
    previous = TwinRevision.initial(VesselParams.telemetron())
    return [
        PassJob(
            vessel_id=f"bench-{i}",
            previous=previous,
            samples=samples,
            route=None,
            registered=VesselParams.telemetron(),
            config=config,
            allow_estimation=estimate,
            force_estimation=estimate,
        )
        for i in range(n)
    ]


def make_executor(kind: str, workers: int, address: str | None) -> Executor:
    setup = passes.ProcessSetup.of(Settings(), nice=0)
    if kind == "local":
        pool = ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=passes.init_process, initargs=(setup,)
        )
        wait([pool.submit(passes.warm_up) for _ in range(workers)])  # (each process: one of them may take two)
        wait([pool.submit(passes.warm_up) for _ in range(4 * workers)])
        return pool
    from service.compute.ray_executor import RayExecutor
    from twin_core.ray_cluster import connect

    connect(address, num_cpus=workers)
    ex = RayExecutor(workers, setup)
    ex.pids()  # every actor made and warm
    return ex


def single(ex: Executor, batch: list[PassJob]) -> dict[str, float]:
    """One pass at a time: the wall time submit -> result, the compute time, their difference."""
    walls, computes = [], []
    for job in batch:
        t0 = time.perf_counter()
        result = ex.submit(passes.twin_pass, job).result()
        walls.append(time.perf_counter() - t0)
        computes.append(result.elapsed_s)
    over = np.array(walls) - np.array(computes)
    return {
        "overhead_median_ms": 1e3 * float(np.median(over)),
        "overhead_p90_ms": 1e3 * float(np.percentile(over, 90)),
        "compute_median_ms": 1e3 * float(np.median(computes)),
    }


def burst(ex: Executor, batch: list[PassJob]) -> float:
    """Every pass of ``batch`` submitted at once: passes/s."""
    t0 = time.perf_counter()
    futures = [ex.submit(passes.twin_pass, job) for job in batch]
    for f in futures:
        f.result()
    return len(batch) / (time.perf_counter() - t0)


def env_step_s(steps: int) -> float:
    """The median wall time of one TwinEnv step (NMPC in the loop; weights mode, light disturbances)."""
    from twin_core.rl.env import EnvConfig, TwinEnv

    env = TwinEnv(EnvConfig(mode="weights", disturbances="light"))
    env.reset(seed=0)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        _obs, _r, term, trunc, _info = env.step(env.action_space.sample())
        times.append(time.perf_counter() - t0)
        if term or trunc:
            env.reset()
    return float(np.median(times))


def projection(light_s: float, estimate_s: float, overhead_s: float, step_s: float) -> list[dict[str, Any]]:
    """Cores (one pass at a time each, kept busy) for a fleet at the service's default intervals,
    and for 64-env training (one core per env actor, plus the learner's)."""
    per_vessel = (light_s + overhead_s) / LIGHT_INTERVAL_S + (estimate_s - light_s + overhead_s) / ESTIMATION_INTERVAL_S
    rows = [
        {"what": f"{n:,} vessels", "core_s_per_s": n * per_vessel, "cores": math.ceil(n * per_vessel)}
        for n in (1_000, 10_000)
    ]
    rows.append(
        {"what": "64-env training", "core_s_per_s": 64.0, "cores": 65, "env_steps_per_s": 64.0 / (step_s + overhead_s)}
    )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2, help="warm processes / actors per executor")
    ap.add_argument("--single", type=int, default=100, help="passes one at a time (the overhead)")
    ap.add_argument("--burst", type=int, default=200, help="light passes at once (the throughput)")
    ap.add_argument("--estimations", type=int, default=6, help="estimation passes (their cost)")
    ap.add_argument("--env-steps", type=int, default=200, help="TwinEnv steps (the cost of one)")
    ap.add_argument("--executors", default="local,ray")
    ap.add_argument("--address", default=None, help="a Ray cluster to join (default: a local Ray)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    samples = simulated_window()
    light, heavy = jobs(samples, max(args.single, args.burst), False), jobs(samples, args.estimations, True)
    rows: dict[str, dict[str, float]] = {}
    for kind in args.executors.split(","):
        ex = make_executor(kind, args.workers, args.address)
        try:
            row = single(ex, light[: args.single])
            row["passes_per_s"] = burst(ex, light[: args.burst])
            row["estimation_median_ms"] = single(ex, heavy)["compute_median_ms"]
            rows[kind] = row
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
        print(f"{kind}: {json.dumps({k: round(v, 2) for k, v in row.items()})}", flush=True)

    print(f"\n{args.workers} workers per executor, {len(samples)} samples per window ({samples.nbytes / 1e3:.0f} kB)")
    print("| executor | overhead median (ms) | overhead p90 (ms) | light pass (ms) | estimation pass (ms) | passes/s |")
    print("|---|---|---|---|---|---|")
    for kind, r in rows.items():
        print(
            f"| {kind} | {r['overhead_median_ms']:.2f} | {r['overhead_p90_ms']:.2f} | {r['compute_median_ms']:.0f} "
            f"| {r['estimation_median_ms']:.0f} | {r['passes_per_s']:.1f} |"
        )
    if "local" in rows and "ray" in rows:
        ratio = rows["ray"]["passes_per_s"] / rows["local"]["passes_per_s"]
        print(f"Ray / local passes/s: {ratio:.2f}; Ray overhead target <= 5 ms median")

    base = rows.get("ray") or next(iter(rows.values()))
    step_s = env_step_s(args.env_steps)
    proj = projection(
        base["compute_median_ms"] / 1e3, base["estimation_median_ms"] / 1e3, base["overhead_median_ms"] / 1e3, step_s
    )
    print(
        f"\nprojection (costs measured here; one env step {1e3 * step_s:.1f} ms; light pass every "
        f"{LIGHT_INTERVAL_S:.0f} s, estimation every {ESTIMATION_INTERVAL_S:.0f} s of vessel time)"
    )
    print("| workload | core-seconds per second | cores |")
    print("|---|---|---|")
    for p in proj:
        print(f"| {p['what']} | {p['core_s_per_s']:.1f} | {p['cores']} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"executors": rows, "env_step_s": step_s, "projection": proj}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
