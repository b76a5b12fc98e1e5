"""AIS targets: reports of other ships in, their acknowledgement, a vessel's targets out."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.api.schemas.common import POSITION_SCHEMA, bounded, one_position


class TargetIn(BaseModel):
    """One report of another ship (an AIS target): where it was at ``t`` (the vessel's telemetry
    clock), its course and speed over ground; predicted at constant velocity from there."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=POSITION_SCHEMA)

    target_id: str = Field(..., pattern=r"^[A-Za-z0-9_.\-]{1,64}$", description="e.g. the MMSI")
    t: float = bounded("t")
    x: float = bounded("x", required=False)
    y: float = bounded("y", required=False)
    lat: float = bounded("lat", required=False)
    lon: float = bounded("lon", required=False)
    sog_mps: float = Field(..., ge=0.0, le=60.0, allow_inf_nan=False, description="speed over ground, m/s")
    cog_rad: float = Field(
        ...,
        ge=-2.0 * math.pi,
        le=2.0 * math.pi,
        allow_inf_nan=False,
        description="course over ground, rad from north, clockwise",
    )
    length_m: float = Field(10.0, gt=0.0, le=500.0, allow_inf_nan=False)
    name: str | None = Field(None, max_length=64)

    @model_validator(mode="after")
    def _position(self) -> TargetIn:
        one_position(self)
        return self


class TargetsIn(BaseModel):
    """Reports of other ships (1 to 1000)."""

    model_config = ConfigDict(extra="forbid")

    targets: list[TargetIn] = Field(..., min_length=1, max_length=1000)


class TargetsAck(BaseModel):
    """Target reports as stored."""

    accepted: int = Field(..., description="reports newer than the stored one of their target")
    stale: int = Field(..., description="reports not newer than the stored one (left as it was)")
    active: int = Field(..., description="targets the prediction now keeps clear of")


class TargetOut(BaseModel):
    """A vessel's target (the newest report of it), its age and whether it is still an obstacle."""

    target_id: str
    t: float
    x: float
    y: float
    lat: float | None = None
    lon: float | None = None
    sog_mps: float
    cog_rad: float
    length_m: float
    name: str | None
    age_s: float = Field(..., description="vessel time since the report")
    active: bool = Field(..., description="younger than the expiry (ASV_TWIN_TARGET_TTL_S)")


class TargetsOut(BaseModel):
    """A vessel's AIS targets, their ages counted to its latest sample."""

    vessel_id: str
    t_s: float | None = Field(..., description="the vessel time the ages count to (its latest sample)")
    ttl_s: float
    targets: list[TargetOut]
