"""Scenarios: seeded random generation, named scenarios, YAML round trip.

Random routes follow the scenario generator of the paper's simulator family (colav-simulator
defaults, reference/telemetron.md): 2-6 waypoints, legs 100-800 m, turns between legs
-90..+90 deg; desired speeds 2-7.5 m/s per leg (within Telemetron's 0-10 m/s); the start pose
near the first waypoint. Target ships, when asked for, are placed 150-800 m away on a course
that crosses the route; static obstacles beside the route, clear of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twin_core.colav import (
    CircleObstacle,
    PolygonObstacle,
    StaticObstacle,
    TargetShip,
    segment_distance,
    static_obstacle_from_dict,
)
from twin_core.disturbances import DisturbanceConfig
from twin_core.guidance import Route
from twin_core.vessel import VesselParams, wrap_angle


@dataclass
class Scenario:
    name: str
    seed: int
    route: Route
    start_state: tuple[float, ...]
    t_max_s: float
    disturbances: DisturbanceConfig = field(default_factory=lambda: DisturbanceConfig.preset("off"))
    statics: list[StaticObstacle] = field(default_factory=list)
    targets: list[TargetShip] = field(default_factory=list)
    true_params: VesselParams = field(default_factory=VesselParams.telemetron)

    def __post_init__(self) -> None:
        self.start_state = tuple(float(v) for v in self.start_state)
        if len(self.start_state) != 6:
            raise ValueError(f"start_state must have 6 entries, got {len(self.start_state)}")
        if not self.t_max_s > 0.0:
            raise ValueError(f"t_max_s must be positive, got {self.t_max_s}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": self.seed,
            "route": self.route.to_dict(),
            "start_state": list(self.start_state),
            "t_max_s": self.t_max_s,
            "disturbances": self.disturbances.to_dict(),
            "statics": [o.to_dict() for o in self.statics],
            "targets": [t.to_dict() for t in self.targets],
            "true_params": self.true_params.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        missing = [k for k in ("route", "start_state") if k not in data]
        if missing:
            raise ValueError(f"scenario is missing: {', '.join(missing)}")
        route = Route.from_dict(data["route"])
        return cls(
            name=str(data.get("name", "custom")),
            seed=int(data.get("seed", 0)),
            route=route,
            start_state=tuple(data["start_state"]),
            t_max_s=float(data.get("t_max_s", default_t_max_s(route))),
            disturbances=DisturbanceConfig.from_dict(data.get("disturbances", "off")),
            statics=[static_obstacle_from_dict(o) for o in data.get("statics", [])],
            targets=[TargetShip.from_dict(t) for t in data.get("targets", [])],
            true_params=VesselParams.from_dict(data["true_params"])
            if "true_params" in data
            else VesselParams.telemetron(),
        )

    def save(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        data = yaml.safe_load(Path(path).read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a scenario file must hold a mapping")
        return cls.from_dict(data)


def _disturbance_config(disturbances: str | DisturbanceConfig) -> DisturbanceConfig:
    return disturbances if isinstance(disturbances, DisturbanceConfig) else DisturbanceConfig.preset(disturbances)


def default_t_max_s(route: Route) -> float:
    """Time allowed: 1.5 x the nominal duration plus a minute for the start and the turns."""
    return 1.5 * route.nominal_duration_s() + 60.0


@dataclass(frozen=True)
class RandomScenarioConfig:
    n_waypoints: tuple[int, int] = (2, 6)
    leg_length_m: tuple[float, float] = (100.0, 800.0)
    turn_deg: tuple[float, float] = (-90.0, 90.0)
    speed_mps: tuple[float, float] = (2.0, 7.5)
    start_offset_m: float = 10.0
    start_heading_offset_deg: float = 20.0
    target_distance_m: tuple[float, float] = (150.0, 800.0)
    target_speed_mps: tuple[float, float] = (2.0, 6.0)
    n_targets: int = 0
    n_statics: int = 0


def random_scenario(
    seed: int, disturbances: str | DisturbanceConfig = "off", config: RandomScenarioConfig | None = None
) -> Scenario:
    """A seeded random path-following scenario (same seed, same scenario)."""
    cfg = config or RandomScenarioConfig()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE7]))
    n_wp = int(rng.integers(cfg.n_waypoints[0], cfg.n_waypoints[1] + 1))
    course = float(rng.uniform(-math.pi, math.pi))
    wps = [(0.0, 0.0)]
    speeds = []
    for i in range(n_wp - 1):
        if i > 0:
            course += math.radians(float(rng.uniform(*cfg.turn_deg)))
        length = float(rng.uniform(*cfg.leg_length_m))
        x, y = wps[-1]
        wps.append((x + length * math.cos(course), y + length * math.sin(course)))
        speeds.append(round(float(rng.uniform(*cfg.speed_mps)), 2))
    route = Route(tuple(wps), tuple(speeds))
    first_course = route.leg_course_rad(0)
    offset = rng.uniform(-cfg.start_offset_m, cfg.start_offset_m, size=2)
    psi0 = first_course + math.radians(float(rng.uniform(-cfg.start_heading_offset_deg, cfg.start_heading_offset_deg)))
    start = (float(offset[0]), float(offset[1]), wrap_angle(psi0), float(speeds[0]), 0.0, 0.0)
    dist_cfg = _disturbance_config(disturbances)
    targets = [_crossing_target(rng, route, cfg) for _ in range(cfg.n_targets)]
    statics: list[CircleObstacle | PolygonObstacle] = [_roadside_obstacle(rng, route) for _ in range(cfg.n_statics)]
    return Scenario(
        name="random",
        seed=int(seed),
        route=route,
        start_state=start,
        t_max_s=default_t_max_s(route),
        disturbances=dist_cfg,
        statics=statics,
        targets=targets,
    )


def _route_point(route: Route, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    """A point on the route (position, leg course, along-route distance from the start)."""
    lengths = route.leg_lengths_m()
    total = sum(lengths)
    s = float(rng.uniform(0.3, 0.8)) * total
    acc = 0.0
    for i, length in enumerate(lengths):
        if s <= acc + length:
            a, b = route.leg(i)
            return a + (b - a) * (s - acc) / length, route.leg_course_rad(i), s
        acc += length
    a, b = route.leg(route.n_legs - 1)
    return b, route.leg_course_rad(route.n_legs - 1), total


def _crossing_target(rng: np.random.Generator, route: Route, cfg: RandomScenarioConfig) -> TargetShip:
    """A target that arrives at a route point when we do, from 150-800 m away, crossing the route."""
    point, course, s = _route_point(route, rng)
    our_time = s / max(route.speeds[0], 0.5)
    speed = float(rng.uniform(*cfg.target_speed_mps))
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    crossing_angle = course + side * math.radians(float(rng.uniform(60.0, 120.0)))
    dist = float(np.clip(speed * our_time, *cfg.target_distance_m))
    start = point - dist * np.array([math.cos(crossing_angle), math.sin(crossing_angle)])
    vel = speed * np.array([math.cos(crossing_angle), math.sin(crossing_angle)])
    return TargetShip(position_ne=(float(start[0]), float(start[1])), velocity_ne=(float(vel[0]), float(vel[1])))


def _roadside_obstacle(rng: np.random.Generator, route: Route, clearance_m: float = 25.0) -> CircleObstacle:
    """A circle beside the route, at least ``clearance_m`` from every leg (redrawn where a bend comes close)."""
    for _ in range(50):
        point, course, _ = _route_point(route, rng)
        radius = float(rng.uniform(10.0, 40.0))
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        offset = radius + float(rng.uniform(clearance_m, 60.0))
        normal = np.array([-math.sin(course), math.cos(course)]) * side
        c = point + offset * normal
        centre = (float(c[0]), float(c[1]))
        if min(segment_distance(centre, *route.leg(i)) for i in range(route.n_legs)) - radius >= clearance_m:
            return CircleObstacle(center_ne=centre, radius_m=radius)
    raise ValueError("could not place a static obstacle clear of this route")


def crossing_give_way(seed: int = 0, disturbances: str | DisturbanceConfig = "off") -> Scenario:
    """COLREG rule 15/16: a target crosses from our starboard side; we give way and pass astern.

    We steam north along x at 5 m/s; the target comes from the east heading west at 4 m/s and
    would reach the crossing point (400 m ahead) when we do.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC055]))
    speed = 5.0
    cross_x = 400.0
    t_meet = cross_x / speed
    target_speed = 4.0 + float(rng.uniform(-0.3, 0.3))
    target = TargetShip(
        position_ne=(cross_x, target_speed * t_meet), velocity_ne=(0.0, -target_speed), length_m=10.0, name="crossing"
    )
    route = Route(((0.0, 0.0), (900.0, 0.0)), (speed,))
    dist_cfg = _disturbance_config(disturbances)
    return Scenario(
        name="crossing_give_way",
        seed=int(seed),
        route=route,
        start_state=(0.0, 0.0, 0.0, speed, 0.0, 0.0),
        t_max_s=default_t_max_s(route),
        disturbances=dist_cfg,
        targets=[target],
    )


def narrow_passage(seed: int = 0, disturbances: str | DisturbanceConfig = "off") -> Scenario:
    """A dog-leg route through a 60 m wide channel between two shoals (polygons)."""
    dist_cfg = _disturbance_config(disturbances)
    west = PolygonObstacle(((250.0, -30.0), (650.0, -30.0), (650.0, -200.0), (250.0, -200.0)))
    east = PolygonObstacle(((250.0, 30.0), (250.0, 200.0), (650.0, 200.0), (650.0, 30.0)))
    islet = CircleObstacle(center_ne=(850.0, 120.0), radius_m=40.0)
    route = Route(((0.0, 0.0), (200.0, 0.0), (700.0, 0.0), (1000.0, 60.0)), (4.0, 4.0, 5.0))
    return Scenario(
        name="narrow_passage",
        seed=int(seed),
        route=route,
        start_state=(0.0, 0.0, 0.0, 4.0, 0.0, 0.0),
        t_max_s=default_t_max_s(route),
        disturbances=dist_cfg,
        statics=[west, east, islet],
    )


def heading_reversal(seed: int = 0, disturbances: str | DisturbanceConfig = "off") -> Scenario:
    """Out and back: a 180 deg turn at the far waypoint (the solver's hardest case)."""
    dist_cfg = _disturbance_config(disturbances)
    route = Route(((0.0, 0.0), (400.0, 0.0), (400.0, 60.0), (0.0, 60.0)), (5.0, 3.0, 5.0))
    return Scenario(
        name="heading_reversal",
        seed=int(seed),
        route=route,
        start_state=(0.0, 0.0, 0.0, 5.0, 0.0, 0.0),
        t_max_s=default_t_max_s(route),
        disturbances=dist_cfg,
    )


NAMED_SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "crossing_give_way": crossing_give_way,
    "narrow_passage": narrow_passage,
    "heading_reversal": heading_reversal,
}


def make_scenario(name_or_path: str, seed: int = 0, disturbances: str | None = None) -> Scenario:
    """``random``, a named scenario, or a YAML file; ``disturbances`` overrides the preset."""
    if name_or_path == "random":
        return random_scenario(seed, disturbances or "off")
    if name_or_path in NAMED_SCENARIOS:
        return NAMED_SCENARIOS[name_or_path](seed, disturbances or "off")
    path = Path(name_or_path)
    if path.suffix.lower() in (".yaml", ".yml", ".json") and path.exists():
        scenario = Scenario.load(path)
        if disturbances is not None:
            scenario.disturbances = DisturbanceConfig.preset(disturbances)
        return scenario
    choices = ", ".join(["random", *NAMED_SCENARIOS])
    raise ValueError(f"unknown scenario {name_or_path!r}: use one of {choices}, or a YAML file that exists")
