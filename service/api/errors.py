"""Refusals: the one refusal type of the API (an HTTP status that names the part of the request at
fault) and the handlers that give every refusal the ErrorOut body, ``{"detail", "message",
"field"}`` with ``message`` as ``"<field>: <reason>"`` (a 422 lists its errors in ``detail``)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

#: errors listed in a 422 (a batch of 10,000 bad samples would otherwise answer megabytes)
MAX_ERRORS_LISTED = 20
#: a check of ours across fields (a ValueError) starts its message with the field it is about:
#: ``speeds``, ``waypoints[3]``, ``samples[2].t`` (about the body), ``lat`` (about one sample)
_NAMED_MESSAGE = re.compile(r"^([a-z_]+(?:\[\d+\])?(?:\.[a-z_]+)?): (.*)$", re.S)


class FieldError(HTTPException):
    """An HTTP refusal that names the part of the request at fault (``field``)."""

    def __init__(self, status: int, field: str, reason: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(status, reason, headers=headers)
        self.field = field


def format_loc(loc: Sequence[Any]) -> str:
    """('body', 'samples', 3, 'u') -> 'samples[3].u'."""
    parts = list(loc[1:] if loc and loc[0] in ("body", "query", "path", "header") else loc)
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "body"


def name_error(e: dict[str, Any]) -> tuple[str, str]:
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


async def validation_refusal(request: Request, exc: Exception) -> JSONResponse:
    """The 422 of an invalid request: up to MAX_ERRORS_LISTED errors (``loc``, ``field``,
    ``msg``, ``type``) in ``detail``, the first five in ``message``, the first's ``field``."""
    assert isinstance(exc, RequestValidationError)  # (registered for that type only)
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


async def http_refusal(request: Request, exc: Exception) -> JSONResponse:
    """Any other refusal: a FieldError's field, or ``path`` for a path under /v1/vessels/ that no
    route matches (a vessel id with a '/' in it); the exception's headers kept."""
    assert isinstance(exc, StarletteHTTPException)  # (registered for that type only)
    field = getattr(exc, "field", None)
    detail = str(exc.detail)
    if field is None and exc.status_code in (404, 405) and request.url.path.startswith("/v1/vessels/"):
        # no route matched: a vessel id with a '/' in it, or a path that does not exist
        field = "path"
        detail = (
            f"{request.method} {request.url.path[:200]!r} is not an endpoint ({exc.detail}); vessel ids "
            "are 1-64 of A-Z a-z 0-9 _ . - and cannot hold '/'"
        )
    return refusal_response(exc.status_code, field, detail, getattr(exc, "headers", None))


def refusal_response(
    status: int, field: str | None, detail: str, headers: dict[str, str] | None = None
) -> JSONResponse:
    """The body every refusal has: ``{"detail", "message": "<field>: <detail>", "field"}``."""
    message = f"{field}: {detail}" if field else detail
    return JSONResponse(
        status_code=status, content={"detail": detail, "message": message, "field": field}, headers=headers
    )


def error_response(exc: FieldError) -> JSONResponse:
    """A FieldError as :func:`http_refusal` answers it (for code outside the routes: middleware)."""
    return refusal_response(exc.status_code, exc.field, str(exc.detail), dict(exc.headers or {}))


def add_refusal_handlers(app: FastAPI) -> None:
    """Register :func:`validation_refusal` and :func:`http_refusal` on ``app``."""
    app.add_exception_handler(RequestValidationError, validation_refusal)
    app.add_exception_handler(StarletteHTTPException, http_refusal)
