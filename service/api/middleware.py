"""The service's ASGI middleware: the body size limit, shedding costly requests before the replica
is ready or while their slots are all taken, and the request metrics."""

from __future__ import annotations

import time
from typing import Any

from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.errors import FieldError, error_response
from service.api.request_slots import costly_kind
from service.settings import Settings


class BodyTooLarge(Exception):
    """A request body over ``ASV_TWIN_MAX_BODY_BYTES`` (declared or as received)."""


class ObserveMiddleware:
    """Plain ASGI (a BaseHTTPMiddleware costs a task and a stream per request): refuses bodies
    over the limit with 413 naming ``body`` (declared in Content-Length, or streamed), counts
    requests by route template and status (``asv_twin_http_requests_total``) and their time."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.settings = settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Handle one connection scope (HTTP is observed; WebSocket and lifespan pass through)."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        limit = self.settings.max_body_bytes
        state: dict[str, Any] = {"status": 500, "started": False, "received": 0}

        async def limited_receive() -> Message:
            message = await receive()
            if message["type"] == "http.request":
                state["received"] += len(message.get("body", b""))
                if state["received"] > limit:
                    raise BodyTooLarge
            return message

        async def observed_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                state["status"] = message["status"]
                state["started"] = True
            await send(message)

        length = dict(scope.get("headers") or ()).get(b"content-length", b"")
        app = scope.get("app")
        services = getattr(app.state, "services", None) if app is not None else None
        kind = costly_kind(scope["method"], scope["path"])
        try:
            refusal = None
            if kind is not None and services is not None:
                # (before the body is read or the token checked: a flood costs as little as it can)
                if not services.worker.readiness.ready:
                    readiness = services.worker.readiness
                    refusal = FieldError(503, kind, readiness.not_ready_reason(), headers=readiness.retry_after())
                elif services.request_slots.full:
                    refusal = services.request_slots.busy(kind)
            if refusal is not None:
                await error_response(refusal)(scope, receive, observed_send)
            else:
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
