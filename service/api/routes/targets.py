"""AIS targets: reports of other ships in, the vessel's current targets out."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter
from sqlalchemy.exc import IntegrityError, OperationalError

from service.api.deps import Services, Svc, Vessel, WritableVessel, current_origin, origin_lock, store_refusal
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.positions import ned_positions
from service.api.schemas.targets import TargetOut, TargetsAck, TargetsIn, TargetsOut
from service.compute.obstacles import is_active
from service.store.records import TargetReport
from service.views.positions import add_latlon

router = APIRouter(responses=ERRORS)


@router.post("/v1/vessels/{vessel_id}/targets", status_code=202, response_model=TargetsAck)
async def post_targets(body: TargetsIn, access: WritableVessel, svc: Svc) -> TargetsAck:
    """Reports of other ships (AIS targets; x/y, or lat/lon about the vessel's origin: 422 naming
    ``targets[i].lat`` for a vessel without one), on the vessel's telemetry clock. Each target
    keeps its newest report; the NMPC's predictions keep clear of those reported within
    ``ASV_TWIN_TARGET_TTL_S`` of the vessel's latest sample, and older ones are forgotten. 503
    naming ``store`` when the store cannot take them now."""
    vessel = access[1]
    vid = vessel.vessel_id
    async with origin_lock(svc, vid):
        x, y = ned_positions(body.targets, current_origin(svc, vid, vessel), "targets", vid)
        reports = [
            TargetReport(t.target_id, t.t, xi, yi, t.sog_mps, t.cog_rad, t.length_m, t.name)
            for t, xi, yi in zip(body.targets, x, y, strict=True)
        ]
        try:
            accepted, stale, rows, now_t = await asyncio.to_thread(_store_targets, svc, vid, reports)
        except IntegrityError as exc:
            raise FieldError(404, "vessel_id", f"vessel {vid!r} is not registered") from exc
        except OperationalError as exc:
            raise store_refusal(svc, exc, "the targets") from exc
    svc.directory.put_targets(vid, rows)
    t_ref = now_t if now_t is not None else max(r.t for r in rows)
    active = sum(is_active(r, t_ref, svc.settings.target_ttl_s) for r in rows)
    return TargetsAck(accepted=accepted, stale=stale, active=active)


def _store_targets(
    svc: Services, vid: str, reports: list[TargetReport]
) -> tuple[int, int, list[TargetReport], float | None]:
    """Keep the newest reports, forget those older than the expiry: (accepted, stale, the stored
    reports, the vessel time they count to)."""
    accepted, stale = svc.store.targets.upsert(vid, reports)
    now_t = _vessel_time(svc, vid)
    if now_t is not None:
        svc.store.targets.delete_before(vid, now_t - svc.settings.target_ttl_s)
    return accepted, stale, svc.store.targets.list(vid), now_t


def _vessel_time(svc: Services, vessel_id: str) -> float | None:
    last = svc.store.telemetry.latest(vessel_id)
    return last.t if last is not None else None


@router.get("/v1/vessels/{vessel_id}/targets", response_model=TargetsOut)
def get_targets(vessel: Vessel, svc: Svc) -> TargetsOut:
    """The vessel's AIS targets (the newest report of each, with lat/lon when it has an origin),
    their age at the vessel's latest sample (or at the newest report, before any telemetry), and
    whether predictions still keep clear of them."""
    vid = vessel.vessel_id
    rows = svc.directory.targets(vid)
    now_t = _vessel_time(svc, vid)
    t_ref = now_t if now_t is not None else max((r.t for r in rows), default=None)
    ttl = svc.settings.target_ttl_s
    out = []
    if t_ref is not None:
        out = [r.to_dict() | {"age_s": t_ref - r.t, "active": is_active(r, t_ref, ttl)} for r in rows]
    targets = [TargetOut.model_validate(d) for d in add_latlon(out, vessel.origin)]
    return TargetsOut(vessel_id=vid, t_s=now_t, ttl_s=ttl, targets=targets)
