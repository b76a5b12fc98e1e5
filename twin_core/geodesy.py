"""Latitude/longitude <-> the vessel's local NED plane (pymap3d, WGS84).

Every vessel model, route and prediction is in a local north-east-down frame whose origin is a
point on the WGS84 ellipsoid (height 0: the sea surface). ``x`` is metres north, ``y`` metres east,
as everywhere in twin_core. Latitudes and longitudes are degrees (north and east positive).
The conversion is the exact ellipsoidal one (geodetic -> ECEF -> local NED), not a flat-earth
approximation: it holds to millimetres at the ranges a vessel's frame is used for (tens of km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymap3d

LAT_LIMIT_DEG = 90.0
LON_LIMIT_DEG = 180.0


@dataclass(frozen=True)
class Origin:
    """The geodetic point of a vessel's NED origin."""

    lat_deg: float
    lon_deg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and abs(self.lat_deg) <= LAT_LIMIT_DEG):
            raise ValueError(f"lat must be a finite latitude in [-90, 90] deg, got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and abs(self.lon_deg) <= LON_LIMIT_DEG):
            raise ValueError(f"lon must be a finite longitude in [-180, 180] deg, got {self.lon_deg}")

    def to_dict(self) -> dict[str, float]:
        return {"lat": self.lat_deg, "lon": self.lon_deg}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Origin | None:
        if data is None:
            return None
        return cls(float(data["lat"]), float(data["lon"]))


def geodetic_to_ned(lat_deg: Any, lon_deg: Any, origin: Origin) -> tuple[np.ndarray, np.ndarray]:
    """Latitudes/longitudes (scalars or arrays, deg) -> (north x, east y) in metres from ``origin``."""
    n, e, _d = pymap3d.geodetic2ned(
        np.asarray(lat_deg, float), np.asarray(lon_deg, float), 0.0, origin.lat_deg, origin.lon_deg, 0.0
    )
    return np.asarray(n, float), np.asarray(e, float)


def ned_to_geodetic(x_m: Any, y_m: Any, origin: Origin) -> tuple[np.ndarray, np.ndarray]:
    """(north x, east y) metres from ``origin`` (scalars or arrays) -> (lat, lon) in degrees, on the
    sea surface (the down offset of the tangent plane at range is taken back to height 0)."""
    x = np.asarray(x_m, float)
    y = np.asarray(y_m, float)
    # the tangent plane drops below the sea surface with range (about 7.8 cm at 1 km): find the down
    # offset d at which (x, y, d) lies on the ellipsoid (height 0), so that geodetic_to_ned gives
    # back exactly (x, y)
    d = np.zeros_like(x + y)
    for _ in range(3):
        lat, lon, _h = pymap3d.ned2geodetic(x, y, d, origin.lat_deg, origin.lon_deg, 0.0)
        _n, _e, d = pymap3d.geodetic2ned(lat, lon, 0.0, origin.lat_deg, origin.lon_deg, 0.0)
    lat, lon, _h = pymap3d.ned2geodetic(x, y, d, origin.lat_deg, origin.lon_deg, 0.0)
    return np.asarray(lat, float), np.asarray(lon, float)


def reexpress(x_m: Any, y_m: Any, old: Origin, new: Origin) -> tuple[np.ndarray, np.ndarray]:
    """NED positions about ``old`` -> the same points on the water, NED about ``new``."""
    lat, lon = ned_to_geodetic(x_m, y_m, old)
    return geodetic_to_ned(lat, lon, new)


def latlon_list(points_ne: Any, origin: Origin) -> list[list[float]]:
    """``[[x, y], ...]`` (or the first two columns of states) -> ``[[lat, lon], ...]``."""
    p = np.atleast_2d(np.asarray(points_ne, float))
    if p.size == 0:
        return []
    lat, lon = ned_to_geodetic(p[:, 0], p[:, 1], origin)
    out: list[list[float]] = np.stack([lat, lon], axis=1).tolist()
    return out
