"""One online-twin pass: from a vessel's telemetry window and its last revision to the next revision.

:func:`update` runs the steps of :mod:`twin_core.twin.steps` in order:

1. **observe**: the published environment takes what the latest samples measure (the true wind
   of an anemometer, the current of a speed log); the disturbance observer runs over the window
   with the published model, and the published model's open-loop prediction error on the latest
   data is measured (30 s replays in the environment's current and wind,
   :func:`twin_core.identification.open_loop_error`);
2. **detect drift**: that error is compared with the one the model had when it was published: a
   rise beyond ``drift_ratio`` flags drift, and the estimators then look at the data since its
   onset only;
3. **estimate** when an estimation is due (every ``estimation_interval_s`` of vessel time, at once
   on drift): the joint hull-and-environment estimator continues its posterior (and on drift, or
   without one, fits afresh); in calm water least squares and, with a route, the DRL model policy
   propose a model too;
4. **select**: the one that predicts the window best, each in its own environment, replaces the
   published model (with that environment) if it beats it there by ``min_improvement`` (at sea
   if it beats it replay by replay with ``significance_at_sea``; with ``validation_s`` > 0:
   only once it also does so on that much newer telemetry, which it was not fitted to).
   Parameters the data do not determine keep their prior, and the uncertainty's ``identified``
   says which ones the data determined. The joint estimator's posterior goes on in the revision
   whichever model is published;
5. **advise**: with a route, the weights policy recommends Q, R, W for the latest state (eq. 11 ->
   eq. 17-19); without one the weights stand.

Steps 1-4 use the latest unbroken run of samples with both inputs and a measured heading (the
inputs of a vessel that does not report its actuators are absent; a heading a gateway took from
the course over ground is flagged): a pass whose latest samples lack them tracks the vessel, the
wind and (with a log) the current only, and the model stands. The revision's ``knowledge`` says
which parts the twin can know, and how (:func:`twin_core.twin.steps.knowledge_of`).

The state carried from one pass to the next is the previous :class:`TwinRevision` only (plus the
telemetry itself), so a restarted worker resumes from the last stored revision.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from twin_core.environment import Environment
from twin_core.guidance import Route
from twin_core.identification.estimate import RouteEstimator
from twin_core.nmpc import NMPCWeights
from twin_core.telemetry import TelemetryWindow, contiguous_tail, decimate, identifiable_tail, since
from twin_core.twin.state import (
    PUBLISHED,
    Candidates,
    Knowledge,
    ModelSource,
    PredictionError,
    Proposal,
    ProposalName,
    TwinConfig,
    TwinRevision,
    Uncertainty,
)
from twin_core.twin.steps import (
    Estimation,
    Observation,
    SeaContext,
    WeightsRecommender,
    advise,
    detect_drift,
    estimate,
    knowledge_of,
    observe,
    refresh_environment,
    select,
    source_of,
    validate,
)
from twin_core.vessel import PARAM_NAMES, VesselParams


@dataclass(frozen=True)
class VesselContext:
    """What a pass knows of the vessel besides its telemetry: its route (None: none sent) and its
    registered clean-hull model (least squares also fits from it as the prior)."""

    route: Route | None = None
    registered: VesselParams | None = None


@dataclass(frozen=True)
class TwinTools:
    """The learned parts a pass may use (loaded once per process by whoever runs the twin): the
    DRL model estimator and the weights recommender; None: not used."""

    drl_estimator: RouteEstimator | None = None
    weights_advisor: WeightsRecommender | None = None


@dataclass(frozen=True)
class EstimationBudget:
    """What the caller's compute allows: ``allow`` False defers an estimation that is due (it stays
    due); ``force`` runs one now (one that was put off), also when no new data came."""

    allow: bool = True
    force: bool = False


def estimation_due(last_estimation_t_s: float | None, t_s: float, interval_s: float) -> bool:
    """An estimation interval has passed since the last estimation, or there was none yet (a
    pass also estimates on drift)."""
    return last_estimation_t_s is None or t_s - last_estimation_t_s >= interval_s


@dataclass(frozen=True)
class _Published:
    """The model the pass publishes, as it stands after each step."""

    params: VesselParams
    estimator: ModelSource
    uncertainty: Uncertainty | None
    observation: Observation
    reference_error_m: float | None
    drift: bool
    environment: Environment


def _publish(
    params: VesselParams,
    source: ModelSource,
    uncertainty: Uncertainty | None,
    full: TelemetryWindow,
    cfg: TwinConfig,
    environment: Environment,
) -> _Published:
    """A new model in place of the published one: observed afresh in ``environment``, its error
    the new reference."""
    observation = observe(params, full, cfg, environment)
    return _Published(params, source, uncertainty, observation, observation.score(cfg), False, environment)


def _pass_window(previous: TwinRevision, telemetry: TelemetryWindow, cfg: TwinConfig) -> TelemetryWindow:
    """The last ``window_s`` without a gap (after drift: since its onset), decimated."""
    t_s = telemetry.t_s
    start_t = t_s[-1] - cfg.window_s
    if previous.window_start_t_s is not None:  # drift: only what came after its onset
        start_t = max(start_t, previous.window_start_t_s)
    start = max(contiguous_tail(t_s, cfg.max_gap_s), int(t_s.searchsorted(start_t - 1e-9)))
    return decimate(telemetry.slice(min(start, t_s.size - 2)), cfg.estimation_rate_hz)


def _with_excitation(uncertainty: Uncertainty | None, estimation: Estimation) -> Uncertainty | None:
    """The published uncertainty, with what this estimation's window excites (judged on the least
    squares fit from the published model, whichever model is published)."""
    ls = estimation.least_squares
    if ls is None:
        return uncertainty
    uncertainty = uncertainty or Uncertainty.of(ls)
    excited = tuple(n for n, ok in zip(PARAM_NAMES, ls.identified, strict=True) if ok)
    return dataclasses.replace(uncertainty, excited_now=excited)


def _outcome(
    published: _Published,
    estimation: Estimation,
    best: ProposalName | None,
    full: TelemetryWindow,
    cfg: TwinConfig,
    t_last: float,
    no_reference: bool,
    pending: Proposal | None,
) -> tuple[_Published, Proposal | None]:
    """What an estimation changes: the ``best`` proposal published with its environment (or
    pending validation: returned); without one, the published model's score on
    the window becomes its reference if it had none."""
    if best is not None:
        chosen = estimation.proposals[best]
        proposal = Proposal(chosen.params, source_of(best), Uncertainty.of(chosen), t_last, estimation.scores[best])
        if cfg.validation_s > 0.0:
            pending = proposal
        else:
            env = estimation.environments[best]
            published = _publish(proposal.params, proposal.source, proposal.uncertainty, full, cfg, env)
    elif no_reference:
        published = dataclasses.replace(published, reference_error_m=estimation.scores[PUBLISHED])
    return dataclasses.replace(published, uncertainty=_with_excitation(published.uncertainty, estimation)), pending


def _observed(previous: TwinRevision, full: TelemetryWindow, cfg: TwinConfig) -> tuple[_Published, float | None]:
    """Steps 1-2: the published model in its environment (with what the latest samples measure),
    and with its disturbance observer, on the latest data; and where a drift's window starts."""
    environment = refresh_environment(previous.environment, full)
    observation = observe(previous.params, full, cfg, environment)
    check = detect_drift(observation.score(cfg), previous, observation.recent, cfg)
    reference = previous.reference_error_m
    published = _Published(
        params=previous.params,
        estimator=previous.estimator,
        uncertainty=previous.uncertainty,
        observation=observation,
        reference_error_m=reference if reference is not None else observation.score(cfg),
        drift=check.drift,
        environment=environment,
    )
    return published, check.window_start_t_s


def update(
    previous: TwinRevision,
    telemetry: TelemetryWindow,
    vessel: VesselContext | None = None,
    config: TwinConfig | None = None,
    tools: TwinTools | None = None,
    budget: EstimationBudget | None = None,
) -> TwinRevision | None:
    """One pass (see the module docstring) over ``telemetry``, oldest first, covering at least the
    last ``config.window_s``. Returns the next revision, or None when there is nothing new since
    ``previous`` (unless the budget forces an estimation: one that was put off)."""
    cfg, vessel, tools = config or TwinConfig(), vessel or VesselContext(), tools or TwinTools()
    budget = budget or EstimationBudget()
    t_last = float(telemetry.t_s[-1])
    if previous.t_s is not None and t_last <= previous.t_s and not budget.force:
        return None
    # the model's steps see only the latest unbroken run of samples with both inputs and a
    # measured heading; without one the pass tracks the vessel and what its sensors measure
    tracked, routed = _pass_window(previous, telemetry, cfg), vessel.route is not None
    identifiable = identifiable_tail(telemetry)
    if identifiable is None:
        return _tracking(previous, tracked, vessel, tools, cfg, t_last, knowledge_of(tracked, None, cfg, routed))
    telemetry = identifiable
    full = window = _pass_window(previous, telemetry, cfg)
    knowledge = knowledge_of(tracked, full, cfg, routed)

    published, window_start = _observed(previous, full, cfg)
    environment = published.environment
    candidates, pending = previous.candidates, previous.pending

    # a proposal from an earlier pass, judged on the data that came after it was fitted
    verdict = validate(pending, telemetry, previous.params, cfg, environment) if pending is not None else None
    if pending is not None and verdict is not None:
        candidates = dataclasses.replace(candidates, validation=verdict)
        if verdict.accepted:
            published = _publish(pending.params, pending.source, pending.uncertainty, full, cfg, environment)
            if window_start is not None and full.span_s >= cfg.window_s - 1e-6:
                window_start = None
        pending = None

    # 3-4. estimation on the window; the proposals compete on it with the published model
    due = estimation_due(previous.last_estimation_t_s, float(window.t_s[-1]), cfg.estimation_interval_s)
    if published.drift and window_start is not None:
        window = decimate(since(telemetry, window_start), cfg.estimation_rate_hz)
    last_estimation = previous.last_estimation_t_s
    posterior = previous.posterior
    # (no new estimation while a proposal waits for its verdict: during drift every pass would
    # replace it and none would ever be judged; without ``budget.allow`` a caller with more
    # vessels than compute defers it to a later pass)
    wanted = ((due or published.drift) and pending is None) or budget.force
    if window.span_s >= cfg.min_window_s and budget.allow and wanted:
        last_estimation = float(window.t_s[-1])
        sea = SeaContext(
            published.environment, previous.posterior, published.drift, published.estimator == ModelSource.SEA
        )
        estimation = estimate(window, published.params, cfg, vessel.registered, tools.drl_estimator, vessel.route, sea)
        candidates = dataclasses.replace(candidates, estimation=estimation.record())
        best = select(estimation, cfg)
        posterior = estimation.posterior(best)
        published, pending = _outcome(
            published, estimation, best, full, cfg, t_last, previous.reference_error_m is None, pending
        )
    if window_start is not None and window.t_s[-1] - window_start >= cfg.window_s:
        window_start = None  # the window holds only post-drift data anyway

    # 5. weights
    weights = advise(previous.weights, telemetry.states[-1], vessel.route, tools.weights_advisor)
    revision = _revision(published, weights, cfg, t_last, last_estimation, window_start, candidates, pending)
    return dataclasses.replace(revision, environment=published.environment, posterior=posterior, knowledge=knowledge)


def _tracking(
    previous: TwinRevision,
    window: TelemetryWindow,
    vessel: VesselContext,
    tools: TwinTools,
    cfg: TwinConfig,
    t_s: float,
    knowledge: Knowledge,
) -> TwinRevision | None:
    """A pass whose latest samples say nothing of the hull (no inputs, or no measured heading):
    the model, its uncertainty and the joint estimator's posterior stand; the environment takes
    what the sensors measure; no prediction error is measured (no replay without inputs), so no
    drift either; the weights are advised as ever. None without new samples (a forced estimation
    has nothing to estimate from)."""
    if previous.t_s is not None and t_s <= previous.t_s:
        return None
    environment = refresh_environment(previous.environment, window)
    weights = advise(previous.weights, window.states[-1], vessel.route, tools.weights_advisor)
    error = PredictionError(
        horizon_s=cfg.prediction_horizon_s,
        score=cfg.score,
        position_m=None,
        model_m=None,
        with_disturbance_m=None,
        reference_m=previous.reference_error_m,
        window_s=0.0,
    )
    return dataclasses.replace(
        previous,
        weights=weights,
        environment=environment,
        prediction_error=error,
        drift_detected=False,
        t_s=t_s,
        knowledge=knowledge,
    )


def _revision(
    published: _Published,
    weights: NMPCWeights,
    cfg: TwinConfig,
    t_s: float,
    last_estimation_t_s: float | None,
    window_start_t_s: float | None,
    candidates: Candidates,
    pending: Proposal | None,
) -> TwinRevision:
    """The revision the pass publishes."""
    obs = published.observation
    errors = obs.errors
    prediction = PredictionError(
        horizon_s=cfg.prediction_horizon_s,
        score=cfg.score,
        position_m=obs.score(cfg),
        model_m=errors.get("model_m"),
        with_disturbance_m=errors.get("with_disturbance_m"),
        reference_m=published.reference_error_m,
        window_s=obs.recent.span_s,
    )
    return TwinRevision(
        params=published.params,
        weights=weights,
        disturbance_estimate=obs.disturbance[-1],
        estimator=published.estimator,
        uncertainty=published.uncertainty,
        prediction_error=prediction,
        drift_detected=bool(published.drift),
        t_s=t_s,
        last_estimation_t_s=last_estimation_t_s,
        reference_error_m=published.reference_error_m,
        window_start_t_s=window_start_t_s,
        candidates=candidates,
        pending=pending,
    )
