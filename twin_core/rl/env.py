"""The gymnasium environment: one closed-loop episode, one NMPC solve per env step.

``TwinEnv(EnvConfig(mode=...))``:

* ``mode="weights"``: the action sets the NMPC weights Q, R, W (eq. 17-19, 8 actions);
* ``mode="model"``: the action sets the model parameters the NMPC (and its disturbance observer)
  predicts with (eq. 26-27, 14 actions);
* ``mode="both"``: the two concatenated (weights first).

Every env step is one control step of ``dt`` = 1 s: the action takes effect, the NMPC solves once,
the true vessel moves once. The observation is eq. (11) (:mod:`twin_core.rl.observation`), the
reward eq. (12)-(16) (:mod:`twin_core.rl.reward`).

Where the truth comes from (``identification``):

* ``"none"``: the true vessel is Telemetron, and so is the model's original (weights training);
* ``"off-centre"``: the truth is Telemetron and the NMPC's original model is a wrong one
  (:data:`OFF_CENTRE_FACTORS` x Telemetron: the actions are centred off the truth). Not the
  paper's setting (a card that says ``paper``, its former name, still loads as ``off-centre``);
* ``"truth-centred"``: the paper's setting as its eq. (26)-(27) are written: the truth is drawn
  per episode as in ``drift`` and the original of the actions *is* the truth, so the zero action
  is the exact model and the agent's error is how far it strays from it;
* ``"drift"``: the truth is drawn per episode (hull fouling, :class:`DriftConfig`: every damping
  entry x U(1.0, 1.5), the mass and the yaw inertia x U(0.95, 1.15)) and the model's original is the middle
  of that prior, so a policy must infer the vessel rather than memorise one.

A model-mode policy is an identifier of one of two kinds (``identifier``): ``closed-loop``, trained
in this env (its action sets the NMPC's model at every step), or ``ls-correction``, trained by
:mod:`twin_core.rl.identifier` (one action per telemetry window, a correction to least squares).

Episodes: ``reset(options={"scenario_seed": s})`` runs the scenario of seed ``s`` (evaluation),
``reset(options={"scenario": sc})`` a given :class:`~twin_core.scenarios.Scenario`;
without it the env draws a training seed >= :data:`TRAIN_SEED_MIN` from its own generator, so
training never sees the evaluation seeds (10000 + i).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np

from twin_core.nmpc import NMPC, NMPC_RETRIES, NMPC_SOLVERS, NMPCConfig, NMPCRetry, NMPCSolver, NMPCWeights
from twin_core.rl.actions import (
    N_MODEL_ACTIONS,
    N_WEIGHT_ACTIONS,
    ModelActionConfig,
    WeightBounds,
    model_from_action,
    weights_from_action,
)
from twin_core.rl.observation import ObservationRanges, one_step_residual, path_observation, residual_feature
from twin_core.rl.reward import RewardConfig, reward_for_step
from twin_core.scenarios import RandomScenarioConfig, Scenario, random_scenario
from twin_core.simulation import ClosedLoop, SimulationConfig
from twin_core.vessel import VesselParams

Mode = Literal["weights", "model", "both"]
Identification = Literal["none", "off-centre", "truth-centred", "drift"]
IdentifierKind = Literal["closed-loop", "ls-correction"]
MODES: tuple[str, ...] = ("weights", "model", "both")
IDENTIFICATIONS: tuple[str, ...] = ("none", "off-centre", "truth-centred", "drift")
IDENTIFIER_KINDS: tuple[str, ...] = ("closed-loop", "ls-correction")
#: where the truth is drawn per episode (a fouled hull)
DRAWN_TRUTH: tuple[str, ...] = ("drift", "truth-centred")
TRAIN_SEED_MIN = 1_000_000
#: observation of an ``ls-correction`` identifier (:mod:`twin_core.rl.identifier`): per parameter the
#: least-squares offset, its log std and its identified flag, then 4 excitation figures
IDENTIFIER_OBS_SIZE = 3 * N_MODEL_ACTIONS + 4
#: the off-centre setting: the NMPC starts from a model with these factors on Telemetron's parameters
#: (masses 10% light, damping 20% high), in PARAM_NAMES order
OFF_CENTRE_FACTORS: tuple[float, ...] = (0.9, 0.9, 1.0, 1.0, 0.9) + (1.2,) * 9


@dataclass(frozen=True)
class DriftConfig:
    """Per-episode truth for the drift setting: factors on Telemetron's parameters."""

    damping_factor: tuple[float, float] = (1.0, 1.5)
    mass_factor: tuple[float, float] = (0.95, 1.15)

    def __post_init__(self) -> None:
        for name in ("damping_factor", "mass_factor"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"{name} must be (low, high) with 0 < low <= high, got {(lo, hi)}")
            object.__setattr__(self, name, (float(lo), float(hi)))

    def _factors(self, which: str) -> np.ndarray:
        lo, hi = getattr(self, which)
        return np.array([lo, hi])

    def center(self, nominal: VesselParams) -> VesselParams:
        """The middle of the prior: the model's original in the drift setting."""
        return self.apply(nominal, self._factors("mass_factor").mean(), self._factors("damping_factor").mean())

    @staticmethod
    def apply(nominal: VesselParams, mass: float | np.ndarray, damping: float | np.ndarray) -> VesselParams:
        p = nominal.to_vector()
        f = np.ones_like(p)
        f[[0, 1, 4]] = mass
        f[5:] = damping
        return VesselParams.from_vector(p * f, limits=nominal.limits)

    def draw(self, nominal: VesselParams, seed: int) -> VesselParams:
        """A fouled hull, seeded: one factor for the mass (m11 and m22 alike), one for the yaw
        inertia m33, one per damping entry.

        m11 and m22 share their factor because both are the rigid-body mass (the model has no
        added mass): drawn apart, their difference would create a Munk moment (m22 - m11) u v
        of several kN m at speed, more than the 2.58 kN m of yaw moment the vessel has.
        """
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD21F7]))
        mass, inertia = rng.uniform(*self.mass_factor, size=2)
        damping = rng.uniform(*self.damping_factor, size=9)
        return self.apply(nominal, np.array([mass, mass, inertia]), damping)


@dataclass(frozen=True)
class EnvConfig:
    mode: Mode = "weights"
    disturbances: str = "off"
    identification: Identification = "none"
    residual_observation: bool = False
    residual_window: int = 10
    alpha: float = 0.25
    weight_bounds: WeightBounds = field(default_factory=WeightBounds)
    drift: DriftConfig = field(default_factory=DriftConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationRanges = field(default_factory=ObservationRanges)
    scenario: RandomScenarioConfig = field(default_factory=RandomScenarioConfig)
    jit: bool | None = None
    identifier: IdentifierKind = "closed-loop"
    #: the NMPC's retry of a failed solve (NMPCConfig.retry): "off" is the paper's configuration
    nmpc_retry: NMPCRetry = "gauss-newton"
    #: the NMPC's solver: the SQP iterated to convergence, or the real-time iteration
    nmpc_solver: NMPCSolver = "sqp"

    def __post_init__(self) -> None:
        if str(self.identification) == "paper":  # its old name (cards written before the rename)
            object.__setattr__(self, "identification", "off-centre")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.identification not in IDENTIFICATIONS:
            raise ValueError(f"identification must be one of {IDENTIFICATIONS}, got {self.identification!r}")
        if self.disturbances not in ("off", "light", "heavy"):
            raise ValueError(f"disturbances must be off, light or heavy, got {self.disturbances!r}")
        if self.identifier not in IDENTIFIER_KINDS:
            raise ValueError(f"identifier must be one of {IDENTIFIER_KINDS}, got {self.identifier!r}")
        if self.residual_window < 1:
            raise ValueError(f"residual_window must be >= 1, got {self.residual_window}")
        if self.nmpc_retry not in NMPC_RETRIES:
            raise ValueError(f"nmpc_retry must be one of {NMPC_RETRIES}, got {self.nmpc_retry!r}")
        if self.nmpc_solver not in NMPC_SOLVERS:
            raise ValueError(f"nmpc_solver must be one of {NMPC_SOLVERS}, got {self.nmpc_solver!r}")

    # --- (de)serialisation for model cards -------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        nested = {
            "weight_bounds": WeightBounds,
            "drift": DriftConfig,
            "reward": RewardConfig,
            "observation": ObservationRanges,
            "scenario": RandomScenarioConfig,
        }
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown env config key(s): {', '.join(sorted(unknown))}")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key in nested and isinstance(value, dict):
                kwargs[key] = nested[key](**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})
            else:
                kwargs[key] = value
        return cls(**kwargs)

    # --- derived ------------------------------------------------------------------------------
    @property
    def controls_weights(self) -> bool:
        return self.mode in ("weights", "both")

    @property
    def controls_model(self) -> bool:
        return self.mode in ("model", "both")

    def model_original(self, truth: VesselParams | None = None) -> VesselParams:
        """The original of the model actions (eq. 26-27), the zero action's model: in the
        truth-centred setting ``truth`` (the episode's true vessel; ValueError without it)."""
        nominal = VesselParams.telemetron()
        if self.identification == "drift":
            return self.drift.center(nominal)
        if self.identification == "off-centre":
            return VesselParams.from_vector(nominal.to_vector() * np.array(OFF_CENTRE_FACTORS))
        if self.identification == "truth-centred":
            if truth is None:
                raise ValueError("the truth-centred setting centres the actions on the episode's truth: none given")
            return truth
        return nominal

    def model_action_config(self, truth: VesselParams | None = None) -> ModelActionConfig:
        """Eq. (26)-(27) around :meth:`model_original` (``truth``: the episode's, truth-centred)."""
        if self.identification == "truth-centred" and truth is None:
            truth = VesselParams.telemetron()  # a placeholder until the episode's truth is drawn
        return ModelActionConfig(alpha=self.alpha, original=self.model_original(truth))

    def action_size(self) -> int:
        return N_WEIGHT_ACTIONS * self.controls_weights + N_MODEL_ACTIONS * self.controls_model

    def observation_size(self) -> int:
        if self.identifier == "ls-correction":
            return IDENTIFIER_OBS_SIZE
        n = 11
        if self.residual_observation:
            n += 3 + (N_MODEL_ACTIONS if self.controls_model else 0)
        return n

    def simulation_config(self) -> SimulationConfig:
        nmpc = NMPCConfig.of_solver(self.nmpc_solver, retry=self.nmpc_retry)
        if self.jit is not None:
            nmpc = dataclasses.replace(nmpc, jit=self.jit)
        return SimulationConfig(nmpc=nmpc, record_predictions=False)


def draw_scenario(cfg: EnvConfig, scenario_seed: int) -> Scenario:
    """The episode of ``scenario_seed``: a random scenario and, in the drift setting, its own truth."""
    scenario = random_scenario(scenario_seed, cfg.disturbances, cfg.scenario)
    if cfg.identification in DRAWN_TRUTH:
        scenario = dataclasses.replace(scenario, true_params=cfg.drift.draw(VesselParams.telemetron(), scenario_seed))
    return scenario


class TwinEnv(gym.Env):
    """See the module docstring. Actions in [-1, 1]^n; observations in [-1, 1]^m."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}  # type: ignore[misc]  # gymnasium's convention

    def __init__(self, config: EnvConfig | None = None, nmpc: NMPC | None = None) -> None:
        super().__init__()
        self.config = config or EnvConfig()
        cfg = self.config
        self.sim_config = cfg.simulation_config()
        self.nmpc = nmpc or NMPC(self.sim_config.nmpc)
        self.model_actions = cfg.model_action_config()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(cfg.action_size(),), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(cfg.observation_size(),), dtype=np.float32)
        self.loop: ClosedLoop | None = None
        self.scenario: Scenario | None = None

    # --- action -> controller -----------------------------------------------------------------
    def weights_for(self, action: np.ndarray) -> NMPCWeights:
        return weights_from_action(
            (np.asarray(action[:N_WEIGHT_ACTIONS], float) + 1.0) / 2.0, self.config.weight_bounds
        )

    def model_for(self, action: np.ndarray) -> VesselParams:
        a = np.asarray(action, float)
        return model_from_action(a[-N_MODEL_ACTIONS:], self.model_actions)

    def _apply(self, action: np.ndarray) -> None:
        assert self.loop is not None
        if self.config.controls_weights:
            self.loop.set_weights(self.weights_for(action))
        if self.config.controls_model:
            self._model_action = np.clip(np.asarray(action[-N_MODEL_ACTIONS:], float), -1.0, 1.0)
            self.loop.set_controller_params(self.model_for(action))

    # --- gym API ----------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "scenario" in options:  # a given scenario (e.g. a named one), as it is
            self.scenario = options["scenario"]
            scenario_seed = int(self.scenario.seed)
        else:
            if "scenario_seed" in options:
                scenario_seed = int(options["scenario_seed"])
            else:
                scenario_seed = int(self.np_random.integers(TRAIN_SEED_MIN, 2**31 - 1))
            self.scenario = draw_scenario(self.config, scenario_seed)
        if self.config.identification == "truth-centred":  # the actions centre on this episode's truth
            self.model_actions = self.config.model_action_config(self.scenario.true_params)
        # the model's original (eq. 26-27): Telemetron, or the start/prior model of an identification setting
        controller = self.model_actions.original
        weights = NMPCWeights.baseline()
        if self.config.controls_weights:
            weights = self.weights_for(np.zeros(N_WEIGHT_ACTIONS))
        self.loop = ClosedLoop(self.scenario, controller, weights, self.sim_config, self.nmpc)
        self._model_action = np.zeros(N_MODEL_ACTIONS)
        self._residuals: list[np.ndarray] = []
        self.total_reward = 0.0
        self.reward_terms = {k: 0.0 for k in ("path", "solver_error", "goal_reached", "goal_passed", "fidelity")}
        return self._observation(), {"scenario_seed": scenario_seed}

    def _observation(self) -> np.ndarray:
        loop = self.loop
        assert loop is not None and self.scenario is not None
        obs = path_observation(loop.state, loop.guidance_out, self.scenario.route, self.config.observation)
        if self.config.residual_observation:
            parts = [obs, residual_feature(self._residuals, self.config.residual_window)]
            if self.config.controls_model:
                parts.append(self._model_action)
            obs = np.concatenate(parts)
        return obs.astype(np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        loop, scenario = self.loop, self.scenario
        if loop is None or scenario is None:
            raise RuntimeError("call reset() first")
        cfg = self.config
        action = np.clip(np.asarray(action, dtype=float).reshape(self.action_space.shape), -1.0, 1.0)
        self._apply(action)
        x_k = loop.state.copy()
        info_step = loop.step()
        residual_sq = 0.0
        if cfg.residual_observation or cfg.reward.fidelity_weight > 0.0:
            res = one_step_residual(
                loop.controller_params,
                x_k,
                info_step.tau,
                info_step.state,
                self.sim_config.dt_s,
                self.sim_config.vessel_substeps,
                cfg.observation,
            )
            if res is not None:
                self._residuals.append(res)
                residual_sq = float(np.mean(np.clip(res, -3.0, 3.0) ** 2))
        terms = reward_for_step(info_step, scenario.t_max_s, cfg.reward, residual_sq)
        reward = float(terms["total"])
        self.total_reward += reward
        for k in self.reward_terms:
            self.reward_terms[k] += float(terms[k])
        terminated = info_step.done and info_step.termination != "t_max"
        truncated = info_step.termination == "t_max"
        info: dict[str, Any] = {"solver_success": info_step.solution.success, "termination": info_step.termination}
        if info_step.done:
            info["episode_metrics"] = loop.episode(total_reward=self.total_reward).metrics
            info["reward_terms"] = dict(self.reward_terms)
        obs = (
            self._observation()
            if np.all(np.isfinite(info_step.state))
            else np.zeros(cfg.observation_size(), np.float32)
        )
        return obs, reward, terminated, truncated, info

    def current_model(self) -> VesselParams:
        assert self.loop is not None
        return self.loop.controller_params
