"""Trained policies in use: loading one with its model card, and the two ways the twin runs them.

* :func:`load_policy`: a PPO policy saved by ``asv-twin train`` and the environment config of its
  YAML card (the observation and action maps it was trained with);
* :class:`WeightsAdvisor`: a ``weights``-mode policy's NMPC weights (eq. 17-19) for a state on a
  route;
* :class:`DRLEstimator`: a ``model``-mode policy as an
  :class:`~twin_core.identification.Estimator`. A ``closed-loop`` one runs over a telemetry window as
  it runs in the loop: at each 1 s step it sees eq. (11) plus the prediction residuals of its own
  previous estimate, and its action is the model by eq. (26)-(27); the estimate is the mean over
  the second half of the window, the uncertainty their standard deviation. An ``ls-correction``
  one (:mod:`twin_core.rl.identifier`) corrects the least-squares fit of the window once.
  :meth:`DRLEstimator.update` takes a window at any rate, as the service and ``evaluate`` have it.

Whatever uses a policy imports this module, never the trainer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twin_core.arrays import Vector
from twin_core.guidance import LOSGuidance, Route, nearest_leg
from twin_core.identification.estimate import Estimate
from twin_core.nmpc import NMPCWeights
from twin_core.rl.actions import N_MODEL_ACTIONS, N_WEIGHT_ACTIONS, model_from_action, weights_from_action
from twin_core.rl.env import EnvConfig
from twin_core.rl.observation import one_step_residual, path_observation, path_observations, residual_feature
from twin_core.telemetry import TelemetryWindow, resample_1hz
from twin_core.vessel import N_PARAMS, VesselParams


def policy_files(path: str | Path) -> tuple[Path, Path]:
    """A saved policy's ``.zip`` and the YAML model card beside it (which holds the env config);
    FileNotFoundError naming the one that is missing."""
    path = Path(path)
    card_path = path.with_suffix(".yaml")
    if not path.exists():
        raise FileNotFoundError(f"policy {path} does not exist")
    if not card_path.exists():
        raise FileNotFoundError(f"policy {path} has no model card {card_path.name} beside it (it holds the env config)")
    return path, card_path


def policy_env_config(path: str | Path) -> EnvConfig:
    """The env config of a saved policy's card (nothing loaded but the card)."""
    _zip, card_path = policy_files(path)
    return EnvConfig.from_dict(yaml.safe_load(card_path.read_text())["env"])


def load_policy(path: str | Path) -> tuple[Any, EnvConfig, dict[str, Any]]:
    """(PPO model, EnvConfig, model card) of a policy saved by :func:`twin_core.rl.training.train`.

    Raises FileNotFoundError when the policy or the YAML card beside it (which holds the
    environment config) is missing."""
    from stable_baselines3 import PPO

    path, card_path = policy_files(path)
    card = yaml.safe_load(card_path.read_text())
    model = PPO.load(str(path), device="cpu")
    return model, EnvConfig.from_dict(card["env"]), card


class WeightsAdvisor:
    """A ``weights``-mode policy: recommended NMPC weights for a state on a route.

    Raises ValueError for a policy that does not set weights (mode ``model``)."""

    def __init__(self, policy_path: str | Path) -> None:
        self.policy, self.env_config, _card = load_policy(policy_path)
        if not self.env_config.controls_weights:
            raise ValueError(f"policy {policy_path} of mode {self.env_config.mode!r} does not set weights")

    def recommend(self, route: Route, state: Vector) -> NMPCWeights:
        """Weights for the vessel at ``state`` (6) on ``route`` (guidance resumed at the nearest leg)."""
        guidance = LOSGuidance(route)
        guidance.leg_index = nearest_leg(route, state[:2])
        obs = path_observation(state, guidance.update(state), route)
        if self.env_config.residual_observation:
            obs = np.concatenate([obs, np.zeros(self.env_config.observation_size() - obs.size)])
        action, _ = self.policy.predict(obs.astype(np.float32), deterministic=True)
        a01 = (np.clip(np.asarray(action, float)[:N_WEIGHT_ACTIONS], -1.0, 1.0) + 1.0) / 2.0
        return weights_from_action(a01, self.env_config.weight_bounds)


class DRLEstimator:
    """A ``model``-mode PPO policy (``asv-twin train --mode model``) as an Estimator: from a policy
    file, or from a loaded ``policy`` with its ``env_config``.

    Raises ValueError for a policy that does not set the model (mode ``weights``)."""

    def __init__(
        self, policy_path: str | Path | None = None, *, policy: Any = None, env_config: EnvConfig | None = None
    ) -> None:
        if policy is None or env_config is None:
            if policy_path is None:
                raise ValueError("a DRL estimator needs a policy path, or a policy with its env_config")
            policy, env_config, _card = load_policy(policy_path)
        if not env_config.controls_model:
            raise ValueError(f"policy of mode {env_config.mode!r} does not set the model; need mode model or both")
        self.policy = policy
        self.env_config = env_config
        self.model_actions = env_config.model_action_config()
        self.corrector = None
        if env_config.identifier == "ls-correction":
            from twin_core.rl.identifier import LSCorrectionIdentifier

            self.corrector = LSCorrectionIdentifier(policy, env_config)

    def update(
        self,
        window: TelemetryWindow,
        route: Route | None = None,
        truth: VesselParams | None = None,
        least_squares: Estimate | None = None,
    ) -> Estimate:
        """The estimate from a telemetry window at any rate: an ``ls-correction`` policy corrects
        ``least_squares`` (the fit of this window with the stale model as prior; fitted here when
        None); a ``closed-loop`` one runs on the window at 1 Hz with eq. (11) along ``route``
        (ValueError without one). ``truth``: the actions' original in the truth-centred setting."""
        if self.corrector is not None:
            ls = least_squares if least_squares is not None else self.corrector.least_squares(window)
            return self.corrector.correct(ls, window)
        if route is None:
            raise ValueError("a closed-loop DRL estimator needs the route (its observation is eq. 11 along it)")
        w1 = resample_1hz(window)
        w1.path_observations = path_observations(route, w1)
        return self._closed_loop(w1, truth)

    def _closed_loop(self, window: TelemetryWindow, truth: VesselParams | None = None) -> Estimate:
        """A ``closed-loop`` policy's estimate over ``window`` (1 Hz, with its
        ``path_observations``; ValueError without); ``truth`` as in :meth:`update`."""
        if window.path_observations is None:
            raise ValueError("the DRL estimator needs the eq. (11) observations of the window (path_observations)")
        cfg = self.env_config
        obs_path = np.asarray(window.path_observations, float)
        n = min(len(obs_path), len(window.t_s))
        substeps = cfg.simulation_config().vessel_substeps  # the env's one-step prediction
        actions = cfg.model_action_config(truth) if truth is not None else self.model_actions
        model_action = np.zeros(N_MODEL_ACTIONS)
        residuals: list[np.ndarray] = []
        estimates = []
        for k in range(n):
            parts = [obs_path[k]]
            if cfg.residual_observation:
                parts += [residual_feature(residuals, cfg.residual_window), model_action]
            obs = np.concatenate(parts).astype(np.float32)
            action, _ = self.policy.predict(obs, deterministic=True)
            model_action = np.clip(np.asarray(action, float)[-N_MODEL_ACTIONS:], -1.0, 1.0)
            params = model_from_action(model_action, actions)
            estimates.append(params.to_vector())
            if k + 1 < len(window.t_s):
                res = one_step_residual(
                    params,
                    window.states[k],
                    window.inputs[k],
                    window.states[k + 1],
                    float(window.t_s[k + 1] - window.t_s[k]),
                    substeps,
                    cfg.observation,
                )
                if res is not None:
                    residuals.append(res)
        est = np.array(estimates)[n // 2 :]
        mean = est.mean(axis=0)
        return Estimate(VesselParams.from_vector(mean), est.std(axis=0), np.zeros(N_PARAMS, dtype=bool))
