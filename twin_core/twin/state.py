"""What the online twin keeps: its configuration and the revision it publishes.

A :class:`TwinRevision` is all the state one pass hands to the next (plus the telemetry itself),
so that a restarted worker resumes from the last stored revision. Its parts are typed records;
``to_dict`` / ``from_dict`` give the JSON the service stores and serves, and read the revisions
stored by earlier versions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal, get_args

import numpy as np

from twin_core.environment import Environment
from twin_core.identification.estimate import Estimate
from twin_core.identification.sea_estimate import SeaPosterior
from twin_core.nmpc import NMPCWeights
from twin_core.vessel import PARAM_NAMES, VesselParams

#: the hull's axes, as the damping force's uncertainty names them
AXES = ("surge", "sway", "yaw")
#: the prediction errors a twin can be scored by (see :attr:`TwinConfig.score`): the model and the
#: observer's disturbance estimate, or the model alone
Score = Literal["with_disturbance_m", "model_m"]
SCORES: tuple[Score, ...] = get_args(Score)


def score_named(name: str) -> Score:
    """``name`` as a :data:`Score` (ValueError for another)."""
    for score in SCORES:
        if name == score:
            return score
    raise ValueError(f"score must be 'with_disturbance_m' or 'model_m', got {name!r}")


class ModelSource(StrEnum):
    """Where the published model came from (:attr:`TwinRevision.estimator`, a proposal's
    ``source``): the registered model, or the estimator of the proposal it was published from (its
    family: both least-squares fits are ``least_squares``, both joint fits ``sea``)."""

    NOMINAL = "nominal"
    LEAST_SQUARES = "least_squares"
    SEA = "sea"
    DRL = "drl"


class ProposalName(StrEnum):
    """The proposals of an estimation (the keys of its scores, parameters, errors and outliers):
    the estimator, and the model it started from."""

    #: least squares with the published model as its prior
    LEAST_SQUARES = "least_squares"
    #: least squares with the registered clean-hull model as its prior
    LEAST_SQUARES_FROM_REGISTERED = "least_squares_from_registered"
    #: the DRL model estimator along the route
    DRL = "drl"
    #: the joint hull-and-environment estimator, continued from its posterior
    SEA = "sea"
    #: the joint estimator afresh from the published model (without a posterior, or on drift)
    SEA_FRESH = "sea_fresh"

    @property
    def source(self) -> ModelSource:
        """The estimator it names (its family)."""
        return _SOURCES[self]


_SOURCES = {
    ProposalName.LEAST_SQUARES: ModelSource.LEAST_SQUARES,
    ProposalName.LEAST_SQUARES_FROM_REGISTERED: ModelSource.LEAST_SQUARES,
    ProposalName.DRL: ModelSource.DRL,
    ProposalName.SEA: ModelSource.SEA,
    ProposalName.SEA_FRESH: ModelSource.SEA,
}
#: the published model's key beside the proposals' in an estimation's scores (and replays)
PUBLISHED: Literal["published"] = "published"
#: what an estimation scores: the published model and the proposals
Scored = ProposalName | Literal["published"]


def scored_named(name: str) -> Scored:
    """``name`` as a :data:`Scored` key (ValueError for another)."""
    return PUBLISHED if name == PUBLISHED else ProposalName(name)


@dataclass(frozen=True)
class TwinConfig:
    """How the online twin treats a vessel's telemetry (vessel time, seconds).

    Raises ValueError for a negative ``validation_s``, a duration or rate that is not positive,
    an unknown ``score``, or ``min_window_s`` over ``window_s``."""

    window_s: float = 300.0  # telemetry the estimators see
    error_window_s: float = 120.0  # latest telemetry the prediction error is measured on
    observer_settle_s: float = 30.0  # the disturbance observer starts this long before the error window
    min_window_s: float = 60.0  # no estimation on less
    estimation_interval_s: float = 60.0
    #: faster telemetry is decimated to this before the pass (a faster rate fits no better and costs
    #: more: docs/design-notes.md)
    estimation_rate_hz: float = 5.0
    prediction_horizon_s: float = 30.0
    prediction_stride_s: float = 10.0
    #: drift: the published model's error on the latest data over its error when it was published
    #: (a right model's error varies with the manoeuvres in the window, a fouling raises it far more:
    #: docs/design-notes.md)
    drift_ratio: float = 2.0
    drift_min_error_m: float = 3.0  # ... and by at least this much
    #: a proposed model replaces the published one only if its error is below this fraction of it.
    #: The candidates are scored on the window they were fitted to, where a fit to the noise beats the
    #: true model by a little and a fouled hull's fit the stale model by far (docs/design-notes.md).
    min_improvement: float = 0.8
    #: at sea the replays judge by significance instead (twin_core.twin.steps.select): better
    #: replay by replay means the mean of the paired differences of the replays' errors at least
    #: this many standard errors below zero (counting overlapping replays as horizon / stride
    #: times fewer); every proposal, the continued joint estimate too, must be better. The 30 s error
    #: of every model at sea is dominated by the wave motion no model predicts (docs/twin-at-sea.md,
    #: "The floor"): a better hull lowers the mean by far less than ``min_improvement`` asks, while
    #: the waves move both models' errors alike
    significance_at_sea: float = 2.0
    #: at sea (a current or a true wind of these or more, as the twin estimates or measures them)
    #: only the joint hull-and-environment estimator proposes hulls
    calm_current_mps: float = 0.1
    calm_wind_mps: float = 3.0
    prior_rel_std: float = 0.5
    #: > 0: a proposal is published only after it also predicts this much newer telemetry (which
    #: it was not fitted to) 20% better than the published model. 0 (default): published at once,
    #: judged on its own window (validation delays a correction and does not stop a distorted model
    #: under disturbances: docs/design-notes.md).
    validation_s: float = 0.0
    max_gap_s: float = 5.0  # a longer gap in the telemetry starts a new window
    #: which prediction error drift detection and model selection use: "with_disturbance_m" (the
    #: model and the observer's disturbance estimate, what the NMPC predicts) or "model_m"
    score: Score = "model_m"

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
        score_named(self.score)
        if self.min_window_s > self.window_s:
            raise ValueError("min_window_s must not exceed window_s")


@dataclass(frozen=True)
class Uncertainty:
    """Per parameter (:data:`PARAM_NAMES`): the standard deviation of the published estimate and
    whether the data determined it; ``not_excited`` lists the others. ``excited_now``: what the
    latest estimation window excited, whichever model is published (None before one)."""

    std: dict[str, float]
    identified: dict[str, bool]
    not_excited: tuple[str, ...]
    excited_now: tuple[str, ...] | None = None
    #: per axis (surge, sway, yaw) the damping force's std over its rms along the velocities the
    #: estimate was fitted at (None: not stated)
    damping_force_rel_std: dict[str, float] | None = None

    @classmethod
    def of(cls, estimate: Estimate) -> Uncertainty:
        """The uncertainty an estimator reports with its estimate."""
        identified = [bool(v) for v in estimate.identified]
        force = estimate.force_rel_std
        return cls(
            std=dict(zip(PARAM_NAMES, [float(v) for v in estimate.std], strict=True)),
            identified=dict(zip(PARAM_NAMES, identified, strict=True)),
            not_excited=tuple(n for n, ok in zip(PARAM_NAMES, identified, strict=True) if not ok),
            damping_force_rel_std=None if force is None else dict(zip(AXES, [float(v) for v in force], strict=True)),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON: std, identified, not_excited (and excited_now, damping_force_rel_std when known)."""
        out: dict[str, Any] = {"std": self.std, "identified": self.identified, "not_excited": list(self.not_excited)}
        if self.excited_now is not None:
            out["excited_now"] = list(self.excited_now)
        if self.damping_force_rel_std is not None:
            out["damping_force_rel_std"] = self.damping_force_rel_std
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Uncertainty | None:
        """The inverse of :meth:`to_dict` (None stays None)."""
        if data is None:
            return None
        excited_now = data.get("excited_now")
        return cls(
            std={k: float(v) for k, v in data.get("std", {}).items()},
            identified={k: bool(v) for k, v in data.get("identified", {}).items()},
            not_excited=tuple(data.get("not_excited", ())),
            excited_now=None if excited_now is None else tuple(excited_now),
            damping_force_rel_std=(
                None
                if data.get("damping_force_rel_std") is None
                else {k: float(v) for k, v in data["damping_force_rel_std"].items()}
            ),
        )


@dataclass(frozen=True)
class PredictionError:
    """The published model's open-loop prediction error on the latest telemetry (m, mean end
    position error of ``horizon_s`` replays over ``window_s``): alone (``model_m``), with the
    observer's disturbance estimate (``with_disturbance_m``), the one ``score`` names
    (``position_m``), and the error it had when it was published (``reference_m``). None where the
    window held no whole replay."""

    horizon_s: float
    score: Score
    position_m: float | None
    model_m: float | None
    with_disturbance_m: float | None
    reference_m: float | None
    window_s: float

    def to_dict(self) -> dict[str, Any]:
        """JSON, by field name."""
        return {
            "horizon_s": self.horizon_s,
            "score": self.score,
            "position_m": self.position_m,
            "model_m": self.model_m,
            "with_disturbance_m": self.with_disturbance_m,
            "reference_m": self.reference_m,
            "window_s": self.window_s,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> PredictionError | None:
        """The inverse of :meth:`to_dict`; an empty or missing one (a revision before any pass) is None."""
        if not data:
            return None
        return cls(
            horizon_s=float(data["horizon_s"]),
            score=score_named(str(data.get("score", "model_m"))),
            position_m=data.get("position_m"),
            model_m=data.get("model_m"),
            with_disturbance_m=data.get("with_disturbance_m"),
            reference_m=data.get("reference_m"),
            window_s=float(data.get("window_s", 0.0)),
        )


@dataclass(frozen=True)
class Proposal:
    """The best model of an estimation, waiting to be judged on telemetry newer than
    ``fitted_until_t_s`` (with ``TwinConfig.validation_s`` > 0); ``in_sample_m`` is its score on
    the window it was fitted to."""

    params: VesselParams
    source: ModelSource
    uncertainty: Uncertainty | None
    fitted_until_t_s: float
    in_sample_m: float | None

    def to_dict(self) -> dict[str, Any]:
        """JSON, by field name (params by parameter name)."""
        return {
            "params": self.params.to_dict(),
            "source": self.source,
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
            "fitted_until_t_s": self.fitted_until_t_s,
            "in_sample_m": self.in_sample_m,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Proposal | None:
        """The inverse of :meth:`to_dict` (None stays None)."""
        if data is None:
            return None
        return cls(
            params=VesselParams.from_dict(data["params"]),
            source=ModelSource(data["source"]),
            uncertainty=Uncertainty.from_dict(data.get("uncertainty")),
            fitted_until_t_s=float(data["fitted_until_t_s"]),
            in_sample_m=data.get("in_sample_m"),
        )


@dataclass(frozen=True)
class Validation:
    """The verdict on a :class:`Proposal`: its error and the published model's on the
    ``window_s`` of newer telemetry (m), and whether it was published."""

    source: ModelSource
    proposal_m: float | None
    published_m: float | None
    window_s: float
    accepted: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON, by field name."""
        return {
            "source": self.source,
            "proposal_m": self.proposal_m,
            "published_m": self.published_m,
            "window_s": self.window_s,
            "accepted": self.accepted,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Validation:
        """The inverse of :meth:`to_dict`."""
        return cls(
            source=ModelSource(data["source"]),
            proposal_m=data.get("proposal_m"),
            published_m=data.get("published_m"),
            window_s=float(data["window_s"]),
            accepted=bool(data["accepted"]),
        )


@dataclass(frozen=True)
class EstimationRecord:
    """One estimation's proposals: their parameters, their scores and the published model's
    (``scores_m``, by ``score`` on the ``window_s`` they were fitted to; None: no finite replay), and
    the estimators that failed (name -> error); ``outliers``: per joint fit, the residuals its
    robust loss down-weighted (a position jump, a spiking log)."""

    score: Score
    scores_m: dict[Scored, float | None]
    window_s: float
    errors: dict[ProposalName, str]
    params: dict[ProposalName, VesselParams]
    outliers: dict[ProposalName, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON, by field name (params by estimator, then by parameter name)."""
        return {
            "score": self.score,
            "scores_m": self.scores_m,
            "window_s": self.window_s,
            "errors": self.errors,
            "params": {k: p.to_dict() for k, p in self.params.items()},
            "outliers": self.outliers,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EstimationRecord:
        """The inverse of :meth:`to_dict`."""
        return cls(
            score=score_named(str(data["score"])),
            scores_m={scored_named(k): v for k, v in (data.get("scores_m") or {}).items()},
            window_s=float(data.get("window_s", 0.0)),
            errors={ProposalName(k): v for k, v in (data.get("errors") or {}).items()},
            params={ProposalName(k): VesselParams.from_dict(p) for k, p in (data.get("params") or {}).items()},
            outliers={ProposalName(k): int(v) for k, v in (data.get("outliers") or {}).items()},
        )


@dataclass(frozen=True)
class Candidates:
    """What the twin last weighed: the latest estimation's proposals and the latest verdict on a
    proposal (each kept until the next one)."""

    estimation: EstimationRecord | None = None
    validation: Validation | None = None

    @property
    def errors(self) -> dict[ProposalName, str]:
        """The estimators that failed in the latest estimation (name -> error)."""
        return {} if self.estimation is None else self.estimation.errors

    def to_dict(self) -> dict[str, Any]:
        """JSON: the estimation's fields at the top level, the verdict under ``validation``."""
        out = {} if self.estimation is None else self.estimation.to_dict()
        if self.validation is not None:
            out["validation"] = self.validation.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Candidates:
        """The inverse of :meth:`to_dict`."""
        data = data or {}
        return cls(
            estimation=EstimationRecord.from_dict(data) if "score" in data else None,
            validation=Validation.from_dict(data["validation"]) if data.get("validation") else None,
        )


#: the parts of the vessel the twin may or may not know from its telemetry
KnowledgePart = Literal["hull", "current", "wind"]
KNOWLEDGE_PARTS: tuple[KnowledgePart, ...] = get_args(KnowledgePart)


@dataclass(frozen=True)
class Knowledge:
    """Which parts of the vessel (:data:`KNOWLEDGE_PARTS`) the twin can know from its latest
    telemetry, and how or why not (``how[part]``: one sentence each), and the input model of its
    predictions (``inputs``: what drives a predicted trajectory)."""

    known: dict[KnowledgePart, bool]
    how: dict[KnowledgePart, str]
    inputs: str

    def to_dict(self) -> dict[str, Any]:
        """JSON: ``{part: {"known", "how"}, ..., "prediction_inputs"}``."""
        out: dict[str, Any] = {p: {"known": self.known[p], "how": self.how[p]} for p in KNOWLEDGE_PARTS}
        out["prediction_inputs"] = self.inputs
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Knowledge | None:
        """The inverse of :meth:`to_dict`; None for a revision without one."""
        if not data:
            return None
        parts = [p for p in KNOWLEDGE_PARTS if p in data]
        return cls(
            {p: bool(data[p]["known"]) for p in parts},
            {p: str(data[p]["how"]) for p in parts},
            str(data.get("prediction_inputs", "")),
        )


@dataclass(frozen=True)
class TwinRevision:
    """What the twin publishes; also all the state the next pass needs.

    ``disturbance_estimate`` is the body-frame force [N, N, N m] of the disturbance observer at
    the last sample; ``t_s`` the vessel time of the last sample this revision has seen;
    ``reference_error_m`` the published model's error when it was published; after drift,
    ``window_start_t_s`` is where the estimation windows start (the drifted data only)."""

    params: VesselParams
    weights: NMPCWeights
    disturbance_estimate: np.ndarray
    estimator: ModelSource = ModelSource.NOMINAL
    uncertainty: Uncertainty | None = None
    prediction_error: PredictionError | None = None
    drift_detected: bool = False
    t_s: float | None = None
    last_estimation_t_s: float | None = None
    reference_error_m: float | None = None
    window_start_t_s: float | None = None
    candidates: Candidates = field(default_factory=Candidates)
    pending: Proposal | None = None
    #: the environment the twin estimated (current, latest true wind, wind coefficients, bias)
    environment: Environment = field(default_factory=Environment)
    #: the joint estimator's posterior (its next window's arrival cost); None before one
    posterior: SeaPosterior | None = None
    #: what the latest telemetry lets the twin know (None: no pass yet)
    knowledge: Knowledge | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON body the service stores (and reads back with :meth:`from_dict`)."""
        return {
            "params": self.params.to_dict(),
            "weights": self.weights.to_dict(),
            "disturbance_estimate": [float(v) for v in self.disturbance_estimate],
            "estimator": self.estimator,
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
            "prediction_error": {} if self.prediction_error is None else self.prediction_error.to_dict(),
            "drift_detected": bool(self.drift_detected),
            "t_s": self.t_s,
            "last_estimation_t_s": self.last_estimation_t_s,
            "reference_error_m": self.reference_error_m,
            "window_start_t_s": self.window_start_t_s,
            "candidates": self.candidates.to_dict(),
            "pending": None if self.pending is None else self.pending.to_dict(),
            "environment": self.environment.to_dict(),
            "posterior": None if self.posterior is None else self.posterior.to_dict(),
            "knowledge": None if self.knowledge is None else self.knowledge.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TwinRevision:
        """A revision from its JSON body (missing optional parts take their defaults)."""
        w = data["weights"]
        return cls(
            params=VesselParams.from_dict(data["params"]),
            weights=NMPCWeights(Q=w["Q"], R=w["R"], W=w["W"]),
            disturbance_estimate=np.asarray(data.get("disturbance_estimate", [0.0, 0.0, 0.0]), float),
            estimator=ModelSource(data.get("estimator", ModelSource.NOMINAL)),
            uncertainty=Uncertainty.from_dict(data.get("uncertainty")),
            prediction_error=PredictionError.from_dict(data.get("prediction_error")),
            drift_detected=bool(data.get("drift_detected", False)),
            t_s=data.get("t_s"),
            last_estimation_t_s=data.get("last_estimation_t_s"),
            reference_error_m=data.get("reference_error_m"),
            window_start_t_s=data.get("window_start_t_s"),
            candidates=Candidates.from_dict(data.get("candidates")),
            pending=Proposal.from_dict(data.get("pending")),
            environment=Environment.from_dict(data.get("environment")),
            posterior=SeaPosterior.from_dict(data.get("posterior")),
            knowledge=Knowledge.from_dict(data.get("knowledge")),
        )

    @classmethod
    def initial(cls, params: VesselParams) -> TwinRevision:
        """The revision of a newly registered vessel: its model, the baseline weights, no disturbance."""
        return cls(params=params, weights=NMPCWeights.baseline(), disturbance_estimate=np.zeros(3))
