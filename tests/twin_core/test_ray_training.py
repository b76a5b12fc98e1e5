"""Env workers as Ray actors (twin_core.rl.ray_vec_env): SubprocVecEnv's semantics step for step on
a toy env, a dead actor's clear error, and PPO learning the identical policy over Ray actors and
over SubprocVecEnv from the same seed. Real Ray (the session's local Ray of two CPUs), real PPO."""

from __future__ import annotations

import csv
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import ray
import torch
from gymnasium import spaces
from ray.exceptions import GetTimeoutError, RayActorError
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from tests.support import wait_until
from twin_core.cli.main import build_parser, main
from twin_core.rl.env import EnvConfig
from twin_core.rl.ray_vec_env import EnvWorkerDied, RayVecEnv
from twin_core.rl.training import PPOConfig, TrainConfig, _model_and_env, subproc_start_method, train
from twin_core.scenarios import RandomScenarioConfig


class ShortEpisodes(gym.Env[np.ndarray, np.ndarray]):
    """Episodes of 3-6 steps drawn at reset from the seeded generator, that end by truncation at that
    length or by termination when the first coordinate leaves [-2, 2]; reset infos and step infos
    carry arrays (so that read-only or shared arrays would show)."""

    observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self, rank: int) -> None:
        self.rank = rank
        self.limit = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t, self.limit = 0, int(self.np_random.integers(3, 7))
        self.state = self.np_random.normal(size=3).astype(np.float32) + (options or {}).get("shift", 0.0)
        return self.state.copy(), {"rank": self.rank, "start": self.state.copy()}

    def step(self, action):
        self.t += 1
        self.state = self.state + np.array([action[0], action[1], self.np_random.normal()], np.float32)
        terminated = bool(abs(self.state[0]) > 2.0)
        info = {"t": self.t, "state": self.state.copy()}
        return self.state.copy(), float(-np.abs(self.state).sum()), terminated, self.t >= self.limit, info

    def scaled_limit(self, factor: int, offset: int = 0) -> int:
        return self.limit * factor + offset


class Tagged(gym.Wrapper):
    """A wrapper that changes nothing (for ``env_is_wrapped``)."""


def _toy_fns(n: int) -> list:
    return [lambda rank=rank: Tagged(ShortEpisodes(rank)) for rank in range(n)]


def _same(a: Any, b: Any) -> bool:
    """Equal, arrays by value (and dtype), through dicts, lists and tuples."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _drive(venv: Any, steps: int = 40) -> list[Any]:
    """What ``venv`` returns for a seeded reset (with options), ``steps`` seeded actions, then a
    reset without seeds; and its attribute/method plumbing."""
    rng = np.random.default_rng(11)
    venv.seed(7)
    venv.set_options([{"shift": 0.5}, {}])
    record: list[Any] = [venv.reset(), list(venv.reset_infos)]
    for _ in range(steps):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        writeable = [i["terminal_observation"].flags.writeable for i in infos if "terminal_observation" in i]
        record.append((obs, rewards, dones, list(infos), list(venv.reset_infos), writeable, obs.flags.writeable))
    record += [venv.reset(), list(venv.reset_infos)]
    venv.set_attr("limit", 9, indices=[1])
    record += [venv.get_attr("limit"), venv.env_method("scaled_limit", 2, offset=1, indices=1)]
    record += [venv.env_is_wrapped(Tagged), venv.env_is_wrapped(Monitor, indices=[0])]
    record += [venv.has_attr("scaled_limit"), venv.has_attr("nope")]
    venv.close()
    return record


def _rewards_as_float32(record: list[Any]) -> list[Any]:
    return [(r[0], r[1].astype(np.float32), *r[2:]) if isinstance(r, tuple) else r for r in record]


@pytest.mark.slow  # (starts Ray: several seconds, and each actor imports torch)
def test_ray_vec_env_steps_as_subproc_and_dummy_vec_env(ray_local):
    """Same observations, rewards, dones, infos (terminal observations, TimeLimit.truncated), reset
    infos, seeds and options used once, get/set_attr, env_method and env_is_wrapped, for the same
    seeded actions; the arrays come back writeable, as from SubprocVecEnv's pipes."""
    ray_record = _drive(RayVecEnv(_toy_fns(2)))
    subproc_record = _drive(SubprocVecEnv(_toy_fns(2), start_method=subproc_start_method()))
    dummy_record = _drive(DummyVecEnv(_toy_fns(2)))
    steps = ray_record[2:-8]
    assert sum(int(step[2].sum()) for step in steps) >= 10  # (episodes ended and the envs reset themselves)
    ends = [i["TimeLimit.truncated"] for step in steps for i in step[3] if "terminal_observation" in i]
    assert True in ends and False in ends  # (by truncation, and by termination)
    assert _same(ray_record, subproc_record)
    # (DummyVecEnv keeps the rewards in a float32 buffer, SubprocVecEnv stacks the envs' floats)
    assert ray_record[2][1].dtype == np.float64 and dummy_record[2][1].dtype == np.float32
    assert _same(_rewards_as_float32(ray_record), dummy_record)
    assert ray_record[-6][1] == 9 and ray_record[-4:] == [[True, True], [False], True, False]


@pytest.mark.slow  # (starts Ray: several seconds, and each actor imports torch)
def _dead(actor: Any) -> bool:
    """Whether Ray reports the actor dead: a call to it fails with RayActorError (a kill lands
    asynchronously; until it has, the actor may still answer)."""
    try:
        ray.get(actor.__ray_ready__.remote(), timeout=60)
    except RayActorError:
        return True
    except GetTimeoutError:
        return False
    return False


def test_a_step_after_an_actor_died_raises_a_clear_error_and_close_still_works(ray_local):
    """Once Ray reports env [1]'s actor dead, the next step raises EnvWorkerDied naming it (rather
    than hang), the other env's actor still answers, and close works, twice."""
    venv = RayVecEnv(_toy_fns(2))
    venv.reset()
    actions = np.zeros((2, 2), np.float32)
    venv.step(actions)
    ray.kill(venv.actors[1], no_restart=True)
    wait_until(lambda: _dead(venv.actors[1]), 120, "Ray reports env [1]'s actor dead")
    with pytest.raises(EnvWorkerDied, match=r"the Ray actor of env \[1\] \(of 2\) died"):
        venv.step(actions)
    assert not _dead(venv.actors[0])
    venv.close()
    venv.close()
    assert venv.closed and venv.actors == []


@pytest.mark.slow  # (starts Ray: several seconds, and each actor imports torch)
def test_too_few_cpus_is_an_error_not_a_hang(ray_local):
    """Three one-CPU actors on the two-CPU Ray: no hang, the error says the cluster's size, and the
    actors that did start are given back (the cluster's two CPUs free again)."""
    with pytest.raises(RuntimeError, match=r"3 env actors of 1.0 CPU each did not start within 2 s: the cluster has 2"):
        RayVecEnv(_toy_fns(3), ready_timeout_s=2)
    wait_until(lambda: ray.available_resources().get("CPU", 0) >= 2, 120, "the cluster's two CPUs free again")
    assert ray.available_resources().get("CPU", 0) == 2


def test_cli_ray_flag():
    parser = build_parser()
    assert parser.parse_args(["train", "--out", "x"]).ray is None
    assert parser.parse_args(["train", "--ray", "--envs", "8", "--out", "x"]).ray == "local"
    assert parser.parse_args(["train", "--ray", "127.0.0.1:6379", "--out", "x"]).ray == "127.0.0.1:6379"
    assert parser.parse_args(["bench", "train", "--ray"]).ray == "local"


def test_cli_train_refuses_a_ray_address_where_nothing_listens(tmp_path, capsys):
    assert main(["train", "--ray", "127.0.0.1:1", "--out", str(tmp_path / "p")]) == 2
    assert "error: --ray: nothing answers at Ray address '127.0.0.1:1'" in capsys.readouterr().err
    assert main(["bench", "train", "--ray", "nohost"]) == 2
    assert not (tmp_path / "p.zip").exists()


def _tiny_config(ray_address: str | None, **kwargs: Any) -> TrainConfig:
    """256 steps of real PPO (2 envs, 2 rollouts of 64 per env, reward normalisation) over the
    weights-mode TwinEnv, on short paths (one leg of 60-120 m at 5-7.5 m/s: episodes of tens of
    steps, so that some end, reset and bootstrap from the terminal observation)."""
    short = RandomScenarioConfig(n_waypoints=(2, 2), leg_length_m=(60.0, 120.0), speed_mps=(5.0, 7.5))
    return TrainConfig(
        env=EnvConfig(mode="weights", scenario=short),
        ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=2),
        timesteps=256,
        envs=2,
        seed=5,
        progress_bar=False,
        final_eval_episodes=0,
        ray_address=ray_address,
        **kwargs,
    )


def _learn(ray_address: str | None) -> Any:
    """The tiny run's model, built as ``train`` builds it (its rollout buffer kept)."""
    from stable_baselines3.common.logger import configure

    torch.set_num_threads(1)  # (as train does: the updates' sums in one order)
    cfg = _tiny_config(ray_address)
    model, venv = _model_and_env(cfg, None)
    model.set_logger(configure(None, []))
    model.learn(total_timesteps=cfg.timesteps)
    venv.close()
    return model


def _same_weights(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_ppo_over_ray_actors_learns_the_policy_subproc_vec_env_learns(ray_local, tmp_path):
    """The same seed: the same weights (bit for bit), rollout buffer and finished episodes, over
    SubprocVecEnv and over two Ray actors; and ``train`` over Ray (the card says so) learns it too."""
    subproc, over_ray = _learn(None), _learn("local")
    assert over_ray.num_timesteps == subproc.num_timesteps == 256
    assert _same_weights(subproc.policy.state_dict(), over_ray.policy.state_dict())
    for name in ("observations", "actions", "rewards", "returns", "values", "log_probs", "advantages"):
        assert np.array_equal(getattr(subproc.rollout_buffer, name), getattr(over_ray.rollout_buffer, name)), name
    assert len(subproc.ep_info_buffer) >= 4  # (episodes ended: the terminal observations' bootstrap was used)
    assert [(e["r"], e["l"]) for e in subproc.ep_info_buffer] == [(e["r"], e["l"]) for e in over_ray.ep_info_buffer]

    card = train(_tiny_config("local", out=str(tmp_path / "p"), run_dir=str(tmp_path / "run"), command="test"))
    assert card["ray_address"] == "local" and card["vec_env"] == "2 Ray actors (local)" and card["timesteps"] == 256
    assert "| vec_env | 2 Ray actors (local) |" in (tmp_path / "p.md").read_text()
    from stable_baselines3 import PPO

    assert _same_weights(subproc.policy.state_dict(), PPO.load(tmp_path / "p.zip", device="cpu").policy.state_dict())
    with (tmp_path / "run" / "episodes.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == len(subproc.ep_info_buffer)
