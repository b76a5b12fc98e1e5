"""Tokens: a vessel's gateway token (rotated) and read-only tokens (issued, listed)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from service.api.schemas.common import VESSEL_ID_PATTERN


class ReadTokenCreate(BaseModel):
    """A read-only token to issue: for ``vessel_id``, or for the fleet (absent or null)."""

    model_config = ConfigDict(extra="forbid")

    #: the vessel the token may read; absent or null: every vessel (and /metrics)
    vessel_id: str | None = Field(None, pattern=VESSEL_ID_PATTERN)
    label: str | None = Field(None, max_length=200)


class ReadTokenOut(BaseModel):
    """A read-only token as listed (never the token itself); ``created_at`` unix time, s."""

    token_id: str
    vessel_id: str | None
    label: str | None
    created_at: float


class ReadTokenCreated(ReadTokenOut):
    """A newly issued read-only token, with the token (shown once)."""

    token: str = Field(..., description="shown once; stored hashed")


class GatewayTokenOut(BaseModel):
    """A vessel's new gateway token."""

    vessel_id: str
    gateway_token: str = Field(..., description="the new token, shown once; the old one no longer works")
