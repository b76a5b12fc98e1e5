"""The OpenAPI document of the service: the bearer token as a security scheme (not as a header
parameter of every operation), and the telemetry body's models, which its route declares by hand
(it parses the body itself, on the hot path)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from service.api.schemas.common import ErrorOut
from service.api.schemas.telemetry import TelemetryBatch

#: every refusal has the ErrorOut body; a 422 or 4xx names the field in ``message``
ERRORS: dict[int | str, dict[str, Any]] = {
    "4XX": {
        "model": ErrorOut,
        "description": "refused: `message` is `<field>: <reason>` (401 no or a wrong token, "
        "403 not this token's vessel, 404 unknown, 409 not possible in the vessel's state now "
        "(no telemetry yet, a twin that cannot predict or replay), 422 invalid, "
        "429 rate limited, with Retry-After)",
    },
}

#: the paths anyone may call without a token
PUBLIC_PATHS = ("/healthz", "/readyz")


def telemetry_body_schema() -> dict[str, Any]:
    """The JSON schema of a telemetry batch, its models referenced under components/schemas."""
    schema = TelemetryBatch.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)
    return schema


def service_openapi(app: FastAPI) -> Callable[[], dict[str, Any]]:
    """The ``app.openapi`` of the service (the document built once, on first use)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            schema.setdefault("components", {}).setdefault("securitySchemes", {})["bearer"] = {
                "type": "http",
                "scheme": "bearer",
                "description": "the admin token, a vessel's gateway token or a read-only token",
            }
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
                    if path not in PUBLIC_PATHS:
                        op["security"] = [{"bearer": []}]
            app.openapi_schema = schema
        return app.openapi_schema

    return openapi
