"""The FastAPI application: ``service.app:app`` (settings from the environment), or
:func:`create_app` with explicit settings. This module only assembles: the container and the
dependencies are in :mod:`service.api.deps`, the routes in :mod:`service.api.routes`, the refusal
handlers in :mod:`service.api.errors`, the OpenAPI document in :mod:`service.api.openapi`, the
middleware in :mod:`service.api.middleware`."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from service.api import log_redaction
from service.api.deps import Services, admin_token
from service.api.errors import add_refusal_handlers
from service.api.middleware import ObserveMiddleware
from service.api.openapi import service_openapi
from service.api.routes import ops, simulate, stream, targets, telemetry, tokens, twin, vessels
from service.settings import Settings

DESCRIPTION = (
    "Digital twin service for autonomous surface vessels: telemetry in; the live model, "
    "recommended NMPC weights and predicted trajectories out."
)


def create_app(settings: Settings | None = None, worker_processes: bool = True) -> FastAPI:
    """The service's app with ``settings`` (default: from the environment). Its container
    (``app.state.services``) is built when the app starts and closed when it stops;
    ``worker_processes=False`` runs the online twin on a thread of this process instead of a
    pool of worker processes (the in-process tests)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # before anything logs: no token in any log record (uvicorn's access log among them)
        log_redaction.install([admin_token(settings)])
        services = Services.start(settings, asyncio.get_running_loop(), worker_processes=worker_processes)
        app.state.services = services
        try:
            yield
        finally:
            services.close()

    app = FastAPI(title="asv-twin", version="1.0", lifespan=lifespan, description=DESCRIPTION)
    add_refusal_handlers(app)
    app.openapi = service_openapi(app)  # type: ignore[method-assign]  # FastAPI's documented way to customise it
    app.add_middleware(ObserveMiddleware, settings=settings)
    for module in (ops, vessels, tokens, telemetry, twin, simulate, targets, stream):
        app.include_router(module.router)
    return app


#: the app of ``uvicorn service.app:app`` (made on first access, by :func:`__getattr__`)
app: FastAPI


def __getattr__(name: str) -> FastAPI:
    # ``service.app:app`` for uvicorn, built on first access so that importing this module
    # (tests, create_app with explicit settings) reads no environment
    if name == "app":
        global app
        app = create_app()
        return app
    raise AttributeError(name)
