"""The FastAPI application: ``service.app:app`` (settings from the environment), or
:func:`create_app` with explicit settings."""

from __future__ import annotations

import asyncio
import logging
import re
import secrets
import time
from contextlib import asynccontextmanager
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.auth import TokenBook
from service.db import make_engine
from service.directory import VesselDirectory
from service.ingest import TelemetryWriter
from service.metrics import Metrics
from service.ratelimit import RateLimiter
from service.repository import Repository
from service.rerun_sink import RerunSink
from service.settings import Settings
from service.stream import StreamHub
from service.worker import TwinWorker

log = logging.getLogger("asv_twin")


@dataclass
class Services:
    settings: Settings
    repo: Repository
    directory: VesselDirectory
    writer: TelemetryWriter
    tokens: TokenBook
    rate_limit: RateLimiter
    auth_failures: RateLimiter
    metrics: Metrics
    hub: StreamHub
    worker: TwinWorker
    rerun: RerunSink
    #: per vessel, held while lat/lon is converted with its origin and stored, or the origin changes
    origin_locks: dict[str, asyncio.Lock] = dataclass_field(default_factory=dict)


class BodyTooLarge(Exception):
    pass


class ObserveMiddleware:
    """Plain ASGI (a BaseHTTPMiddleware costs a task and a stream per request): refuses bodies
    over the limit with 413 (declared or streamed), counts requests by route template and status."""

    def __init__(self, app, settings: Settings) -> None:
        self.app = app
        self.settings = settings

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        limit = self.settings.max_body_bytes
        state = {"status": 500, "started": False, "received": 0}

        async def limited_receive():
            message = await receive()
            if message["type"] == "http.request":
                state["received"] += len(message.get("body", b""))
                if state["received"] > limit:
                    raise BodyTooLarge
            return message

        async def observed_send(message) -> None:
            if message["type"] == "http.response.start":
                state["status"] = message["status"]
                state["started"] = True
            await send(message)

        length = dict(scope.get("headers") or ()).get(b"content-length", b"")
        try:
            if length.isdigit() and int(length) > limit:
                raise BodyTooLarge
            await self.app(scope, limited_receive, observed_send)
        except BodyTooLarge:
            if not state["started"]:
                response = JSONResponse(
                    status_code=413,
                    content={
                        "detail": f"request body over {limit} bytes",
                        "field": "body",
                        "message": f"body: request body too large (limit {limit} bytes)",
                    },
                )
                await response(scope, receive, observed_send)
        app_state = scope.get("app").state if scope.get("app") is not None else None
        services = getattr(app_state, "services", None)
        if services is not None:
            route = scope.get("route")
            m = services.metrics
            m.inc(
                "asv_twin_http_requests_total",
                method=scope["method"],
                route=getattr(route, "path", "unmatched"),
                status=str(state["status"]),
            )
            m.inc("asv_twin_http_request_seconds_sum", time.perf_counter() - started)
            m.inc("asv_twin_http_request_seconds_count")


def _admin_token(settings: Settings) -> str:
    if settings.admin_token:
        return settings.admin_token
    path = Path(settings.data_dir) / "admin_token"
    if path.exists():
        return path.read_text().strip()
    token = "adm_" + secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.touch(mode=0o600)
    path.write_text(token + "\n")
    log.warning("no ASV_TWIN_ADMIN_TOKEN set: generated one in %s", path)
    return token


#: errors listed in a 422 (a batch of 10,000 bad samples would otherwise answer megabytes)
MAX_ERRORS_LISTED = 20
#: a check of ours across fields (a ValueError) starts its message with the field it is about:
#: ``speeds``, ``waypoints[3]``, ``samples[2].t`` (about the body), ``lat`` (about one sample)
_NAMED_MESSAGE = re.compile(r"^([a-z_]+(?:\[\d+\])?(?:\.[a-z_]+)?): (.*)$", re.S)


def format_loc(loc) -> str:
    """('body', 'samples', 3, 'u') -> 'samples[3].u'."""
    parts = list(loc[1:] if loc and loc[0] in ("body", "query", "path", "header") else loc)
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "body"


def name_error(e: dict) -> tuple[str, str]:
    """(field, reason) of one pydantic error: its location, or the sample or field that a check
    across fields names at the start of its message."""
    msg = str(e.get("msg", ""))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    field = format_loc(e.get("loc", ()))
    named = _NAMED_MESSAGE.match(msg) if e.get("type") == "value_error" else None
    if named and field == "body":  # a whole-body check (a batch's t order, a route's shape)
        return named.group(1), named.group(2)
    if named and field.endswith("]") and re.fullmatch(r"[a-z_]+", named.group(1)):  # one item's fields
        return f"{field}.{named.group(1)}", named.group(2)
    return field, msg


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        Path(settings.data_dir).mkdir(parents=True, exist_ok=True)
        engine = make_engine(
            settings.sqlalchemy_url(),
            settings.sqlite_synchronous,
            settings.sqlite_busy_timeout_s,
            settings.sqlite_max_bytes,
        )
        repo = Repository(engine)

        metrics = Metrics()
        hub = StreamHub(asyncio.get_running_loop(), metrics, settings.stream_queue_size)
        rerun = RerunSink(settings.rerun, settings.data_dir, metrics, settings.rerun_grpc_port)
        directory = VesselDirectory(repo)
        writer = TelemetryWriter(repo)
        worker = TwinWorker(settings, repo, metrics, hub, rerun, directory, writer)
        app.state.services = Services(
            settings,
            repo,
            directory,
            writer,
            TokenBook(_admin_token(settings), repo.token_owner),
            RateLimiter(settings.rate_limit_per_s, settings.rate_limit_burst),
            RateLimiter(settings.auth_failures_per_s, settings.auth_failures_burst),
            metrics,
            hub,
            worker,
            rerun,
        )
        for v in repo.list_vessels():
            if v["route"]:
                rerun.submit(v["vessel_id"], "route", {**v["route"], "origin": v.get("origin")})
        worker.start()
        log.info("asv-twin service up: store %s, rerun %s", settings.sqlalchemy_url(), settings.rerun)
        try:
            yield
        finally:
            worker.close()
            writer.close()
            rerun.close()
            engine.dispose()

    app = FastAPI(
        title="asv-twin",
        version="1.0",
        lifespan=lifespan,
        description="Digital twin service for autonomous surface vessels: telemetry in; the live model, "
        "recommended NMPC weights and predicted trajectories out.",
    )

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = []
        all_errors = exc.errors()
        for e in all_errors[:MAX_ERRORS_LISTED]:
            field, msg = name_error(e)
            errors.append({"loc": list(e.get("loc", ())), "field": field, "msg": msg, "type": e.get("type")})
        message = "; ".join(f"{e['field']}: {e['msg']}" for e in errors[:5])
        if len(all_errors) > len(errors):
            message += f" (and {len(all_errors) - len(errors)} more errors)"
        return JSONResponse(
            status_code=422,
            content={"detail": errors, "message": message, "field": errors[0]["field"] if errors else None},
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        field = getattr(exc, "field", None)
        detail = str(exc.detail)
        if field is None and exc.status_code in (404, 405) and request.url.path.startswith("/v1/vessels/"):
            # no route matched: a vessel id with a '/' in it, or a path that does not exist
            field = "path"
            detail = (
                f"{request.method} {request.url.path[:200]!r} is not an endpoint ({exc.detail}); vessel ids "
                "are 1-64 of A-Z a-z 0-9 _ . - and cannot hold '/'"
            )
        message = f"{field}: {detail}" if field else detail
        return JSONResponse(
            status_code=exc.status_code,
            content={"detail": detail, "message": message, "field": field},
            headers=getattr(exc, "headers", None),
        )

    def openapi() -> dict:
        # the bearer token as a security scheme (not as a header parameter of each operation)
        if app.openapi_schema is None:
            from fastapi.openapi.utils import get_openapi

            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            schema.setdefault("components", {}).setdefault("securitySchemes", {})["bearer"] = {
                "type": "http",
                "scheme": "bearer",
                "description": "the admin token, a vessel's gateway token or a read-only token",
            }
            # the telemetry body is declared by hand (its route parses the body itself): its models
            from service.schemas import TelemetryBatch

            batch = TelemetryBatch.model_json_schema(ref_template="#/components/schemas/{model}")
            schema["components"].setdefault("schemas", {}).update(batch.get("$defs", {}))
            for path, item in schema["paths"].items():
                for op in item.values():
                    params = [
                        p
                        for p in op.get("parameters", [])
                        if not (p["in"] == "header" and p["name"].lower() == "authorization")
                    ]
                    if params:
                        op["parameters"] = params
                    else:
                        op.pop("parameters", None)
                    if path != "/healthz":
                        op["security"] = [{"bearer": []}]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    app.add_middleware(ObserveMiddleware, settings=settings)

    from service.api import router

    app.include_router(router)
    return app


def __getattr__(name: str):
    # ``service.app:app`` for uvicorn, built on first access so that importing this module
    # (tests, create_app with explicit settings) reads no environment
    if name == "app":
        global app
        app = create_app()
        return app
    raise AttributeError(name)
