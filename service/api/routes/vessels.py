"""Vessels: registration, listing, deletion, the route and the origin of the NED frame."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Response
from sqlalchemy.exc import IntegrityError, OperationalError

from service.api.auth import hash_token, new_gateway_token
from service.api.deps import (
    Admin,
    Services,
    Svc,
    Vessel,
    VesselId,
    Who,
    WritableVessel,
    current_origin,
    origin_lock,
    store_refusal,
)
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.schemas.vessels import OriginIn, RouteIn, VesselCreate, VesselCreated, VesselOut
from service.store.records import VesselRecord
from twin_core.geodesy import Origin, geodetic_to_ned, latlon_list, reexpress
from twin_core.guidance import Route
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

router = APIRouter(responses=ERRORS)


def vessel_out(svc: Services, v: VesselRecord) -> VesselOut:
    """The VesselOut body of a vessel: its record (the route with ``waypoints_latlon`` too when
    it has an origin), the telemetry stored (count, newest t) and its latest revision's number."""
    count, last_t = svc.store.telemetry.stats(v.vessel_id)
    route = v.route
    if route and v.origin is not None:
        route = {**route, "waypoints_latlon": latlon_list(route["waypoints"], v.origin)}
    return VesselOut(
        vessel_id=v.vessel_id,
        name=v.name,
        model=v.model,
        params=v.params,
        route=route,
        origin=v.origin_dict,
        created_at=v.created_at,
        telemetry_count=count,
        last_t=last_t,
        revision=svc.store.revisions.latest_number(v.vessel_id),
    )


@router.post("/v1/vessels", status_code=201, response_model=VesselCreated)
def create_vessel(body: VesselCreate, svc: Svc, _admin: Admin) -> VesselCreated:
    """Register a vessel (the admin): its model is the Telemetron's with ``params`` overriding
    by name (422 naming ``params`` if that is no valid model), its first revision that model;
    409 naming ``vessel_id`` if it exists. The gateway token is in the answer, once."""
    try:
        params = VesselParams.telemetron().to_dict() | (body.params or {})
        model = VesselParams.from_dict(params)
    except ValueError as exc:
        raise FieldError(422, "params", str(exc)) from exc
    token = new_gateway_token()
    try:
        v = svc.store.vessels.create(
            body.vessel_id,
            body.name,
            body.model,
            model.to_dict(),
            hash_token(token),
            TwinRevision.initial(model),
            Origin(body.origin.lat, body.origin.lon) if body.origin is not None else None,
        )
    except IntegrityError as exc:
        raise FieldError(409, "vessel_id", f"vessel {body.vessel_id!r} already exists") from exc
    svc.directory.put_vessel(v)
    svc.leases.offer(body.vessel_id)  # (this replica runs it if below its share, else another does)
    return VesselCreated(**dict(vessel_out(svc, v)), gateway_token=token)


@router.get("/v1/vessels", response_model=list[VesselOut])
def list_vessels(svc: Svc, who: Who) -> list[VesselOut]:
    """The vessels this token may read."""
    return [vessel_out(svc, v) for v in svc.store.vessels.list() if who.may_read(v.vessel_id)]


@router.get("/v1/vessels/{vessel_id}", response_model=VesselOut)
def get_vessel(vessel: Vessel, svc: Svc) -> VesselOut:
    """One vessel (refusals as :func:`service.api.deps.authorize`)."""
    return vessel_out(svc, vessel)


@router.delete("/v1/vessels/{vessel_id}", status_code=204)
def delete_vessel(vessel_id: VesselId, svc: Svc, _admin: Admin) -> Response:
    """The vessel, its telemetry, revisions and tokens (the admin); 404 naming ``vessel_id`` if
    it is not registered."""
    if not svc.store.vessels.delete(vessel_id):
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
    svc.tokens.forget(vessel_id=vessel_id)
    svc.directory.remove(vessel_id)
    svc.worker.remove_vessel(vessel_id)
    return Response(status_code=204)


@router.put("/v1/vessels/{vessel_id}/route", response_model=VesselOut)
def put_route(body: RouteIn, access: WritableVessel, svc: Svc) -> VesselOut:
    """The vessel's route (the admin or its gateway): waypoints in m, or in lat/lon for a vessel
    with an origin (422 naming ``waypoints_latlon`` for one without); 422 naming ``waypoints``
    for a route twin_core refuses; 503 naming ``store`` if the store cannot take it now."""
    vessel = access[1]
    vid = vessel.vessel_id
    points = body.waypoints
    if points is None:  # lat/lon: into the vessel's frame
        origin = current_origin(svc, vid, vessel)
        if origin is None:
            raise FieldError(
                422,
                "waypoints_latlon",
                f"vessel {vid!r} has no origin: PUT /v1/vessels/{vid}/origin first, or send waypoints in m",
            )
        latlon = body.waypoints_latlon or []
        x, y = geodetic_to_ned([p[0] for p in latlon], [p[1] for p in latlon], origin)
        points = list(zip(x.tolist(), y.tolist(), strict=True))
    try:
        route = Route(tuple((float(a), float(b)) for a, b in points), tuple(body.speeds))
    except ValueError as exc:
        raise FieldError(422, "waypoints", str(exc)) from exc
    try:
        svc.store.vessels.set_route(vid, route.to_dict())
    except OperationalError as exc:
        raise store_refusal(svc, exc, "the route") from exc
    updated = svc.store.vessels.get(vid)
    if updated is None:  # deleted meanwhile
        raise FieldError(404, "vessel_id", f"vessel {vid!r} is not registered")
    svc.directory.put_vessel(updated)
    svc.rerun.submit(vid, "route", {**route.to_dict(), "origin": updated.origin_dict})
    return vessel_out(svc, updated)


@router.put("/v1/vessels/{vessel_id}/origin", response_model=VesselOut)
async def put_origin(body: OriginIn, access: WritableVessel, svc: Svc) -> VesselOut:
    """Where the vessel's NED frame is (the admin or the vessel's gateway; 403 naming
    ``authorization`` for a read-only token). A vessel without an origin gets one: its x/y stay
    as they are and gain lat/lon. A vessel that had one is moved to the new frame: its stored
    telemetry, route and targets are re-expressed about the new origin (the same points on the
    water), so that lat/lon in and out stay right. 503 naming ``store`` if the store cannot take
    it now."""
    who, vessel = access
    vessel_id = vessel.vessel_id
    if who.role not in ("admin", "gateway"):
        raise FieldError(403, "authorization", "a read-only token cannot change the origin")
    new = Origin(body.lat, body.lon)
    async with origin_lock(svc, vessel_id):
        old = current_origin(svc, vessel_id, vessel)
        move = None if old is None or old == new else (lambda x, y: reexpress(x, y, old, new))
        try:
            ok = await asyncio.wrap_future(svc.writer.call(lambda: svc.store.vessels.set_origin(vessel_id, new, move)))
        except OperationalError as exc:
            raise store_refusal(svc, exc, "the origin") from exc
        updated = await asyncio.to_thread(svc.store.vessels.get, vessel_id) if ok else None
        if updated is None:
            raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
        svc.directory.put_vessel(updated)
        svc.directory.put_targets(vessel_id, await asyncio.to_thread(svc.store.targets.list, vessel_id))
    if updated.route:
        svc.rerun.submit(vessel_id, "route", {**updated.route, "origin": updated.origin_dict})
    return await asyncio.to_thread(vessel_out, svc, updated)
