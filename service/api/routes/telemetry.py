"""Telemetry: batches in (the hot path), pages out."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from service.api.deps import (
    Services,
    Svc,
    Vessel,
    VesselId,
    authorize_request,
    current_origin,
    origin_lock,
    store_refusal,
)
from service.api.errors import FieldError
from service.api.openapi import ERRORS, telemetry_body_schema
from service.api.positions import ned_positions
from service.api.schemas.common import ErrorOut
from service.api.schemas.telemetry import IngestResponse, Sample, SampleOut, TelemetryBatch, TelemetryPage
from service.store.errors import OriginMoved, UnknownVessel
from service.store.records import IngestResult, VesselRecord
from service.views.positions import add_latlon
from twin_core.geodesy import Origin

router = APIRouter(responses=ERRORS)


@router.post(
    "/v1/vessels/{vessel_id}/telemetry",
    status_code=202,
    response_model=IngestResponse,
    openapi_extra={
        "requestBody": {"required": True, "content": {"application/json": {"schema": telemetry_body_schema()}}}
    },
    responses={
        413: {"model": ErrorOut, "description": "more than 10,000 samples, or a body over the size limit"},
        409: {
            "model": ErrorOut,
            "description": "lat/lon samples while the origin kept changing; nothing was stored, send them again",
        },
        415: {"model": ErrorOut, "description": "not application/json"},
        503: {
            "model": ErrorOut,
            "description": "the store could not take the batch now; nothing was "
            "stored, send it again (after Retry-After)",
        },
    },
)
async def post_telemetry(vessel_id: VesselId, request: Request) -> Any:
    """A batch of samples, validated whole and stored durably before the 202 (idempotent on t:
    a sample already stored counts as a duplicate). 415 naming ``content-type`` for a body that
    is not JSON, 422 naming the sample's field (``samples[i].u``), 413 naming ``samples`` over
    the batch limit, 404 naming ``vessel_id``, 503 naming ``store`` when the store cannot take it
    now. The body is parsed here rather than by the framework: this is the hot path."""
    svc: Services = request.app.state.services
    _who, vessel = authorize_request(request, vessel_id, write=True)
    content_type = request.headers.get("content-type", "")
    if content_type.split(";")[0].strip().lower() != "application/json":
        raise FieldError(415, "content-type", f"must be application/json, got {content_type[:80]!r}")
    raw = await request.body()
    try:
        batch = TelemetryBatch.model_validate_json(raw, context={"max_t": time.time() + svc.settings.max_clock_skew_s})
    except ValidationError as exc:
        svc.metrics.inc("asv_twin_batches_rejected_total")
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]) from exc
    n = len(batch.samples)
    if n > svc.settings.max_batch_samples:
        svc.metrics.inc("asv_twin_batches_rejected_total")
        raise FieldError(413, "samples", f"{n} samples in one batch; at most {svc.settings.max_batch_samples}")
    try:
        if any(s.x is None for s in batch.samples):  # lat/lon: into the frame of the vessel's origin
            result = await _store_latlon(svc, vessel, batch.samples)
        else:
            result = await _store_samples(
                svc, vessel_id, batch.samples, [s.x for s in batch.samples], [s.y for s in batch.samples]
            )
    except UnknownVessel as exc:
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered") from exc
    except FieldError:
        raise
    except Exception as exc:
        raise store_refusal(svc, exc, "the batch") from exc
    svc.metrics.inc("asv_twin_samples_ingested_total", result.accepted)
    svc.metrics.inc("asv_twin_samples_duplicate_total", result.duplicates)
    svc.worker.notify(vessel.vessel_id, result.last_t)
    return JSONResponse(
        status_code=202, content={"accepted": result.accepted, "duplicates": result.duplicates, "last_t": result.last_t}
    )


async def _store_samples(
    svc: Services,
    vessel_id: str,
    samples: Sequence[Sample],
    x: list[float],
    y: list[float],
    about: Origin | None = None,
) -> IngestResult:
    rows = [
        (
            *(s.t, xi, yi, s.psi, s.u, s.v, s.r, s.tau_u, s.tau_r, s.u_w, s.v_w, s.wind_speed_mps, s.wind_angle_rad),
            1.0 if s.heading_from_cog else None,
        )
        for s, xi, yi in zip(samples, x, y, strict=True)
    ]
    result: IngestResult = await asyncio.wrap_future(svc.writer.submit(vessel_id, rows, about))
    return result


async def _store_latlon(svc: Services, vessel: VesselRecord, samples: Sequence[Sample]) -> IngestResult:
    """Samples with lat/lon, converted about the vessel's origin and stored, under its lock (this
    replica's PUT .../origin waits); if another replica moved the origin meanwhile, converted
    again about the new one (:class:`service.store.errors.OriginMoved`)."""
    vessel_id = vessel.vessel_id
    for _attempt in range(3):
        async with origin_lock(svc, vessel_id):
            origin = current_origin(svc, vessel_id, vessel)
            x, y = ned_positions(samples, origin, "samples", vessel_id)
            try:
                return await _store_samples(svc, vessel_id, samples, x, y, origin)
            except OriginMoved:
                moved = await asyncio.to_thread(svc.directory.reload_vessel, vessel_id)
                if moved is None:
                    raise UnknownVessel(vessel_id) from None
                vessel = moved
    raise FieldError(409, "samples", f"the origin of vessel {vessel_id!r} kept changing; send the batch again")


@router.get("/v1/vessels/{vessel_id}/telemetry", response_model=TelemetryPage)
def get_telemetry(
    vessel: Vessel,
    svc: Svc,
    since: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    until: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> TelemetryPage:
    """Samples with ``since < t <= until``, oldest first (with lat/lon when the vessel has an
    origin, else null; the sensor fields ``u_w``, ``v_w``, ``wind_speed_mps``, ``wind_angle_rad``
    null where a sample had none); ``next_since`` continues the listing (null on the last page)."""
    page = svc.store.telemetry.page(vessel.vessel_id, since, until, limit)
    items = add_latlon([s.to_dict() for s in page], vessel.origin)
    next_since = items[-1]["t"] if len(items) == limit else None
    return TelemetryPage(items=[SampleOut.model_validate(s) for s in items], next_since=next_since)
