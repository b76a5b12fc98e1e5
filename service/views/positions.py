"""Positions out: NED metres about the vessel's origin, with latitude/longitude (twin_core.geodesy)
when the vessel has an origin (positions in: :mod:`service.api.positions`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from twin_core.geodesy import Origin, latlon_list, reexpress


def add_latlon(rows: list[dict[str, Any]], origin: Origin | None) -> list[dict[str, Any]]:
    """Rows (API bodies) with x/y (m) get lat/lon (deg) too, in place, when there is an origin."""
    if origin is not None and rows:
        for r, (lat, lon) in zip(rows, latlon_list([[r["x"], r["y"]] for r in rows], origin), strict=True):
            r["lat"], r["lon"] = lat, lon
    return rows


def latlon_of_states(states: Sequence[Sequence[float]], origin: Origin | None) -> list[list[float]] | None:
    """[[lat, lon], ...] of states whose first two entries are x, y; None without an origin."""
    return None if origin is None else latlon_list(states, origin)


def position_at(t: float, x: float, y: float, psi: float, origin: Origin | None) -> dict[str, Any]:
    """A position as a revision stores it: about ``origin`` (kept with it), with lat/lon when
    there is one, so that serving it needs no conversion while the origin stays."""
    position = {"t": t, "x": x, "y": y, "psi": psi, "origin": origin.to_dict() if origin is not None else None}
    return add_latlon([position], origin)[0]


def position_out(position: dict[str, Any] | None, current: Origin | None) -> dict[str, Any] | None:
    """A revision's position (x, y about the origin it was computed with, ``origin``) in the
    vessel's current frame, with lat/lon."""
    if position is None:
        return None
    then = Origin.from_dict(position.get("origin"))
    if then == current and (current is None or "lat" in position):  # as stored: converted when published
        return {k: position[k] for k in ("t", "x", "y", "psi", "lat", "lon") if k in position}
    x, y = position["x"], position["y"]
    if then is not None and current is not None:  # the origin moved since
        nx, ny = reexpress(x, y, then, current)
        x, y = float(nx), float(ny)
    out = {"t": position["t"], "x": x, "y": y, "psi": position["psi"]}
    return add_latlon([out], current)[0]
