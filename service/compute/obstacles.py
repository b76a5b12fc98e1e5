"""AIS targets of a vessel: stored reports -> the ships its NMPC keeps clear of.

A report says where a ship was at ``t`` (the vessel's telemetry clock, NED metres about the
vessel's origin) and its course and speed over ground; the ship is predicted at that constant
velocity (as twin_core.colav.TargetShip). A report older than the expiry ``ttl_s`` (vessel
time) no longer makes an obstacle: AIS class A reports every 2-10 s under way and every 3 min at
anchor, so the default 180 s drops a ship whose transmissions stopped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from service.store.records import TargetReport
from twin_core.colav import TargetShip


def ship_at(report: TargetReport, t_s: float) -> TargetShip:
    """The ship of a stored report, moved at its course and speed to vessel time ``t_s``."""
    velocity = (report.sog_mps * math.cos(report.cog_rad), report.sog_mps * math.sin(report.cog_rad))
    ship = TargetShip((report.x, report.y), velocity, report.length_m, report.target_id)
    return ship.advanced(t_s - report.t)


def is_active(report: TargetReport, t_s: float, ttl_s: float) -> bool:
    """Reported within ``ttl_s`` of ``t_s`` (either side: AIS and telemetry arrive separately)."""
    return abs(t_s - report.t) <= ttl_s


def active_ships(reports: Sequence[TargetReport], t_s: float, ttl_s: float) -> list[TargetShip]:
    """The ships (positions at ``t_s``) of the reports that have not expired."""
    return [ship_at(r, t_s) for r in reports if is_active(r, t_s, ttl_s)]
