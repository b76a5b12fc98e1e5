"""Closed-loop metrics of the baseline NMPC weights over N random seeds, per disturbance preset.

    .venv/bin/python benchmarks/baseline_seeds.py --seeds 20 [--first-seed 0] [--json out.json]

Prints one Markdown table per preset (a row per seed) and a summary table in the columns of the
paper's Tables 1-2.
"""

from __future__ import annotations

import argparse
import json
import time

from twin_core.episode_metrics import aggregate
from twin_core.nmpc import NMPC, NMPCConfig, NMPCWeights
from twin_core.scenarios import random_scenario
from twin_core.simulation import SimulationConfig, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--presets", nargs="+", default=["off", "light", "heavy"])
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    config = SimulationConfig(nmpc=NMPCConfig())
    mpc = NMPC(config.nmpc, weights=NMPCWeights.baseline())
    summary = {}
    per_seed = {}
    for preset in args.presets:
        rows = []
        started = time.perf_counter()
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            m = simulate(random_scenario(seed, preset), config=config, nmpc=mpc).metrics
            rows.append({"seed": seed, **m})
        wall = time.perf_counter() - started
        per_seed[preset] = rows
        summary[preset] = {**aggregate(rows), "wall_s": wall, "sim_steps_per_s": sum(r["steps"] for r in rows) / wall}
        print(f"\n### disturbances: {preset}\n")
        print(
            "| seed | end | steps | CTE avg m | CTE max m | heading err avg deg | surge err avg m/s | "
            "WP reached/passed | failed solves | NMPC median ms |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['seed']} | {r['termination']} | {r['steps']} | {r['cte_avg_m']:.2f} | {r['cte_max_m']:.2f} | "
                f"{r['heading_err_avg_deg']:.2f} | {r['surge_err_avg_mps']:.3f} | "
                f"{r['waypoints_reached']}/{r['waypoints_passed']} | "
                f"{r['infeasible_solves']} | {r['nmpc_solve_ms_median']:.2f} |"
            )

    print("\n### summary (means over seeds; CTE max = largest over all episodes)\n")
    cols = [
        ("goals reached %", "goals_reached_pct", ".0f"),
        ("CTE avg m", "cte_avg_m", ".2f"),
        ("CTE mean m", "cte_mean_m", ".2f"),
        ("CTE std m", "cte_std_m", ".2f"),
        ("CTE max m", "cte_max_over_episodes_m", ".2f"),
        ("steps", "steps", ".0f"),
        ("failed solves", "infeasible_solves_total", "d"),
        ("heading err avg deg", "heading_err_avg_deg", ".2f"),
        ("heading err max deg", "heading_err_max_deg", ".2f"),
        ("surge err avg m/s", "surge_err_avg_mps", ".3f"),
        ("surge err max m/s", "surge_err_max_mps", ".3f"),
        ("NMPC median ms", "nmpc_solve_ms_median", ".2f"),
        ("sim steps/s", "sim_steps_per_s", ".0f"),
    ]
    print("| disturbances | " + " | ".join(c[0] for c in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for preset, agg in summary.items():
        print(f"| {preset} | " + " | ".join(format(agg[key], fmt) for _, key, fmt in cols) + " |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "episodes": per_seed}, fh, indent=2, default=float)


if __name__ == "__main__":
    main()
