"""The ``asv-twin`` command line."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

from twin_core.cli.identifier import add_train_identifier
from twin_core.serialization import write_json

if TYPE_CHECKING:  # (imported where used: ``asv-twin --help`` loads no solver and no torch)
    from twin_core.nmpc import NMPCWeights
    from twin_core.rl.env import EnvConfig, Identification


#: twin_core.rl.env.IDENTIFICATIONS (not imported: ``asv-twin --help`` loads no solver)
IDENTIFICATION_CHOICES = ("none", "off-centre", "truth-centred", "drift")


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


def cmd_bench_nmpc(args: argparse.Namespace) -> int:
    from twin_core.experiments.nmpc_benchmark import format_results, meets_targets, pin_to_one_core, run_nmpc_benchmark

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


def _env_config_from_args(args: argparse.Namespace) -> EnvConfig:
    """The env of ``train`` and ``bench train``; a mode that sets the model defaults to the drift
    setting with the residual observation."""
    from twin_core.rl.env import EnvConfig
    from twin_core.rl.reward import RewardConfig

    identification = cast(
        "Identification", getattr(args, "identification", None) or ("drift" if args.mode != "weights" else "none")
    )
    residual = getattr(args, "residual_observation", None)
    residual = residual if residual is not None else args.mode != "weights"
    from twin_core.rl.actions import WeightBounds
    from twin_core.rl.tunings import tuning

    centre = getattr(args, "weights_centre", None)
    bounds = WeightBounds.centred_on(tuning(centre)) if centre is not None else WeightBounds()
    return EnvConfig(
        mode=args.mode,
        disturbances=args.disturbances,
        identification=identification,
        residual_observation=residual,
        alpha=getattr(args, "alpha", 0.25),
        reward=RewardConfig(fidelity_weight=getattr(args, "fidelity_weight", 0.0)),
        jit=args.jit,
        weight_bounds=bounds,
        nmpc_retry=args.nmpc_retry,
        nmpc_solver=getattr(args, "nmpc_solver", "sqp"),
    )


def cmd_train(args: argparse.Namespace) -> int:
    import shlex

    from twin_core.rl.training import PPOConfig, TrainConfig, train

    if _ray_address_refused(args):
        return 2
    try:
        env_cfg = _env_config_from_args(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: --weights-centre: {exc}", file=sys.stderr)
        return 2
    try:
        cfg = TrainConfig(
            env=env_cfg,
            ppo=PPOConfig(learning_rate=args.learning_rate, n_steps=args.n_steps),
            timesteps=args.timesteps,
            envs=args.envs,
            seed=args.seed,
            out=args.out,
            run_dir=args.run_dir,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
            progress_bar=not args.no_progress,
            final_eval_episodes=args.final_eval_episodes,
            command="asv-twin " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
            ray_address=args.ray,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        card = train(cfg)
    except FileNotFoundError as exc:
        print(f"error: --resume: {exc}", file=sys.stderr)
        return 2
    except ConnectionError as exc:
        print(f"error: --ray {args.ray}: cannot join that Ray cluster ({exc})", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(
        f"trained {card['timesteps']} steps in {card['wall_time_s']:.0f} s ({card['env_steps_per_s']} env steps/s); "
        f"wrote {out.with_suffix('.zip')}, {out.with_suffix('.md')}, {out.with_suffix('.yaml')}"
    )
    if card.get("final_eval"):
        fe = card["final_eval"]
        print(
            f"held-out check ({fe['episodes']} episodes): CTE avg {fe['cte_avg_m']:.2f} m, "
            f"goals {fe['goals_reached_pct']:.0f}%, "
            f"failed solves {fe['infeasible_solves_total']}"
        )
    return 0


def cmd_bench_train(args: argparse.Namespace) -> int:
    from twin_core.rl.training import bench_train

    if _ray_address_refused(args):
        return 2
    try:
        r = bench_train(_env_config_from_args(args), envs=args.envs, timesteps=args.timesteps, ray_address=args.ray)
    except ConnectionError as exc:
        print(f"error: --ray {args.ray}: cannot join that Ray cluster ({exc})", file=sys.stderr)
        return 2
    print(
        f"mode {args.mode}, disturbances {args.disturbances}: "
        f"one env alone {r['single_env_steps_per_s']:.0f} env steps/s ({r['env_step_s'] * 1e3:.2f} ms a step); "
        f"PPO over {r['vec_env']} {r['ppo_env_steps_per_s']:.0f} env steps/s "
        f"({r['timesteps']} steps in {r['learn_s']:.1f} s, NMPC in the loop, updates included)"
    )
    if args.json:
        write_json(Path(args.json), r)
    return 0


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
    from twin_core.experiments.report import controller_dirnames, episode_writer
    from twin_core.experiments.tables import format_summary_md
    from twin_core.rl.evaluation import EvalSpec, compare_spec, evaluate

    controllers = _controllers(args)
    for c in controllers:
        why = _unknown_controller(c)
        if why is not None:
            print(f"error: --policy/--compare/--weights: {why}", file=sys.stderr)
            return 2
    if _ray_address_refused(args):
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


def _jit_flag(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--jit",
        dest="jit",
        action="store_true",
        default=None,
        help="JIT-compile the solver (default when gcc is present)",
    )
    group.add_argument("--no-jit", dest="jit", action="store_false", help="do not JIT-compile the solver")


def _nmpc_retry_flag(parser: argparse.ArgumentParser, solver_flag: bool = True) -> None:
    """``--nmpc-retry`` and (``solver_flag``: simulate names its solver with ``--solver``)
    ``--nmpc-solver``."""
    from twin_core.nmpc.config import NMPC_RETRIES, NMPC_SOLVERS

    parser.add_argument(
        "--nmpc-retry",
        choices=NMPC_RETRIES,
        default="gauss-newton",
        help="a failed exact-Hessian SQP solve is solved again by the Gauss-Newton SQP (default); off: the "
        "paper's NMPC, where such a solve falls back on the previous plan",
    )
    if solver_flag:
        parser.add_argument(
            "--nmpc-solver",
            choices=NMPC_SOLVERS,
            default="sqp",
            help="the NMPC's solver: the SQP iterated to convergence (default) or the real-time iteration",
        )


COMMAND_GROUP = "asv_twin.commands"


DISTURBANCE_PRESETS = ("off", "light", "heavy")


def _disturbances_arg(p: argparse.ArgumentParser, default: str | None, help_text: str | None = None) -> None:
    p.add_argument("--disturbances", choices=DISTURBANCE_PRESETS, default=default, help=help_text)


def _add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "simulate", help="run one closed-loop episode and write metrics, trajectory, figure and a Rerun recording"
    )
    p.add_argument(
        "--scenario",
        default="random",
        help="random | crossing_give_way | narrow_passage | heading_reversal | FILE.yaml",
    )
    p.add_argument("--seed", type=int, default=0)
    _disturbances_arg(p, None, "environmental disturbances (default: off, or what the scenario file says)")
    p.add_argument(
        "--weights",
        default=None,
        help='NMPC weights: a tuning (baseline, naive, mid), JSON {"Q": [6], "R": [2], "W": [6]} or a JSON file',
    )
    p.add_argument("--solver", choices=["sqp", "rti", "ipopt"], default="sqp")
    _nmpc_retry_flag(p, solver_flag=False)
    _jit_flag(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-figure", action="store_true")
    p.add_argument("--no-rerun", action="store_true")
    p.set_defaults(func=cmd_simulate)


def _add_bench(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("bench", help="speed benchmarks")
    bench_sub = p.add_subparsers(dest="bench", required=True)
    b = bench_sub.add_parser("nmpc", help="NMPC solve time on the heading-reversal test, against IPOPT")
    b.add_argument("--steps", type=int, default=240)
    b.add_argument("--repeats", type=int, default=2)
    b.add_argument("--no-ipopt", action="store_true", help="skip the IPOPT reference")
    b.add_argument("--json", default=None, help="also write the rows to this JSON file")
    _jit_flag(b)
    b.set_defaults(func=cmd_bench_nmpc)

    b = bench_sub.add_parser(
        "train", help="env steps/s with the NMPC in the loop: one env, and PPO over SubprocVecEnv or Ray actors"
    )
    b.add_argument("--mode", choices=["weights", "model", "both"], default="weights")
    _disturbances_arg(b, "off")
    b.add_argument("--envs", type=int, default=2, help="SubprocVecEnv workers, or Ray actors with --ray")
    _ray_flag(b)
    b.add_argument("--timesteps", type=int, default=16_384)
    b.add_argument("--json", default=None)
    _nmpc_retry_flag(b)
    _jit_flag(b)
    b.set_defaults(func=cmd_bench_train)


def _ray_flag(
    p: argparse.ArgumentParser,
    what: str = "run the env workers as Ray actors (one CPU each) on the cluster at ADDRESS (HOST:PORT, "
    "what `ray start --head` printed); --ray alone starts a local Ray",
) -> None:
    """``--ray [ADDRESS]`` (``train``, ``bench train``, ``evaluate``): ``local`` when given alone."""
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help=what)


def _ray_address_refused(args: argparse.Namespace) -> bool:
    """Is ``--ray``'s address one where nothing listens (said on stderr)? Checked before any work:
    ``ray.init`` retries such an address for minutes."""
    from twin_core.ray_cluster import check_address

    try:
        if args.ray is not None:
            check_address(args.ray)
    except ValueError as exc:
        print(f"error: --ray: {exc}", file=sys.stderr)
        return True
    return False


def _add_train(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("train", help="train a PPO agent that tunes the NMPC weights and/or its model (twin_core.rl)")
    p.add_argument("--mode", choices=["weights", "model", "both"], default="weights")
    _disturbances_arg(p, "off")
    p.add_argument(
        "--identification",
        choices=IDENTIFICATION_CHOICES,
        default=None,
        help="where the true vessel comes from (default: none for weights, drift otherwise); off-centre was "
        "called paper",
    )
    p.add_argument(
        "--residual-observation",
        dest="residual_observation",
        action="store_true",
        default=None,
        help="add the model's prediction residuals to the observation (default on for model/both)",
    )
    p.add_argument("--no-residual-observation", dest="residual_observation", action="store_false")
    p.add_argument(
        "--fidelity-weight",
        type=float,
        default=0.0,
        help="weight of the prediction-residual reward term (0 = the paper's reward)",
    )
    p.add_argument("--alpha", type=float, default=0.25, help="model action range coefficient of eq. (26)-(27)")
    p.add_argument(
        "--weights-centre",
        default=None,
        metavar="TUNING",
        help="centre the weight actions on a tuning (baseline, naive, mid or FILE.json): bounds [0, 2 w]; "
        "default: the bounds around the baseline of twin_core.rl.actions.WeightBounds",
    )
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--envs", type=int, default=2, help="SubprocVecEnv workers, or Ray actors with --ray")
    _ray_flag(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length per worker")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints")
    p.add_argument("--resume", default=None, help="continue from this checkpoint .zip to --timesteps in all")
    p.add_argument("--run-dir", default=None, help="checkpoints and logs (default runs/train/NAME)")
    p.add_argument("--final-eval-episodes", type=int, default=20, help="held-out episodes for the model card (0: none)")
    p.add_argument("--no-progress", action="store_true")
    _nmpc_retry_flag(p)
    _jit_flag(p)
    p.add_argument("--out", required=True, help="policy path without suffix: writes OUT.zip, OUT.md, OUT.yaml")
    p.set_defaults(func=cmd_train)


def _add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    _disturbances_arg(p, None, "default: the policy's training setting (off for baseline/true-model)")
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
    _nmpc_retry_flag(p)
    _ray_flag(p, "run the episodes as Ray tasks: alone a local Ray, or join the cluster at HOST:PORT (same summary)")
    p.add_argument(
        "--out", required=True, help="writes summary.json, summary.md and episodes/CONTROLLER/SEED.csv|.yaml"
    )
    p.set_defaults(func=cmd_evaluate)


def _add_report(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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


def _add_scenario(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("scenario", help="write a scenario to YAML (edit it, then simulate --scenario FILE)")
    p.add_argument("--name", default="random")
    p.add_argument("--seed", type=int, default=0)
    _disturbances_arg(p, None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_scenario)


def build_parser() -> argparse.ArgumentParser:
    """The ``asv-twin`` parser: the library's commands, then those the service and the clients
    register through the ``asv_twin.commands`` entry points (so that twin_core never imports them)."""
    from importlib.metadata import entry_points

    parser = argparse.ArgumentParser(prog="asv-twin", description="Digital twin of an autonomous surface vessel.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens (solver builds, cache)")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_simulate, _add_bench, _add_train, add_train_identifier, _add_evaluate, _add_report, _add_scenario):
        add(sub)
    for ep in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
