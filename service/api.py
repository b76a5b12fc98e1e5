"""API v1 routes: thin; the work is in the repository, the worker and twin_core."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import ValidationError
from sqlalchemy.exc import IntegrityError

from service.app import Services
from service.auth import Principal, hash_token, new_gateway_token
from service.repository import UnknownVessel
from service.schemas import (IngestResponse, Page, PredictionOut, RouteIn, TelemetryBatch, TelemetryPage, TwinOut,
                             VesselCreate, VesselCreated, VesselOut, WeightsOut)
from service.worker import twin_message
from twin_core.guidance import Route
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

router = APIRouter()


async def services(request: Request) -> Services:
    return request.app.state.services


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization[:7].lower() == "bearer ":
        return authorization[7:].strip()
    return None


def _identify(svc: Services, authorization: str | None) -> Principal:
    who = svc.tokens.identify(_bearer(authorization))
    if who is None:
        raise HTTPException(401, "missing or invalid bearer token", headers={"WWW-Authenticate": "Bearer"})
    return who


async def principal(request: Request, authorization: Annotated[str | None, Header()] = None) -> Principal:
    return _identify(request.app.state.services, authorization)


async def admin(who: Annotated[Principal, Depends(principal)]) -> Principal:
    if who.role != "admin":
        raise HTTPException(403, "this needs the admin token")
    return who


def authorize(svc: Services, authorization: str | None, vessel_id: str) -> dict[str, Any]:
    """The vessel, if this token may use it: 401 without a valid token, 403 for another vessel's
    token (whether or not that vessel exists), 404 if unknown."""
    who = _identify(svc, authorization)
    if not who.may_access(vessel_id):
        raise HTTPException(403, f"this token is not for vessel {vessel_id!r}")
    vessel = svc.directory.vessel(vessel_id)
    if vessel is None:
        raise HTTPException(404, f"vessel {vessel_id!r} is not registered")
    return vessel


async def vessel_access(vessel_id: str, request: Request,
                        authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    return authorize(request.app.state.services, authorization, vessel_id)


Vessel = Annotated[dict[str, Any], Depends(vessel_access)]
Svc = Annotated[Services, Depends(services)]


def _vessel_out(svc: Services, v: dict[str, Any]) -> dict[str, Any]:
    count, last_t = svc.repo.telemetry_stats(v["vessel_id"])
    rev = svc.repo.latest_revision(v["vessel_id"])
    return {"vessel_id": v["vessel_id"], "name": v["name"], "model": v["model"], "params": v["params"],
            "route": v["route"], "created_at": v["created_at"], "telemetry_count": count, "last_t": last_t,
            "revision": rev["revision"] if rev else None}


def _latest(svc: Services, vessel_id: str) -> dict[str, Any]:
    rev = svc.directory.twin(vessel_id)
    if rev is None:
        raise HTTPException(404, f"vessel {vessel_id!r} has no twin revision")
    return rev


# --- service ----------------------------------------------------------------------------------
@router.get("/healthz")
def healthz(svc: Svc) -> dict[str, Any]:
    return {"status": "ok", "vessels": len(svc.repo.list_vessels())}


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(svc: Svc) -> PlainTextResponse:
    return PlainTextResponse(svc.metrics.render(), media_type="text/plain; version=0.0.4")


# --- vessels ----------------------------------------------------------------------------------
@router.post("/v1/vessels", status_code=201, response_model=VesselCreated)
def create_vessel(body: VesselCreate, svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> dict[str, Any]:
    try:
        params = VesselParams.telemetron().to_dict() | (body.params or {})
        model = VesselParams.from_dict(params)
    except ValueError as exc:
        raise HTTPException(422, f"params: {exc}") from exc
    token = new_gateway_token()
    try:
        v = svc.repo.create_vessel(body.vessel_id, body.name, body.model, model.to_dict(), hash_token(token),
                                   TwinRevision.initial(model).to_dict())
    except IntegrityError as exc:
        raise HTTPException(409, f"vessel {body.vessel_id!r} already exists") from exc
    svc.directory.put_vessel(v)
    svc.worker.add_vessel(body.vessel_id)
    return {**_vessel_out(svc, v), "gateway_token": token}


@router.get("/v1/vessels", response_model=list[VesselOut])
def list_vessels(svc: Svc, who: Annotated[Principal, Depends(principal)]) -> list[dict[str, Any]]:
    return [_vessel_out(svc, v) for v in svc.repo.list_vessels() if who.may_access(v["vessel_id"])]


@router.get("/v1/vessels/{vessel_id}", response_model=VesselOut)
def get_vessel(vessel: Vessel, svc: Svc) -> dict[str, Any]:
    return _vessel_out(svc, vessel)


@router.delete("/v1/vessels/{vessel_id}", status_code=204)
def delete_vessel(vessel_id: str, svc: Svc, _admin: Annotated[Principal, Depends(admin)]) -> Response:
    if not svc.repo.delete_vessel(vessel_id):
        raise HTTPException(404, f"vessel {vessel_id!r} is not registered")
    svc.tokens.forget_vessel(vessel_id)
    svc.directory.remove(vessel_id)
    svc.worker.remove_vessel(vessel_id)
    return Response(status_code=204)


@router.put("/v1/vessels/{vessel_id}/route", response_model=VesselOut)
def put_route(body: RouteIn, vessel: Vessel, svc: Svc) -> dict[str, Any]:
    try:
        route = Route(tuple(tuple(p) for p in body.waypoints), tuple(body.speeds))
    except ValueError as exc:
        raise HTTPException(422, f"route: {exc}") from exc
    svc.repo.set_route(vessel["vessel_id"], route.to_dict())
    updated = svc.repo.get_vessel(vessel["vessel_id"])
    svc.directory.put_vessel(updated)
    svc.rerun.submit(vessel["vessel_id"], "route", route.to_dict())
    return _vessel_out(svc, updated)


# --- telemetry --------------------------------------------------------------------------------
def _batch_schema() -> dict[str, Any]:
    schema = TelemetryBatch.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)
    return schema


@router.post("/v1/vessels/{vessel_id}/telemetry", status_code=202, response_model=IngestResponse,
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/json": {"schema": _batch_schema()}}}},
             responses={413: {"description": "more than 10,000 samples, or a body over the size limit"},
                        415: {"description": "not application/json"},
                        503: {"description": "the store could not take the batch now; nothing was stored, send it again"}})
async def post_telemetry(vessel_id: str, request: Request) -> Any:
    """A batch of samples, validated whole and stored durably before the 202 (idempotent on t).
    The body is parsed here rather than by the framework: this is the hot path."""
    svc: Services = request.app.state.services
    vessel = authorize(svc, request.headers.get("authorization"), vessel_id)
    content_type = request.headers.get("content-type", "")
    if content_type.split(";")[0].strip().lower() != "application/json":
        raise HTTPException(415, f"Content-Type must be application/json, got {content_type!r}")
    raw = await request.body()
    try:
        batch = TelemetryBatch.model_validate_json(raw)
    except ValidationError as exc:
        svc.metrics.inc("asv_twin_batches_rejected_total")
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]) from exc
    n = len(batch.samples)
    if n > svc.settings.max_batch_samples:
        svc.metrics.inc("asv_twin_batches_rejected_total")
        raise HTTPException(413, f"samples: {n} samples in one batch; at most {svc.settings.max_batch_samples}")
    rows = [(s.t, s.x, s.y, s.psi, s.u, s.v, s.r, s.tau_u, s.tau_r) for s in batch.samples]
    try:
        result = await asyncio.wrap_future(svc.writer.submit(vessel["vessel_id"], rows))
    except UnknownVessel as exc:
        raise HTTPException(404, f"vessel {vessel_id!r} is not registered") from exc
    except Exception as exc:  # noqa: BLE001 - a store that cannot write now: nothing acknowledged
        svc.metrics.inc("asv_twin_store_errors_total")
        raise HTTPException(503, f"the store could not take the batch ({type(exc).__name__}); nothing was stored, "
                                 "send it again", headers={"Retry-After": "1"}) from exc
    svc.metrics.inc("asv_twin_samples_ingested_total", result.accepted)
    svc.metrics.inc("asv_twin_samples_duplicate_total", result.duplicates)
    svc.worker.notify(vessel["vessel_id"], result.last_t)
    return JSONResponse(status_code=202, content={"accepted": result.accepted, "duplicates": result.duplicates,
                                                  "last_t": result.last_t})


@router.get("/v1/vessels/{vessel_id}/telemetry", response_model=TelemetryPage)
def get_telemetry(vessel: Vessel, svc: Svc, since: Annotated[float | None, Query(allow_inf_nan=False)] = None,
                  until: Annotated[float | None, Query(allow_inf_nan=False)] = None,
                  limit: Annotated[int, Query(ge=1, le=10_000)] = 1000) -> dict[str, Any]:
    """Samples with ``since < t <= until``, oldest first; ``next_since`` continues the listing."""
    items = svc.repo.telemetry_page(vessel["vessel_id"], since, until, limit)
    return {"items": items, "next_since": items[-1]["t"] if len(items) == limit else None}


# --- the twin ---------------------------------------------------------------------------------
def _twin_out(svc: Services, vessel_id: str, rev: dict[str, Any]) -> dict[str, Any]:
    return {"vessel_id": vessel_id, "revision": rev["revision"], "updated_at": rev["updated_at"],
            **twin_message(rev["body"]), "worker": svc.worker.status(vessel_id)}


@router.get("/v1/vessels/{vessel_id}/twin", response_model=TwinOut,
            responses={304: {"description": "the revision named in If-None-Match is still the latest"}})
async def get_twin(vessel_id: str, request: Request) -> Any:
    svc: Services = request.app.state.services
    authorize(svc, request.headers.get("authorization"), vessel_id)
    rev = _latest(svc, vessel_id)
    etag = f'"{rev["revision"]}"'
    if_none_match = request.headers.get("if-none-match")
    if if_none_match is not None and etag in [t.strip() for t in if_none_match.split(",")] + ["*"]:
        return Response(status_code=304, headers={"ETag": etag})
    return JSONResponse(_twin_out(svc, vessel_id, rev), headers={"ETag": etag})


@router.get("/v1/vessels/{vessel_id}/twin/history", response_model=Page)
def twin_history(vessel: Vessel, svc: Svc, since: Annotated[int | None, Query(ge=0)] = None,
                 limit: Annotated[int, Query(ge=1, le=1000)] = 100) -> dict[str, Any]:
    """Revisions after ``since``, oldest first."""
    rows = svc.repo.revision_history(vessel["vessel_id"], since, limit)
    items = [{"revision": r["revision"], "updated_at": r["updated_at"], **twin_message(r["body"])} for r in rows]
    return {"items": items, "next_since": items[-1]["revision"] if len(items) == limit else None}


@router.get("/v1/vessels/{vessel_id}/weights", response_model=WeightsOut)
def get_weights(vessel: Vessel, svc: Svc) -> dict[str, Any]:
    rev = _latest(svc, vessel["vessel_id"])
    w = rev["body"]["weights"]
    return {"vessel_id": vessel["vessel_id"], "revision": rev["revision"], "Q": w["Q"], "R": w["R"], "W": w["W"]}


@router.get("/v1/vessels/{vessel_id}/prediction", response_model=PredictionOut)
async def get_prediction(vessel: Vessel, svc: Svc, horizon: Annotated[int, Query(ge=1, le=600)] = 10) -> dict[str, Any]:
    """The NMPC's predicted trajectory (``horizon`` steps of 1 s) from the latest sample with the
    twin's current model, weights and disturbance estimate."""
    vid = vessel["vessel_id"]
    rev = await asyncio.to_thread(_latest, svc, vid)
    last = await asyncio.to_thread(svc.repo.latest_sample, vid)
    if last is None:
        raise HTTPException(409, f"vessel {vid!r} has sent no telemetry yet; a prediction starts from the latest sample")
    state = [last[k] for k in ("x", "y", "psi", "u", "v", "r")]
    job = {"revision": rev["body"], "state": state, "t_s": last["t"], "route": vessel["route"], "horizon": horizon}
    try:
        result = await asyncio.wrap_future(svc.worker.predict(job))
    except Exception as exc:  # noqa: BLE001 - this vessel's state, not the service, is at fault
        svc.metrics.inc("asv_twin_prediction_faults_total", vessel=vid)
        raise HTTPException(409, f"the twin of {vid!r} cannot predict from its current state: "
                                 f"{type(exc).__name__}: {exc}") from exc
    svc.metrics.inc("asv_twin_nmpc_solves_total", result.get("solves", 0))
    svc.metrics.inc("asv_twin_nmpc_solve_failures_total", result.get("solver_failures", 0))
    return {"vessel_id": vid, "revision": rev["revision"], "horizon": horizon, "dt_s": 1.0, **result}


# --- stream -----------------------------------------------------------------------------------
@router.websocket("/v1/vessels/{vessel_id}/stream")
async def stream(websocket: WebSocket, vessel_id: str) -> None:
    """A JSON message on every new revision (``type: twin``) and prediction (``type: prediction``).
    Token: ``Authorization: Bearer`` or ``?token=``; refused with close code 4401, 4403 or 4404.
    The client may send ``{"since": revision}`` to get the stored revisions after that one first."""
    svc: Services = websocket.app.state.services
    token = _bearer(websocket.headers.get("authorization")) or websocket.query_params.get("token")
    who = svc.tokens.identify(token)
    # accepted, then closed with an application code (4000 + the HTTP status): a browser's
    # WebSocket sees close codes, never the status of a refused handshake
    refusal = None
    if who is None:
        refusal = (4401, "missing or invalid token")
    elif not who.may_access(vessel_id):
        refusal = (4403, f"this token is not for vessel {vessel_id!r}")
    elif svc.directory.vessel(vessel_id) is None:
        refusal = (4404, f"vessel {vessel_id!r} is not registered")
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
            for r in rows:
                await websocket.send_json({"type": "twin", "revision": r["revision"], "updated_at": r["updated_at"],
                                           **twin_message(r["body"])})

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

