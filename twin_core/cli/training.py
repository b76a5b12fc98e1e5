"""``asv-twin train`` (a PPO agent that tunes the NMPC weights and/or its model,
:mod:`twin_core.rl.training`) and ``asv-twin train-identifier`` (the ls-correction DRL identifier,
:mod:`twin_core.rl.identifier`)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from twin_core.cli.flags import (
    IDENTIFICATION_CHOICES,
    disturbances_arg,
    env_config_from_args,
    jit_flag,
    nmpc_retry_flag,
    ray_address_refused,
    ray_flag,
)


def _command_line() -> str:
    """This run's command line, for the model card."""
    return "asv-twin " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def add_train(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("train", help="train a PPO agent that tunes the NMPC weights and/or its model (twin_core.rl)")
    p.add_argument("--mode", choices=["weights", "model", "both"], default="weights")
    disturbances_arg(p, "off")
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
    ray_flag(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length per worker")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints")
    p.add_argument("--resume", default=None, help="continue from this checkpoint .zip to --timesteps in all")
    p.add_argument("--run-dir", default=None, help="checkpoints and logs (default runs/train/NAME)")
    p.add_argument("--final-eval-episodes", type=int, default=20, help="held-out episodes for the model card (0: none)")
    p.add_argument("--no-progress", action="store_true")
    nmpc_retry_flag(p)
    jit_flag(p)
    p.add_argument("--out", required=True, help="policy path without suffix: writes OUT.zip, OUT.md, OUT.yaml")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from twin_core.rl.training import PPOConfig, TrainConfig, train

    if ray_address_refused(args):
        return 2
    try:
        env_cfg = env_config_from_args(args)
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
            command=_command_line(),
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


def add_train_identifier(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "train-identifier",
        help="train the ls-correction DRL identifier: PPO correcting least squares per telemetry window "
        "(twin_core.rl.identifier)",
    )
    p.add_argument("--windows", type=int, default=1000, help="training windows (closed-loop episodes, fitted once)")
    p.add_argument("--check-windows", type=int, default=200, help="held-out windows for the card (seeds 90000 + i)")
    p.add_argument("--timesteps", type=int, default=300_000, help="PPO steps (one per window drawn)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--alpha", type=float, default=0.5, help="correction range: +-alpha x the prior centre's scale")
    p.add_argument(
        "--force-weight", type=float, default=1.0, help="weight of the damping-force error in the reward (0: none)"
    )
    p.add_argument("--rate-hz", type=float, default=10.0, help="telemetry rate of the windows")
    p.add_argument("--telemetry-noise", choices=["on", "off"], default="on")
    p.add_argument("--workers", type=int, default=2, help="processes fitting the windows")
    p.add_argument("--samples-cache", default=None, help="an .npz of the fitted windows (reused when it matches)")
    p.add_argument("--out", required=True, help="policy path without suffix: writes OUT.zip, OUT.md, OUT.yaml")
    p.set_defaults(func=cmd_train_identifier)


def cmd_train_identifier(args: argparse.Namespace) -> int:
    from twin_core.rl.identifier_training import IdentifierTrainConfig, train_identifier

    try:
        cfg = IdentifierTrainConfig(
            windows=args.windows,
            check_windows=args.check_windows,
            timesteps=args.timesteps,
            seed=args.seed,
            alpha=args.alpha,
            force_weight=args.force_weight,
            rate_hz=args.rate_hz,
            noise=args.telemetry_noise == "on",
            workers=args.workers,
            out=args.out,
            samples_cache=args.samples_cache,
            command=_command_line(),
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    card = train_identifier(cfg)
    fe = card["final_eval"]
    print(
        f"trained on {card['windows']} windows, {card['timesteps']} steps; held-out mean relative error "
        f"({fe['windows']} windows): DRL {fe['drl']:.2f}%, least squares {fe['least_squares']:.2f}%, "
        f"null {fe['null']:.2f}%; wrote {Path(args.out).with_suffix('.zip')}"
    )
    return 0
