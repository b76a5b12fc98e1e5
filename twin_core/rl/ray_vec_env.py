"""Env workers as Ray actors behind stable-baselines3's ``VecEnv`` interface (``asv-twin train --ray``).

:class:`RayVecEnv` is :class:`~stable_baselines3.common.vec_env.SubprocVecEnv` with its worker
processes replaced by Ray actors, one per env, each holding ``num_cpus_per_env`` CPUs of the
cluster (default 1: ``K`` envs need ``K`` CPUs, wherever the cluster has them), so that ``K`` can
exceed one machine's cores. It keeps SubprocVecEnv's semantics exactly (auto-reset on done with
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]``, ``reset_infos``, the seeds
and options handed over on the next reset and then cleared, ``get_attr``/``set_attr``/
``env_method``/``env_is_wrapped``, rendering), so that PPO learns the identical policy from the
same seed over either.

The caller joins Ray first (:func:`twin_core.ray_cluster.connect`; this module never starts one).
The env functions travel to the actors by cloudpickle, so the cluster's workers need the same
code importable (the project installed on every node). An actor that dies (its node gone, killed,
out of memory) makes the next step raise :class:`EnvWorkerDied` naming it, rather than hang; an
exception inside an env's ``step``/``reset`` is raised in the driver as the env raised it.

The price: a step is one Ray actor call per env, a dearer round trip than SubprocVecEnv's pipes,
so Ray pays where K exceeds one machine's cores, not below (benchmarks/ray_training.py). Not Ray's
Compiled Graphs: their actors poll a whole core while they wait, which the learner's updates
would compete with (figures: docs/design-notes.md, twin_core.rl.ray_vec_env).
"""

from __future__ import annotations

import logging
import pickle
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import ray
from ray.exceptions import GetTimeoutError, RayActorError
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

log = logging.getLogger(__name__)

#: how long the actors may take to start (placed, env built) before the cluster is called too small [s]
READY_TIMEOUT_S = 300.0


class EnvWorkerDied(RuntimeError):
    """A Ray actor holding one of the envs died: its episode and the rollout are lost."""


class EnvWorker:
    """One env in a Ray actor: what SubprocVecEnv's ``_worker`` loop does per command, as methods."""

    def __init__(self, env_fn: Callable[[], gym.Env[Any, Any]]) -> None:
        from stable_baselines3.common.vec_env.patch_gym import _patch_env

        self.env = _patch_env(env_fn())
        self.reset_info: dict[str, Any] = {}

    def step(self, action: Any) -> tuple[Any, Any, bool, dict[str, Any], dict[str, Any]]:
        """One step in the SB3 VecEnv convention: on done the final observation goes into the info
        and the env resets at once. Beside, the info of the env's latest reset (as SubprocVecEnv's
        worker sends it on every step, not only on the step that reset)."""
        observation, reward, terminated, truncated, info = self.env.step(action)
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if done:
            info["terminal_observation"] = observation
            observation, self.reset_info = self.env.reset()
        return observation, reward, done, info, self.reset_info

    def reset(self, seed: int | None, options: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        maybe_options = {"options": options} if options else {}
        observation, self.reset_info = self.env.reset(seed=seed, **maybe_options)
        return observation, self.reset_info

    def spaces(self) -> tuple[gym.Space[Any], gym.Space[Any]]:
        return self.env.observation_space, self.env.action_space

    def render(self) -> Any:
        return self.env.render()

    def env_method(self, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        return self.env.get_wrapper_attr(name)(*args, **kwargs)

    def get_attr(self, name: str) -> Any:
        return self.env.get_wrapper_attr(name)

    def has_attr(self, name: str) -> bool:
        try:
            self.env.get_wrapper_attr(name)
        except AttributeError:
            return False
        return True

    def set_attr(self, name: str, value: Any) -> None:
        setattr(self.env, name, value)

    def is_wrapped(self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]]) -> bool:
        from stable_baselines3.common.env_util import is_wrapped

        return is_wrapped(self.env, wrapper_class)

    def close(self) -> None:
        self.env.close()

    def call(self, method: str, args: bytes) -> bytes:
        """``method(*args)``, its arguments and its result pickled as SubprocVecEnv's pipes pickle
        them (Ray would hand numpy arrays over read-only, zero-copy; these are the env's own copies)."""
        return pickle.dumps(getattr(self, method)(*pickle.loads(args)), protocol=pickle.HIGHEST_PROTOCOL)


_RemoteEnvWorker = ray.remote(EnvWorker)


class RayVecEnv(VecEnv):
    """``len(env_fns)`` envs, each in a Ray actor of ``num_cpus_per_env`` CPUs, stepped in parallel
    (``step_async`` sends every action, ``step_wait`` gathers). ``ready_timeout_s``: how long the
    actors may take to be placed and build their envs; ``step_timeout_s`` bounds one step's wait
    (None: no bound; a dead actor raises at once either way)."""

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env[Any, Any]]],
        num_cpus_per_env: float = 1.0,
        ready_timeout_s: float = READY_TIMEOUT_S,
        step_timeout_s: float | None = None,
    ) -> None:
        if not ray.is_initialized():
            raise RuntimeError("RayVecEnv needs Ray joined first: twin_core.ray_cluster.connect(address)")
        self.waiting = False
        self.closed = False
        self.step_timeout_s = step_timeout_s
        self._pending: list[Any] = []
        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus < len(env_fns) * num_cpus_per_env:
            log.warning(
                "%d env actors of %g CPU each on a Ray cluster of %g CPUs: they start as it grows, "
                "or in %.0f s it is an error",
                len(env_fns),
                num_cpus_per_env,
                cpus,
                ready_timeout_s,
            )
        worker = _RemoteEnvWorker.options(num_cpus=num_cpus_per_env, max_restarts=0)
        # (Any: Ray's handle types do not see the ``.remote`` of an actor's methods)
        self.actors: list[Any] = [worker.remote(fn) for fn in env_fns]
        everyone = range(len(self.actors))
        try:
            spaces = self._gather([self._send(i, "spaces") for i in everyone], everyone, ready_timeout_s)
        except (EnvWorkerDied, GetTimeoutError) as exc:
            self._kill()
            if isinstance(exc, EnvWorkerDied):
                raise
            cpus, free = ray.cluster_resources().get("CPU", 0), ray.available_resources().get("CPU", 0)
            raise RuntimeError(
                f"{len(env_fns)} env actors of {num_cpus_per_env} CPU each did not start within "
                f"{ready_timeout_s:.0f} s: the cluster has {cpus:g} CPUs ({free:g} free)"
            ) from exc
        observation_space, action_space = spaces[0]
        super().__init__(len(env_fns), observation_space, action_space)

    def _send(self, i: int, method: str, *args: Any) -> Any:
        """``EnvWorker.method(*args)`` on env ``i``'s actor: its result's ref."""
        return self.actors[i].call.remote(method, pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL))

    def _gather(self, refs: list[Any], indices: Sequence[int], timeout_s: float | None = None) -> list[Any]:
        """The results of the calls ``refs`` (one per env of ``indices``). A dead actor raises
        :class:`EnvWorkerDied`, a wait past ``timeout_s`` :class:`~ray.exceptions.GetTimeoutError`,
        an exception of the env's own is raised as the env raised it."""
        try:
            return [pickle.loads(r) for r in ray.get(refs, timeout=timeout_s)]
        except RayActorError as exc:
            dead = [i for i, ref in zip(indices, refs, strict=True) if _died(ref)]
            raise EnvWorkerDied(f"the Ray actor of env {dead or '?'} (of {self.num_envs}) died: {exc}") from exc

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = [self._send(i, "step", action) for i, action in enumerate(actions)]
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        refs, self._pending = self._pending, []
        self.waiting = False
        results = self._gather(refs, range(self.num_envs), self.step_timeout_s)
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)  # type: ignore[assignment]
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos  # type: ignore[return-value]

    def reset(self) -> VecEnvObs:
        refs = [self._send(i, "reset", self._seeds[i], self._options[i]) for i in range(self.num_envs)]
        results = self._gather(refs, range(self.num_envs), self.step_timeout_s)
        obs, self.reset_infos = zip(*results, strict=True)  # type: ignore[assignment]
        # (seeds and options are used once, as SubprocVecEnv does)
        self._reset_seeds()
        self._reset_options()
        return _stack_obs(obs, self.observation_space)

    def close(self) -> None:
        """Close the envs (their ``close``), then kill the actors (their CPUs go back to the cluster)."""
        if self.closed:
            return
        self.closed = True
        try:
            if self.waiting:
                ray.get(self._pending, timeout=60)
            ray.get([self._send(i, "close") for i in range(self.num_envs)], timeout=60)
        except (RayActorError, GetTimeoutError):
            pass  # (a dead or stuck actor: killed below all the same)
        finally:
            self.waiting = False
            self._pending = []
            self._kill()

    def _kill(self) -> None:
        """Kill the actors and let go of their handles here and now: a handle left to the garbage
        collector may be collected in a process forked from this one later (a SubprocVecEnv
        worker), where Ray's locks, held by threads that do not exist there, deadlock it."""
        for actor in self.actors:
            ray.kill(actor, no_restart=True)
        self.actors = []

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images.",
                stacklevel=2,
            )
            return [None for _ in self.actors]
        return self._call("render", None)

    def has_attr(self, attr_name: str) -> bool:
        return all(self._call("has_attr", None, attr_name))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", indices, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return self._call("env_method", indices, method_name, method_args, method_kwargs)

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]], indices: VecEnvIndices = None
    ) -> list[bool]:
        return self._call("is_wrapped", indices, wrapper_class)

    def _call(self, method: str, indices: VecEnvIndices, *args: Any) -> list[Any]:
        """``EnvWorker.method(*args)`` on the actors of ``indices`` (all for None), in parallel."""
        chosen = list(self._get_indices(indices))
        return self._gather([self._send(i, method, *args) for i in chosen], chosen)


def _died(ref: Any) -> bool:
    """Whether the call ``ref`` failed because its actor died (it has finished: ``ray.get`` raised)."""
    try:
        ray.get(ref, timeout=0)
    except RayActorError:
        return True
    except Exception:  # noqa: BLE001 (any other outcome of the call, or none yet: not a death)
        return False
    return False
