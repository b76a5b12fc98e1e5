"""The steps of one online-twin pass, each a function with a typed result.

observe -> detect drift -> (judge a waiting proposal) -> estimate -> select -> advise; the pass
that strings them together is :func:`twin_core.twin.online.update`, the prediction that follows
it :func:`twin_core.twin.prediction.predict`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twin_core.arrays import Vector
from twin_core.environment import Environment, EnvironmentTrack, measured_current, measured_true_wind
from twin_core.guidance import Route
from twin_core.identification.at_sea import SeaEstimator
from twin_core.identification.estimate import Estimate, RouteEstimator
from twin_core.identification.fidelity import open_loop_errors, sea_replay_errors
from twin_core.identification.least_squares import LeastSquaresEstimator
from twin_core.identification.sea_estimate import SeaEstimate, SeaPosterior
from twin_core.identification.sea_problem import latest_wind
from twin_core.nmpc import NMPCWeights
from twin_core.observer import DisturbanceObserver
from twin_core.telemetry import TelemetryWindow, decimate, since, tail
from twin_core.twin.prediction import INPUT_MODELS
from twin_core.twin.state import (
    PUBLISHED,
    EstimationRecord,
    Knowledge,
    ModelSource,
    Proposal,
    ProposalName,
    Score,
    Scored,
    TwinConfig,
    TwinRevision,
    Validation,
)
from twin_core.vessel import VesselParams


class WeightsRecommender(Protocol):
    """What recommends NMPC weights for a state on a route (a weights policy's
    :class:`~twin_core.rl.policy.WeightsAdvisor`)."""

    def recommend(self, route: Route, state: Vector) -> NMPCWeights:
        """Weights for the vessel at ``state`` (6) on ``route``."""
        ...


# ---------------------------------------------------------------------------------------------
# observe
# ---------------------------------------------------------------------------------------------


def observed_disturbance(params: VesselParams, window: TelemetryWindow) -> np.ndarray:
    """The disturbance observer's estimate (n, 3) at every sample of the window, run with ``params``
    from a zero estimate at the window's start (a first-order lag of 1/K: 4 s at the default gains of
    0.25/s, settled within about 10 s)."""
    observer = DisturbanceObserver(params)
    observer.reset(window.states[0, 3:])
    return observer.run(window.states[:, 3:], window.inputs, np.diff(window.t_s))


def prediction_errors(
    params: VesselParams,
    window: TelemetryWindow,
    cfg: TwinConfig,
    d_hat: np.ndarray | None = None,
    keys: Sequence[Score] = ("model_m", "with_disturbance_m"),
    environment: Environment | None = None,
    track: EnvironmentTrack | None = None,
) -> dict[Score, float | None]:
    """Mean end-position errors (m) of ``cfg.prediction_horizon_s`` open-loop replays on the window:
    the model in the twin's ``environment`` (``model_m``, the twin-fidelity measure: the what-if
    replay, with the current, wind and wave drift the twin estimated, :func:`without_bias`) and the
    model with the observer's disturbance estimate held over each replay instead
    (``with_disturbance_m``). None where the window holds no whole replay."""
    out: dict[Score, float | None] = {}
    for key in keys:
        errors = replay_errors(params, window, cfg, key, d_hat, environment, track)
        out[key] = float(np.mean(errors)) if errors.size else None
    return out


def replay_errors(
    params: VesselParams,
    window: TelemetryWindow,
    cfg: TwinConfig,
    key: Score,
    d_hat: np.ndarray | None = None,
    environment: Environment | None = None,
    track: EnvironmentTrack | None = None,
) -> np.ndarray:
    """The end-position errors (m) of each replay :func:`prediction_errors` averages for ``key``."""
    dist, env = None, environment
    if key == "with_disturbance_m":
        dist = observed_disturbance(params, window) if d_hat is None else d_hat
        env = None
    return open_loop_errors(
        params,
        window,
        cfg.prediction_horizon_s,
        cfg.prediction_stride_s,
        [dist],
        environment=None if env is None else without_bias(env),
        track=track if env is not None else None,
        with_bias=False,
    )[0]


def without_bias(environment: Environment) -> Environment:
    """The environment a fidelity replay uses: the current, the wind and the mean wave drift (a
    force that turns with the heading, applied at each replay's), not the bias. The bias
    is a body-frame force at the heading it was estimated at; held over replays that start at
    other headings it made them worse (docs/design-notes.md), so it serves the NMPC's short horizon
    only."""
    return dataclasses.replace(environment, bias_force=(0.0, 0.0, 0.0))


def score_of(
    params: VesselParams,
    window: TelemetryWindow,
    cfg: TwinConfig,
    environment: Environment | None = None,
    track: EnvironmentTrack | None = None,
) -> float | None:
    """The error ``cfg.score`` names of ``params`` on ``window`` (m) in ``environment`` (with the
    current and bias of ``track`` at each replay's start: a joint fit's environment along the
    window)."""
    return prediction_errors(params, window, cfg, keys=(cfg.score,), environment=environment, track=track)[cfg.score]


@dataclass(frozen=True)
class Observation:
    """A model on the latest telemetry: the observer's disturbance estimate (n, 3, body frame
    [N, N, N m]) over the error window and the time it needs to settle before it, the error window
    itself (``recent``), and the model's prediction errors there (m)."""

    disturbance: np.ndarray
    recent: TelemetryWindow
    errors: dict[Score, float | None]

    def score(self, cfg: TwinConfig) -> float | None:
        """The error ``cfg.score`` names (m)."""
        return self.errors[cfg.score]


def observe(
    params: VesselParams, window: TelemetryWindow, cfg: TwinConfig, environment: Environment | None = None
) -> Observation:
    """``params`` in ``environment``, and with its disturbance observer, on the latest
    ``cfg.error_window_s`` of ``window``."""
    d_hat = observed_disturbance(params, tail(window, cfg.error_window_s + cfg.observer_settle_s))
    recent = tail(window, cfg.error_window_s)
    errors = prediction_errors(params, recent, cfg, d_hat[-recent.t_s.size :], environment=environment)
    return Observation(d_hat, recent, errors)


def refresh_environment(environment: Environment, window: TelemetryWindow, span_s: float = 30.0) -> Environment:
    """The environment with what the latest samples measure: the true wind of the last few seconds
    (an anemometer), and the current of the last ``span_s`` (a speed log: ground minus water
    velocity, with its standard error); the rest as estimated. Samples whose heading is the course
    over ground measure neither (the log and the anemometer are read along the heading)."""
    recent = tail(window, span_s)
    if recent.heading_from_cog is not None:
        measured = np.flatnonzero(~recent.heading_from_cog)
        if measured.size < 2:
            return environment
        recent = recent.take(measured)
    winds = measured_true_wind(recent)
    speed, from_rad = latest_wind(winds, recent.t_s)
    if speed is not None:
        environment = dataclasses.replace(environment, wind_speed_mps=speed, wind_from_rad=from_rad)
    current = measured_current(recent) if recent.has_log else None
    if current is not None:
        mean = current.mean(axis=0)
        std = float(np.sqrt(np.mean(current.var(axis=0)) / max(len(current) / 10.0, 1.0)))
        environment = dataclasses.replace(
            environment, current_ne_mps=(float(mean[0]), float(mean[1])), current_std_mps=std
        )
    return environment


def knowledge_of(
    window: TelemetryWindow, model_window: TelemetryWindow | None, cfg: TwinConfig, routed: bool
) -> Knowledge:
    """What the pass ``window`` lets the twin know (:class:`Knowledge`): the hull only from the
    latest unbroken run of samples with both inputs and a measured heading (``model_window``), at
    least ``cfg.min_window_s`` of it; the current from a speed log read along a measured heading,
    else with the hull; the wind from an anemometer read along a measured heading. Predictions are
    the NMPC's on the twin's model, never the vessel's own inputs."""
    measured = window.heading_from_cog is None or not window.heading_from_cog[-1]
    hull = model_window is not None and model_window.span_s >= cfg.min_window_s
    if hull:
        hull_how = "identified from the samples' inputs and headings"
    elif not np.all(np.isfinite(window.inputs[-1])):
        hull_how = "not identified: the vessel does not report its actuators (tau_u, tau_r absent); the model stands"
    elif not measured:
        hull_how = "not identified: the heading is the course over ground (no heading sensor); the model stands"
    else:
        hull_how = f"not yet: fewer than {cfg.min_window_s:g} s of samples with inputs and a measured heading"
    log = measured and bool(np.isfinite(window.sensor("u_w")[-1]))
    current_how = (
        "measured: speed log (ground minus water velocity)"
        if log
        else "estimated with the hull (no speed log)"
        if hull
        else "unknown: needs a speed log with a measured heading, or actuator data"
    )
    wind = measured and bool(np.isfinite(window.sensor("wind_speed_mps")[-1]))
    wind_how = "measured: anemometer" if wind else "unknown: needs an anemometer with a measured heading"
    return Knowledge(
        {"hull": hull, "current": log or hull, "wind": wind},
        {"hull": hull_how, "current": current_how, "wind": wind_how},
        INPUT_MODELS["route" if routed else "hold"] + "; the vessel's own inputs are not used",
    )


# ---------------------------------------------------------------------------------------------
# detect drift
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DriftCheck:
    """Whether the published model has drifted, and where the estimation windows start from now
    on (the drift's onset; None: the whole window)."""

    drift: bool
    window_start_t_s: float | None


def detect_drift(error_m: float | None, previous: TwinRevision, recent: TelemetryWindow, cfg: TwinConfig) -> DriftCheck:
    """Drift when the published model's error ``error_m`` on the latest data rose ``drift_ratio``-fold
    and by ``drift_min_error_m`` over its error at publication, or its replay is not finite. At
    its onset the estimators start looking at the error window's data only."""
    reference = previous.reference_error_m
    drift = False
    if error_m is not None and not math.isfinite(error_m):
        drift = True  # the published model's replay blows up: it must be replaced
    elif error_m is not None and reference is not None:
        drift = error_m > max(cfg.drift_ratio * reference, reference + cfg.drift_min_error_m)
    window_start = previous.window_start_t_s
    if drift and not previous.drift_detected:
        window_start = float(recent.t_s[0])
    return DriftCheck(drift, window_start)


# ---------------------------------------------------------------------------------------------
# judge a waiting proposal
# ---------------------------------------------------------------------------------------------


def validate(
    pending: Proposal,
    telemetry: TelemetryWindow,
    published: VesselParams,
    cfg: TwinConfig,
    environment: Environment | None = None,
) -> Validation | None:
    """The verdict on ``pending`` once ``cfg.validation_s`` of telemetry came after it was fitted
    (None before): accepted if it predicts that data ``min_improvement`` better than ``published``.
    A fit that explained its own window by absorbing a disturbance does not carry over to new data."""
    if telemetry.t_s[-1] - pending.fitted_until_t_s < cfg.validation_s - 1e-6:
        return None
    fresh = decimate(since(telemetry, pending.fitted_until_t_s), cfg.estimation_rate_hz)
    e_new = score_of(pending.params, fresh, cfg, environment)
    e_pub = score_of(published, fresh, cfg, environment)
    accepted = e_new is not None and e_pub is not None and e_new < cfg.min_improvement * e_pub
    return Validation(pending.source, e_new, e_pub, fresh.span_s, bool(accepted))


# ---------------------------------------------------------------------------------------------
# estimate and select
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimation:
    """The proposals of the estimators on one window, their scores and the published model's
    (``scores``, key ``published``; None: no finite replay), and the estimators that failed;
    ``environments``: the environment each proposal was scored in (and is published with)."""

    proposals: dict[ProposalName, Estimate]
    scores: dict[Scored, float | None]
    failures: dict[ProposalName, str]
    window_s: float
    score: Score
    environments: dict[ProposalName, Environment] = dataclasses.field(default_factory=dict)
    #: the window was at sea (:func:`at_sea`): only joint fits proposed, scored along their tracks
    at_sea: bool = False
    #: in calm water, the joint fit that carries the posterior on without competing
    carried: SeaEstimate | None = None
    #: at sea, each replay's error (m) behind ``scores`` (same keys; the replays are the same ones)
    replays: dict[Scored, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def least_squares(self) -> Estimate | None:
        """The fit from the published model (what the window excites is judged on it; at sea,
        where least squares does not run, the joint fit's)."""
        for name in (ProposalName.LEAST_SQUARES, ProposalName.SEA, ProposalName.SEA_FRESH):
            if name in self.proposals:
                return self.proposals[name]
        return None

    def posterior(self, chosen: ProposalName | None) -> SeaPosterior | None:
        """The joint estimator's posterior to carry on: that of the chosen proposal when it is a
        joint one, else the continued one's (information accumulates whatever is published)."""
        for name in (chosen, ProposalName.SEA, ProposalName.SEA_FRESH):
            est = self.proposals.get(name) if name else None
            if isinstance(est, SeaEstimate):
                return est.posterior
        return None if self.carried is None else self.carried.posterior

    def record(self) -> EstimationRecord:
        """What the revision keeps of it."""
        joint = {k: e for k, e in self.proposals.items() if isinstance(e, SeaEstimate)}
        if self.carried is not None:
            joint.setdefault(ProposalName.SEA, self.carried)
        return EstimationRecord(
            self.score,
            self.scores,
            self.window_s,
            self.failures,
            {k: e.params for k, e in self.proposals.items()},
            {k: e.outliers for k, e in joint.items()},
        )


def _propose(
    name: ProposalName,
    run: Callable[[], Estimate],
    proposals: dict[ProposalName, Estimate],
    failures: dict[ProposalName, str],
) -> None:
    # one estimator's failure (an exception, a non-finite model) leaves the others to compete
    try:
        est = run()
        if not np.all(np.isfinite(est.params.to_vector())):
            raise FloatingPointError("non-finite parameters")
    except Exception as exc:  # noqa: BLE001 - reported in the revision's candidates.errors
        failures[name] = f"{type(exc).__name__}: {exc}"[:300]
        return
    proposals[name] = est


@dataclass(frozen=True)
class SeaContext:
    """What the joint hull-and-environment estimator continues from: the twin's environment (its
    wind coefficients are the prior's without a posterior), its posterior, and whether the
    published model drifted (then a fresh fit without the posterior competes too)."""

    environment: Environment = dataclasses.field(default_factory=Environment)
    posterior: SeaPosterior | None = None
    drift: bool = False
    #: the published model came from the joint estimator (its environment goes with it)
    published_joint: bool = False


def _sea_proposals(
    window: TelemetryWindow, published: VesselParams, cfg: TwinConfig, sea: SeaContext
) -> tuple[dict[ProposalName, Estimate], dict[ProposalName, str]]:
    proposals: dict[ProposalName, Estimate] = {}
    failures: dict[ProposalName, str] = {}

    def joint(posterior: SeaPosterior | None) -> Callable[[], Estimate]:
        coefficients = sea.environment.wind_coefficients
        return lambda: SeaEstimator(
            prior=published, prior_rel_std=cfg.prior_rel_std, posterior=posterior, coefficients=coefficients
        ).update(window)

    if sea.posterior is not None:
        _propose(ProposalName.SEA, joint(sea.posterior), proposals, failures)
    if sea.posterior is None or sea.drift:
        _propose(ProposalName.SEA_FRESH, joint(None), proposals, failures)
    return proposals, failures


def estimate(
    window: TelemetryWindow,
    published: VesselParams,
    cfg: TwinConfig,
    registered: VesselParams | None = None,
    drl: RouteEstimator | None = None,
    route: Route | None = None,
    sea: SeaContext | None = None,
) -> Estimation:
    """The joint hull-and-environment estimator (from its posterior; with drift or none, also
    afresh from the published model), least squares from the published model as its prior, and
    from the ``registered`` clean-hull model (so that a poor published model is not the only
    starting point: errors would compound), and with a ``route`` the ``drl`` estimator, each propose
    a model fitted to ``window``; all are scored on it beside the published one (in the twin's
    environment, ``sea.environment``), each in its own environment."""
    sea = sea or SeaContext()
    joints, failures = _sea_proposals(window, published, cfg, sea)
    joint = next((e for e in joints.values() if isinstance(e, SeaEstimate)), None)
    if joint is not None and at_sea(refresh_environment(joint.environment, window), cfg):
        # the hull-alone estimators would let the damping stand in for the environment
        return _scored(window, published, cfg, sea, joints, failures, tracks=True)
    # in calm water the hull-alone fits compete (the continued joint fit, held by its arrival cost,
    # publishes a worse hull there: docs/design-notes.md); the joint fit carries its posterior on,
    # so that information accumulates for the sea
    proposals: dict[ProposalName, Estimate] = {}

    def least_squares(prior: VesselParams) -> Callable[[], Estimate]:
        return lambda: LeastSquaresEstimator(prior=prior, prior_rel_std=cfg.prior_rel_std).update(window)

    _propose(ProposalName.LEAST_SQUARES, least_squares(published), proposals, failures)
    if registered is not None and not np.allclose(registered.to_vector(), published.to_vector()):
        _propose(ProposalName.LEAST_SQUARES_FROM_REGISTERED, least_squares(registered), proposals, failures)
    if drl is not None and route is not None:
        estimator = drl

        def run_drl() -> Estimate:
            return estimator.update(window, route)

        _propose(ProposalName.DRL, run_drl, proposals, failures)
    # (after drift the fresh fit's: the continued one still leans on the hull before it)
    carried = joints.get(ProposalName.SEA_FRESH, joint)
    return dataclasses.replace(
        _scored(window, published, cfg, sea, proposals, failures),
        carried=carried if isinstance(carried, SeaEstimate) else None,
    )


def at_sea(environment: Environment, cfg: TwinConfig) -> bool:
    """A current of ``cfg.calm_current_mps`` or more (determined: its std below half of it), or a
    true wind of ``cfg.calm_wind_mps`` or more: then only the joint estimator proposes hulls
    (least squares and the DRL policy model the hull alone, so at sea the damping stands in for the
    environment: docs/design-notes.md), and it is scored along its environment track."""
    current = math.hypot(*environment.current_ne_mps)
    wind = environment.wind_speed_mps or 0.0
    # (a current the data do not determine, e.g. straight ahead without a log, does not count)
    determined = environment.current_std_mps < 0.5 * current
    return (current >= cfg.calm_current_mps and determined) or wind >= cfg.calm_wind_mps


def _scored(
    window: TelemetryWindow,
    published: VesselParams,
    cfg: TwinConfig,
    sea: SeaContext,
    proposals: dict[ProposalName, Estimate],
    failures: dict[ProposalName, str],
    tracks: bool = False,
) -> Estimation:
    """The proposals and the published model scored on ``window`` (with ``tracks``, the joint fits
    along the environment they fitted: at sea; in calm water every hull in the same calm water, so
    that the better hull wins)."""
    # each model in its own environment: a joint fit in the one fitted with it, the others
    # (which model the hull alone) in calm water with what the sensors measure, the published
    # model in the twin's
    alone = refresh_environment(Environment(), window)
    environments = {
        name: (est.environment if isinstance(est, SeaEstimate) else alone) for name, est in proposals.items()
    }
    # a published joint fit is scored along the window's environment too (the widest track)
    joint_tracks = [
        e.track
        for e in (proposals.get(ProposalName.SEA_FRESH), proposals.get(ProposalName.SEA))
        if isinstance(e, SeaEstimate)
    ]
    published_track = joint_tracks[0] if joint_tracks and sea.published_joint and tracks else None

    def replayed(params: VesselParams, environment: Environment, track: EnvironmentTrack | None) -> np.ndarray:
        # at sea the replays start from wave-filtered states and score 5, 10 and 30 s with the
        # heading (sea_replay_errors): from raw states the waves' motion, which no hull predicts,
        # moves every model's error alike (docs/design-notes.md)
        if tracks:
            return sea_replay_errors(params, window, without_bias(environment), track)
        return replay_errors(params, window, cfg, cfg.score, None, environment, track)

    replays: dict[Scored, np.ndarray] = {PUBLISHED: replayed(published, sea.environment, published_track)}
    for name, est in proposals.items():
        track = est.track if isinstance(est, SeaEstimate) and tracks else None
        replays[name] = replayed(est.params, environments[name], track)
    # a model whose replay is not finite scores as no score at all
    scores: dict[Scored, float | None] = {}
    for key, errors in replays.items():
        mean = float(np.mean(errors)) if errors.size else None
        scores[key] = mean if mean is not None and math.isfinite(mean) else None
    return Estimation(
        proposals,
        scores,
        failures,
        window.span_s,
        cfg.score,
        environments,
        tracks,
        replays=replays if tracks else {},
    )


def select(estimation: Estimation, cfg: TwinConfig) -> ProposalName | None:
    """The proposal that replaces the published model: in calm water the one whose score is
    furthest below its bar, the published model's score times ``min_improvement``. At sea every
    model's error sits on the waves' floor (a better hull lowers it by little, and the waves move
    every model's replays alike), so the replays (:func:`sea_replay_errors`) judge by
    significance: a proposal is published only when the evidence says it is better, replay by
    replay (:func:`significantly_better`), the continued joint estimate too (its arrival cost
    can carry a false confidence on: docs/design-notes.md); of those, the lowest score. Any
    finite score beats a published model without one."""
    # (the proposals in the order they were scored)
    finite = {k: v for k in estimation.proposals if (v := estimation.scores.get(k)) is not None}
    if not finite:
        return None
    current = estimation.scores[PUBLISHED]
    if current is None:
        return min(finite, key=finite.__getitem__)
    if estimation.at_sea:
        published = estimation.replays[PUBLISHED]

        def acceptable(name: ProposalName) -> bool:
            return significantly_better(estimation.replays[name], published, cfg)

        passing = {k: v for k, v in finite.items() if acceptable(k)}
        return min(passing, key=passing.__getitem__) if passing else None
    bar = cfg.min_improvement * float(current)
    passing = {k: v / bar for k, v in finite.items() if v < bar}
    return min(passing, key=passing.__getitem__) if passing else None


def significantly_better(errors_m: np.ndarray, published_m: np.ndarray, cfg: TwinConfig) -> bool:
    """The replays' errors ``errors_m`` lower than the published model's on the same replays, the
    mean paired difference at least ``cfg.significance_at_sea`` standard errors below zero (the
    replays overlap ``horizon / stride`` times: counted as that many times fewer)."""
    if errors_m.shape != published_m.shape or errors_m.size < 3:
        return False
    diff = errors_m - published_m
    if not np.all(np.isfinite(diff)):
        return False
    n_eff = diff.size * min(1.0, cfg.prediction_stride_s / cfg.prediction_horizon_s)
    se = float(np.std(diff, ddof=1)) / math.sqrt(max(n_eff, 1.0))
    mean = float(np.mean(diff))
    return mean < 0.0 and mean <= -cfg.significance_at_sea * se


def source_of(proposal: ProposalName) -> ModelSource:
    """The estimator a proposal names (both least-squares fits are ``least_squares``, both joint
    fits ``sea``): :attr:`ProposalName.source`."""
    return proposal.source


# ---------------------------------------------------------------------------------------------
# advise
# ---------------------------------------------------------------------------------------------


def advise(
    previous: NMPCWeights, state: Vector, route: Route | None, advisor: WeightsRecommender | None
) -> NMPCWeights:
    """The weights to recommend at ``state``: the advisor's on a route, else ``previous``."""
    if advisor is not None and route is not None:
        return advisor.recommend(route, state)
    return previous
