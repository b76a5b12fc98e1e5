"""The ``asv-twin`` command line."""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(f"not JSON serialisable: {type(value)}")


def _clean(value: Any) -> Any:
    """JSON has no inf/nan: write them as null."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
        return None
    return value


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(_clean(data), indent=2, default=_json_default) + "\n")


def _load_weights(spec: str | None):
    from twin_core.nmpc import NMPCWeights

    if spec is None:
        return NMPCWeights.baseline()
    text = Path(spec).read_text() if Path(spec).exists() else spec
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--weights: not a JSON object or a JSON file ({exc})") from exc
    try:
        return NMPCWeights(Q=data["Q"], R=data["R"], W=data["W"])
    except (KeyError, TypeError, ValueError) as exc:
        raise SystemExit(f"--weights: need Q (6), R (2), W (6) non-negative numbers: {exc}") from exc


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
    nmpc_cfg = NMPCConfig(solver=args.solver) if args.jit is None else NMPCConfig(solver=args.solver, jit=args.jit)
    config = SimulationConfig(nmpc=nmpc_cfg)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episode = simulate(scenario, weights=weights, config=config)
    scenario.save(out / "scenario.yaml")
    metrics = dict(episode.metrics)
    metrics.update(scenario=scenario.name, seed=scenario.seed, disturbances=scenario.disturbances.name, weights=weights.to_dict())
    write_json(out / "metrics.json", metrics)
    cols = episode.trajectory_columns()
    with (out / "trajectory.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(cols))
        for row in zip(*cols.values()):
            writer.writerow([f"{v:.6g}" for v in row])
    written = ["metrics.json", "trajectory.csv", "scenario.yaml"]
    if not args.no_figure:
        from twin_core.plotting import plot_episode

        plot_episode(episode, out / "figure.png")
        written.append("figure.png")
    if not args.no_rerun:
        from twin_core.recording import write_episode_rrd

        write_episode_rrd(episode, out / "episode.rrd")
        written.append("episode.rrd")
    m = episode.metrics
    print(f"{scenario.name} seed {scenario.seed} ({scenario.disturbances.name}): {m['termination']} after {m['steps']} steps; "
          f"CTE avg {m['cte_avg_m']:.2f} m, max {m['cte_max_m']:.2f} m; heading err avg {m['heading_err_avg_deg']:.2f} deg; "
          f"failed solves {m['infeasible_solves']}; min distance {m['min_distance_m']:.1f} m; "
          f"NMPC median {m['nmpc_solve_ms_median']:.2f} ms")
    print(f"wrote {', '.join(written)} to {out}")
    return 0


def cmd_bench_nmpc(args: argparse.Namespace) -> int:
    from twin_core.benchmarking import format_results, meets_targets, pin_to_one_core, run_nmpc_benchmark

    print(pin_to_one_core())
    results = run_nmpc_benchmark(steps=args.steps, repeats=args.repeats, include_ipopt=not args.no_ipopt, jit=args.jit)
    print(format_results(results))
    ok = meets_targets(results)
    print("targets met" if ok else "TARGETS NOT MET")
    if args.json:
        write_json(Path(args.json), [r.as_row() for r in results])
    return 0 if ok else 1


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


def _jit_flag(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--jit", dest="jit", action="store_true", default=None, help="JIT-compile the solver (default when gcc is present)")
    group.add_argument("--no-jit", dest="jit", action="store_false", help="do not JIT-compile the solver")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="asv-twin", description="Digital twin of an autonomous surface vessel.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens (solver builds, cache)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="run one closed-loop episode and write metrics, trajectory, figure and a Rerun recording")
    p.add_argument("--scenario", default="random", help="random | crossing_give_way | narrow_passage | heading_reversal | FILE.yaml")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--disturbances", choices=["off", "light", "heavy"], default=None,
                   help="environmental disturbances (default: off, or what the scenario file says)")
    p.add_argument("--weights", default=None, help='NMPC weights as JSON {"Q": [6], "R": [2], "W": [6]} or a JSON file')
    p.add_argument("--solver", choices=["sqp", "ipopt"], default="sqp")
    _jit_flag(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument("--no-rerun", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("bench", help="speed benchmarks")
    bench_sub = p.add_subparsers(dest="bench", required=True)
    b = bench_sub.add_parser("nmpc", help="NMPC solve time on the heading-reversal test, against IPOPT")
    b.add_argument("--steps", type=int, default=240)
    b.add_argument("--repeats", type=int, default=2)
    b.add_argument("--no-ipopt", action="store_true", help="skip the IPOPT reference")
    b.add_argument("--json", default=None, help="also write the rows to this JSON file")
    _jit_flag(b)
    b.set_defaults(func=cmd_bench_nmpc)

    p = sub.add_parser("scenario", help="write a scenario to YAML (edit it, then simulate --scenario FILE)")
    p.add_argument("--name", default="random")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--disturbances", choices=["off", "light", "heavy"], default=None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_scenario)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
