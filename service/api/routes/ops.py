"""Operating the service: liveness, readiness and the Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, PlainTextResponse

from service.api.deps import Svc, Who
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.schemas.common import HealthOut

router = APIRouter(responses=ERRORS)


@router.get("/healthz", response_model=HealthOut)
def healthz() -> HealthOut:
    """Liveness, without a token (says nothing about the vessels)."""
    return HealthOut()


@router.get(
    "/readyz",
    responses={
        503: {
            "description": "not ready: the worker's solvers are being built (or their build failed), "
            "with Retry-After; predictions and what-if replays are refused meanwhile"
        }
    },
)
def readyz(svc: Svc) -> JSONResponse:
    """Readiness, without a token: 200 once the prediction process has its solvers and policies
    (built, or loaded from ``ASV_TWIN_CACHE_DIR``), 503 with Retry-After before (``status``
    starting, or failed with the reason)."""
    readiness = svc.worker.readiness
    state = readiness.state()
    if readiness.ready:
        return JSONResponse(state)
    return JSONResponse(state, status_code=503, headers=readiness.retry_after())


@router.get(
    "/metrics",
    responses={
        200: {
            "description": "Prometheus text exposition format",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        }
    },
)
def metrics(svc: Svc, who: Who) -> PlainTextResponse:
    """Prometheus text; the admin token or a fleet-wide read-only token (the labels name vessels):
    403 naming ``authorization`` for a gateway or one vessel's read-only token."""
    if not who.fleet_wide:
        raise FieldError(403, "authorization", "/metrics needs the admin token or a fleet-wide read-only token")
    svc.worker.compute_status()  # (the actors up and pending, as of now)
    return PlainTextResponse(svc.metrics.render(), media_type="text/plain; version=0.0.4")
