"""Positions in and out of the API: NED metres about the vessel's origin, and latitude/longitude
(twin_core.geodesy) for a vessel that has an origin."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from service.errors import FieldError
from twin_core.geodesy import Origin, geodetic_to_ned, ned_to_geodetic, reexpress


def origin_of(vessel: dict[str, Any]) -> Origin | None:
    return Origin.from_dict(vessel.get("origin"))


def ned_positions(items: Sequence[Any], origin: Origin | None, collection: str, vessel_id: str) -> tuple[list[float], list[float]]:
    """The (x, y) of each item (a Sample or TargetIn): its own x/y, or its lat/lon converted
    about ``origin`` (refused, naming the first such item, when the vessel has none)."""
    x = [it.x for it in items]
    y = [it.y for it in items]
    geo = [i for i, it in enumerate(items) if it.x is None]
    if geo:
        if origin is None:
            raise FieldError(422, f"{collection}[{geo[0]}].lat",
                             f"vessel {vessel_id!r} has no origin, so lat/lon cannot be placed in its frame: register it "
                             f"with an origin or PUT /v1/vessels/{vessel_id}/origin first, or send x/y")
        n, e = geodetic_to_ned([items[i].lat for i in geo], [items[i].lon for i in geo], origin)
        for i, a, b in zip(geo, np.atleast_1d(n), np.atleast_1d(e)):
            x[i], y[i] = float(a), float(b)
    return x, y


def add_latlon(rows: list[dict[str, Any]], origin: Origin | None) -> list[dict[str, Any]]:
    """Rows with x/y get lat/lon (deg) too, in place, when there is an origin."""
    if origin is not None and rows:
        lat, lon = ned_to_geodetic([r["x"] for r in rows], [r["y"] for r in rows], origin)
        for r, a, b in zip(rows, np.atleast_1d(lat), np.atleast_1d(lon)):
            r["lat"], r["lon"] = float(a), float(b)
    return rows


def latlon_of_states(states: Sequence[Sequence[float]], origin: Origin | None) -> list[list[float]] | None:
    """[[lat, lon], ...] of states whose first two entries are x, y; None without an origin."""
    if origin is None:
        return None
    p = np.asarray(states, float).reshape(len(states), -1)
    lat, lon = ned_to_geodetic(p[:, 0], p[:, 1], origin)
    return np.stack([np.atleast_1d(lat), np.atleast_1d(lon)], axis=1).tolist()


def position_out(position: dict[str, Any] | None, current: Origin | None) -> dict[str, Any] | None:
    """A revision's position (x, y about the origin it was computed with, ``origin``) in the
    vessel's current frame, with lat/lon."""
    if position is None:
        return None
    then = Origin.from_dict(position.get("origin"))
    x, y = position["x"], position["y"]
    if then is not None and current is not None and then != current:
        nx, ny = reexpress(x, y, then, current)
        x, y = float(nx), float(ny)
    out = {"t": position["t"], "x": x, "y": y, "psi": position["psi"]}
    return add_latlon([out], current)[0]
