"""``asv-twin simulate`` (one closed-loop episode: metrics, trajectory, figure, Rerun recording) and
``asv-twin scenario`` (a scenario written to YAML, for ``simulate --scenario FILE``)."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from twin_core.cli.flags import disturbances_arg, jit_flag, nmpc_retry_flag
from twin_core.serialization import write_json

if TYPE_CHECKING:  # (imported where used: ``asv-twin --help`` loads no solver and no torch)
    from twin_core.nmpc import NMPCWeights


def add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "simulate", help="run one closed-loop episode and write metrics, trajectory, figure and a Rerun recording"
    )
    p.add_argument(
        "--scenario",
        default="random",
        help="random | crossing_give_way | narrow_passage | heading_reversal | FILE.yaml",
    )
    p.add_argument("--seed", type=int, default=0)
    disturbances_arg(p, None, "environmental disturbances (default: off, or what the scenario file says)")
    p.add_argument(
        "--weights",
        default=None,
        help='NMPC weights: a tuning (baseline, naive, mid), JSON {"Q": [6], "R": [2], "W": [6]} or a JSON file',
    )
    p.add_argument("--solver", choices=["sqp", "rti", "ipopt"], default="sqp")
    nmpc_retry_flag(p, solver_flag=False)
    jit_flag(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument("--no-rerun", action="store_true")
    p.set_defaults(func=cmd_simulate)


def _load_weights(spec: str | None) -> NMPCWeights:
    """``simulate --weights``: a tuning's name, a JSON weights file or a JSON object (default baseline)."""
    from twin_core.rl.tunings import TUNINGS, tuning, weights_from_json

    try:
        if spec is None or spec in TUNINGS:
            return tuning(spec or "baseline")
        if Path(spec).exists():
            return weights_from_json(Path(spec).read_text(), spec)
        return weights_from_json(spec, "the JSON object")
    except ValueError as exc:
        raise SystemExit(f"--weights: {exc}") from exc


def cmd_simulate(args: argparse.Namespace) -> int:
    from twin_core.nmpc import NMPCConfig
    from twin_core.scenarios import make_scenario
    from twin_core.simulation import SimulationConfig, simulate

    try:
        scenario = make_scenario(args.scenario, args.seed, args.disturbances)
    except (ValueError, OSError) as exc:
        print(f"error: --scenario: {exc}", file=sys.stderr)
        return 2
    weights = _load_weights(args.weights)
    nmpc_cfg = NMPCConfig.of_solver(args.solver, retry=args.nmpc_retry)
    if args.jit is not None:
        nmpc_cfg = dataclasses.replace(nmpc_cfg, jit=args.jit)
    config = SimulationConfig(nmpc=nmpc_cfg)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episode = simulate(scenario, weights=weights, config=config)
    scenario.save(out / "scenario.yaml")
    metrics = dict(episode.metrics)
    metrics.update(
        scenario=scenario.name, seed=scenario.seed, disturbances=scenario.disturbances.name, weights=weights.to_dict()
    )
    write_json(out / "metrics.json", metrics)
    cols = episode.trajectory_columns()
    with (out / "trajectory.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(cols))
        for row in zip(*cols.values(), strict=True):
            writer.writerow([f"{v:.6g}" for v in row])
    written = ["metrics.json", "trajectory.csv", "scenario.yaml"]
    if not args.no_figure:
        from twin_core.experiments.plotting import plot_episode

        plot_episode(episode, out / "figure.png")
        written.append("figure.png")
    if not args.no_rerun:
        from twin_core.recording import write_episode_rrd

        write_episode_rrd(episode, out / "episode.rrd")
        written.append("episode.rrd")
    m = episode.metrics
    print(
        f"{scenario.name} seed {scenario.seed} ({scenario.disturbances.name}): "
        f"{m['termination']} after {m['steps']} steps; CTE avg {m['cte_avg_m']:.2f} m, max {m['cte_max_m']:.2f} m; "
        f"heading err avg {m['heading_err_avg_deg']:.2f} deg; "
        f"failed solves {m['infeasible_solves']} (retried {m['solve_retries']}); "
        f"min distance {m['min_distance_m']:.1f} m; "
        f"NMPC median {m['nmpc_solve_ms_median']:.2f} ms"
    )
    print(f"wrote {', '.join(written)} to {out}")
    return 0


def add_scenario(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("scenario", help="write a scenario to YAML (edit it, then simulate --scenario FILE)")
    p.add_argument("--name", default="random")
    p.add_argument("--seed", type=int, default=0)
    disturbances_arg(p, None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_scenario)


def cmd_scenario(args: argparse.Namespace) -> int:
    from twin_core.scenarios import make_scenario

    try:
        scenario = make_scenario(args.name, args.seed, args.disturbances)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    scenario.save(args.out)
    print(f"wrote {args.out}")
    return 0
