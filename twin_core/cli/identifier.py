"""``asv-twin train-identifier``: the ls-correction DRL identifier (:mod:`twin_core.rl.identifier`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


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
    import shlex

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
            command="asv-twin " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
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
