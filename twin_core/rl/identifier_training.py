"""Training the ``ls-correction`` DRL identifier (:mod:`twin_core.rl.identifier`): its one-step
environment, the held-out table of its windows, and ``asv-twin train-identifier``."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from twin_core.identification import relative_errors
from twin_core.rl.actions import N_MODEL_ACTIONS
from twin_core.rl.env import IDENTIFIER_OBS_SIZE, EnvConfig
from twin_core.rl.identifier import (
    LSCorrectionIdentifier,
    Sample,
    build_samples,
    damping_force_error_pct,
    mean_relative_error_pct,
    sample_seeds,
)
from twin_core.rl.training import PPOConfig, _ppo_kwargs, write_model_card
from twin_core.vessel import VesselParams


class IdentifierEnv(gym.Env):
    """One window per episode: observe it, act once (the correction), rewarded by the error removed."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, samples: Sequence[Sample], env_config: EnvConfig, force_weight: float = 1.0) -> None:
        super().__init__()
        self.force_weight = force_weight
        if not samples:
            raise ValueError("an identifier env needs at least one sample")
        self.samples = list(samples)
        self.env_config = env_config
        self.identifier = LSCorrectionIdentifier(None, env_config)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(IDENTIFIER_OBS_SIZE,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(N_MODEL_ACTIONS,), dtype=np.float32)
        self._current: Sample | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._current = self.samples[int(self.np_random.integers(len(self.samples)))]
        return self._current.obs, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        s = self._current
        if s is None:
            raise RuntimeError("call reset() first")
        est = self.identifier.corrected(VesselParams.from_vector(s.ls), action).to_vector()
        e_ls, e_est = mean_relative_error_pct(s.ls, s.truth), mean_relative_error_pct(est, s.truth)
        f_ls, f_est = damping_force_error_pct(s.ls, s.truth), damping_force_error_pct(est, s.truth)
        info = {"rel_error_pct": e_est, "ls_rel_error_pct": e_ls, "force_error_pct": f_est, "ls_force_error_pct": f_ls}
        return s.obs, float(e_ls - e_est - self.force_weight * (f_est - f_ls)), True, False, info


def table(policy: Any, env_config: EnvConfig, samples: Sequence[Sample]) -> dict[str, float]:
    """Mean relative error (%) over ``samples`` of the agent, least squares and the centre (null),
    and the error of their damping force over the operating envelope (%)."""
    ident = LSCorrectionIdentifier(policy, env_config)
    centre = ident.centre.to_vector()
    rows: dict[str, list[np.ndarray]] = {"drl": [], "least_squares": [], "null": []}
    forces: dict[str, list[float]] = {}
    for s in samples:
        action, _ = policy.predict(s.obs, deterministic=True)
        est = ident.corrected(VesselParams.from_vector(s.ls), action).to_vector()
        rows["drl"].append(relative_errors(est, s.truth))
        rows["least_squares"].append(relative_errors(s.ls, s.truth))
        rows["null"].append(relative_errors(centre, s.truth))
        for name, p in (("drl", est), ("least_squares", s.ls), ("null", centre)):
            forces.setdefault(name, []).append(damping_force_error_pct(p, s.truth))
    # as Table 5: per parameter over the windows, then over the parameters (those with a truth not 0)
    scored = np.any(np.array([s.truth for s in samples]) != 0.0, axis=0)
    out = {k: float(100.0 * np.mean(np.nanmean(np.array(v)[:, scored], axis=0))) for k, v in rows.items()}
    return {**out, **{f"{k}_damping_force_error_pct": float(np.mean(v)) for k, v in forces.items()}}


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentifierTrainConfig:
    windows: int = 1000
    check_windows: int = 200
    timesteps: int = 300_000
    seed: int = 0
    alpha: float = 0.5
    force_weight: float = 1.0
    rate_hz: float = 10.0
    noise: bool = True
    workers: int = 2
    out: str = "models/model-drift"
    samples_cache: str | None = None  # an .npz of fitted windows to reuse (written when missing)
    command: str | None = None

    def __post_init__(self) -> None:
        if self.windows < 1 or self.check_windows < 1:
            raise ValueError("windows and check_windows must be >= 1")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")


def identifier_env_config(cfg: IdentifierTrainConfig) -> EnvConfig:
    return EnvConfig(mode="model", identification="drift", alpha=cfg.alpha, identifier="ls-correction")


def _cached_samples(cfg: IdentifierTrainConfig, env_cfg: EnvConfig) -> tuple[list[Sample], list[Sample]]:
    """(training, check) samples: from the cache when it holds these seeds, else fitted (and cached)."""
    train_seeds = sample_seeds(cfg.seed, cfg.windows)
    check_seeds = [90_000 + i for i in range(cfg.check_windows)]
    path = Path(cfg.samples_cache) if cfg.samples_cache else None
    key = np.array(train_seeds + check_seeds + [int(cfg.rate_hz * 1000), int(cfg.noise)])
    if path is not None and path.exists():
        data = np.load(path)
        if np.array_equal(data["key"], key):
            n = int(data["n_train"])
            samples = [Sample(o, ls, t) for o, ls, t in zip(data["obs"], data["ls"], data["truth"], strict=True)]
            return samples[:n], samples[n:]
    train = build_samples(env_cfg, train_seeds, cfg.rate_hz, cfg.noise, cfg.workers)
    check = build_samples(env_cfg, check_seeds, cfg.rate_hz, cfg.noise, cfg.workers)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        every = train + check
        np.savez(
            path,
            key=key,
            n_train=len(train),
            obs=np.array([s.obs for s in every]),
            ls=np.array([s.ls for s in every]),
            truth=np.array([s.truth for s in every]),
        )
    return train, check


def train_identifier(cfg: IdentifierTrainConfig) -> dict[str, Any]:
    """Fit the windows, train PPO on them, save ``cfg.out``.zip with its model card; the card."""
    import platform

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    torch.set_num_threads(1)
    env_cfg = identifier_env_config(cfg)
    started = time.perf_counter()
    train, check = _cached_samples(cfg, env_cfg)
    fit_s = time.perf_counter() - started
    ppo_cfg = dataclasses.replace(
        PPOConfig(), n_steps=512, batch_size=256, gamma=0.0, gae_lambda=0.0, normalize_reward=False
    )
    venv = VecMonitor(DummyVecEnv([lambda: IdentifierEnv(train, env_cfg, cfg.force_weight)]))
    model = PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0, **_ppo_kwargs(ppo_cfg))
    learn_started = time.perf_counter()
    model.learn(total_timesteps=cfg.timesteps)
    learn_s = time.perf_counter() - learn_started
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(out.with_suffix(".zip")))
    card: dict[str, Any] = {
        "name": out.name,
        "command": cfg.command,
        "mode": "model",
        "kind": "ls-correction identifier (one action per telemetry window)",
        "seed": cfg.seed,
        "timesteps": int(model.num_timesteps),
        "windows": len(train),
        "window_seeds": f"{sample_seeds(cfg.seed, 1)[0]}..{sample_seeds(cfg.seed, cfg.windows)[-1]}",
        "force_weight": cfg.force_weight,
        "rate_hz": cfg.rate_hz,
        "telemetry_noise": cfg.noise,
        "samples_cache": cfg.samples_cache,
        "fit_wall_time_s": round(fit_s, 1),  # (seconds to read the cache where it matched)
        "wall_time_s": round(learn_s, 1),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "policy": f"MlpPolicy {'x'.join(map(str, ppo_cfg.net_arch))} (pi and vf), actions in [-1, 1]",
        "env": env_cfg.to_dict(),
        "ppo": dataclasses.asdict(ppo_cfg),
        "training_windows_mean_rel_error_pct": table(model, env_cfg, train),
        "final_eval": {"windows": len(check), "seed": 90_000, **table(model, env_cfg, check)},
    }
    write_model_card(out, card)
    return card
