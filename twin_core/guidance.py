"""Routes and line-of-sight (LOS) guidance: psi_des, u_des, cross-track error, waypoint events.

The cross-track error epsilon (m) is signed: positive when the vessel is to the starboard
(right) of the active leg, looking along it. LOS: ``psi_des = alpha_k - atan(epsilon / Delta)``
with the leg's course alpha_k and the lookahead distance Delta (m). With crab compensation the
sideslip angle ``beta = atan2(v, u)`` is subtracted, so that the course over ground, not the
heading, points along the LOS vector (a vessel set sideways by current or wind still converges).
The sideslip is low-pass filtered (time constant ``crab_time_constant_s``): a steady set by
current or wind passes, the transient sway of a turn does not (fed back unfiltered, it excites
a heading oscillation).

Waypoint events, as the reward of eq. (14)-(15) needs them:
- *reached*: the vessel comes within the acceptance radius of the active leg's end waypoint;
- *passed*: its along-track distance goes beyond the leg's end without having reached it.
Either switches to the next leg. The goal is the last waypoint reached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.vessel import wrap_angle


@dataclass(frozen=True)
class Route:
    """Waypoints (NED m) and one desired surge speed (m/s) per leg."""

    waypoints: tuple[tuple[float, float], ...]
    speeds: tuple[float, ...]

    def __post_init__(self) -> None:
        wps = tuple((float(a), float(b)) for a, b in self.waypoints)
        speeds = tuple(float(s) for s in self.speeds)
        if len(wps) < 2:
            raise ValueError(f"a route needs at least 2 waypoints, got {len(wps)}")
        if len(speeds) != len(wps) - 1:
            raise ValueError(f"a route needs one speed per leg: {len(wps) - 1} legs, got {len(speeds)} speeds")
        for i, (x, y) in enumerate(wps):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"waypoint {i} must be finite, got {(x, y)}")
        for i in range(len(wps) - 1):
            if math.hypot(wps[i + 1][0] - wps[i][0], wps[i + 1][1] - wps[i][1]) < 1.0:
                raise ValueError(f"leg {i} is shorter than 1 m (waypoints {i} and {i + 1} coincide)")
        for i, s in enumerate(speeds):
            if not (math.isfinite(s) and s > 0.0):
                raise ValueError(f"speed of leg {i} must be positive, got {s}")
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "speeds", speeds)

    @property
    def n_legs(self) -> int:
        return len(self.speeds)

    def leg(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.waypoints[i]), np.array(self.waypoints[i + 1])

    def leg_course_rad(self, i: int) -> float:
        a, b = self.leg(i)
        return math.atan2(b[1] - a[1], b[0] - a[0])

    def leg_lengths_m(self) -> list[float]:
        w = self.waypoints
        return [math.hypot(w[i + 1][0] - w[i][0], w[i + 1][1] - w[i][1]) for i in range(self.n_legs)]

    def length_m(self) -> float:
        return float(sum(self.leg_lengths_m()))

    def nominal_duration_s(self) -> float:
        return float(sum(length / speed for length, speed in zip(self.leg_lengths_m(), self.speeds, strict=True)))

    def to_dict(self) -> dict[str, Any]:
        return {"waypoints": [list(w) for w in self.waypoints], "speeds": list(self.speeds)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Route:
        return cls(waypoints=tuple(tuple(w) for w in data["waypoints"]), speeds=tuple(data["speeds"]))


@dataclass(frozen=True)
class LOSConfig:
    lookahead_m: float = 40.0
    acceptance_radius_m: float = 15.0
    crab_compensation: bool = True
    crab_min_speed_mps: float = 0.5
    crab_time_constant_s: float = 20.0

    def __post_init__(self) -> None:
        if not self.lookahead_m > 0.0:
            raise ValueError(f"lookahead_m must be positive, got {self.lookahead_m}")
        if not self.acceptance_radius_m > 0.0:
            raise ValueError(f"acceptance_radius_m must be positive, got {self.acceptance_radius_m}")


@dataclass(frozen=True)
class WaypointEvent:
    kind: str  # "reached" | "passed"
    waypoint_index: int
    cte_m: float


@dataclass
class GuidanceOutput:
    psi_des_rad: float
    u_des_mps: float
    cte_m: float
    along_track_m: float
    leg_index: int
    events: list[WaypointEvent] = field(default_factory=list)
    goal_reached: bool = False
    finished: bool = False


def cross_track(point: Vector, a: Vector, b: Vector) -> tuple[float, float]:
    """(along-track s, signed cross-track epsilon) of a point relative to the leg a -> b."""
    alpha = math.atan2(b[1] - a[1], b[0] - a[0])
    dx, dy = point[0] - a[0], point[1] - a[1]
    s = dx * math.cos(alpha) + dy * math.sin(alpha)
    e = -dx * math.sin(alpha) + dy * math.cos(alpha)
    return s, e


class LOSGuidance:
    """Stateful LOS guidance along a route (the active leg advances on reached/passed events)."""

    def __init__(self, route: Route, config: LOSConfig | None = None) -> None:
        self.route = route
        self.config = config or LOSConfig()
        self.reset()

    def reset(self) -> None:
        self.leg_index = 0
        self.finished = False
        self.goal_reached = False
        self.waypoints_reached = 0
        self.waypoints_passed = 0
        self.crab_angle_rad = 0.0

    def _leg_geometry(self, i: int, point: Vector) -> tuple[float, float, float, float]:
        a, b = self.route.waypoints[i], self.route.waypoints[i + 1]
        s, e = cross_track(point, a, b)
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        return s, e, length, math.atan2(b[1] - a[1], b[0] - a[0])

    def update(self, state: Vector, dt_s: float = 1.0) -> GuidanceOutput:
        """References for the current state (``dt_s`` since the last update); advances the leg on events."""
        point = (float(state[0]), float(state[1]))
        events: list[WaypointEvent] = []
        cfg = self.config
        while not self.finished:
            s, e, length, _ = self._leg_geometry(self.leg_index, point)
            end = self.route.waypoints[self.leg_index + 1]
            dist_end = math.hypot(point[0] - end[0], point[1] - end[1])
            if dist_end <= cfg.acceptance_radius_m:
                events.append(WaypointEvent("reached", self.leg_index + 1, e))
                self.waypoints_reached += 1
            elif s > length:
                events.append(WaypointEvent("passed", self.leg_index + 1, e))
                self.waypoints_passed += 1
            else:
                break
            if self.leg_index + 1 >= self.route.n_legs:
                self.finished = True
                self.goal_reached = events[-1].kind == "reached"
            else:
                self.leg_index += 1
        i = min(self.leg_index, self.route.n_legs - 1)
        s, e, _length, alpha = self._leg_geometry(i, point)
        psi_des = alpha - math.atan2(e, cfg.lookahead_m)
        u, v = float(state[3]), float(state[4])
        if cfg.crab_compensation:
            beta = math.atan2(v, u) if u > cfg.crab_min_speed_mps else 0.0
            self.crab_angle_rad += (1.0 - math.exp(-dt_s / cfg.crab_time_constant_s)) * (beta - self.crab_angle_rad)
            psi_des -= self.crab_angle_rad
        return GuidanceOutput(
            psi_des_rad=wrap_angle(psi_des),
            u_des_mps=self.route.speeds[i],
            cte_m=e,
            along_track_m=s,
            leg_index=i,
            events=events,
            goal_reached=self.goal_reached,
            finished=self.finished,
        )


def nearest_leg(route: Route, point: Vector) -> int:
    """The leg whose segment is closest to ``point`` (where guidance resumes mid-route)."""
    best, best_d = 0, math.inf
    for i in range(route.n_legs):
        a, b = route.leg(i)
        s, e = cross_track(point, a, b)
        length = float(np.hypot(*(b - a)))
        d = (
            abs(e)
            if 0.0 <= s <= length
            else min(math.hypot(point[0] - a[0], point[1] - a[1]), math.hypot(point[0] - b[0], point[1] - b[1]))
        )
        if d < best_d:
            best, best_d = i, d
    return best
