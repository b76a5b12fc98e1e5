"""A vessel's readings -> the service's telemetry samples: the one mapping both gateways use.

``asv-twin gateway-nmea`` (:mod:`clients.nmea.sentences`: NMEA 0183 sentences) and ``asv-twin
gateway-signalk`` (:mod:`clients.signalk.mapping`: Signal K deltas) each turn what they hear into
readings in SI units and radians, stamped with the vessel clock, and ask :class:`SampleMapper` for
a sample at each position fix. Every rule of a sample, its ages and its counted approximations are
here, once.

Readings (each the latest one heard, with the vessel time it came)
    ``heading`` [rad true], ``rate_of_turn`` [rad/s, positive to starboard], ``course`` (speed over
    ground [m/s], course over ground [rad true] or None), ``rudder`` [rad, positive to starboard],
    ``revolutions`` per propeller [Hz, negative astern] (keyed by source, ``"S"`` shaft or ``"E"``
    engine, and the propeller's id), and the speed log and anemometer in :class:`SensorReadings`. A reading is
    used only if it came within ``max_age_s`` of vessel time (default 5 s) before the fix: a sensor
    that stops does not leave its value frozen in the samples.

Samples (the service's JSON, SI units and radians)
    ``{"t", "lat", "lon", "psi", "u", "v", "r"}`` and, when the vessel reports its actuators,
    ``"tau_u"``, ``"tau_r"``; ``"heading_from_cog": True`` on a sample whose heading is its course
    over ground; then the sensor fields of :class:`SensorReadings`.

    * psi from the heading. Without a fresh heading, a vessel making 1 kn or more
      (:data:`HEADING_FROM_COG_MIN_SOG_KN`) with a course over ground takes that course as its
      heading: an approximation (its sway is 0 by construction and its yaw is the track's), counted
      ``heading_from_cog`` and flagged on the sample, so that the twin does not read sway or yaw
      damping from it. Slower, or without a course: ``no_heading``, no sample.
    * u, v from the course: u = U cos(chi - psi), v = U sin(chi - psi). A course without a COG at
      under 0.2 kn is a vessel at rest (u = v = 0); no course, or no COG while moving:
      ``no_velocity``, no sample.
    * r from the rate of turn; without a fresh one the wrapped heading difference to the previous
      sample over their time difference (a backward difference: it lags half a fix interval),
      counted ``r_from_heading``; without a previous sample within ``max_age_s`` either, r = 0,
      counted ``r_unknown``.
    * tau_u, tau_r through :class:`ActuatorMap` from the revolutions and the rudder angle. A vessel
      that does not report one leaves it out of the sample (counted ``tau_u_absent``,
      ``tau_r_absent``), never 0: the service stores it as absent, and the twin does not identify
      a hull from samples without both.

The thrust/rudder map (:class:`ActuatorMap`, every field overridable on the command line)
    tau_u = TAU_U_MAX * (n / RPM_MAX)^2 for n >= 0 (ahead), tau_u = -TAU_U_ASTERN_MAX * (n / RPM_MAX)^2
    for n < 0 (astern: the propeller's astern thrust has its own, lower limit), |n| clipped to
    RPM_MAX, n = 60 x revolutions [Hz]; TAU_U_MAX = 13100 N and TAU_U_ASTERN_MAX = 6550 N (the
    Telemetron's surge-force limits, ../shared/reference/telemetron.md), RPM_MAX = 3000 rpm. With
    several propellers, tau_u is the mean of the map over the latest reading of each; shaft readings
    are used when there are any, else engine readings. tau_r = TAU_R_MAX * clip(delta / DELTA_MAX,
    -1, 1), TAU_R_MAX = 2580 N m (the Telemetron's yaw-moment limit), DELTA_MAX = 35 deg: a
    starboard rudder (delta > 0) gives the yaw moment that turns the bow to starboard (r > 0,
    clockwise seen from above, the NED convention of twin_core).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from clients.constants import KNOT_MPS, NMEA_MAX_AGE_S, STATIONARY_SOG_KN, WIND_SPEED_LIMIT_MPS

T = TypeVar("T")
#: one telemetry sample as the service takes it (keys and units: the module docstring)
Sample = dict[str, float]
#: a vessel at least this fast [kn] without a heading takes its course over ground as its heading
HEADING_FROM_COG_MIN_SOG_KN = 1.0
#: why a fix gave no sample (counted in the mapper's ``stats``)
MAPPING_DROPS = ("no_heading", "no_velocity")
#: the approximations a sample may carry (counted)
MAPPING_APPROXIMATIONS = ("heading_from_cog", "r_from_heading", "r_unknown", "wind_from_true")
#: the inputs a vessel did not report (counted per sample that lacks it)
ABSENT_INPUTS = ("tau_u_absent", "tau_r_absent")
#: the optional sensor fields of a sample, in the service's order
SENSOR_KEYS = ("u_w", "v_w", "wind_speed_mps", "wind_angle_rad")


def wrap_pi(a: float) -> float:
    """An angle ``a`` [rad] wrapped to [-pi, pi) (pi itself becomes -pi)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w


@dataclass
class Reading(Generic[T]):
    """A value heard at vessel time ``stamp`` [s] (None: before the vessel clock started)."""

    value: T
    stamp: float | None


@dataclass(frozen=True)
class ActuatorMap:
    """Engine rpm and rudder angle -> the model's inputs tau_u [N], tau_r [N m] (module docstring).

    ``rpm_max`` [rpm] gives full thrust, ``tau_u_max_n`` / ``tau_u_astern_max_n`` [N] the surge
    force at full rpm ahead / astern, ``rudder_max_deg`` [deg] the rudder angle of the full yaw
    moment ``tau_r_max_nm`` [N m]. Every field must be finite and > 0: ValueError naming it."""

    rpm_max: float = 3000.0
    tau_u_max_n: float = 13100.0
    tau_u_astern_max_n: float = 6550.0
    rudder_max_deg: float = 35.0
    tau_r_max_nm: float = 2580.0

    def __post_init__(self) -> None:
        for name in ("rpm_max", "tau_u_max_n", "tau_u_astern_max_n", "rudder_max_deg", "tau_r_max_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")

    def tau_u(self, rpm: float) -> float:
        """Surge force [N] at ``rpm`` (negative: astern), quadratic in rpm, |rpm| clipped to ``rpm_max``."""
        k = min(abs(rpm) / self.rpm_max, 1.0) ** 2
        return self.tau_u_max_n * k if rpm >= 0 else -self.tau_u_astern_max_n * k

    def tau_r(self, rudder_deg: float) -> float:
        """Yaw moment [N m] at rudder angle ``rudder_deg`` (positive: starboard), linear, clipped at
        +-``rudder_max_deg``."""
        return self.tau_r_max_nm * max(-1.0, min(1.0, rudder_deg / self.rudder_max_deg))


@dataclass(frozen=True)
class TrueWind:
    """A true wind (over ground): ``speed_mps`` from ``angle_rad``, off the bow (``north`` False)
    or from north (``north`` True)."""

    speed_mps: float
    angle_rad: float
    north: bool


def apparent_of_true(speed_mps: float, off_bow_rad: float, u: float, v: float) -> tuple[float, float]:
    """The apparent wind (speed [m/s], angle FROM off the bow [rad, [-pi, pi)]) of a true wind of
    ``speed_mps`` from ``off_bow_rad`` off the bow, seen from a hull moving at ``u``, ``v`` [m/s]
    (body axes, over ground); angle 0 in still air at rest. In body axes the air moves at
    ``-V (cos b, sin b)`` over ground, so relative to the hull at ``(a_u, a_v) = (-V cos b - u,
    -V sin b - v)``: speed ``hypot(a_u, a_v)`` FROM ``atan2(-a_v, -a_u)``."""
    a_u = -speed_mps * math.cos(off_bow_rad) - u
    a_v = -speed_mps * math.sin(off_bow_rad) - v
    speed = math.hypot(a_u, a_v)
    return speed, (wrap_pi(math.atan2(-a_v, -a_u)) if speed > 0.0 else 0.0)


class SensorReadings:
    """The latest speed-log and anemometer readings, and the sensor fields of a sample.

    ``water_speed``: u_w [m/s] of a single-axis log; ``water_velocity``: (u_w, v_w or None) [m/s]
    of a two-axis log (used before ``water_speed`` when both are fresh); ``apparent``: the apparent
    wind (speed [m/s], angle FROM off the bow [rad, [-pi, pi)], positive to starboard), and
    ``apparent_alt`` the same from a second source used only where ``apparent`` is not fresh;
    ``true``: a true wind, converted to the apparent wind with the sample's own heading and body
    velocities over ground (counted ``wind_from_true``; instruments that compute the true wind from
    the speed through the water give the wind over the water: the conversion then differs by the
    current). A converted apparent wind beyond 80 m/s is not attached."""

    def __init__(self) -> None:
        self.water_speed: Reading[float] | None = None
        self.water_velocity: Reading[tuple[float, float | None]] | None = None
        self.apparent: Reading[tuple[float, float]] | None = None
        self.apparent_alt: Reading[tuple[float, float]] | None = None
        self.true: Reading[TrueWind] | None = None

    def readings(self) -> list[Reading[Any]]:
        """Every reading held."""
        held = (self.water_speed, self.water_velocity, self.apparent, self.apparent_alt, self.true)
        return [r for r in held if r is not None]

    def fields(self, mapper: SampleMapper, t: float, psi: float, u: float, v: float) -> tuple[dict[str, float], bool]:
        """The sensor fields of a sample at vessel time ``t`` with heading ``psi`` [rad] and body
        velocities ``u``, ``v`` [m/s] over ground (in SENSOR_KEYS order), from the readings fresh
        at ``t``, and whether its wind was converted from a true wind."""
        out: dict[str, float] = {}
        velocity, speed = mapper.fresh(self.water_velocity, t), mapper.fresh(self.water_speed, t)
        if velocity is not None:
            out["u_w"] = velocity[0]
            if velocity[1] is not None:
                out["v_w"] = velocity[1]
        elif speed is not None:
            out["u_w"] = speed
        wind, true = mapper.fresh(self.apparent, t), None
        if wind is None:
            wind = mapper.fresh(self.apparent_alt, t)
        if wind is None:
            true = mapper.fresh(self.true, t)
            if true is not None:
                off_bow = true.angle_rad - (psi if true.north else 0.0)
                wind = apparent_of_true(true.speed_mps, off_bow, u, v)
        if wind is not None and wind[0] <= WIND_SPEED_LIMIT_MPS:
            out["wind_speed_mps"], out["wind_angle_rad"] = wind
            return out, true is not None
        return out, False


class SampleMapper:
    """The readings of one vessel and the samples they make (module docstring: every rule).

    ``actuators``: the thrust/rudder map; ``max_age_s`` (> 0, else ValueError): how long a reading
    stays usable [s of vessel time]; ``stats``: where the rules count (a gateway passes its own)."""

    def __init__(
        self, actuators: ActuatorMap | None = None, max_age_s: float = NMEA_MAX_AGE_S, stats: Counter[str] | None = None
    ) -> None:
        if not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s}")
        self.actuators = actuators or ActuatorMap()
        self.max_age_s = max_age_s
        self.stats: Counter[str] = stats if stats is not None else Counter()
        self.heading: Reading[float] | None = None
        self.rate_of_turn: Reading[float] | None = None
        self.course: Reading[tuple[float, float | None]] | None = None
        self.rudder: Reading[float] | None = None
        self.revolutions: dict[tuple[str, str], Reading[float]] = {}
        self.sensors = SensorReadings()
        self._prev: tuple[float, float] | None = None  # (t, psi) of the latest sample

    def readings(self) -> Iterator[Reading[Any]]:
        """Every reading held."""
        for reading in (self.heading, self.rate_of_turn, self.course, self.rudder, *self.revolutions.values()):
            if reading is not None:
                yield reading
        yield from self.sensors.readings()

    def stamp_unstamped(self, t: float) -> None:
        """Readings heard before the vessel clock started count from vessel time ``t``."""
        for reading in self.readings():
            if reading.stamp is None:
                reading.stamp = t

    def fresh(self, reading: Reading[T] | None, t: float) -> T | None:
        """The reading's value if it came within ``max_age_s`` before vessel time ``t``, else None."""
        if reading is None or (reading.stamp is not None and t - reading.stamp > self.max_age_s):
            return None
        return reading.value

    def sample(self, t: float, lat: float, lon: float) -> Sample | None:
        """The sample of a position fix at vessel time ``t`` [s] (lat, lon [deg]), or None (counted
        ``no_heading`` or ``no_velocity``)."""
        course = self.fresh(self.course, t)
        heading, from_cog = self.fresh(self.heading, t), False
        if heading is None:
            moving = course is not None and course[0] >= HEADING_FROM_COG_MIN_SOG_KN * KNOT_MPS
            if not moving or course is None or course[1] is None:
                self.stats["no_heading"] += 1
                return None
            heading, from_cog = course[1], True
        psi = wrap_pi(heading)
        velocity = _body_velocity(course, psi)
        if velocity is None:
            self.stats["no_velocity"] += 1
            return None
        u, v = velocity
        r = self._yaw_rate(psi, t)
        self._prev = (t, psi)
        self.stats["samples"] += 1
        sample: Sample = {"t": t, "lat": lat, "lon": lon, "psi": psi, "u": u, "v": v, "r": r}
        sample.update(self._inputs(t))
        if from_cog:
            self.stats["heading_from_cog"] += 1
            sample["heading_from_cog"] = True
        sensors, from_true = self.sensors.fields(self, t, psi, u, v)
        if from_true:
            self.stats["wind_from_true"] += 1
        sample.update(sensors)
        return sample

    def _yaw_rate(self, psi: float, t: float) -> float:
        """r [rad/s]: the rate of turn, else the heading difference to the previous sample, else 0."""
        rot = self.fresh(self.rate_of_turn, t)
        if rot is not None:
            return rot
        if self._prev is not None and t - self._prev[0] <= self.max_age_s:
            self.stats["r_from_heading"] += 1
            return wrap_pi(psi - self._prev[1]) / (t - self._prev[0])
        self.stats["r_unknown"] += 1
        return 0.0

    def _inputs(self, t: float) -> dict[str, float]:
        """tau_u [N] (the mean of the map over the fresh shaft readings, else engine readings) and
        tau_r [N m] (from the fresh rudder angle), each only if the vessel reported it."""
        out: dict[str, float] = {}
        readings = {key: self.fresh(reading, t) for key, reading in self.revolutions.items()}
        fresh = {key: hz for key, hz in readings.items() if hz is not None}
        source = "S" if any(s == "S" for s, _ in fresh) else "E"
        rpms = [60.0 * hz for (s, _), hz in fresh.items() if s == source]
        if rpms:
            out["tau_u"] = sum(self.actuators.tau_u(n) for n in rpms) / len(rpms)
        else:
            self.stats["tau_u_absent"] += 1
        rudder = self.fresh(self.rudder, t)
        if rudder is not None:
            out["tau_r"] = self.actuators.tau_r(math.degrees(rudder))
        else:
            self.stats["tau_r_absent"] += 1
        return out


def _body_velocity(course: tuple[float, float | None] | None, psi: float) -> tuple[float, float] | None:
    """(u, v) [m/s] in the body frame at heading ``psi`` from (SOG [m/s], COG [rad] or None);
    None without a course, or moving without a COG."""
    if course is None:
        return None
    sog, cog = course
    if cog is None:
        return (0.0, 0.0) if sog < STATIONARY_SOG_KN * KNOT_MPS else None
    beta = cog - psi
    return sog * math.cos(beta), sog * math.sin(beta)
