"""The API view of a twin revision: what GET .../twin, .../twin/history and the stream's ``twin``
and ``prediction`` messages say of it (the schemas' TwinOut and the stream messages). Positions
are given in the frame of the vessel's origin now, with lat/lon when it has one."""

from __future__ import annotations

from typing import Any

from service.store.records import INVALID_REVISION, RevisionRecord
from service.views.positions import latlon_of_states, position_out
from twin_core.environment import Environment
from twin_core.geodesy import Origin
from twin_core.twin import Prediction
from twin_core.vessel import group_params


def twin_message(record: RevisionRecord, origin: Origin | None = None) -> dict[str, Any]:
    """The parts of a revision a client reads: ``t_s`` (s, vessel time), ``position`` (the last
    sample it has seen, about ``origin``), ``last_estimation_t_s``, ``params`` (grouped: masses by
    name, damping groups as [u, v, r]), ``estimator``, ``uncertainty``, ``disturbance_estimate``
    ([N, N, N m], body frame), ``prediction_error`` (m; {} before the first pass),
    ``drift_detected``, ``estimator_errors`` (name -> error of the estimators that failed in
    the latest estimation; the others competed) and ``environment`` (current over ground, true
    wind, wind coefficients, bias force: :meth:`twin_core.environment.Environment.to_dict`,
    documented in :class:`service.api.schemas.twin.EnvironmentOut`) and ``knowledge`` (which
    parts of the vessel its telemetry lets the twin know, and how; the input model of its
    predictions; null before the first pass). A stored body that is no
    valid twin state is shown as it is stored (:func:`stored_message`)."""
    try:
        twin = record.twin
    except INVALID_REVISION:
        return stored_message(record, origin)
    return {
        "t_s": twin.t_s,
        "position": position_out(record.position, origin),
        "last_estimation_t_s": twin.last_estimation_t_s,
        "params": twin.params.to_grouped(),
        "estimator": twin.estimator,
        "uncertainty": None if twin.uncertainty is None else twin.uncertainty.to_dict(),
        "disturbance_estimate": [float(v) for v in twin.disturbance_estimate],
        "prediction_error": {} if twin.prediction_error is None else twin.prediction_error.to_dict(),
        "drift_detected": twin.drift_detected,
        "estimator_errors": twin.candidates.errors,
        "environment": twin.environment.to_dict(),
        "knowledge": None if twin.knowledge is None else twin.knowledge.to_dict(),
    }


def stored_message(record: RevisionRecord, origin: Origin | None = None) -> dict[str, Any]:
    """:func:`twin_message` read off the stored JSON document as it is, without validating it:
    for a revision that is no valid TwinRevision (written by hand, or by another version); one
    stored before revisions held an environment shows calm water."""
    body = record.body
    return {
        "t_s": body.get("t_s"),
        "position": position_out(record.position, origin),
        "last_estimation_t_s": body.get("last_estimation_t_s"),
        "params": group_params(body["params"]),
        "estimator": body.get("estimator", "nominal"),
        "uncertainty": body.get("uncertainty"),
        "disturbance_estimate": body.get("disturbance_estimate", [0.0, 0.0, 0.0]),
        "prediction_error": body.get("prediction_error") or {},
        "drift_detected": bool(body.get("drift_detected", False)),
        "estimator_errors": (body.get("candidates") or {}).get("errors") or {},
        "environment": body.get("environment") or Environment().to_dict(),
        "knowledge": body.get("knowledge"),
    }


def revision_view(record: RevisionRecord, origin: Origin | None = None) -> dict[str, Any]:
    """A revision as listed (history, the stream's replay): its number and ``updated_at`` (unix
    s), then :func:`twin_message`."""
    return {"revision": record.revision, "updated_at": record.updated_at, **twin_message(record, origin)}


def twin_out(record: RevisionRecord, origin: Origin | None, worker: dict[str, Any] | None) -> dict[str, Any]:
    """The body of GET .../twin: the vessel, :func:`revision_view` and the vessel's ``worker``
    status (:func:`service.api.deps.worker_status`; None while no replica runs it)."""
    return {"vessel_id": record.vessel_id, **revision_view(record, origin), "worker": worker}


def twin_stream_message(record: RevisionRecord, origin: Origin | None) -> dict[str, Any]:
    """The stream's message for a new or replayed revision (``type: twin``)."""
    return {"type": "twin", **revision_view(record, origin)}


def prediction_stream_message(revision: int, prediction: Prediction, origin: Origin | None) -> dict[str, Any]:
    """The stream's message for a pass's prediction (``type: prediction``): the revision it
    came with, ``t`` (s), ``states`` (N+1, 6), ``inputs`` (N, 2), the solver's status and
    failures, and ``geodetic`` ([lat, lon] deg of each state, when the vessel has an origin)."""
    return stored_prediction_message(revision, prediction.to_dict(), origin)


def stored_prediction_message(revision: int, body: dict[str, Any], origin: Origin | None) -> dict[str, Any]:
    """:func:`prediction_stream_message` of a prediction as stored (``Prediction.to_dict()``)."""
    return {"type": "prediction", "revision": revision, **body, "geodetic": latlon_of_states(body["states"], origin)}
