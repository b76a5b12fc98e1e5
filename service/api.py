"""API v1 routes: thin; the work is in the repository, the worker and twin_core."""

from __future__ import annotations

import asyncio
import json
import re
import time
import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Path, Query, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import ValidationError
from sqlalchemy.exc import IntegrityError, OperationalError

from service.app import Services
from service.auth import Principal, hash_token, new_gateway_token, new_read_token
from service.errors import FieldError
from service.positions import add_latlon, latlon_of_states, ned_positions, origin_of
from service.ratelimit import RateLimiter
from service.repository import UnknownVessel, store_error_reason
from service.schemas import (
    VESSEL_ID_PATTERN,
    ErrorOut,
    GatewayTokenOut,
    IngestResponse,
    OriginIn,
    Page,
    PredictionOut,
    ReadTokenCreate,
    ReadTokenCreated,
    ReadTokenOut,
    RouteIn,
    TargetsAck,
    TargetsIn,
    TargetsOut,
    TelemetryBatch,
    TelemetryPage,
    TwinOut,
    VesselCreate,
    VesselCreated,
    VesselOut,
    WeightsOut,
)
from service.targets import active_ships, is_active
from service.worker import twin_message
from twin_core.geodesy import Origin, geodetic_to_ned, latlon_list, reexpress
from twin_core.guidance import Route
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

#: every refusal has the ErrorOut body; a 422 or 4xx names the field in ``message``
ERRORS: dict[int | str, dict[str, Any]] = {
    "4XX": {
        "model": ErrorOut,
        "description": "refused: `message` is `<field>: <reason>` (401 no or a wrong token, "
        "403 not this token's vessel, 404 unknown, 422 invalid, "
        "429 rate limited, with Retry-After)",
    },
}
router = APIRouter(responses=ERRORS)

VesselId = Annotated[
    str, Path(pattern=VESSEL_ID_PATTERN, description="1-64 of A-Z a-z 0-9 _ . - (a letter or digit first)")
]
_VESSEL_ID = re.compile(VESSEL_ID_PATTERN)


async def services(request: Request) -> Services:
    return request.app.state.services


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization[:7].lower() == "bearer ":
        return authorization[7:].strip()
    return None


def identify(svc: Services, token: str | None, client: str | None) -> Principal:
    """The token's principal, within its rate limit: 401 for a missing or wrong token (429 once a
    client address sends too many of those), 429 over the token's own limit."""
    who = svc.tokens.identify(token)
    if who is None:
        wait = svc.auth_failures.acquire(client or "?")
        if wait > 0.0:
            svc.metrics.inc("asv_twin_rate_limited_total", kind="auth_failures")
            raise FieldError(
                429,
                "authorization",
                f"too many requests without a valid token from {client}; retry in {wait:.1f} s",
                headers={"Retry-After": RateLimiter.retry_after(wait)},
            )
        svc.metrics.inc("asv_twin_auth_failures_total")
        raise FieldError(
            401, "authorization", "missing or invalid bearer token", headers={"WWW-Authenticate": "Bearer"}
        )
    wait = svc.rate_limit.acquire(who.key)
    if wait > 0.0:
        svc.metrics.inc("asv_twin_rate_limited_total", kind="token")
        raise FieldError(
            429,
            "authorization",
            f"rate limit of this token ({svc.rate_limit.rate:g} requests/s) exceeded; retry in {wait:.1f} s",
            headers={"Retry-After": RateLimiter.retry_after(wait)},
        )
    return who


def _client(request: Request | WebSocket) -> str | None:
    return request.client.host if request.client else None


async def principal(request: Request, authorization: Annotated[str | None, Header()] = None) -> Principal:
    return identify(request.app.state.services, _bearer(authorization), _client(request))


async def admin(who: Annotated[Principal, Depends(principal)]) -> Principal:
    if who.role != "admin":
        raise FieldError(403, "authorization", "this needs the admin token")
    return who


def authorize(
    svc: Services, token: str | None, client: str | None, vessel_id: str, write: bool = False
) -> tuple[Principal, dict[str, Any]]:
    """The principal and the vessel, if this token may read (or ``write``) it: 401 without a
    valid token, 422 for an id that cannot be one, 403 for another vessel's token or a read-only
    token writing (whether or not that vessel exists), 404 if unknown."""
    who = identify(svc, token, client)
    if not _VESSEL_ID.match(vessel_id):
        raise FieldError(
            422,
            "vessel_id",
            f"{vessel_id[:80]!r} is not a vessel id (1-64 of A-Z a-z 0-9 _ . -, a letter or digit first)",
        )
    if not who.may_read(vessel_id):
        raise FieldError(403, "authorization", f"this token is not for vessel {vessel_id!r}")
    if write and not who.may_write(vessel_id):
        raise FieldError(403, "authorization", f"this token may read vessel {vessel_id!r} but not write to it")
    vessel = svc.directory.vessel(vessel_id)
    if vessel is None:
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
    return who, vessel


def authorize_request(request: Request, vessel_id: str, write: bool = False) -> tuple[Principal, dict[str, Any]]:
    return authorize(
        request.app.state.services, _bearer(request.headers.get("authorization")), _client(request), vessel_id, write
    )


async def vessel_access(vessel_id: VesselId, request: Request) -> dict[str, Any]:
    return authorize_request(request, vessel_id)[1]


async def vessel_write(vessel_id: VesselId, request: Request) -> tuple[Principal, dict[str, Any]]:
    return authorize_request(request, vessel_id, write=True)


Vessel = Annotated[dict[str, Any], Depends(vessel_access)]
WritableVessel = Annotated[tuple[Principal, dict[str, Any]], Depends(vessel_write)]
Svc = Annotated[Services, Depends(services)]


def _vessel_out(svc: Services, v: dict[str, Any]) -> dict[str, Any]:
    count, last_t = svc.repo.telemetry_stats(v["vessel_id"])
    rev = svc.repo.latest_revision(v["vessel_id"])
    origin = origin_of(v)
    route = v["route"]
    if route and origin is not None:
        route = {**route, "waypoints_latlon": latlon_list(route["waypoints"], origin)}
    return {
        "vessel_id": v["vessel_id"],
        "name": v["name"],
        "model": v["model"],
        "params": v["params"],
        "route": route,
        "origin": v.get("origin"),
        "created_at": v["created_at"],
        "telemetry_count": count,
        "last_t": last_t,
        "revision": rev["revision"] if rev else None,
    }


def store_refusal(svc: Services, exc: BaseException, what: str) -> FieldError:
    """The 503 for a write the store could not take now (locked, full, I/O): nothing of it stored."""
    reason = store_error_reason(exc)
    svc.metrics.inc("asv_twin_store_errors_total", reason=reason)
    return FieldError(
        503,
        "store",
        f"the store could not take {what} ({reason}: {str(exc)[:200]}); nothing was stored, send it again",
        headers={"Retry-After": "1"},
    )


def _origin(svc: Services, vessel_id: str, known: dict[str, Any] | None = None) -> Origin | None:
    """The vessel's origin now: the directory's (updated by PUT .../origin), else ``known``'s."""
    return origin_of(svc.directory.vessel(vessel_id) or known or {})


def _origin_lock(svc: Services, vessel_id: str) -> asyncio.Lock:
    """Held from reading a vessel's origin to storing what was converted with it, and while the
    origin changes: a lat/lon batch is never stored in a frame that was just replaced."""
    return svc.origin_locks.setdefault(vessel_id, asyncio.Lock())


def _latest(svc: Services, vessel_id: str) -> dict[str, Any]:
    rev = svc.directory.twin(vessel_id)
    if rev is None:
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} has no twin revision")
    return rev


# --- service ----------------------------------------------------------------------------------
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
def metrics(svc: Svc, who: Annotated[Principal, Depends(principal)]) -> PlainTextResponse:
    """Prometheus text; the admin token or a fleet-wide read-only token (the labels name vessels)."""
    if not who.fleet_wide:
        raise FieldError(403, "authorization", "/metrics needs the admin token or a fleet-wide read-only token")
    return PlainTextResponse(svc.metrics.render(), media_type="text/plain; version=0.0.4")


# --- vessels ----------------------------------------------------------------------------------
@router.post("/v1/vessels", status_code=201, response_model=VesselCreated)
def create_vessel(body: VesselCreate, svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> dict[str, Any]:
    try:
        params = VesselParams.telemetron().to_dict() | (body.params or {})
        model = VesselParams.from_dict(params)
    except ValueError as exc:
        raise FieldError(422, "params", str(exc)) from exc
    token = new_gateway_token()
    try:
        v = svc.repo.create_vessel(
            body.vessel_id,
            body.name,
            body.model,
            model.to_dict(),
            hash_token(token),
            TwinRevision.initial(model).to_dict(),
            body.origin.model_dump() if body.origin is not None else None,
        )
    except IntegrityError as exc:
        raise FieldError(409, "vessel_id", f"vessel {body.vessel_id!r} already exists") from exc
    svc.directory.put_vessel(v)
    svc.worker.add_vessel(body.vessel_id)
    return {**_vessel_out(svc, v), "gateway_token": token}


@router.get("/v1/vessels", response_model=list[VesselOut])
def list_vessels(svc: Svc, who: Annotated[Principal, Depends(principal)]) -> list[dict[str, Any]]:
    """The vessels this token may read."""
    return [_vessel_out(svc, v) for v in svc.repo.list_vessels() if who.may_read(v["vessel_id"])]


@router.get("/v1/vessels/{vessel_id}", response_model=VesselOut)
def get_vessel(vessel: Vessel, svc: Svc) -> dict[str, Any]:
    return _vessel_out(svc, vessel)


@router.delete("/v1/vessels/{vessel_id}", status_code=204)
def delete_vessel(vessel_id: VesselId, svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> Response:
    """The vessel, its telemetry, revisions and tokens."""
    if not svc.repo.delete_vessel(vessel_id):
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
    svc.tokens.forget(vessel_id=vessel_id)
    svc.directory.remove(vessel_id)
    svc.worker.remove_vessel(vessel_id)
    return Response(status_code=204)


@router.put("/v1/vessels/{vessel_id}/route", response_model=VesselOut)
def put_route(body: RouteIn, access: WritableVessel, svc: Svc) -> dict[str, Any]:
    vessel = access[1]
    points = body.waypoints
    if points is None:  # lat/lon: into the vessel's frame
        origin = _origin(svc, vessel["vessel_id"], vessel)
        if origin is None:
            raise FieldError(
                422,
                "waypoints_latlon",
                f"vessel {vessel['vessel_id']!r} has no origin: PUT "
                f"/v1/vessels/{vessel['vessel_id']}/origin first, or send waypoints in m",
            )
        x, y = geodetic_to_ned([p[0] for p in body.waypoints_latlon], [p[1] for p in body.waypoints_latlon], origin)
        points = list(zip(x.tolist(), y.tolist(), strict=True))
    try:
        route = Route(tuple(tuple(p) for p in points), tuple(body.speeds))
    except ValueError as exc:
        raise FieldError(422, "waypoints", str(exc)) from exc
    try:
        svc.repo.set_route(vessel["vessel_id"], route.to_dict())
    except OperationalError as exc:
        raise store_refusal(svc, exc, "the route") from exc
    updated = svc.repo.get_vessel(vessel["vessel_id"])
    svc.directory.put_vessel(updated)
    svc.rerun.submit(vessel["vessel_id"], "route", {**route.to_dict(), "origin": updated.get("origin")})
    return _vessel_out(svc, updated)


@router.put("/v1/vessels/{vessel_id}/origin", response_model=VesselOut)
async def put_origin(body: OriginIn, access: WritableVessel, svc: Svc) -> dict[str, Any]:
    """Where the vessel's NED frame is (the admin or the vessel's gateway). A vessel without an
    origin gets one: its x/y stay as they are and gain lat/lon. A vessel that had one is moved to
    the new frame: its stored telemetry, route and targets are re-expressed about the new origin
    (the same points on the water), so that lat/lon in and out stay right."""
    who, vessel = access
    vessel_id = vessel["vessel_id"]
    if who.role not in ("admin", "gateway"):
        raise FieldError(403, "authorization", "a read-only token cannot change the origin")
    new = Origin(body.lat, body.lon)
    async with _origin_lock(svc, vessel_id):
        old = _origin(svc, vessel_id, vessel)
        move = None if old is None or old == new else (lambda x, y: reexpress(x, y, old, new))
        try:
            ok = await asyncio.wrap_future(svc.writer.call(lambda: svc.repo.set_origin(vessel_id, new.to_dict(), move)))
        except OperationalError as exc:
            raise store_refusal(svc, exc, "the origin") from exc
        if not ok:
            raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
        updated = await asyncio.to_thread(svc.repo.get_vessel, vessel_id)
        svc.directory.put_vessel(updated)
        svc.directory.put_targets(vessel_id, await asyncio.to_thread(svc.repo.list_targets, vessel_id))
    if updated.get("route"):
        svc.rerun.submit(vessel_id, "route", {**updated["route"], "origin": updated["origin"]})
    return await asyncio.to_thread(_vessel_out, svc, updated)


# --- tokens -----------------------------------------------------------------------------------
@router.post("/v1/vessels/{vessel_id}/token", response_model=GatewayTokenOut)
def rotate_gateway_token(access: WritableVessel, svc: Svc) -> dict[str, Any]:
    """A new gateway token for the vessel (the admin, or the vessel's gateway itself); the old one
    stops working at once."""
    who, vessel = access
    if who.role not in ("admin", "gateway"):
        raise FieldError(403, "authorization", "a read-only token cannot rotate the gateway token")
    token = new_gateway_token()
    if not svc.repo.set_gateway_token(vessel["vessel_id"], hash_token(token)):
        raise FieldError(404, "vessel_id", f"vessel {vessel['vessel_id']!r} is not registered")
    svc.tokens.forget(vessel_id=vessel["vessel_id"])
    # (read-only tokens of the vessel were dropped from the cache too; the store still has them)
    return {"vessel_id": vessel["vessel_id"], "gateway_token": token}


@router.post("/v1/tokens", status_code=201, response_model=ReadTokenCreated)
def create_read_token(body: ReadTokenCreate, svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> dict[str, Any]:
    """A read-only token for one vessel (``vessel_id``) or for the whole fleet (no ``vessel_id``)."""
    if body.vessel_id is not None and svc.directory.vessel(body.vessel_id) is None:
        raise FieldError(404, "vessel_id", f"vessel {body.vessel_id!r} is not registered")
    token = new_read_token()
    row = svc.repo.create_read_token(uuid.uuid4().hex, hash_token(token), body.vessel_id, body.label)
    return {**_token_out(row), "token": token}


def _token_out(row: dict[str, Any]) -> dict[str, Any]:
    return {k: row[k] for k in ("token_id", "vessel_id", "label", "created_at")}


@router.get("/v1/tokens", response_model=list[ReadTokenOut])
def list_read_tokens(svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> list[dict[str, Any]]:
    return [_token_out(r) for r in svc.repo.list_read_tokens()]


@router.delete("/v1/tokens/{token_id}", status_code=204)
def revoke_read_token(
    token_id: Annotated[str, Path(pattern=r"^[0-9a-f]{32}$")], svc: Svc, _admin: Annotated[Principal, Depends(admin)]
) -> Response:
    token_hash = svc.repo.delete_read_token(token_id)
    if token_hash is None:
        raise FieldError(404, "token_id", f"no read-only token {token_id!r}")
    svc.tokens.forget(token_hash=token_hash)
    return Response(status_code=204)


# --- telemetry --------------------------------------------------------------------------------
def _batch_schema() -> dict[str, Any]:
    schema = TelemetryBatch.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)
    return schema


@router.post(
    "/v1/vessels/{vessel_id}/telemetry",
    status_code=202,
    response_model=IngestResponse,
    openapi_extra={"requestBody": {"required": True, "content": {"application/json": {"schema": _batch_schema()}}}},
    responses={
        413: {"model": ErrorOut, "description": "more than 10,000 samples, or a body over the size limit"},
        415: {"model": ErrorOut, "description": "not application/json"},
        503: {
            "model": ErrorOut,
            "description": "the store could not take the batch now; nothing was "
            "stored, send it again (after Retry-After)",
        },
    },
)
async def post_telemetry(vessel_id: VesselId, request: Request) -> Any:
    """A batch of samples, validated whole and stored durably before the 202 (idempotent on t).
    The body is parsed here rather than by the framework: this is the hot path."""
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
            async with _origin_lock(svc, vessel_id):
                x, y = ned_positions(batch.samples, _origin(svc, vessel_id, vessel), "samples", vessel_id)
                result = await _store_samples(svc, vessel_id, batch.samples, x, y)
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
    svc.worker.notify(vessel["vessel_id"], result.last_t)
    return JSONResponse(
        status_code=202, content={"accepted": result.accepted, "duplicates": result.duplicates, "last_t": result.last_t}
    )


async def _store_samples(svc: Services, vessel_id: str, samples, x: list[float], y: list[float]):
    rows = [(s.t, xi, yi, s.psi, s.u, s.v, s.r, s.tau_u, s.tau_r) for s, xi, yi in zip(samples, x, y, strict=True)]
    return await asyncio.wrap_future(svc.writer.submit(vessel_id, rows))


@router.get("/v1/vessels/{vessel_id}/telemetry", response_model=TelemetryPage)
def get_telemetry(
    vessel: Vessel,
    svc: Svc,
    since: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    until: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> dict[str, Any]:
    """Samples with ``since < t <= until``, oldest first (with lat/lon when the vessel has an
    origin); ``next_since`` continues the listing."""
    items = add_latlon(svc.repo.telemetry_page(vessel["vessel_id"], since, until, limit), origin_of(vessel))
    return {"items": items, "next_since": items[-1]["t"] if len(items) == limit else None}


# --- the twin ---------------------------------------------------------------------------------
def _twin_out(svc: Services, vessel_id: str, rev: dict[str, Any]) -> dict[str, Any]:
    return {
        "vessel_id": vessel_id,
        "revision": rev["revision"],
        "updated_at": rev["updated_at"],
        **twin_message(rev["body"], _origin(svc, vessel_id)),
        "worker": svc.worker.status(vessel_id),
    }


@router.get(
    "/v1/vessels/{vessel_id}/twin",
    response_model=TwinOut,
    responses={304: {"description": "the revision named in If-None-Match is still the latest"}},
)
async def get_twin(vessel_id: VesselId, request: Request) -> Any:
    svc: Services = request.app.state.services
    authorize_request(request, vessel_id)
    rev = _latest(svc, vessel_id)
    etag = f'"{rev["revision"]}"'
    if_none_match = request.headers.get("if-none-match")
    if if_none_match is not None and etag in [t.strip() for t in if_none_match.split(",")] + ["*"]:
        return Response(status_code=304, headers={"ETag": etag})
    return JSONResponse(_twin_out(svc, vessel_id, rev), headers={"ETag": etag})


@router.get("/v1/vessels/{vessel_id}/twin/history", response_model=Page)
def twin_history(
    vessel: Vessel,
    svc: Svc,
    since: Annotated[int | None, Query(ge=0)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> dict[str, Any]:
    """Revisions after ``since``, oldest first."""
    rows = svc.repo.revision_history(vessel["vessel_id"], since, limit)
    origin = origin_of(vessel)
    items = [
        {"revision": r["revision"], "updated_at": r["updated_at"], **twin_message(r["body"], origin)} for r in rows
    ]
    return {"items": items, "next_since": items[-1]["revision"] if len(items) == limit else None}


@router.get("/v1/vessels/{vessel_id}/weights", response_model=WeightsOut)
def get_weights(vessel: Vessel, svc: Svc) -> dict[str, Any]:
    rev = _latest(svc, vessel["vessel_id"])
    w = rev["body"]["weights"]
    return {"vessel_id": vessel["vessel_id"], "revision": rev["revision"], "Q": w["Q"], "R": w["R"], "W": w["W"]}


@router.get("/v1/vessels/{vessel_id}/prediction", response_model=PredictionOut)
async def get_prediction(vessel: Vessel, svc: Svc, horizon: Annotated[int, Query(ge=1, le=600)] = 10) -> dict[str, Any]:
    """The NMPC's predicted trajectory (``horizon`` steps of 1 s) from the latest sample with the
    twin's current model, weights and disturbance estimate, keeping clear of the vessel's AIS
    targets that have not expired; with lat/lon of each state when the vessel has an origin."""
    vid = vessel["vessel_id"]
    rev = await asyncio.to_thread(_latest, svc, vid)
    last = await asyncio.to_thread(svc.repo.latest_sample, vid)
    if last is None:
        raise FieldError(
            409, "telemetry", f"vessel {vid!r} has sent no telemetry yet; a prediction starts from the latest sample"
        )
    state = [last[k] for k in ("x", "y", "psi", "u", "v", "r")]
    targets = active_ships(await asyncio.to_thread(svc.directory.targets, vid), last["t"], svc.settings.target_ttl_s)
    job = {
        "vessel_id": vid,
        "revision": rev["body"],
        "state": state,
        "t_s": last["t"],
        "route": vessel["route"],
        "horizon": horizon,
        "targets": targets,
    }
    try:
        result = await asyncio.wrap_future(svc.worker.predict(job))
    except Exception as exc:
        svc.metrics.inc("asv_twin_prediction_faults_total", vessel=vid)
        raise FieldError(
            409,
            "twin",
            f"the twin of {vid!r} cannot predict from its current state: {type(exc).__name__}: {str(exc)[:300]}",
        ) from exc
    svc.metrics.inc("asv_twin_nmpc_solves_total", result.get("solves", 0))
    svc.metrics.inc("asv_twin_nmpc_solve_failures_total", result.get("solver_failures", 0))
    return {
        "vessel_id": vid,
        "revision": rev["revision"],
        "horizon": horizon,
        "dt_s": 1.0,
        **result,
        "geodetic": latlon_of_states(result["states"], origin_of(vessel)),
        "targets": targets,
    }


# --- AIS targets ------------------------------------------------------------------------------
@router.post("/v1/vessels/{vessel_id}/targets", status_code=202, response_model=TargetsAck)
async def post_targets(body: TargetsIn, access: WritableVessel, svc: Svc) -> dict[str, Any]:
    """Reports of other ships (AIS targets; x/y, or lat/lon about the vessel's origin), on the
    vessel's telemetry clock. Each target keeps its newest report; the NMPC's predictions keep
    clear of those reported within ``ASV_TWIN_TARGET_TTL_S`` of the vessel's latest sample, and
    older ones are forgotten."""
    vessel = access[1]
    vid = vessel["vessel_id"]
    async with _origin_lock(svc, vid):
        x, y = ned_positions(body.targets, _origin(svc, vid, vessel), "targets", vid)
        reports = [
            {**t.model_dump(exclude={"lat", "lon"}), "x": xi, "y": yi}
            for t, xi, yi in zip(body.targets, x, y, strict=True)
        ]
        try:
            accepted, stale, rows, now_t = await asyncio.to_thread(_store_targets, svc, vid, reports)
        except IntegrityError as exc:
            raise FieldError(404, "vessel_id", f"vessel {vid!r} is not registered") from exc
        except OperationalError as exc:
            raise store_refusal(svc, exc, "the targets") from exc
    svc.directory.put_targets(vid, rows)
    t_ref = now_t if now_t is not None else max(r["t"] for r in rows)
    return {
        "accepted": accepted,
        "stale": stale,
        "active": sum(is_active(r, t_ref, svc.settings.target_ttl_s) for r in rows),
    }


def _store_targets(svc: Services, vid: str, reports: list[dict[str, Any]]):
    """Keep the newest reports, forget those older than the expiry: (accepted, stale, the stored
    reports, the vessel time they count to)."""
    accepted, stale = svc.repo.upsert_targets(vid, reports)
    now_t = _vessel_time(svc, vid)
    if now_t is not None:
        svc.repo.delete_targets_before(vid, now_t - svc.settings.target_ttl_s)
    return accepted, stale, svc.repo.list_targets(vid), now_t


def _vessel_time(svc: Services, vessel_id: str) -> float | None:
    last = svc.repo.latest_sample(vessel_id)
    return last["t"] if last is not None else None


@router.get("/v1/vessels/{vessel_id}/targets", response_model=TargetsOut)
def get_targets(vessel: Vessel, svc: Svc) -> dict[str, Any]:
    """The vessel's AIS targets (the newest report of each, with lat/lon when it has an origin),
    their age at the vessel's latest sample, and whether predictions still keep clear of them."""
    vid = vessel["vessel_id"]
    rows = [dict(r) for r in svc.directory.targets(vid)]
    now_t = _vessel_time(svc, vid)
    t_ref = now_t if now_t is not None else max((r["t"] for r in rows), default=None)
    ttl = svc.settings.target_ttl_s
    out = [
        {k: r[k] for k in ("target_id", "t", "x", "y", "sog_mps", "cog_rad", "length_m", "name")}
        | {"age_s": t_ref - r["t"], "active": is_active(r, t_ref, ttl)}
        for r in rows
    ]
    return {"vessel_id": vid, "t_s": now_t, "ttl_s": ttl, "targets": add_latlon(out, origin_of(vessel))}


# --- stream -----------------------------------------------------------------------------------
@router.websocket("/v1/vessels/{vessel_id}/stream")
async def stream(websocket: WebSocket, vessel_id: str) -> None:
    """A JSON message on every new revision (``type: twin``) and prediction (``type: prediction``).
    Token: ``Authorization: Bearer`` or ``?token=``; refused with close code 4401, 4403, 4404,
    4422 or 4429 (4000 + the HTTP status it would have had).
    The client may send ``{"since": revision}`` to get the stored revisions after that one first."""
    svc: Services = websocket.app.state.services
    token = _bearer(websocket.headers.get("authorization")) or websocket.query_params.get("token")
    # accepted, then closed with an application code (4000 + the HTTP status: 4401, 4403, 4404,
    # 4422, 4429): a browser's WebSocket sees close codes, never the status of a refused handshake
    refusal = None
    try:
        authorize(svc, token, _client(websocket), vessel_id)
    except FieldError as exc:
        refusal = (4000 + exc.status_code, f"{exc.field}: {exc.detail}"[:120])
    await websocket.accept()
    if refusal is not None:
        await websocket.close(code=refusal[0], reason=refusal[1])
        return
    queue = svc.hub.subscribe(vessel_id)

    async def receive() -> None:
        while True:
            text = await websocket.receive_text()
            try:
                since = json.loads(text).get("since")
                if since is not None and (not isinstance(since, int) or since < 0):
                    raise ValueError
            except (ValueError, AttributeError, TypeError):
                await websocket.send_json({"type": "error", "message": 'send {"since": <revision number>}'})
                continue
            rows = await asyncio.to_thread(svc.repo.revision_history, vessel_id, since, 1000)
            origin = _origin(svc, vessel_id)
            for r in rows:
                await websocket.send_json(
                    {
                        "type": "twin",
                        "revision": r["revision"],
                        "updated_at": r["updated_at"],
                        **twin_message(r["body"], origin),
                    }
                )

    async def send() -> None:
        while True:
            msg = await queue.get()
            await websocket.send_json(msg)

    tasks = [asyncio.create_task(receive()), asyncio.create_task(send())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    except WebSocketDisconnect:
        pass
    finally:
        for t in tasks:
            t.cancel()
        svc.hub.unsubscribe(vessel_id, queue)
