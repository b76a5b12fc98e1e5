"""NMPC speed benchmark: the heading-reversal test, without and with 5 active obstacles.

The heading-reversal test (reference/measured-here.md): the vessel runs at 5 m/s and the
heading reference flips by 180 deg every 60 s (psi_des = pi, 0, pi, 0), closed loop with the
true Telemetron model, 240 control steps. It is the case on which an SQP with default
convexification diverged. With obstacles, four static fields sit beside the lanes the vessel
sweeps and a target ship crosses them, so all five APF terms shape the solutions.
The same test is run with a plain warm-started IPOPT solve of the same OCP for the ratio.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from twin_core.colav import APFSlot
from twin_core.nmpc import NMPC, NMPCConfig, NMPCWeights
from twin_core.vessel import VesselParams, step


@dataclass
class BenchResult:
    name: str
    solver: str
    jit: bool
    obstacles: int
    steps: int
    median_ms: float
    p99_ms: float
    max_ms: float
    failures: int
    iterations_median: float
    build_s: float

    def as_row(self) -> dict[str, Any]:
        return self.__dict__.copy()


def bench_obstacles() -> list[APFSlot]:
    """Five live fields beside the lanes the reversal test sweeps (x -225..0 m, y -200..0 m).

    Each comes within a few tens of metres of the path, so its potential and gradient matter
    in the solves; the fifth is a target ship that moves across the area.
    """
    return [
        APFSlot(60.0, (-80.0, -22.0), (-80.0, -22.0), (0.0, 0.0), 8.0, 12.0),
        APFSlot(60.0, (-150.0, -72.0), (-150.0, -72.0), (0.0, 0.0), 8.0, 12.0),
        APFSlot(60.0, (-60.0, -122.0), (-120.0, -122.0), (0.0, 0.0), 3.0, 12.0),
        APFSlot(60.0, (-235.0, -150.0), (-235.0, -150.0), (0.0, 0.0), 10.0, 12.0),
        APFSlot(60.0, (-250.0, -172.0), (-250.0, -172.0), (1.0, 0.0), 15.0, 20.0),
    ]


def heading_reversal_run(
    mpc: NMPC, steps: int = 240, with_obstacles: bool = False
) -> tuple[np.ndarray, int, np.ndarray]:
    truth = VesselParams.telemetron()
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    mpc.reset()
    slots = bench_obstacles() if with_obstacles else []
    mpc.set_obstacles(slots)
    times, iters = [], []
    failures = 0
    for k in range(steps):
        if with_obstacles:
            # the moving field advances with time, as a tracked target would
            mpc.set_obstacles(
                [
                    replace(
                        s,
                        a_ne=(s.a_ne[0] + s.velocity_ne[0] * k, s.a_ne[1] + s.velocity_ne[1] * k),
                        b_ne=(s.b_ne[0] + s.velocity_ne[0] * k, s.b_ne[1] + s.velocity_ne[1] * k),
                    )
                    for s in slots
                ]
            )
        psi_des = math.pi if (k // 60) % 2 == 0 else 0.0
        sol = mpc.solve(x, psi_des, 5.0)
        times.append(sol.solve_time_ms)
        iters.append(sol.iterations)
        failures += int(not sol.success)
        x = step(truth, x, sol.tau, mpc.config.dt_s, substeps=4)
    return np.array(times), failures, np.array(iters)


def pin_to_one_core() -> str:
    """Pin this process to one core (the speed targets are per core)."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return f"pinned to cpu {cpus[-1]}"
    except (AttributeError, OSError):
        return "not pinned (sched_setaffinity unavailable)"


def run_nmpc_benchmark(
    steps: int = 240, repeats: int = 1, include_ipopt: bool = True, jit: bool | None = None
) -> list[BenchResult]:
    """The heading-reversal run (without and with five obstacles) on every solver of the same OCP:
    the real-time iteration, the SQP iterated to convergence and (``include_ipopt``) IPOPT."""
    results = []
    configs = [NMPCConfig.of_solver("rti"), NMPCConfig()]
    if include_ipopt:  # (warm-started as the SQP is, and as the RTI is)
        configs += [NMPCConfig(solver="ipopt"), NMPCConfig(solver="ipopt", warm_start="model")]
    for cfg in configs:
        if jit is not None:
            cfg = replace(cfg, jit=jit)
        solver = cfg.solver + ("" if cfg.warm_start is None else f"+{cfg.warm_start}")
        started = time.perf_counter()
        mpc = NMPC(cfg, VesselParams.telemetron(), NMPCWeights.baseline())
        build_s = time.perf_counter() - started
        for with_obstacles in (False, True):
            all_t, all_it, fails = [], [], 0
            for _ in range(repeats):
                t, f, it = heading_reversal_run(mpc, steps, with_obstacles)
                all_t.append(t)
                all_it.append(it)
                fails += f
            t = np.concatenate(all_t)
            it = np.concatenate(all_it)
            results.append(
                BenchResult(
                    name="heading_reversal" + ("+5obstacles" if with_obstacles else ""),
                    solver=solver,
                    jit=cfg.jit,
                    obstacles=5 if with_obstacles else 0,
                    steps=int(t.size),
                    median_ms=float(np.median(t)),
                    p99_ms=float(np.percentile(t, 99)),
                    max_ms=float(t.max()),
                    failures=fails,
                    iterations_median=float(np.median(it)),
                    build_s=build_s,
                )
            )
    return results


TARGETS = {0: 1.0, 5: 2.0}
P99_TARGET_MS = 10.0
#: the fast solver's median against IPOPT's on the same OCP, and its p99 against its own median
SPEEDUP_TARGET = 10.0
P99_OVER_MEDIAN_TARGET = 3.0


def format_results(results: list[BenchResult]) -> str:
    lines = [
        "IPOPT+model: IPOPT warm-started from the plan shifted as the RTI shifts it (its last two stages by the model)",
        "",
        "| test | solver | jit | median ms | p99 ms | p99 / median | max ms | failures | iters (median) | target |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        target = (
            f"median <= {TARGETS[r.obstacles]} ms, p99 < {P99_TARGET_MS} ms, 0 failures"
            if r.solver == "sqp"
            else f"IPOPT / median >= {SPEEDUP_TARGET:g}, p99 / median <= {P99_OVER_MEDIAN_TARGET:g}"
            if r.solver == "rti"
            else "reference"
        )
        lines.append(
            f"| {r.name} | {r.solver} | {r.jit} | {r.median_ms:.3f} | {r.p99_ms:.2f} | {r.p99_ms / r.median_ms:.1f} "
            f"| {r.max_ms:.2f} | {r.failures} | {r.iterations_median:.0f} | {target} |"
        )
    by = {(r.solver, r.obstacles): r for r in results}
    for obstacles in (0, 5):
        for solver, reference, how in (
            ("rti", "ipopt+model", "IPOPT warm-started as the RTI is"),
            ("rti", "ipopt", "IPOPT warm-started as the SQP is"),
            ("sqp", "ipopt", "IPOPT warm-started as the SQP is"),
        ):
            if (solver, obstacles) in by and (reference, obstacles) in by:
                ratio = by[(reference, obstacles)].median_ms / by[(solver, obstacles)].median_ms
                lines.append(f"IPOPT / {solver.upper()} median with {obstacles} obstacles ({how}): {ratio:.1f}x")
    return "\n".join(lines)


def meets_targets(results: list[BenchResult]) -> bool:
    by = {(r.solver, r.obstacles): r for r in results}
    sqp = all(
        r.median_ms <= TARGETS[r.obstacles] and r.p99_ms < P99_TARGET_MS and r.failures == 0
        for r in results
        if r.solver == "sqp"
    )
    rti = all(
        r.failures == 0
        and r.p99_ms <= P99_OVER_MEDIAN_TARGET * r.median_ms
        and (
            ("ipopt+model", r.obstacles) not in by
            or by[("ipopt+model", r.obstacles)].median_ms >= SPEEDUP_TARGET * r.median_ms
        )
        for r in results
        if r.solver == "rti"
    )
    return sqp and rti
