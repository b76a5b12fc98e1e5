"""``asv-twin evaluate`` (controllers on seeded held-out episodes: the paper's Tables 1-5) and
``asv-twin report`` (the paper's figures and tables from an ``evaluate --out`` directory)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin_core.cli.flags import IDENTIFICATION_CHOICES, disturbances_arg, nmpc_retry_flag, ray_address_refused, ray_flag
from twin_core.serialization import write_json


def add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("evaluate", help="evaluate controllers on seeded held-out episodes: the paper's Tables 1-5")
    who = p.add_mutually_exclusive_group()
    who.add_argument(
        "--policy",
        default=None,
        help="a controller: a tuning (baseline, naive, mid), true-model, a .json weights file, or a policy .zip "
        "from asv-twin train / train-identifier (default baseline)",
    )
    who.add_argument("--weights", default=None, metavar="FILE.json", help="fixed weights, a JSON file of Q, R, W")
    who.add_argument(
        "--compare",
        nargs=2,
        metavar=("A", "B"),
        help="two controllers side by side, under the same conditions (the flags, else the first policy's card)",
    )
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=10_000, help="first scenario seed (episode i uses seed + i)")
    disturbances_arg(p, None, "default: the policy's training setting (off for baseline/true-model)")
    p.add_argument("--scenario", default=None, help="a named scenario or YAML file instead of random ones")
    p.add_argument(
        "--identification",
        choices=IDENTIFICATION_CHOICES,
        default=None,
        help="true vessel per episode (default: the policy's setting); not none adds Table 5 and twin fidelity; "
        "truth-centred is the paper's setting (the actions centred on the truth)",
    )
    p.add_argument(
        "--telemetry-noise", choices=["on", "off"], default="on", help="measurement noise on the identification data"
    )
    nmpc_retry_flag(p)
    ray_flag(p, "run the episodes as Ray tasks: alone a local Ray, or join the cluster at HOST:PORT (same summary)")
    p.add_argument(
        "--out", required=True, help="writes summary.json, summary.md and episodes/CONTROLLER/SEED.csv|.yaml"
    )
    p.set_defaults(func=cmd_evaluate)


def _controllers(args: argparse.Namespace) -> list[str]:
    """The controllers of ``evaluate``: ``--compare A B``, ``--weights FILE``, or ``--policy`` (baseline)."""
    if args.compare:
        return list(args.compare)
    if args.weights:
        return [args.weights]
    return [args.policy or "baseline"]


def _unknown_controller(c: str) -> str | None:
    """Why ``c`` is no controller (None when it is one)."""
    from twin_core.rl.tunings import TUNINGS, is_weights_file

    if c == "true-model" or c in TUNINGS or Path(c).exists():
        return None
    if is_weights_file(c):
        return f"weights file {c!r} does not exist"
    return f"{c!r} is neither {', '.join(['true-model', *TUNINGS])}, a .json weights file nor an existing policy file"


def cmd_evaluate(args: argparse.Namespace) -> int:
    from twin_core.experiments.paper_tables import format_summary_md
    from twin_core.experiments.report import controller_dirnames, episode_writer
    from twin_core.rl.evaluation import EvalSpec, compare_spec, evaluate

    controllers = _controllers(args)
    for c in controllers:
        why = _unknown_controller(c)
        if why is not None:
            print(f"error: --policy/--compare/--weights: {why}", file=sys.stderr)
            return 2
    if ray_address_refused(args):
        return 2
    out = Path(args.out)
    episodes_dir = out / "episodes"
    try:
        spec = EvalSpec(
            episodes=args.episodes,
            seed=args.seed,
            disturbances=args.disturbances,
            scenario=args.scenario,
            identification=args.identification,
            telemetry_noise=args.telemetry_noise == "on",
            nmpc_retry=args.nmpc_retry,
            nmpc_solver=args.nmpc_solver,
        )
        spec = compare_spec(controllers, spec)  # one table, one sea
        summaries = [
            evaluate(c, spec, on_episode=episode_writer(episodes_dir / d), ray_address=args.ray)
            for c, d in zip(controllers, controller_dirnames(controllers), strict=True)
        ]
    except ConnectionError as exc:  # ray.init: e.g. --ray auto with no cluster running
        print(f"error: --ray {args.ray}: cannot join that Ray cluster ({exc})", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_json(out / "summary.json", summaries[0] if len(summaries) == 1 else {"compare": summaries})
    md = format_summary_md(summaries)
    (out / "summary.md").write_text(md)
    print(md)
    print(
        f"wrote {out / 'summary.json'} and {out / 'summary.md'}, and each episode's trajectory and scenario under "
        f"{episodes_dir} (asv-twin report {out} draws them)"
    )
    return 0


def add_report(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "report", help="the paper's figures (training curves, paths) and tables from an evaluate --out directory"
    )
    p.add_argument("dir", help="an asv-twin evaluate --out directory (summary.json, episodes/)")
    p.add_argument("--out", default=None, help="where to write (default DIR/report)")
    p.add_argument(
        "--training",
        nargs="+",
        action="extend",
        default=[],
        metavar="RUN_DIR",
        help="training run dirs with episodes.csv (default: the evaluated policies' run_dir)",
    )
    p.add_argument(
        "--episode",
        type=int,
        action="append",
        default=None,
        metavar="SEED",
        help="draw this episode (repeatable; default: the first and the largest CTE difference)",
    )
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from twin_core.experiments.report import ReportError, make_report

    try:
        written = make_report(
            args.dir, args.out, training=args.training, episodes=args.episode, note=lambda text: print(f"note: {text}")
        )
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot write the report: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0
