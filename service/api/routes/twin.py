"""The twin: the latest revision (with ETag), its history, the recommended NMPC weights and an
on-demand prediction."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import JSONResponse

from service.api.deps import (
    Services,
    Svc,
    Vessel,
    VesselId,
    authorize_request,
    current_origin,
    latest_revision,
    worker_status,
)
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.schemas.common import Page
from service.api.schemas.twin import PredictionOut, TwinOut, WeightsOut
from service.compute.jobs import PredictionJob
from service.compute.obstacles import active_ships
from service.store.records import INVALID_REVISION
from service.views.positions import latlon_of_states
from service.views.twin import revision_view, twin_out
from twin_core.guidance import Route

router = APIRouter(responses=ERRORS)


@router.get(
    "/v1/vessels/{vessel_id}/twin",
    response_model=TwinOut,
    responses={304: {"description": "the revision named in If-None-Match is still the latest"}},
)
async def get_twin(vessel_id: VesselId, request: Request) -> Any:
    """The latest revision (TwinOut) with the vessel's worker status; ``ETag`` is the revision
    number in quotes, and a matching ``If-None-Match`` (or ``*``) gets a 304 without a body."""
    svc: Services = request.app.state.services
    authorize_request(request, vessel_id)
    rev = latest_revision(svc, vessel_id)
    etag = f'"{rev.revision}"'
    if_none_match = request.headers.get("if-none-match")
    tags = {t.strip() for t in if_none_match.split(",")} if if_none_match is not None else set()
    if etag in tags or "*" in tags:
        return Response(status_code=304, headers={"ETag": etag})
    body = twin_out(rev, current_origin(svc, vessel_id), await worker_status(svc, vessel_id))
    return JSONResponse(body, headers={"ETag": etag})


@router.get("/v1/vessels/{vessel_id}/twin/history", response_model=Page)
def twin_history(
    vessel: Vessel,
    svc: Svc,
    since: Annotated[int | None, Query(ge=0)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> Page:
    """Revisions numbered after ``since``, oldest first; ``next_since`` continues the listing."""
    rows = svc.store.revisions.history(vessel.vessel_id, since, limit)
    items = [revision_view(r, vessel.origin) for r in rows]
    return Page(items=items, next_since=items[-1]["revision"] if len(items) == limit else None)


@router.get("/v1/vessels/{vessel_id}/weights", response_model=WeightsOut)
def get_weights(vessel: Vessel, svc: Svc) -> WeightsOut:
    """The NMPC weights the latest revision recommends: the diagonals of Q (6), R (2), W (6)."""
    rev = latest_revision(svc, vessel.vessel_id)
    try:
        w = rev.twin.weights
        q, r, w_ = list(w.Q), list(w.R), list(w.W)
    except INVALID_REVISION:  # shown as stored
        stored = rev.body["weights"]
        q, r, w_ = stored["Q"], stored["R"], stored["W"]
    return WeightsOut(vessel_id=vessel.vessel_id, revision=rev.revision, Q=q, R=r, W=w_)


@router.get(
    "/v1/vessels/{vessel_id}/prediction",
    response_model=PredictionOut,
    responses={503: {"description": "every request slot of this replica is busy (Retry-After)"}},
)
async def get_prediction(
    vessel: Vessel,
    svc: Svc,
    horizon: Annotated[
        int, Query(ge=1, description="steps of 1 s, at most ASV_TWIN_MAX_PREDICTION_HORIZON_S (600)")
    ] = 10,
) -> PredictionOut:
    """The NMPC's predicted trajectory (``horizon`` steps of 1 s) from the latest sample with the
    twin's current model, weights and disturbance estimate, keeping clear of the vessel's AIS
    targets that have not expired; with lat/lon of each state when the vessel has an origin.
    At most ``ASV_TWIN_MAX_PREDICTION_HORIZON_S`` steps (422 naming ``horizon`` beyond); it runs
    in the prediction process, at most ``ASV_TWIN_REQUEST_SLOTS`` such requests at once (503
    naming ``prediction``, with Retry-After, beyond). 409 naming ``telemetry`` before the first
    sample, naming ``twin`` when the twin cannot predict (the solver failed, or the trajectory is
    not finite)."""
    vid = vessel.vessel_id
    cap = svc.settings.max_prediction_horizon_s
    if horizon > cap:
        raise FieldError(
            422, "horizon", f"{horizon} steps of 1 s is over the cap of {cap} (ASV_TWIN_MAX_PREDICTION_HORIZON_S)"
        )
    rev = await asyncio.to_thread(latest_revision, svc, vid)
    last = await asyncio.to_thread(svc.store.telemetry.latest, vid)
    if last is None:
        raise FieldError(
            409, "telemetry", f"vessel {vid!r} has sent no telemetry yet; a prediction starts from the latest sample"
        )
    reports = await asyncio.to_thread(svc.directory.targets, vid)
    targets = tuple(active_ships(reports, last.t, svc.settings.target_ttl_s))
    try:
        job = PredictionJob(
            vessel_id=vid,
            revision=rev.twin,
            state=tuple(last.state),
            t_s=last.t,
            route=Route.from_dict(vessel.route) if vessel.route else None,
            horizon=horizon,
            targets=targets,
        )
        prediction = await svc.request_slots.run("prediction", svc.worker.predict, job)
    except FieldError:
        raise
    except Exception as exc:
        svc.metrics.inc("asv_twin_prediction_faults_total", vessel=vid)
        raise FieldError(
            409,
            "twin",
            f"the twin of {vid!r} cannot predict from its current state: {type(exc).__name__}: {str(exc)[:300]}",
        ) from exc
    svc.worker.count_solves(prediction.solves, prediction.solver_failures, prediction.solver_retries)
    result = prediction.to_dict()
    return PredictionOut(
        vessel_id=vid,
        revision=rev.revision,
        horizon=horizon,
        dt_s=1.0,
        **result,
        geodetic=latlon_of_states(result["states"], vessel.origin),
        targets=[t.to_dict() for t in targets],
    )
