"""The DRL identifier of kind ``ls-correction``: a PPO policy that corrects least squares.

Least squares (:class:`~twin_core.identification.LeastSquaresEstimator`, its prior the stale model)
identifies what a window excites and leaves the rest at its prior; relative to a fleet's prior
(the drift setting's :class:`~twin_core.rl.env.DriftConfig`) that is sometimes the best answer and
sometimes worse than the prior's centre. The agent learns which, per parameter, from what the fit
itself says:

* observation (:data:`~twin_core.rl.env.IDENTIFIER_OBS_SIZE`): the least-squares estimate in
  units of the centre's scale (``(p_ls - p_c) / (OBS_SPAN * n_c)``, n_c the centre with 1000 for a
  zero, as eq. 26-27), the log10 of its posterior standard deviation relative to n_c, whether it
  counts as identified, and the window's excitation (duration, spread of surge, sway and yaw rate);
* action ``a`` in [-1, 1]^14: the estimate ``p = p_ls + alpha a n_c`` (eq. 26-27 with the
  least-squares estimate as the original), made admissible; a parameter whose centre is 0 keeps
  least squares' value (:func:`corrected`);
* reward: how much the action lowers the mean relative error against the truth, in percent
  points (the truth is known in training only), less ``force_weight`` times what it adds to the
  error of the damping force over the operating envelope (:func:`damping_force_error_pct`):
  ``100 (e(p_ls) - e(p)) - w (f(p) - f(p_ls))``. The force term keeps the agent from moving each
  parameter toward the fleet's prior at the cost of the force balance least squares fitted
  (docs/design-notes.md). One action per window, so an episode is one step (a
  contextual bandit, which PPO's advantage handles as any episode).

Training windows (:func:`build_samples`) are what ``asv-twin evaluate`` identifies from, on seeds of
their own: a closed-loop episode of the baseline controller on a random scenario with a drawn
truth, replayed at ``rate_hz`` with the measurement noise of :class:`TelemetryNoise`. Least squares
is the costly part of a sample, so the windows are fitted once, then reused by PPO.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin_core.identification import LeastSquaresEstimator, episode_telemetry, relative_errors
from twin_core.identification.estimate import Estimate
from twin_core.rl.actions import N_MODEL_ACTIONS, ZERO_NOMINAL, admissible_model
from twin_core.rl.env import IDENTIFIER_OBS_SIZE, EnvConfig, draw_scenario
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import VesselParams

#: half-width of the observed least-squares offset from the centre, in units of the centre's scale
OBS_SPAN = 0.5
#: seeds of the training windows: 3e6 + 100000 seed + i (evaluation uses 10000 + i, cards 90000 + i,
#: the closed-loop envs >= 1e6 drawn at random)
SAMPLE_SEED_BASE = 3_000_000


def centre_scale(centre: VesselParams) -> np.ndarray:
    """n_c: the centre's parameters, 1000 where one is 0 (eq. 26-27's scale)."""
    p = centre.to_vector()
    return np.asarray(np.where(p == 0.0, ZERO_NOMINAL, np.abs(p)))


def excitation(window: TelemetryWindow) -> np.ndarray:
    """Duration (/600 s) and the 5-95 percentile spread of surge (/5 m/s), sway (/1 m/s) and
    yaw rate (/0.2 rad/s) over the window, each clipped to [0, 1]."""
    nu = window.states[:, 3:6]
    spread = np.percentile(nu, 95, axis=0) - np.percentile(nu, 5, axis=0)
    duration = float(window.t_s[-1] - window.t_s[0])
    return np.asarray(
        np.clip(np.array([duration / 600.0, spread[0] / 5.0, spread[1] / 1.0, spread[2] / 0.2]), 0.0, 1.0)
    )


def observation(ls: Estimate, window: TelemetryWindow, centre: VesselParams) -> np.ndarray:
    """The agent's view of a window: see the module docstring."""
    n_c = centre_scale(centre)
    offset = np.clip((ls.params.to_vector() - centre.to_vector()) / (OBS_SPAN * n_c), -1.0, 1.0)
    with np.errstate(divide="ignore"):
        log_std = np.log10(np.maximum(np.asarray(ls.std, float), 1e-12) / n_c)
    std = np.clip(np.nan_to_num(log_std, nan=6.0, posinf=6.0) / 6.0, -1.0, 1.0)
    identified = np.asarray(ls.identified, float) * 2.0 - 1.0
    obs = np.concatenate([offset, std, identified, excitation(window) * 2.0 - 1.0])
    assert obs.size == IDENTIFIER_OBS_SIZE
    return obs.astype(np.float32)


def corrected(ls_params: VesselParams, action: np.ndarray, centre: VesselParams, alpha: float) -> VesselParams:
    """The estimate of ``action``: ``p_ls + alpha a n_c``, admissible. A parameter whose centre is
    0 (the off-diagonal masses, the damping terms Telemetron lacks) keeps least squares' value: no
    relative error can score a correction of it, and one of +-alpha 1000 would wreck the model.
    m22 takes m11's correction (its own action is ignored): both are the rigid-body mass of a model
    without added mass, and a difference between them is a Munk moment (m22 - m11) u v of kN m at
    speed, which wrecks the replays (docs/design-notes.md)."""
    a = np.clip(np.asarray(action, float).reshape(N_MODEL_ACTIONS), -1.0, 1.0)
    a[1] = a[0]  # m22 moves with m11: both are the rigid-body mass (apart, a Munk moment)
    scale = np.where(centre.to_vector() == 0.0, 0.0, centre_scale(centre))
    return admissible_model(ls_params.to_vector() + alpha * a * scale, ls_params)


#: the operating envelope the damping force is scored over (:func:`damping_force_error_pct`):
#: surge 1-8 m/s, sway and yaw rate +-1 m/s and +-0.2 rad/s
FORCE_GRID = (np.linspace(1.0, 8.0, 15), np.linspace(-1.0, 1.0, 15), np.linspace(-0.2, 0.2, 15))


def _axis_damping_force(p: np.ndarray, axis: int, speeds: np.ndarray) -> np.ndarray:
    """(d_l + d_q |s| + d_c s^2) s of one axis (0 surge, 1 sway, 2 yaw) at ``speeds``."""
    d_l, d_q, d_c = p[5 + axis], p[8 + axis], p[11 + axis]
    return np.asarray((d_l + d_q * np.abs(speeds) + d_c * speeds**2) * speeds)


def damping_force_error_pct(estimate: np.ndarray, truth: np.ndarray) -> float:
    """How far the damping force of ``estimate`` is from the truth's over :data:`FORCE_GRID`, per
    axis rms(error) / rms(truth's force), averaged over surge, sway and yaw, in percent: what a
    correction that moves the parameters one by one can break although least squares fitted the
    force the window sailed at (the twin's open-loop fidelity follows it)."""
    out = []
    for axis, speeds in enumerate(FORCE_GRID):
        f_est, f_true = (_axis_damping_force(p, axis, speeds) for p in (estimate, truth))
        out.append(np.sqrt(np.mean((f_est - f_true) ** 2)) / max(float(np.sqrt(np.mean(f_true**2))), 1e-9))
    return float(100.0 * np.mean(out))


def mean_relative_error_pct(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Mean over the parameters with a non-zero truth of |estimate - truth| / |truth|, in percent."""
    return float(100.0 * np.nanmean(relative_errors(estimate, truth)))


class LSCorrectionIdentifier:
    """A trained ``ls-correction`` policy with its env config, as an Estimator over a telemetry
    window at any rate (the least-squares fit runs inside; no route needed)."""

    def __init__(self, policy: Any, env_config: EnvConfig) -> None:
        self.policy = policy
        self.env_config = env_config
        self.centre = env_config.model_original()

    def least_squares(self, window: TelemetryWindow) -> Estimate:
        """The fit the agent corrects: least squares with the stale model as its prior, as
        ``asv-twin evaluate`` runs it beside the agent."""
        return LeastSquaresEstimator(prior=VesselParams.telemetron()).update(window)

    def corrected(self, ls_params: VesselParams, action: np.ndarray) -> VesselParams:
        """:func:`corrected` with this identifier's centre and alpha."""
        return corrected(ls_params, np.asarray(action, float), self.centre, self.env_config.alpha)

    def correct(self, ls: Estimate, window: TelemetryWindow) -> Estimate:
        action, _ = self.policy.predict(observation(ls, window, self.centre), deterministic=True)
        params = self.corrected(ls.params, action)
        return Estimate(params, np.asarray(ls.std, float), np.zeros(N_MODEL_ACTIONS, dtype=bool))

    def update(self, window: TelemetryWindow) -> Estimate:
        return self.correct(self.least_squares(window), window)


# ---------------------------------------------------------------------------------------------
# Training data and the one-step environment
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sample:
    """One training window, fitted: the agent's observation, the least-squares estimate and the truth."""

    obs: np.ndarray
    ls: np.ndarray
    truth: np.ndarray


def sample_window(cfg: EnvConfig, scenario_seed: int, rate_hz: float, noise: bool) -> tuple[TelemetryWindow, Any]:
    """The noisy window of the episode of ``scenario_seed`` (baseline controller, stale model),
    and the scenario: what ``asv-twin evaluate`` identifies from."""
    from twin_core.rl.tunings import fixed_episode

    scenario = draw_scenario(cfg, scenario_seed)
    ep = fixed_episode(scenario, "baseline", cfg, _process_nmpc(cfg))
    return episode_telemetry(ep, rate_hz, noise), scenario


_NMPC: dict[str, Any] = {}


def _process_nmpc(cfg: EnvConfig) -> Any:
    if "nmpc" not in _NMPC:
        from twin_core.nmpc import NMPC

        _NMPC["nmpc"] = NMPC(cfg.simulation_config().nmpc)
    return _NMPC["nmpc"]


def make_sample(args: tuple[EnvConfig, int, float, bool]) -> Sample | None:
    """The sample of one seed (None for an episode too short to fit)."""
    cfg, seed, rate_hz, noise = args
    window, scenario = sample_window(cfg, seed, rate_hz, noise)
    if window.t_s.size < 3:
        return None
    ident = LSCorrectionIdentifier(None, cfg)
    ls = ident.least_squares(window)
    return Sample(observation(ls, window, ident.centre), ls.params.to_vector(), scenario.true_params.to_vector())


def build_samples(cfg: EnvConfig, seeds: Sequence[int], rate_hz: float, noise: bool, workers: int) -> list[Sample]:
    """The samples of ``seeds`` in ``workers`` processes (each with one BLAS thread), in seed order."""
    jobs = [(cfg, int(s), rate_hz, noise) for s in seeds]
    if workers <= 1:
        out = [make_sample(j) for j in jobs]
    else:
        import multiprocessing as mp

        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with mp.get_context("forkserver").Pool(workers) as pool:
            out = pool.map(make_sample, jobs, chunksize=4)
    return [s for s in out if s is not None]


def sample_seeds(seed: int, n: int) -> list[int]:
    return [SAMPLE_SEED_BASE + 100_000 * seed + i for i in range(n)]
