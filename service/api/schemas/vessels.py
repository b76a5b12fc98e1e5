"""Vessels: registration, the origin of the NED frame, the route, and a vessel as served."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from service.api.schemas.common import VESSEL_ID_PATTERN
from twin_core.vessel import PARAM_NAMES


class OriginIn(BaseModel):
    """The geodetic point of the vessel's NED origin (WGS84, on the sea surface)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    lat: float = Field(..., ge=-90.0, le=90.0, allow_inf_nan=False, description="deg north")
    lon: float = Field(..., ge=-180.0, le=180.0, allow_inf_nan=False, description="deg east")


class VesselCreate(BaseModel):
    """A vessel to register: its id, a name, the model (Telemetron) with overrides, an origin."""

    model_config = ConfigDict(extra="forbid")

    vessel_id: str = Field(..., pattern=VESSEL_ID_PATTERN)
    name: str | None = Field(None, max_length=200)
    model: Literal["telemetron"] = "telemetron"
    #: where the vessel's NED frame is on the Earth; without it, positions are x/y only
    origin: OriginIn | None = None
    #: overrides of the Telemetron values, by PARAM_NAMES
    params: dict[str, float] | None = None

    @field_validator("params")
    @classmethod
    def _param_names(cls, v: dict[str, float] | None) -> dict[str, float] | None:
        if v is None:
            return v
        unknown = sorted(set(v) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; names are {list(PARAM_NAMES)}")
        bad = [k for k, x in v.items() if not math.isfinite(x)]
        if bad:
            raise ValueError(f"parameter(s) {bad} must be finite")
        return v


class RouteIn(BaseModel):
    """Waypoints in NED metres (``waypoints``: [x north, y east]) or, for a vessel with an origin,
    in degrees (``waypoints_latlon``: [lat, lon]); one speed per leg."""

    model_config = ConfigDict(extra="forbid")

    waypoints: list[tuple[float, float]] | None = Field(None, min_length=2, max_length=1000)
    waypoints_latlon: list[tuple[float, float]] | None = Field(None, min_length=2, max_length=1000)
    speeds: list[float] = Field(..., min_length=1, max_length=999)

    @model_validator(mode="after")
    def _shape(self) -> RouteIn:
        if (self.waypoints is None) == (self.waypoints_latlon is None):
            raise ValueError("waypoints: give waypoints ([x, y] m) or waypoints_latlon ([lat, lon] deg), one of them")
        points = self.waypoints if self.waypoints is not None else self.waypoints_latlon
        assert points is not None  # (one of the two, just checked)
        if len(self.speeds) != len(points) - 1:
            raise ValueError(f"speeds: need one speed per leg ({len(points) - 1}), got {len(self.speeds)}")
        for i, (a, b) in enumerate(points):
            if self.waypoints is not None and not (
                math.isfinite(a) and math.isfinite(b) and max(abs(a), abs(b)) <= 1.0e7
            ):
                raise ValueError(f"waypoints[{i}]: coordinates must be finite metres within 1e7")
            if self.waypoints_latlon is not None and not (abs(a) <= 90.0 and abs(b) <= 180.0):  # (NaN fails too)
                raise ValueError(f"waypoints_latlon[{i}]: must be [lat, lon] with |lat| <= 90 and |lon| <= 180 deg")
        for i, v in enumerate(self.speeds):
            if not (math.isfinite(v) and 0.0 < v <= 30.0):
                raise ValueError(f"speeds[{i}]: must be in (0, 30] m/s, got {v}")
        return self


class VesselOut(BaseModel):
    """A registered vessel: its model (``params`` by name), route, origin, when it was registered
    (unix s), the telemetry stored (count, newest ``t``) and its latest revision's number."""

    vessel_id: str
    name: str | None
    model: str
    params: dict[str, float]
    route: dict[str, Any] | None
    origin: dict[str, float] | None = Field(None, description="{lat, lon} of the NED origin, deg")
    created_at: float
    telemetry_count: int
    last_t: float | None
    revision: int | None


class VesselCreated(VesselOut):
    """A newly registered vessel, with its gateway token (shown once)."""

    gateway_token: str = Field(..., description="shown once; stored hashed")
