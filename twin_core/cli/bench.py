"""``asv-twin bench``: the speed benchmarks, ``bench nmpc`` (NMPC solve time on the heading-reversal
test, against IPOPT) and ``bench train`` (env steps/s with the NMPC in the loop, one env and PPO)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin_core.cli.flags import (
    disturbances_arg,
    env_config_from_args,
    jit_flag,
    nmpc_retry_flag,
    ray_address_refused,
    ray_flag,
)
from twin_core.serialization import write_json


def add_bench(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``bench`` and its two subcommands."""
    p = sub.add_parser("bench", help="speed benchmarks")
    bench_sub = p.add_subparsers(dest="bench", required=True)
    add_bench_nmpc(bench_sub)
    add_bench_train(bench_sub)


def add_bench_nmpc(bench_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    b = bench_sub.add_parser("nmpc", help="NMPC solve time on the heading-reversal test, against IPOPT")
    b.add_argument("--steps", type=int, default=240)
    b.add_argument("--repeats", type=int, default=2)
    b.add_argument("--no-ipopt", action="store_true", help="skip the IPOPT reference")
    b.add_argument("--json", default=None, help="also write the rows to this JSON file")
    jit_flag(b)
    b.set_defaults(func=cmd_bench_nmpc)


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


def add_bench_train(bench_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    b = bench_sub.add_parser(
        "train", help="env steps/s with the NMPC in the loop: one env, and PPO over SubprocVecEnv or Ray actors"
    )
    b.add_argument("--mode", choices=["weights", "model", "both"], default="weights")
    disturbances_arg(b, "off")
    b.add_argument("--envs", type=int, default=2, help="SubprocVecEnv workers, or Ray actors with --ray")
    ray_flag(b)
    b.add_argument("--timesteps", type=int, default=16_384)
    b.add_argument("--json", default=None)
    nmpc_retry_flag(b)
    jit_flag(b)
    b.set_defaults(func=cmd_bench_train)


def cmd_bench_train(args: argparse.Namespace) -> int:
    from twin_core.rl.training import bench_train

    if ray_address_refused(args):
        return 2
    try:
        r = bench_train(env_config_from_args(args), envs=args.envs, timesteps=args.timesteps, ray_address=args.ray)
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
