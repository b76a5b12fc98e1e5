"""Why the naive tuning failed, and what the retry does: the same weights under the paper's SQP
(exact Hessian, no retry), the product's (exact Hessian, a failed solve retried by the
Gauss-Newton SQP), a Gauss-Newton SQP alone and IPOPT, on the same held-out episodes.

    .venv/bin/python benchmarks/naive_solvers.py [--episodes 20] [--tuning naive]

Prints goals reached, CTE avg, surge error avg, failed and retried solves per solver (Markdown).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from twin_core.episode_metrics import aggregate
from twin_core.nmpc import NMPC, NMPCConfig
from twin_core.rl.env import EnvConfig, draw_scenario
from twin_core.rl.tunings import tuning
from twin_core.simulation import ClosedLoop
from twin_core.vessel import VesselParams

SOLVERS = {
    "sqp, exact Hessian, no retry (the paper's: --nmpc-retry off)": NMPCConfig(retry="off"),
    "sqp, exact Hessian, Gauss-Newton retry (the product's)": NMPCConfig(),
    "sqp, Gauss-Newton Hessian": NMPCConfig(hessian="gauss-newton"),
    "ipopt": NMPCConfig(solver="ipopt"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=10_000)
    parser.add_argument("--tuning", default="naive")
    args = parser.parse_args()
    cfg = EnvConfig()
    weights = tuning(args.tuning)
    print(f"{args.tuning} on {args.episodes} episodes from seed {args.seed} (calm water)\n")
    print(
        "| solver | goals reached [%] | CTE avg [m] | surge error avg [m/s] | failed solves / episode "
        "| retried solves / episode | NMPC solve median [ms] | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, nmpc_cfg in SOLVERS.items():
        sim = dataclasses.replace(cfg.simulation_config(), nmpc=nmpc_cfg)
        nmpc = NMPC(nmpc_cfg)
        started = time.perf_counter()
        rows = []
        for i in range(args.episodes):
            loop = ClosedLoop(draw_scenario(cfg, args.seed + i), VesselParams.telemetron(), weights, sim, nmpc)
            while not loop.done:
                loop.step()
            rows.append(loop.episode(total_reward=0.0).metrics)
        a = aggregate(rows)
        print(
            f"| {name} | {a['goals_reached_pct']:.0f} | {a['cte_avg_m']:.2f} | {a['surge_err_avg_mps']:.3f} | "
            f"{a['infeasible_solves_total'] / args.episodes:.1f} | {a['solve_retries_total'] / args.episodes:.1f} "
            f"| {a['nmpc_solve_ms_median']:.2f} | {time.perf_counter() - started:.0f} |"
        )


if __name__ == "__main__":
    main()
