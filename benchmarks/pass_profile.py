"""Where a twin pass goes: light and estimation passes under cProfile, and their median times.

The passes of :mod:`benchmarks.ray_passes` (:func:`service.compute.passes.twin_pass` on a 300 s window of
a simulated vessel under light disturbances at 10 Hz, the shipped policies), run in this process
after a warm-up: ``--light`` light passes and ``--estimations`` estimation passes, each kind timed
without the profiler (the medians) and then once more under cProfile (the table: the functions
with the most cumulative time, ``--top`` of them, and the ones with the most own time).

    .venv/bin/python benchmarks/pass_profile.py [--light 20] [--estimations 4] [--top 25]
    make profile
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))
sys.path.insert(0, str(ROOT))

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from ray_passes import jobs, simulated_window

from service.compute import passes
from service.settings import Settings


def timed(batch: list) -> list[float]:
    """The wall time (s) of each pass of ``batch``, one after another."""
    out = []
    for job in batch:
        t0 = time.perf_counter()
        passes.twin_pass(job)
        out.append(time.perf_counter() - t0)
    return out


def profiled(batch: list, top: int) -> str:
    """The cProfile tables of ``batch``: by cumulative time, then by own time."""
    profile = cProfile.Profile()
    profile.enable()
    for job in batch:
        passes.twin_pass(job)
    profile.disable()
    text = io.StringIO()
    stats = pstats.Stats(profile, stream=text)
    stats.strip_dirs().sort_stats("cumulative").print_stats(top)
    stats.sort_stats("tottime").print_stats(top)
    return "\n".join(line for line in text.getvalue().splitlines() if line.strip())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--light", type=int, default=20, help="light passes timed")
    ap.add_argument("--estimations", type=int, default=4, help="estimation passes timed")
    ap.add_argument("--top", type=int, default=25, help="rows of each profile table")
    args = ap.parse_args(argv)

    passes.init_process(passes.ProcessSetup.of(Settings(), nice=0), die_with_parent=False)
    started = time.perf_counter()
    passes.warm_up()
    print(f"warm-up (policies, solvers: built or loaded from the cache): {time.perf_counter() - started:.1f} s")
    samples = simulated_window()
    light, heavy = jobs(samples, args.light, False), jobs(samples, args.estimations, True)
    timed(light[:2])  # (first calls: lazy imports)
    rows = []
    for name, batch in (("light", light), ("estimation", heavy)):
        times = 1e3 * np.array(timed(batch))
        rows.append((name, len(batch), float(np.median(times)), float(np.percentile(times, 90))))
        print(f"\n== {name} pass: cProfile of {len(batch)} passes ==")
        print(profiled(batch, args.top))
    print(f"\n{len(samples)} samples per window; passes one after another in this process")
    print("| pass | n | median (ms) | p90 (ms) |")
    print("|---|---|---|---|")
    for name, n, median, p90 in rows:
        print(f"| {name} | {n} | {median:.1f} | {p90:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
