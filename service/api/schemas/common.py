"""What the bodies of API v1 share: the limits of telemetry values, positions (x/y or lat/lon),
angles, refusals and pages."""

from __future__ import annotations

import math
from typing import Any, Literal, Protocol

from pydantic import BaseModel, Field

VESSEL_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"


#: accepted magnitudes of telemetry (beyond them a sample is an error, not a vessel)
LIMITS = {
    "t": (0.0, 1.0e10),  # s, vessel clock (0 = wherever the gateway starts counting, or unix time)
    "x": (-1.0e7, 1.0e7),  # m north of the vessel's origin
    "y": (-1.0e7, 1.0e7),  # m east
    "lat": (-90.0, 90.0),  # deg north (instead of x, y: needs the vessel's origin)
    "lon": (-180.0, 180.0),  # deg east
    "psi": (-2.0 * math.pi, 2.0 * math.pi),  # rad; wrapped to [-pi, pi) on the way in
    "u": (-10.0, 30.0),  # m/s
    "v": (-15.0, 15.0),  # m/s
    "r": (-3.0, 3.0),  # rad/s
    "tau_u": (-1.0e6, 1.0e6),  # N
    "tau_r": (-1.0e6, 1.0e6),  # N m
    # the optional sensor fields (twin_core.telemetry.SENSOR_FIELDS)
    "u_w": (-10.0, 30.0),  # m/s, surge relative to the water (a speed log)
    "v_w": (-15.0, 15.0),  # m/s, sway relative to the water (a two-axis log)
    "wind_speed_mps": (0.0, 80.0),  # m/s, apparent wind (an anemometer)
    "wind_angle_rad": (-2.0 * math.pi, 2.0 * math.pi),  # rad FROM off the bow; wrapped to [-pi, pi)
}


def bounded(name: str, required: bool = True, description: str | None = None) -> Any:
    """A float field within ``LIMITS[name]``, finite; optional ones default to None (an explicit null
    is still refused: the field is typed float)."""
    lo, hi = LIMITS[name]
    return Field(... if required else None, ge=lo, le=hi, allow_inf_nan=False, description=description)


def wrap_pi(v: float) -> float:
    """An angle [rad] wrapped to [-pi, pi)."""
    w = (v + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w  # (just below -pi the modulo rounds up to +pi)


#: in the JSON schema: a position is x and y, or lat and lon (never both)
POSITION_SCHEMA: dict[str, Any] = {"oneOf": [{"required": ["x", "y"]}, {"required": ["lat", "lon"]}]}


class Positioned(Protocol):
    """A body with a position: x and y (m), or lat and lon (deg)."""

    @property
    def x(self) -> float | None:
        """m north, or None."""

    @property
    def y(self) -> float | None:
        """m east, or None."""

    @property
    def lat(self) -> float | None:
        """deg north, or None."""

    @property
    def lon(self) -> float | None:
        """deg east, or None."""


def one_position(model: Positioned, prefix: str = "") -> None:
    """x and y, or lat and lon: one pair, whole. Messages start with the field they name (after
    ``prefix``, the path of ``model`` in its body: ``"state."``)."""
    xy = (model.x is not None, model.y is not None)
    geo = (model.lat is not None, model.lon is not None)
    if any(geo) and any(xy):
        raise ValueError(f"{prefix}{'lat' if geo[0] else 'lon'}: give x and y, or lat and lon, not both")
    if any(geo):
        if not all(geo):
            raise ValueError(f"{prefix}{'lon' if geo[0] else 'lat'}: Field required (lat and lon come together)")
        return
    if not all(xy):
        raise ValueError(f"{prefix}{'y' if xy[0] else 'x'}: Field required (a position is x and y, or lat and lon)")


class PositionOut(BaseModel):
    """Where the vessel was at ``t``: NED metres, heading, and lat/lon when it has an origin."""

    t: float
    x: float
    y: float
    psi: float
    lat: float | None = None
    lon: float | None = None


class ErrorItem(BaseModel):
    """One error of a 422: its pydantic location, the field it names, the reason and the error type."""

    loc: list[str | int]
    field: str
    msg: str
    type: str | None = None


class ErrorOut(BaseModel):
    """Every refusal (4xx, 503): ``message`` is ``"<field>: <reason>"``."""

    detail: str | list[ErrorItem]
    message: str
    field: str | None = None


class Page(BaseModel):
    """A page of a listing, oldest first; ``next_since`` continues it (null on the last page)."""

    items: list[dict[str, Any]]
    next_since: float | int | None


class HealthOut(BaseModel):
    """Liveness: the process answers (nothing about the vessels, the store or the solvers)."""

    status: Literal["ok"] = "ok"
