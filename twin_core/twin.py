"""The online twin of one vessel: from streamed telemetry to the published model and weights.

One :func:`update` call is one worker pass over a vessel's telemetry window:

1. the disturbance observer runs over the window with the published model;
2. the published model's open-loop prediction error on the latest data (30 s replays, as in
   :func:`twin_core.identification.open_loop_error`, with the observer's estimate held over each)
   is measured and compared with the error it had when it was published: a rise beyond
   ``drift_ratio`` flags drift, and the estimators then look at the data since its onset only;
3. when an estimation is due (every ``estimation_interval_s`` of vessel time, at once on drift),
   the least-squares estimator and, with a route, the DRL model policy each propose a model; the
   one that predicts the window best replaces the published model if it beats it there by
   ``min_improvement`` (with ``validation_s`` > 0: only once it also does so on that much newer
   telemetry, which it was not fitted to). Parameters the data do not excite keep their prior (the published model),
   and ``uncertainty.identified`` says which ones the data determined;
4. with a route, the weights policy recommends Q, R, W for the latest state (eq. 11 -> eq. 17-19);
   without one the manual baseline weights stand.

The state carried from one pass to the next is the previous :class:`TwinRevision` only (plus the
telemetry itself), so a restarted worker resumes from the last stored revision.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core.colav import ObstacleField, TargetShip
from twin_core.guidance import LOSGuidance, Route, cross_track
from twin_core.identification import Estimate, LeastSquaresEstimator, TelemetryWindow, open_loop_errors
from twin_core.nmpc import NMPCWeights
from twin_core.observer import DisturbanceObserver
from twin_core.vessel import PARAM_NAMES, VesselParams

#: the fields of one telemetry sample, in the order of every array and table of them
TELEMETRY_FIELDS = ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")


@dataclass(frozen=True)
class TwinConfig:
    """How the online twin treats a vessel's telemetry (vessel time, seconds)."""

    window_s: float = 300.0  # telemetry the estimators see
    error_window_s: float = 120.0  # latest telemetry the prediction error is measured on
    observer_settle_s: float = 30.0  # the disturbance observer starts this long before the error window
    min_window_s: float = 60.0  # no estimation on less
    estimation_interval_s: float = 60.0
    #: faster telemetry is decimated to this before the pass (5 Hz: the least-squares fit is as good
    #: as at 10 Hz on the simulated vessel, in a third of the time)
    estimation_rate_hz: float = 5.0
    prediction_horizon_s: float = 30.0
    prediction_stride_s: float = 10.0
    #: drift: the published model's error on the latest data over its error when it was published
    #: (the error of a right model varies about 2x with the manoeuvres in the window: a ratio of 1.5
    #: flagged a model with 3% force error as drifted; a +30% fouling raises it 5-20x)
    drift_ratio: float = 2.0
    drift_min_error_m: float = 3.0  # ... and by at least this much
    #: a proposed model replaces the published one only if its error is below this fraction of it.
    #: The candidates are scored on the window they were fitted to: on clean-hull data a fit to the
    #: noise beat the true model by 5-10%, a real +30% fouling gives ratios of 0.05-0.2.
    min_improvement: float = 0.8
    prior_rel_std: float = 0.5
    #: > 0: a proposal is published only after it also predicts this much newer telemetry (which
    #: it was not fitted to) 20% better than the published model. 0 (default): published at once,
    #: judged on its own window. On the drift benchmark (+30% step, calm water) validation over 60 s
    #: delayed the targets from 190-250 s to 410-420 s after the step, and under light disturbances
    #: it did not stop a distorted model either (it did predict the disturbed vessel better).
    validation_s: float = 0.0
    max_gap_s: float = 5.0  # a longer gap in the telemetry starts a new window
    #: which prediction error drift detection and model selection use: "with_disturbance_m" (the
    #: model and the observer's disturbance estimate, what the NMPC predicts) or "model_m"
    score: str = "model_m"

    def __post_init__(self) -> None:
        if self.validation_s < 0.0:
            raise ValueError(f"validation_s must be >= 0, got {self.validation_s}")
        for name in (
            "window_s",
            "error_window_s",
            "min_window_s",
            "estimation_interval_s",
            "estimation_rate_hz",
            "prediction_horizon_s",
            "prediction_stride_s",
            "max_gap_s",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.score not in ("with_disturbance_m", "model_m"):
            raise ValueError(f"score must be 'with_disturbance_m' or 'model_m', got {self.score!r}")
        if self.min_window_s > self.window_s:
            raise ValueError("min_window_s must not exceed window_s")


@dataclass
class TwinRevision:
    """What the twin publishes; also all the state the next :func:`update` needs."""

    params: VesselParams
    weights: NMPCWeights
    disturbance_estimate: np.ndarray  # body frame [N, N, N m]
    estimator: str = "nominal"
    uncertainty: dict[str, Any] | None = None
    prediction_error: dict[str, Any] = field(default_factory=dict)
    drift_detected: bool = False
    t_s: float | None = None  # vessel time of the last sample this revision has seen
    last_estimation_t_s: float | None = None
    reference_error_m: float | None = None  # published model's error when it was published
    window_start_t_s: float | None = None  # after drift: estimation windows start here
    candidates: dict[str, Any] = field(default_factory=dict)  # the last estimation's proposals
    #: the best proposal of the last estimation, waiting to be judged on newer data
    pending: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.params.to_dict(),
            "weights": self.weights.to_dict(),
            "disturbance_estimate": [float(v) for v in self.disturbance_estimate],
            "estimator": self.estimator,
            "uncertainty": self.uncertainty,
            "prediction_error": self.prediction_error,
            "drift_detected": bool(self.drift_detected),
            "t_s": self.t_s,
            "last_estimation_t_s": self.last_estimation_t_s,
            "reference_error_m": self.reference_error_m,
            "window_start_t_s": self.window_start_t_s,
            "candidates": self.candidates,
            "pending": self.pending,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TwinRevision:
        w = data["weights"]
        return cls(
            params=VesselParams.from_dict(data["params"]),
            weights=NMPCWeights(Q=w["Q"], R=w["R"], W=w["W"]),
            disturbance_estimate=np.asarray(data.get("disturbance_estimate", [0.0, 0.0, 0.0]), float),
            estimator=data.get("estimator", "nominal"),
            uncertainty=data.get("uncertainty"),
            prediction_error=dict(data.get("prediction_error") or {}),
            drift_detected=bool(data.get("drift_detected", False)),
            t_s=data.get("t_s"),
            last_estimation_t_s=data.get("last_estimation_t_s"),
            reference_error_m=data.get("reference_error_m"),
            window_start_t_s=data.get("window_start_t_s"),
            candidates=dict(data.get("candidates") or {}),
            pending=data.get("pending"),
        )

    @classmethod
    def initial(cls, params: VesselParams) -> TwinRevision:
        return cls(params=params, weights=NMPCWeights.baseline(), disturbance_estimate=np.zeros(3))


# ---------------------------------------------------------------------------------------------
# Telemetry windows
# ---------------------------------------------------------------------------------------------


def contiguous_tail(t_s: np.ndarray, max_gap_s: float) -> int:
    """Index where the last stretch without a gap longer than ``max_gap_s`` begins."""
    gaps = np.flatnonzero(np.diff(t_s) > max_gap_s)
    return int(gaps[-1] + 1) if gaps.size else 0


def decimate(t_s: np.ndarray, states: np.ndarray, inputs: np.ndarray, rate_hz: float) -> TelemetryWindow:
    """Every k-th sample so that the rate is at most ``rate_hz`` (inputs are piecewise constant,
    so picking samples keeps them exact; states are instantaneous measurements)."""
    dt = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1.0
    k = max(int(math.floor((1.0 / rate_hz) / dt + 1e-9)), 1)
    return TelemetryWindow(t_s[::k], states[::k], inputs[::k])


def resample_1hz(window: TelemetryWindow) -> TelemetryWindow:
    """The sample at (or just after) each whole second: the agent's 1 s step."""
    t = window.t_s
    grid = np.arange(math.ceil(t[0]), math.floor(t[-1]) + 1.0)
    idx = np.unique(np.clip(np.searchsorted(t, grid - 1e-6), 0, t.size - 1))
    return TelemetryWindow(t[idx], window.states[idx], window.inputs[idx])


def nearest_leg(route: Route, point: Sequence[float]) -> int:
    """The leg whose segment is closest to ``point`` (where guidance resumes mid-route)."""
    best, best_d = 0, math.inf
    for i in range(route.n_legs):
        a, b = route.leg(i)
        s, e = cross_track(point, a, b)
        length = float(np.hypot(*(b - a)))
        d = (
            abs(e)
            if 0.0 <= s <= length
            else min(math.hypot(point[0] - a[0], point[1] - a[1]), math.hypot(point[0] - b[0], point[1] - b[1]))
        )
        if d < best_d:
            best, best_d = i, d
    return best


def path_observations(route: Route, window: TelemetryWindow) -> np.ndarray:
    """Eq. (11) at every sample of a 1 Hz window, guidance resumed at the nearest leg."""
    from twin_core.rl.observation import path_observation

    guidance = LOSGuidance(route)
    guidance.leg_index = nearest_leg(route, window.states[0, :2])
    out = []
    prev_t = window.t_s[0]
    for t, x in zip(window.t_s, window.states, strict=True):
        g = guidance.update(x, dt_s=max(float(t - prev_t), 1e-3))
        prev_t = t
        out.append(path_observation(x, g, route))
    return np.array(out)


# ---------------------------------------------------------------------------------------------
# Policies (loaded once per process by whoever runs the twin)
# ---------------------------------------------------------------------------------------------


class WeightsAdvisor:
    """A ``weights``-mode policy: recommended NMPC weights for a state on a route."""

    def __init__(self, policy_path: str) -> None:
        from twin_core.rl.actions import N_WEIGHT_ACTIONS, weights_from_action
        from twin_core.rl.training import load_policy

        self.policy, self.env_config, _card = load_policy(policy_path)
        if not self.env_config.controls_weights:
            raise ValueError(f"policy {policy_path} of mode {self.env_config.mode!r} does not set weights")
        self._n = N_WEIGHT_ACTIONS
        self._map = weights_from_action

    def recommend(self, route: Route, state: Sequence[float]) -> NMPCWeights:
        """Weights for the vessel at ``state`` on ``route`` (guidance resumed at the nearest leg)."""
        from twin_core.rl.observation import path_observation

        guidance = LOSGuidance(route)
        guidance.leg_index = nearest_leg(route, state[:2])
        obs = path_observation(state, guidance.update(state), route)
        if self.env_config.residual_observation:
            obs = np.concatenate([obs, np.zeros(self.env_config.observation_size() - obs.size)])
        action, _ = self.policy.predict(obs.astype(np.float32), deterministic=True)
        a01 = (np.clip(np.asarray(action, float)[: self._n], -1.0, 1.0) + 1.0) / 2.0
        return self._map(a01, self.env_config.weight_bounds)


# ---------------------------------------------------------------------------------------------
# One pass
# ---------------------------------------------------------------------------------------------


def observed_disturbance(params: VesselParams, window: TelemetryWindow) -> np.ndarray:
    """The disturbance observer's estimate (n, 3) at every sample of the window, run with ``params``
    from a zero estimate at the window's start (it settles within about 10 s)."""
    observer = DisturbanceObserver(params)
    observer.reset(window.states[0, 3:])
    return observer.run(window.states[:, 3:], window.inputs, np.diff(window.t_s))


def prediction_errors(
    params: VesselParams,
    window: TelemetryWindow,
    cfg: TwinConfig,
    d_hat: np.ndarray | None = None,
    keys: Sequence[str] = ("model_m", "with_disturbance_m"),
) -> dict[str, float | None]:
    """Mean end-position errors (m) of ``cfg.prediction_horizon_s`` open-loop replays on the window:
    the model alone (``model_m``, the rl issue's twin-fidelity measure) and the model with the
    observer's disturbance estimate held over each replay (``with_disturbance_m``: what the twin
    and its NMPC actually predict). None where the window holds no whole replay."""
    dists = []
    for key in keys:
        dist = None
        if key == "with_disturbance_m":
            dist = observed_disturbance(params, window) if d_hat is None else d_hat
        dists.append(dist)
    errors = open_loop_errors(params, window, cfg.prediction_horizon_s, cfg.prediction_stride_s, dists)
    return {key: (float(np.mean(e)) if e.size else None) for key, e in zip(keys, errors, strict=True)}


def _tail(window: TelemetryWindow, seconds: float) -> TelemetryWindow:
    start = int(np.searchsorted(window.t_s, window.t_s[-1] - seconds - 1e-9))
    start = min(start, window.t_s.size - 2)
    return TelemetryWindow(window.t_s[start:], window.states[start:], window.inputs[start:])


def _uncertainty(est: Estimate) -> dict[str, Any]:
    return {
        "std": dict(zip(PARAM_NAMES, [float(v) for v in est.std], strict=True)),
        "identified": dict(zip(PARAM_NAMES, [bool(v) for v in est.identified], strict=True)),
        "not_excited": [n for n, ok in zip(PARAM_NAMES, est.identified, strict=True) if not ok],
    }


def update(
    previous: TwinRevision,
    t_s: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
    route: Route | None = None,
    config: TwinConfig | None = None,
    drl_estimator: Any | None = None,
    weights_advisor: WeightsAdvisor | None = None,
    force_estimation: bool = False,
    registered: VesselParams | None = None,
    allow_estimation: bool = True,
) -> TwinRevision | None:
    """One worker pass (see the module docstring) over the telemetry ``t_s`` (n), ``states``
    (n, 6), ``inputs`` (n, 2), oldest first, covering at least the last ``config.window_s``.
    ``allow_estimation`` False: no estimation in this pass, even when one is due (it stays due).
    ``registered``: the vessel's clean-hull model; least squares then also fits from it as the
    prior, so that a poor published model is not the only starting point (errors would compound).
    Returns the next revision, or None when there is nothing new since ``previous``."""
    cfg = config or TwinConfig()
    t_s = np.asarray(t_s, float)
    states = np.asarray(states, float).reshape(-1, 6)
    inputs = np.asarray(inputs, float).reshape(-1, 2)
    if t_s.size < 2 or (previous.t_s is not None and t_s[-1] <= previous.t_s and not force_estimation):
        return None  # nothing new (unless an estimation is asked for: one that was put off)
    start_t = t_s[-1] - cfg.window_s
    if previous.window_start_t_s is not None:  # drift: only what came after its onset
        start_t = max(start_t, previous.window_start_t_s)
    start = max(contiguous_tail(t_s, cfg.max_gap_s), int(np.searchsorted(t_s, start_t - 1e-9)))
    start = min(start, t_s.size - 2)
    window = full = decimate(t_s[start:], states[start:], inputs[start:], cfg.estimation_rate_hz)
    span = float(window.t_s[-1] - window.t_s[0])

    # 1-2. the published model, with its disturbance observer, on the latest data
    # (the observer runs on the error window and the time it needs to settle before it)
    d_hat = observed_disturbance(previous.params, _tail(window, cfg.error_window_s + cfg.observer_settle_s))
    recent = _tail(window, cfg.error_window_s)
    errors = prediction_errors(previous.params, recent, cfg, d_hat[-recent.t_s.size :])
    err = errors[cfg.score]
    reference = previous.reference_error_m
    drift = False
    if err is not None and not math.isfinite(err):
        drift = True  # the published model's replay blows up: it must be replaced
    elif err is not None and reference is not None:
        drift = err > max(cfg.drift_ratio * reference, reference + cfg.drift_min_error_m)
    window_start = previous.window_start_t_s
    if drift and not previous.drift_detected:
        window_start = float(recent.t_s[0])  # the estimators look at the drifted data only

    params, estimator, uncertainty = previous.params, previous.estimator, previous.uncertainty
    candidates = dict(previous.candidates)
    pending = previous.pending
    last_est = previous.last_estimation_t_s
    reference_next = reference if reference is not None else err

    def publish(new_params: VesselParams, source: str, new_uncertainty: dict[str, Any] | None) -> None:
        nonlocal params, estimator, uncertainty, d_hat, errors, err, reference_next, drift
        params, estimator, uncertainty = new_params, source, new_uncertainty
        d_hat = observed_disturbance(params, _tail(full, cfg.error_window_s + cfg.observer_settle_s))
        tail = _tail(full, cfg.error_window_s)
        errors = prediction_errors(params, tail, cfg, d_hat[-tail.t_s.size :])
        err = errors[cfg.score]
        reference_next = err
        drift = False

    # 3a. a proposal from an earlier pass, judged on the data that came after it was fitted: a fit
    # that explained its own window by absorbing a disturbance does not carry over to new data
    if pending is not None and t_s[-1] - pending["fitted_until_t_s"] >= cfg.validation_s - 1e-6:
        fresh = decimate(*_since(t_s, states, inputs, pending["fitted_until_t_s"]), cfg.estimation_rate_hz)
        proposal = VesselParams.from_dict(pending["params"])
        e_new = prediction_errors(proposal, fresh, cfg, keys=(cfg.score,))[cfg.score]
        e_pub = prediction_errors(previous.params, fresh, cfg, keys=(cfg.score,))[cfg.score]
        accepted = e_new is not None and e_pub is not None and e_new < cfg.min_improvement * e_pub
        candidates["validation"] = {
            "source": pending["source"],
            "proposal_m": e_new,
            "published_m": e_pub,
            "window_s": float(fresh.t_s[-1] - fresh.t_s[0]),
            "accepted": bool(accepted),
        }
        if accepted:
            publish(proposal, pending["source"], pending.get("uncertainty"))
            if window_start is not None and span >= cfg.window_s - 1e-6:
                window_start = None
        pending = None

    due = estimation_due(last_est, float(window.t_s[-1]), cfg.estimation_interval_s)
    if drift and window_start is not None:
        window = decimate(*_since(t_s, states, inputs, window_start), cfg.estimation_rate_hz)
        span = float(window.t_s[-1] - window.t_s[0])
    # (no new estimation while a proposal waits for its verdict: during drift every pass would
    # replace it and none would ever be judged)
    # (``allow_estimation`` off: a caller with more vessels than compute defers it to a later pass)
    if span >= cfg.min_window_s and allow_estimation and (((due or drift) and pending is None) or force_estimation):
        # 3b. estimation on the window; the proposals compete on it with the published model
        last_est = float(window.t_s[-1])
        proposals: dict[str, tuple[VesselParams, Estimate]] = {}
        failures: dict[str, str] = {}

        def propose(name: str, run: Callable[[], Estimate]) -> Estimate | None:
            # one estimator's failure (an exception, a non-finite model) leaves the others to compete
            try:
                est = run()
                if not np.all(np.isfinite(est.params.to_vector())):
                    raise FloatingPointError("non-finite parameters")
            except Exception as exc:  # noqa: BLE001 - reported in the revision's candidates.errors
                failures[name] = f"{type(exc).__name__}: {exc}"[:300]
                return None
            proposals[name] = (est.params, est)
            return est

        ls = propose(
            "least_squares", lambda: LeastSquaresEstimator(prior=params, prior_rel_std=cfg.prior_rel_std).update(window)
        )
        if registered is not None and not np.allclose(registered.to_vector(), params.to_vector()):
            propose(
                "least_squares_from_registered",
                lambda: LeastSquaresEstimator(prior=registered, prior_rel_std=cfg.prior_rel_std).update(window),
            )
        if drl_estimator is not None and route is not None:

            def drl() -> Estimate:
                w1 = resample_1hz(window)
                w1.path_observations = path_observations(route, w1)
                return drl_estimator.update(w1)

            propose("drl", drl)
        scores = {"published": prediction_errors(params, window, cfg, keys=(cfg.score,))[cfg.score]}
        for name, (p, _e) in proposals.items():
            scores[name] = prediction_errors(p, window, cfg, keys=(cfg.score,))[cfg.score]
        # a model whose replay is not finite scores as no score at all
        scores = {k: (v if v is not None and math.isfinite(v) else None) for k, v in scores.items()}
        candidates.update(
            {
                "score": cfg.score,
                "scores_m": scores,
                "window_s": span,
                "errors": failures,
                "params": {k: p.to_dict() for k, (p, _e) in proposals.items()},
            }
        )
        best = min(proposals, key=lambda k: math.inf if scores[k] is None else scores[k], default=None)
        current = scores["published"]
        # (a published model without a score here has a replay that is not finite: any finite one wins)
        if (
            best is not None
            and scores[best] is not None
            and (current is None or scores[best] < cfg.min_improvement * current)
        ):
            source = "least_squares" if best.startswith("least_squares") else best
            if cfg.validation_s > 0.0:
                pending = {
                    "params": proposals[best][0].to_dict(),
                    "source": source,
                    "uncertainty": _uncertainty(proposals[best][1]),
                    "fitted_until_t_s": float(t_s[-1]),
                    "in_sample_m": scores[best],
                }
            else:
                publish(proposals[best][0], source, _uncertainty(proposals[best][1]))
        elif reference is None:
            reference_next = current
        if uncertainty is None and ls is not None:
            uncertainty = _uncertainty(ls)
        if ls is not None:  # what this window excites, whichever model is published
            uncertainty = {
                **(uncertainty or {}),
                "excited_now": [n for n, ok in zip(PARAM_NAMES, ls.identified, strict=True) if ok],
            }
    if window_start is not None and window.t_s[-1] - window_start >= cfg.window_s:
        window_start = None  # the window holds only post-drift data anyway

    # 4. weights
    weights = previous.weights
    if weights_advisor is not None and route is not None:
        weights = weights_advisor.recommend(route, states[-1])

    prediction = {
        "horizon_s": cfg.prediction_horizon_s,
        "score": cfg.score,
        "position_m": err,
        **errors,
        "reference_m": reference_next,
        "window_s": float(recent.t_s[-1] - recent.t_s[0]),
    }
    return TwinRevision(
        params=params,
        weights=weights,
        disturbance_estimate=d_hat[-1],
        estimator=estimator,
        uncertainty=uncertainty,
        prediction_error=prediction,
        drift_detected=bool(drift),
        t_s=float(t_s[-1]),
        last_estimation_t_s=last_est,
        reference_error_m=reference_next,
        window_start_t_s=window_start,
        candidates=candidates,
        pending=pending,
    )


def estimation_due(last_estimation_t_s: float | None, t_s: float, interval_s: float) -> bool:
    """An estimation interval has passed since the last estimation, or there was none yet (a
    pass also estimates on drift)."""
    return last_estimation_t_s is None or t_s - last_estimation_t_s >= interval_s


def _since(t_s: np.ndarray, states: np.ndarray, inputs: np.ndarray, t0: float):
    i = min(int(np.searchsorted(t_s, t0 - 1e-9)), t_s.size - 2)
    return t_s[i:], states[i:], inputs[i:]


def damping_force_error(estimate: VesselParams, truth: VesselParams, nu: np.ndarray) -> np.ndarray:
    """Relative error per axis (surge, sway, yaw) of the damping force D(nu) nu at the velocities
    ``nu`` (n, 3) sailed: rms(estimate - truth) / rms(truth). What the data can tell apart; the
    individual linear/quadratic/cubic coefficients at one speed cannot be."""
    from twin_core.vessel import damping_matrix

    nu = np.asarray(nu, float).reshape(-1, 3)
    f_est = np.array([damping_matrix(estimate, n) @ n for n in nu])
    f_true = np.array([damping_matrix(truth, n) @ n for n in nu])
    return np.sqrt(np.mean((f_est - f_true) ** 2, axis=0)) / np.maximum(np.sqrt(np.mean(f_true**2, axis=0)), 1e-12)


@dataclass
class Prediction:
    t_s: np.ndarray  # (N+1,)
    states: np.ndarray  # (N+1, 6)
    inputs: np.ndarray  # (N, 2)
    solver_status: str
    solver_failures: int
    solves: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t_s.tolist(),
            "states": self.states.tolist(),
            "inputs": self.inputs.tolist(),
            "solver_status": self.solver_status,
            "solver_failures": self.solver_failures,
        }


def predict(
    nmpc: Any,
    revision: TwinRevision,
    state: Sequence[float],
    t_s: float,
    route: Route | None,
    horizon: int,
    targets: Sequence[TargetShip] = (),
) -> Prediction:
    """The NMPC's predicted trajectory from ``state`` with the twin's model, weights and
    disturbance estimate. ``horizon`` steps of the NMPC's dt: up to its own horizon this is the
    solution's plan; beyond it, the receding-horizon loop run on the twin model (one solve per step).
    References from LOS guidance on the route, resumed at the nearest leg; without a route, hold the
    current heading and speed. ``targets`` (other ships at ``t_s``, moving at constant velocity) are
    the APF obstacles of every solve, as in the closed loop of twin_core.simulation."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    x = np.asarray(state, float).reshape(6).copy()
    dt = nmpc.config.dt_s
    nmpc.reset()
    nmpc.set_model(revision.params)
    nmpc.set_weights(revision.weights)
    nmpc.set_disturbance(revision.disturbance_estimate)
    obstacles = ObstacleField(targets=list(targets))
    slots = nmpc.config.max_obstacles
    nmpc.set_obstacles(obstacles.slots(x, slots))
    guidance = None
    if route is not None:
        guidance = LOSGuidance(route)
        guidance.leg_index = nearest_leg(route, x[:2])
    hold = (float(x[2]), float(x[3]))

    def refs(xk: np.ndarray) -> tuple[float, float]:
        if guidance is None:
            return hold
        g = guidance.update(xk, dt)
        return g.psi_des_rad, g.u_des_mps

    first = nmpc.solve(x, *refs(x))
    failures, solves = int(not first.success), 1
    n_plan = nmpc.config.horizon
    if horizon <= n_plan:
        states, inputs = first.states[: horizon + 1], first.inputs[:horizon]
    else:
        from twin_core.vessel import step as vessel_step

        states, inputs = [x.copy()], []
        sol = first
        for k in range(horizon):
            if k > 0:
                nmpc.set_obstacles(obstacles.slots(x, slots))
                sol = nmpc.solve(x, *refs(x))
                solves += 1
                failures += int(not sol.success)
            tau = sol.tau
            x = vessel_step(revision.params, x, tau, dt, d=revision.disturbance_estimate, substeps=4)
            obstacles.advance(dt)
            states.append(x.copy())
            inputs.append(np.asarray(tau, float))
        states, inputs = np.array(states), np.array(inputs)
    t = t_s + dt * np.arange(len(states))
    return Prediction(
        t,
        np.asarray(states),
        np.asarray(inputs),
        first.status if first.success else f"failed: {first.status}",
        failures,
        solves,
    )
