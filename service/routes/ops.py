"""Operating the service: liveness and the Prometheus metrics."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from service.deps import Svc, Who
from service.errors import FieldError
from service.openapi import ERRORS

router = APIRouter(responses=ERRORS)


@router.get("/healthz")
def healthz() -> dict[str, Any]:
    """Liveness, without a token (says nothing about the vessels)."""
    return {"status": "ok"}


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
