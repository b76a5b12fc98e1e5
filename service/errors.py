"""The one refusal type of the API: an HTTP status that names the part of the request at fault."""

from __future__ import annotations

from fastapi import HTTPException


class FieldError(HTTPException):
    """An HTTP refusal that names the part of the request at fault (``field``)."""

    def __init__(self, status: int, field: str, reason: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(status, reason, headers=headers)
        self.field = field
