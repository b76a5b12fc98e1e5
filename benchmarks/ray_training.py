"""PPO training speed over Ray actors against SubprocVecEnv (issue 16): env steps/s of PPO learning
(rollouts plus the gradient updates, the NMPC in the loop) with K env workers, each way, under the
same conditions: the same env, seed, hyper-parameters and timesteps, the runs interleaved (K by K,
SubprocVecEnv then Ray, ``--repeats`` rounds; the best round of each is reported), and the local
Ray running (idle) in the SubprocVecEnv runs too. SubprocVecEnv is SubprocVecEnv at K = 1 as well
(``asv-twin train --envs 1`` runs its one env in the learner's process instead).

Printed: one env's step cost alone (s, in this process, no learning), then per K the env steps/s
each way, the ratio Ray / SubprocVecEnv (target: >= 0.9 at K = 2), and each worker's wall time per
env step (s: its env step, the transport and its share of the learner's time), the figures a
projection to a cluster of K workers starts from.

    .venv/bin/python benchmarks/ray_training.py                      # K = 1, 2, local Ray
    .venv/bin/python benchmarks/ray_training.py --envs 1,2 --timesteps 4096 --n-steps 512 --repeats 2
    .venv/bin/python benchmarks/ray_training.py --ray 10.0.0.5:6379 --envs 8,16,32 --vec ray
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from twin_core.ray_cluster import connect
from twin_core.rl.env import EnvConfig
from twin_core.rl.training import _make_env, bench_ppo, bench_single_env, make_vec_env, subproc_start_method

VECS = ("subproc", "ray")


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def _vecs(text: str) -> list[str]:
    vecs = [x for x in text.split(",") if x]
    if not vecs or any(v not in VECS for v in vecs):
        raise argparse.ArgumentTypeError(f"--vec: a comma-separated subset of {','.join(VECS)}")
    return vecs


def _venv(vec: str, env_cfg: EnvConfig, k: int, ray_address: str) -> Any:
    """K workers of ``vec``, built as ``train`` builds them (seed 0)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

    if vec == "ray":
        return make_vec_env(env_cfg, k, seed=0, ray_address=ray_address)
    fns = [_make_env(env_cfg, i, 0) for i in range(k)]
    return VecMonitor(SubprocVecEnv(fns, start_method=subproc_start_method()))


def run(args: argparse.Namespace) -> dict[str, Any]:
    env_cfg = EnvConfig(mode=args.mode, disturbances=args.disturbances)
    if "ray" in args.vec:
        connect(args.ray, num_cpus=max(args.envs) if args.ray == "local" else None)
    single = bench_single_env(env_cfg)
    rows: list[dict[str, Any]] = []
    for round_ in range(args.repeats):
        for k in args.envs:
            for vec in args.vec:
                r = bench_ppo(_venv(vec, env_cfg, k, args.ray), timesteps=args.timesteps, n_steps=args.n_steps)
                rows.append({"round": round_, "envs": k, "vec": vec, **r})
                print(
                    f"  round {round_} K={k} {vec:7s} {r['ppo_env_steps_per_s']:7.1f} env steps/s "
                    f"({r['timesteps']} steps in {r['learn_s']:.1f} s)",
                    flush=True,
                )
    return {"env_step_s": 1.0 / single, "single_env_steps_per_s": single, "rows": rows}


def table(result: dict[str, Any], envs: list[int], vecs: list[str]) -> str:
    best = {}
    for row in result["rows"]:
        key = (row["envs"], row["vec"])
        if key not in best or row["ppo_env_steps_per_s"] > best[key]["ppo_env_steps_per_s"]:
            best[key] = row
    lines = [
        f"one env alone: {result['single_env_steps_per_s']:.0f} env steps/s, env step {result['env_step_s']:.2e} s",
        "",
        "| K | " + " | ".join(f"{v} env steps/s | {v} worker s/env step" for v in vecs) + " | Ray / SubprocVecEnv |",
        "|---|" + "---|---|" * len(vecs) + "---|",
    ]
    for k in envs:
        cells = [f"{best[k, v]['ppo_env_steps_per_s']:.1f} | {best[k, v]['worker_s_per_env_step']:.2e}" for v in vecs]
        ratio = (
            f"{best[k, 'ray']['ppo_env_steps_per_s'] / best[k, 'subproc']['ppo_env_steps_per_s']:.2f}"
            if set(vecs) == set(VECS)
            else "-"
        )
        lines.append(f"| {k} | " + " | ".join(cells) + f" | {ratio} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=["weights", "model", "both"], default="weights")
    ap.add_argument("--disturbances", choices=["off", "light", "heavy"], default="off")
    ap.add_argument("--envs", type=_ints, default=[1, 2], help="K values, comma-separated (default 1,2)")
    ap.add_argument("--vec", type=_vecs, default=list(VECS), help="subproc,ray (default both)")
    ap.add_argument("--ray", default="local", help="Ray cluster address, or local (a Ray of K CPUs of its own)")
    ap.add_argument("--timesteps", type=int, default=8192, help="PPO env steps per run (over all workers)")
    ap.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length per worker")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved rounds; the best of each is reported")
    ap.add_argument("--json", default=None, help="also write the rounds to this JSON file")
    args = ap.parse_args()
    print(
        f"PPO env steps/s, mode {args.mode}, disturbances {args.disturbances}, {args.timesteps} steps per run, "
        f"n_steps {args.n_steps}, K {args.envs}, {args.repeats} rounds, Ray at {args.ray}, {os.cpu_count()} cores",
        flush=True,
    )
    result = run(args)
    print(table(result, args.envs, args.vec))
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), **result}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
