"""PPO training of the NMPC-tuning / identification agent (stable-baselines3).

``train(TrainConfig(...))`` runs PPO over ``envs`` :class:`~twin_core.rl.env.TwinEnv` workers in
subprocesses (each with one torch thread), with a progress bar, periodic checkpoints (policy and
reward-normalisation statistics), CSV and TensorBoard logs, one row per finished training episode
in ``RUN_DIR/episodes.csv`` (the raw data of the paper's Fig. 3/5 curves; see :class:`EpisodeLog`),
and writes the policy ``OUT.zip`` with its model card beside it: ``OUT.yaml`` (machine-readable; the
environment config that :func:`twin_core.rl.policy.load_policy` needs, and ``run_dir`` relative to the card's folder)
and ``OUT.md`` (the same for people). ``resume`` continues from a checkpoint to the same total
number of timesteps, and continues ``episodes.csv`` from the checkpoint's timestep.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from twin_core.rl.env import EnvConfig, TwinEnv
from twin_core.rl.evaluation import EvalSpec, evaluate
from twin_core.serialization import clean_for_json

POLICY_ARCH = (64, 64)


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (SB3 names). The defaults were what trained our shipped policies."""

    learning_rate: float = 3e-4
    n_steps: int = 1024  # per env, per rollout
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -1.0  # std 0.37 of a [-1, 1] action: explore around the start, not the bounds
    net_arch: tuple[int, ...] = POLICY_ARCH
    normalize_reward: bool = True


@dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    timesteps: int = 200_000
    envs: int = 2
    seed: int = 0
    out: str = "models/policy"
    run_dir: str | None = None  # checkpoints and logs; default runs/train/<name of out>
    checkpoint_every: int = 50_000  # env steps (over all workers)
    resume: str | None = None
    progress_bar: bool = True
    final_eval_episodes: int = 20
    command: str | None = None
    ray_address: str | None = None  # env workers as Ray actors on this cluster ("local": a Ray of this process's own)

    def __post_init__(self) -> None:
        if self.timesteps < 1:
            raise ValueError(f"timesteps must be >= 1, got {self.timesteps}")
        if self.envs < 1:
            raise ValueError(f"envs must be >= 1, got {self.envs}")

    def run_path(self) -> Path:
        return Path(self.run_dir) if self.run_dir else Path("runs") / "train" / Path(self.out).name


def _make_env(cfg: EnvConfig, rank: int, seed: int) -> Callable[[], TwinEnv]:
    def init() -> TwinEnv:
        import torch

        torch.set_num_threads(1)
        env = TwinEnv(cfg)
        env.reset(seed=seed + 1000 * rank)
        env.action_space.seed(seed + 1000 * rank)
        return env

    return init


def make_vec_env(cfg: EnvConfig, n_envs: int, seed: int, ray_address: str | None = None) -> Any:
    """K workers in subprocesses (an env step, an NMPC solve, costs well above their overhead), or,
    given ``ray_address`` (``HOST:PORT``, or ``"local"`` for a Ray of this process's own), K Ray
    actors of one CPU each on that cluster (:class:`~twin_core.rl.ray_vec_env.RayVecEnv`, also for
    K = 1), so that K can exceed this machine's cores. Either way the same seed gives the same envs."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    fns: list[Callable[[], gym.Env[Any, Any]]] = [_make_env(cfg, i, seed) for i in range(n_envs)]
    if ray_address is not None:
        from twin_core.ray_cluster import connect
        from twin_core.rl.ray_vec_env import RayVecEnv

        # (a local Ray as large as K, at least this machine: K workers as SubprocVecEnv would run them)
        connect(ray_address, num_cpus=max(os.cpu_count() or 1, n_envs) if ray_address == "local" else None)
        return VecMonitor(RayVecEnv(fns))
    venv = SubprocVecEnv(fns, start_method=subproc_start_method()) if n_envs > 1 else DummyVecEnv(fns)
    return VecMonitor(venv)


def subproc_start_method() -> str:
    """How SubprocVecEnv starts its workers: by fork (at once), but not from a process that has
    joined Ray (forking one is unsafe: a Ray object collected in the child takes a lock that a
    thread of the parent held, and the worker hangs), nor where there is no fork."""
    import sys

    ray = sys.modules.get("ray")
    if os.name != "posix":
        return "spawn"
    return "forkserver" if ray is not None and ray.is_initialized() else "fork"


def vec_env_kind(n_envs: int, ray_address: str | None) -> str:
    """What :func:`make_vec_env` runs the envs on, in words (for the cards and the benchmarks)."""
    if ray_address is not None:
        return f"{n_envs} Ray actors ({ray_address})"
    return f"{n_envs} SubprocVecEnv workers" if n_envs > 1 else "1 env in the learner's process (DummyVecEnv)"


EPISODE_COLUMNS: tuple[str, ...] = (
    "timesteps",
    "episode",
    "reward",
    "cte_avg_m",
    "cte_max_m",
    "goal_reached",
    "heading_err_avg_deg",
    "surge_err_avg_mps",
    "infeasible_solves",
    "steps",
    "termination",
)


class EpisodeLog:
    """``episodes.csv`` of a training run: one row per finished episode, :data:`EPISODE_COLUMNS`.

    ``timesteps`` is the run's env-step count (over all workers) when the episode ended,
    ``episode`` its 1-based index, ``goal_reached`` 0/1, ``reward`` the episode's total
    (unnormalised) reward, ``cte_avg_m`` [m], ``heading_err_avg_deg`` [deg], ``surge_err_avg_mps``
    [m/s], ``steps`` its control steps (1 s each). Opening keeps the rows up to ``start_timesteps``
    (those a run resumed from that checkpoint continues; 0 for a fresh run: a new file) and
    appends from there, so that ``timesteps`` never goes back.
    """

    def __init__(self, path: str | Path, start_timesteps: int = 0) -> None:
        self.path = Path(path)
        kept: list[dict[str, str]] = []
        if start_timesteps > 0 and self.path.exists():
            with self.path.open(newline="") as fh:
                kept = [row for row in csv.DictReader(fh) if int(row["timesteps"]) <= start_timesteps]
        with self.path.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(kept)
        self.episodes = int(kept[-1]["episode"]) if kept else 0

    def append(self, timesteps: int, metrics: dict[str, Any]) -> None:
        """One finished episode (``metrics`` as in ``info["episode_metrics"]``), written at once."""
        self.episodes += 1
        row: dict[str, Any] = {
            "timesteps": int(timesteps),
            "episode": self.episodes,
            "goal_reached": int(bool(metrics["goal_reached"])),
        }
        for key in EPISODE_COLUMNS:
            if key not in row:
                value = metrics.get(key, math.nan)
                row[key] = f"{value:.6g}" if isinstance(value, float) else value
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS).writerow(row)


def episode_metrics_callback(window: int = 100, log: EpisodeLog | None = None) -> Any:
    """An SB3 callback that logs the paper's training curves (Fig. 3 and 5): episode CTE, goals
    reached, heading error, infeasible solves, reward, as means over the last ``window`` episodes,
    and, given ``log``, every finished episode as a row of ``episodes.csv``. Its ``recent`` holds
    the last ``window`` episodes' metrics."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeMetricsCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.recent: collections.deque[dict[str, Any]] = collections.deque(maxlen=window)
            self.episodes = log.episodes if log else 0

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                m = info.get("episode_metrics")
                if m is not None:
                    self.recent.append(m)
                    self.episodes += 1
                    if log is not None:
                        log.append(self.num_timesteps, m)
            return True

        def _on_rollout_end(self) -> None:
            if not self.recent:
                return
            for key, value in summarize_recent(self.recent).items():
                self.logger.record(f"episode/{key}", value)
            self.logger.record("episode/count", self.episodes)

    return EpisodeMetricsCallback()


def summarize_recent(episodes: Sequence[dict[str, Any]]) -> dict[str, float]:
    eps = list(episodes)
    return {
        "cte_avg_m": float(np.mean([e["cte_avg_m"] for e in eps])),
        "heading_err_avg_deg": float(np.mean([e["heading_err_avg_deg"] for e in eps])),
        "goals_reached_pct": 100.0 * float(np.mean([bool(e["goal_reached"]) for e in eps])),
        "infeasible_solves": float(np.mean([e["infeasible_solves"] for e in eps])),
        "reward": float(np.mean([e.get("reward", math.nan) for e in eps])),
    }


def _ppo_kwargs(p: PPOConfig) -> dict[str, Any]:
    return dict(
        learning_rate=p.learning_rate,
        n_steps=p.n_steps,
        batch_size=p.batch_size,
        n_epochs=p.n_epochs,
        gamma=p.gamma,
        gae_lambda=p.gae_lambda,
        clip_range=p.clip_range,
        ent_coef=p.ent_coef,
        vf_coef=p.vf_coef,
        max_grad_norm=p.max_grad_norm,
        policy_kwargs=dict(net_arch=dict(pi=list(p.net_arch), vf=list(p.net_arch)), log_std_init=p.log_std_init),
    )


def _find_vecnormalize(checkpoint: Path) -> Path | None:
    steps = checkpoint.stem.split("_")[-2] if checkpoint.stem.endswith("_steps") else None
    if steps is None:
        return None
    candidate = checkpoint.with_name(f"{checkpoint.stem.rsplit('_', 2)[0]}_vecnormalize_{steps}_steps.pkl")
    return candidate if candidate.exists() else None


def _model_and_env(cfg: TrainConfig, resume: Path | None) -> tuple[Any, Any]:
    """PPO (fresh, or loaded from the checkpoint ``resume``) over its vectorised envs, with the
    reward normalisation (its statistics from the checkpoint when there are some)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(cfg.env, cfg.envs, cfg.seed, ray_address=cfg.ray_address)
    if cfg.ppo.normalize_reward:
        vn_path = _find_vecnormalize(resume) if resume else None
        if vn_path is not None:
            venv = VecNormalize.load(str(vn_path), venv)
        else:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.ppo.gamma)
    if resume is not None:
        if not resume.exists():
            raise FileNotFoundError(f"checkpoint {resume} does not exist")
        return PPO.load(str(resume), env=venv, device="cpu"), venv
    return PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0, **_ppo_kwargs(cfg.ppo)), venv


def _learn(model: Any, cfg: TrainConfig, run: Path) -> tuple[float, Any]:
    """Learn up to ``cfg.timesteps`` in all, with checkpoints, logs and ``episodes.csv``: the wall
    time (s) and the episode callback (its ``recent`` episodes)."""
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, ProgressBarCallback
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(run / "logs"), ["csv", "tensorboard"]))
    done_before = int(model.num_timesteps)
    episode_log = episode_metrics_callback(log=EpisodeLog(run / "episodes.csv", start_timesteps=done_before))
    callbacks = [
        CheckpointCallback(
            save_freq=max(cfg.checkpoint_every // cfg.envs, 1),
            save_path=str(run / "checkpoints"),
            save_vecnormalize=cfg.ppo.normalize_reward,
        ),
        episode_log,
    ]
    if cfg.progress_bar:
        callbacks.append(ProgressBarCallback())
    remaining = max(cfg.timesteps - done_before, 0)
    t0 = time.perf_counter()
    if remaining:
        model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), reset_num_timesteps=False)
    return time.perf_counter() - t0, episode_log


def _history(
    cfg: TrainConfig, out: Path, resume: Path | None, done_before: int, timesteps: int, wall_s: float
) -> list[dict[str, Any]]:
    """The runs that made the policy: those of the card being continued, then this one."""
    history: list[dict[str, Any]] = []
    previous_card = out.with_suffix(".yaml")
    if resume is not None and previous_card.exists():
        prev = yaml.safe_load(previous_card.read_text()) or {}
        first = {
            "command": prev.get("command"),
            "from_timesteps": 0,
            "to_timesteps": prev.get("timesteps"),
            "wall_time_s": prev.get("wall_time_s", 0.0),
        }
        history = list(prev.get("history") or [first])
    this = {
        "command": cfg.command,
        "from_timesteps": done_before,
        "to_timesteps": timesteps,
        "wall_time_s": round(wall_s, 1),
    }
    return [*history, this]


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train, save ``cfg.out``.zip with its model card, return the card."""
    import torch

    torch.set_num_threads(1)
    run = cfg.run_path()
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    resume = Path(cfg.resume) if cfg.resume else None
    model, venv = _model_and_env(cfg, resume)
    done_before = int(model.num_timesteps)
    wall_s, episode_log = _learn(model, cfg, run)
    venv.close()
    model.save(str(out.with_suffix(".zip")))

    timesteps = int(model.num_timesteps)
    history = _history(cfg, out, resume, done_before, timesteps, wall_s)
    card: dict[str, Any] = {
        "name": out.name,
        "command": cfg.command,
        "mode": cfg.env.mode,
        "seed": cfg.seed,
        "timesteps": timesteps,
        "timesteps_this_run": timesteps - done_before,
        "resumed_from": str(resume) if resume else None,
        "envs": cfg.envs,
        "ray_address": cfg.ray_address,
        "vec_env": vec_env_kind(cfg.envs, cfg.ray_address),
        "run_dir": _relative_to(run, out.parent),
        "wall_time_s": round(wall_s, 1),
        "wall_time_total_s": round(sum(h["wall_time_s"] for h in history), 1),
        "history": history,
        "env_steps_per_s": round((timesteps - done_before) / wall_s, 1) if wall_s > 0 else None,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "policy": f"MlpPolicy {'x'.join(map(str, cfg.ppo.net_arch))} (pi and vf), actions in [-1, 1]",
        "env": cfg.env.to_dict(),
        "ppo": dataclasses.asdict(cfg.ppo),
        "training_episodes_last_100": summarize_recent(episode_log.recent) if episode_log.recent else None,
    }
    if cfg.final_eval_episodes:
        # held-out seeds of their own (the evaluation tables use 10000 + i; training draws >= 1e6)
        spec = EvalSpec(episodes=cfg.final_eval_episodes, seed=90_000)
        summary = evaluate(str(out.with_suffix(".zip")), spec, policy=(model, cfg.env))
        card["final_eval"] = {
            "episodes": cfg.final_eval_episodes,
            "seed": 90_000,
            **{k: summary["aggregate"].get(k) for k in CARD_METRICS},
        }
    write_model_card(out, card)
    return card


def _relative_to(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (so that a card and its run dir can move together), else absolute."""
    try:
        return os.path.relpath(path.resolve(), base.resolve())
    except ValueError:  # another drive
        return str(path.resolve())


CARD_METRICS = (
    "reward_avg",
    "cte_avg_m",
    "cte_max_over_episodes_m",
    "goals_reached_pct",
    "infeasible_solves_total",
    "solve_retries_total",
    "heading_err_avg_deg",
    "surge_err_avg_mps",
)


def write_model_card(out: Path, card: dict[str, Any]) -> None:
    clean = clean_for_json(card)
    out.with_suffix(".yaml").write_text(yaml.safe_dump(clean, sort_keys=False))
    what = (
        f"the {card['kind']}: `twin_core.rl.identifier`"
        if card.get("kind")
        else f"the `{card['mode']}` mode of `twin_core.rl.TwinEnv`"
    )
    lines = [f"# Model card: {card['name']}", "", f"PPO policy (stable-baselines3) for {what}.", ""]
    lines += ["| | |", "|---|---|"]
    identifier_keys = ("windows", "window_seeds", "force_weight", "rate_hz", "telemetry_noise", "fit_wall_time_s")
    for key in (
        *(k for k in identifier_keys if k in card),
        "command",
        "seed",
        "timesteps",
        "envs",
        "vec_env",
        "run_dir",
        "wall_time_s",
        "wall_time_total_s",
        "env_steps_per_s",
        "machine",
        "policy",
        "resumed_from",
    ):
        value = card.get(key)
        lines.append(f"| {key} | `{value}` |" if key == "command" else f"| {key} | {value} |")
    if len(card.get("history", [])) > 1:
        lines += ["", "## Training history", "", "| command | steps | wall time s |", "|---|---|---|"]
        lines += [
            f"| `{h['command']}` | {h['from_timesteps']} -> {h['to_timesteps']} | {h['wall_time_s']} |"
            for h in card["history"]
        ]
    env = card["env"]
    lines += [
        "",
        "## Environment",
        "",
        f"mode `{env['mode']}`, disturbances `{env['disturbances']}`, identification `{env['identification']}`, "
        f"residual observation {env['residual_observation']}, alpha {env['alpha']}, "
        f"fidelity reward weight {env['reward']['fidelity_weight']}.",
        "The full environment config is in the YAML card beside this file (what `load_policy` reads).",
    ]
    for title, key in (
        ("Training episodes (last 100)", "training_episodes_last_100"),
        ("Held-out check", "final_eval"),
    ):
        if card.get(key):
            lines += ["", f"## {title}", "", "| metric | value |", "|---|---|"]
            lines += [f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in card[key].items()]
    lines += [
        "",
        "Retrain with the command above; `asv-twin evaluate --policy "
        f"models/{card['name']}.zip --episodes 100 --seed 10000` gives the evaluation tables.",
        "",
    ]
    out.with_suffix(".md").write_text("\n".join(lines))


def bench_single_env(env_cfg: EnvConfig, steps: int = 2000) -> float:
    """Env steps per second of one env alone in this process (zero actions, no learning): the
    per-step cost of the env itself, what a worker pays before any IPC or learning."""
    import torch

    torch.set_num_threads(1)
    env = TwinEnv(env_cfg)
    env.reset(seed=0)
    zero = np.zeros(env_cfg.action_size(), dtype=np.float32)
    n, t0 = 0, time.perf_counter()
    while n < steps:
        _obs, _r, term, trunc, _info = env.step(zero)
        n += 1
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t0)


def bench_ppo(venv: Any, timesteps: int = 16_384, n_steps: int = 1024, seed: int = 0) -> dict[str, float]:
    """PPO (the default hyper-parameters but ``n_steps``) learning ``timesteps`` over ``venv``,
    which it closes: env steps/s of the whole (rollouts plus the gradient updates, what training
    achieves), the wall time (s) and ``worker_s_per_env_step``, each worker's wall time per env
    step (its env step, the transport and its share of the learner's time)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **_ppo_kwargs(PPOConfig(n_steps=n_steps)))
    model.set_logger(configure(None, []))
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    learn_s = time.perf_counter() - t0
    venv.close()
    steps = int(model.num_timesteps)
    return {
        "ppo_env_steps_per_s": steps / learn_s,
        "worker_s_per_env_step": learn_s * venv.num_envs / steps,
        "timesteps": steps,
        "learn_s": learn_s,
    }


def bench_train(
    env_cfg: EnvConfig, envs: int = 2, timesteps: int = 16_384, n_steps: int = 1024, ray_address: str | None = None
) -> dict[str, Any]:
    """Env steps per second: one env alone (no learning; ``env_step_s`` its cost per step), and PPO
    learning over ``envs`` workers as ``train`` runs them (subprocesses, or Ray actors on the
    cluster at ``ray_address``): rollouts plus the gradient updates, i.e. what training achieves."""
    single = bench_single_env(env_cfg)
    venv = make_vec_env(env_cfg, envs, seed=0, ray_address=ray_address)
    return {
        "single_env_steps_per_s": single,
        "env_step_s": 1.0 / single,
        **bench_ppo(venv, timesteps=timesteps, n_steps=n_steps),
        "envs": envs,
        "vec_env": vec_env_kind(envs, ray_address),
        "ray_address": ray_address,
    }
