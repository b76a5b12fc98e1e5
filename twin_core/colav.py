"""Obstacles, target ships, COLREG encounter classification and the APF fields of the NMPC.

Every repulsive field the NMPC sees is a *capsule*: a segment ``a -> b`` with a radius,
moving at a constant NED velocity. A static circle is a capsule with ``a == b``; a polygon
(land, a shoal) contributes one radius-0 capsule per edge (anti-grounding); a target ship is a
capsule that starts at the ship and, depending on the COLREG encounter, reaches ahead of its bow
(so that the give-way vessel of rule 16 is pushed to pass astern) or to its starboard side
(head-on, rule 14: pass port to port). The potential of one capsule at distance ``d`` (m, from
its surface) is ``weight * exp(-d / decay_m)``.

Positions are NED metres ``(x north, y east)``, velocities NED m/s, headings rad from north.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from twin_core.arrays import AnyVector, Vector
from twin_core.vessel import wrap_angle

#: Parameters per APF slot in the NMPC's parameter vector.
APF_SLOT_SIZE = 9
_EPS_SEG = 1e-6
_EPS_DIST = 1e-4


@dataclass(frozen=True)
class CircleObstacle:
    """A static circular obstacle (an islet, a buoy field, a shoal)."""

    center_ne: tuple[float, float]
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            raise ValueError(f"circle radius_m must be positive, got {self.radius_m}")

    def distance_m(self, point_ne: Vector) -> float:
        """Signed distance from the boundary (negative inside)."""
        return math.hypot(point_ne[0] - self.center_ne[0], point_ne[1] - self.center_ne[1]) - self.radius_m

    def to_dict(self) -> dict[str, Any]:
        return {"type": "circle", "center": list(self.center_ne), "radius_m": self.radius_m}


@dataclass(frozen=True)
class PolygonObstacle:
    """A static polygon (land, a shoal), vertices in order (either orientation)."""

    vertices_ne: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        verts = tuple((float(a), float(b)) for a, b in self.vertices_ne)
        if len(verts) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {len(verts)}")
        object.__setattr__(self, "vertices_ne", verts)

    def edges(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        v = self.vertices_ne
        return [(v[i], v[(i + 1) % len(v)]) for i in range(len(v))]

    def contains(self, point_ne: Vector) -> bool:
        """Even-odd rule point-in-polygon test."""
        px, py = float(point_ne[0]), float(point_ne[1])
        inside = False
        for (x1, y1), (x2, y2) in self.edges():
            if (y1 > py) != (y2 > py):
                x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
                if px < x_cross:
                    inside = not inside
        return inside

    def distance_m(self, point_ne: Vector) -> float:
        """Signed distance from the boundary (negative inside)."""
        d = min(segment_distance(point_ne, a, b) for a, b in self.edges())
        return -d if self.contains(point_ne) else d

    def to_dict(self) -> dict[str, Any]:
        return {"type": "polygon", "vertices": [list(v) for v in self.vertices_ne]}


StaticObstacle = CircleObstacle | PolygonObstacle


def static_obstacle_from_dict(data: dict[str, Any]) -> StaticObstacle:
    kind = data.get("type")
    if kind == "circle":
        return CircleObstacle(center_ne=tuple(data["center"]), radius_m=float(data["radius_m"]))
    if kind == "polygon":
        return PolygonObstacle(vertices_ne=tuple(tuple(v) for v in data["vertices"]))
    raise ValueError(f"obstacle type must be 'circle' or 'polygon', got {kind!r}")


@dataclass(frozen=True)
class TargetShip:
    """Another vessel, predicted at constant velocity (its course and speed over ground)."""

    position_ne: tuple[float, float]
    velocity_ne: tuple[float, float]
    length_m: float = 10.0
    name: str = "target"

    def position_at(self, t_s: float) -> tuple[float, float]:
        return (self.position_ne[0] + self.velocity_ne[0] * t_s, self.position_ne[1] + self.velocity_ne[1] * t_s)

    @property
    def course_rad(self) -> float:
        return math.atan2(self.velocity_ne[1], self.velocity_ne[0])

    @property
    def speed_mps(self) -> float:
        return math.hypot(*self.velocity_ne)

    def advanced(self, dt_s: float) -> TargetShip:
        return TargetShip(self.position_at(dt_s), self.velocity_ne, self.length_m, self.name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "position": list(self.position_ne),
            "velocity": list(self.velocity_ne),
            "length_m": self.length_m,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TargetShip:
        (x, y), (vx, vy) = data["position"], data["velocity"]
        return cls(
            position_ne=(float(x), float(y)),
            velocity_ne=(float(vx), float(vy)),
            length_m=float(data.get("length_m", 10.0)),
            name=str(data.get("name", "target")),
        )


class Encounter(enum.StrEnum):
    """COLREG situation as seen from the own ship."""

    SAFE = "safe"
    HEAD_ON = "head_on"  # rule 14: both turn to starboard
    CROSSING_GIVE_WAY = "crossing_give_way"  # rule 15/16: target on our starboard side, we keep clear astern
    CROSSING_STAND_ON = "crossing_stand_on"  # rule 17: target on our port side
    OVERTAKING = "overtaking"  # rule 13: we overtake the target


@dataclass(frozen=True)
class APFConfig:
    """Shape and strength of the repulsive fields (dimensionless cost weights, metres, seconds)."""

    static_weight: float = 60.0
    static_decay_m: float = 12.0
    static_margin_m: float = 8.0
    ship_weight: float = 60.0
    ship_decay_m: float = 20.0
    ship_safety_radius_m: float = 30.0
    give_way_bow_time_s: float = 40.0
    head_on_lateral_m: float = 40.0
    encounter_range_m: float = 600.0
    collision_distance_m: float = 10.0


@dataclass(frozen=True)
class APFSlot:
    """One capsule field as the NMPC's parameters: ``[weight, ax, ay, bx, by, vx, vy, radius, decay]``."""

    weight: float
    a_ne: tuple[float, float]
    b_ne: tuple[float, float]
    velocity_ne: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0
    decay_m: float = 10.0
    encounter: Encounter | None = None

    def to_vector(self) -> list[float]:
        return [self.weight, *self.a_ne, *self.b_ne, *self.velocity_ne, self.radius_m, self.decay_m]

    def distance_m(self, point_ne: Vector, t_s: float = 0.0) -> float:
        shift = (self.velocity_ne[0] * t_s, self.velocity_ne[1] * t_s)
        a = (self.a_ne[0] + shift[0], self.a_ne[1] + shift[1])
        b = (self.b_ne[0] + shift[0], self.b_ne[1] + shift[1])
        return segment_distance(point_ne, a, b) - self.radius_m


#: A switched-off slot: zero weight far away (its gradient is exactly zero).
INACTIVE_SLOT = APFSlot(weight=0.0, a_ne=(1e6, 1e6), b_ne=(1e6, 1e6), radius_m=0.0, decay_m=1.0)


def segment_distance(p: Vector, a: Vector, b: Vector) -> float:
    return float(capsule_distance_terms(p, a, b, 0.0, lambda x, y: min(x, y), lambda x, y: max(x, y), math.sqrt))


def capsule_distance_terms(
    p: AnyVector,
    a: AnyVector,
    b: AnyVector,
    radius: Any,
    fmin: Callable[[Any, Any], Any],
    fmax: Callable[[Any, Any], Any],
    sqrt: Callable[[Any], Any],
    eps: float = 0.0,
) -> Any:
    """Distance from point p to the capsule a-b of the given radius (floats or CasADi symbols)."""
    abx, aby = b[0] - a[0], b[1] - a[1]
    apx, apy = p[0] - a[0], p[1] - a[1]
    s = (apx * abx + apy * aby) / (abx * abx + aby * aby + _EPS_SEG)
    s = fmin(1.0, fmax(0.0, s))
    dx = apx - s * abx
    dy = apy - s * aby
    return sqrt(dx * dx + dy * dy + eps) - radius


def casadi_apf_residual(position: Any, slot: Any, t_s: float) -> tuple[Any, Any]:
    """(weight, residual) of one slot's APF at prediction time t_s (CasADi; slot = parameter column).

    The potential ``weight * exp(-d / decay)`` is written ``weight * residual^2`` with
    ``residual = exp(-d / (2 decay))``, so that it joins the weighted least-squares terms of the
    NMPC cost (and its Gauss-Newton Hessian).
    """
    import casadi as ca

    vx, vy = slot[5], slot[6]
    a = (slot[1] + vx * t_s, slot[2] + vy * t_s)
    b = (slot[3] + vx * t_s, slot[4] + vy * t_s)
    dist = capsule_distance_terms(position, a, b, slot[7], ca.fmin, ca.fmax, ca.sqrt, eps=_EPS_DIST)
    return slot[0], ca.exp(-0.5 * dist / slot[8])


def bearing_rad(own_ne: Vector, own_psi_rad: float, target_ne: Vector) -> float:
    """Relative bearing of the target from our bow, [-pi, pi), positive to starboard."""
    absolute = math.atan2(target_ne[1] - own_ne[1], target_ne[0] - own_ne[0])
    return wrap_angle(absolute - own_psi_rad)


def classify_encounter(
    own_ne: Vector,
    own_psi_rad: float,
    own_velocity_ne: Vector,
    target: TargetShip,
    range_m: float = 600.0,
) -> Encounter:
    """COLREG situation by relative bearing and relative course (rules 13-17).

    SAFE when the target is beyond ``range_m`` or the two are opening (range rate > 0).
    """
    rel = (target.position_ne[0] - own_ne[0], target.position_ne[1] - own_ne[1])
    dist = math.hypot(*rel)
    rel_vel = (target.velocity_ne[0] - own_velocity_ne[0], target.velocity_ne[1] - own_velocity_ne[1])
    if dist > range_m or (dist > 1e-6 and (rel[0] * rel_vel[0] + rel[1] * rel_vel[1]) > 0.0):
        return Encounter.SAFE
    brg = bearing_rad(own_ne, own_psi_rad, target.position_ne)
    if target.speed_mps < 0.2:
        return Encounter.CROSSING_GIVE_WAY if brg > 0.0 else Encounter.CROSSING_STAND_ON
    course_diff = wrap_angle(target.course_rad - own_psi_rad)
    if abs(brg) < math.radians(22.5) and abs(course_diff) > math.radians(157.5):
        return Encounter.HEAD_ON
    if abs(brg) < math.radians(67.5) and abs(course_diff) < math.radians(67.5):
        return Encounter.OVERTAKING
    if brg > 0.0 and abs(brg) < math.radians(112.5):
        return Encounter.CROSSING_GIVE_WAY
    if brg < 0.0 and abs(brg) < math.radians(112.5):
        return Encounter.CROSSING_STAND_ON
    return Encounter.SAFE


def target_slot(
    own_ne: Vector,
    own_psi_rad: float,
    own_velocity_ne: Vector,
    target: TargetShip,
    config: APFConfig,
) -> APFSlot:
    """The COLREG-shaped capsule for one target ship."""
    encounter = classify_encounter(own_ne, own_psi_rad, own_velocity_ne, target, config.encounter_range_m)
    a = target.position_ne
    b = a
    speed = target.speed_mps
    if speed > 1e-6:
        heading = (target.velocity_ne[0] / speed, target.velocity_ne[1] / speed)
        starboard = (-heading[1], heading[0])
        if encounter == Encounter.CROSSING_GIVE_WAY:
            reach = speed * config.give_way_bow_time_s
            b = (a[0] + heading[0] * reach, a[1] + heading[1] * reach)
        elif encounter == Encounter.HEAD_ON:
            lat = config.head_on_lateral_m
            b = (a[0] + starboard[0] * lat, a[1] + starboard[1] * lat)
    radius = config.ship_safety_radius_m + 0.5 * target.length_m
    return APFSlot(config.ship_weight, a, b, target.velocity_ne, radius, config.ship_decay_m, encounter)


def static_slots(obstacles: Iterable[StaticObstacle], config: APFConfig) -> list[APFSlot]:
    slots: list[APFSlot] = []
    for obstacle in obstacles:
        if isinstance(obstacle, CircleObstacle):
            slots.append(
                APFSlot(
                    config.static_weight,
                    obstacle.center_ne,
                    obstacle.center_ne,
                    (0.0, 0.0),
                    obstacle.radius_m + config.static_margin_m,
                    config.static_decay_m,
                )
            )
        else:
            for a, b in obstacle.edges():
                slots.append(
                    APFSlot(config.static_weight, a, b, (0.0, 0.0), config.static_margin_m, config.static_decay_m)
                )
    return slots


@dataclass
class ObstacleField:
    """What the own ship must keep clear of: static obstacles and target ships."""

    statics: list[StaticObstacle] = field(default_factory=list)
    targets: list[TargetShip] = field(default_factory=list)
    config: APFConfig = field(default_factory=APFConfig)

    def slots(self, own_state: Vector, max_slots: int) -> list[APFSlot]:
        """The ``max_slots`` nearest capsules for the current own state, padded with inactive ones."""
        own_ne = (float(own_state[0]), float(own_state[1]))
        psi = float(own_state[2])
        u, v = float(own_state[3]), float(own_state[4])
        own_vel = (math.cos(psi) * u - math.sin(psi) * v, math.sin(psi) * u + math.cos(psi) * v)
        candidates = static_slots(self.statics, self.config)
        candidates += [target_slot(own_ne, psi, own_vel, t, self.config) for t in self.targets]
        candidates.sort(key=lambda s: s.distance_m(own_ne))
        chosen = candidates[:max_slots]
        return chosen + [INACTIVE_SLOT] * (max_slots - len(chosen))

    def min_static_distance_m(self, point_ne: Vector) -> float:
        return min((o.distance_m(point_ne) for o in self.statics), default=math.inf)

    def min_target_distance_m(self, point_ne: Vector) -> float:
        return min(
            (math.hypot(point_ne[0] - t.position_ne[0], point_ne[1] - t.position_ne[1]) for t in self.targets),
            default=math.inf,
        )

    def advance(self, dt_s: float) -> None:
        self.targets = [t.advanced(dt_s) for t in self.targets]
