"""Signal K deltas -> the service's telemetry samples and targets: every rule of reading them.

:class:`SignalKMapping` takes the deltas of a Signal K server's stream (``{"context", "updates":
[{"timestamp", "$source", "values": [{"path", "value"}]}]}``) and turns the own vessel's values
into readings of :class:`clients.telemetry_mapping.SampleMapper` (the one mapping of a sample, the
same rules, ages and counted approximations as ``gateway-nmea``), and the other vessels' into
targets. Signal K's units are SI and radians, the service's too: nothing is converted but the
revolutions to rpm inside the thrust map.

The own vessel (the context ``vessels.self``, or the ``self`` the server's hello names)
    * ``navigation.position`` {latitude, longitude} [deg]: a fix; its sample's ``t`` is the
      update's own ``timestamp`` (the vessel's clock, as ``gateway-nmea`` uses the fix time). One
      sample per position update, made when the next one comes (or at the end) from the readings
      heard before it, as ``gateway-nmea`` makes a fix of the sentences up to the next fix time: an
      update's position is taken before its other values, so a position and the course of one
      NMEA RMC (one update on the server) give the sample ``gateway-nmea`` gives. An update at or
      before the previous one (a repeat, a server's initial values after a reconnect) is dropped
      (``non_increasing``), so t increases strictly.
    * ``navigation.headingTrue`` [rad]; without a fresh one ``navigation.headingMagnetic`` plus
      ``navigation.magneticVariation`` [rad] (counted ``heading_from_magnetic``).
    * ``navigation.rateOfTurn`` [rad/s]; ``navigation.speedOverGround`` [m/s] with
      ``navigation.courseOverGroundTrue`` [rad] (the course: a COG older than the SOG's max age is
      none).
    * ``navigation.speedThroughWater`` [m/s] (u_w) and ``navigation.speedThroughWaterTransverse``
      [m/s, positive to starboard] (v_w, with it).
    * ``environment.wind.angleApparent`` [rad, positive to starboard] and ``speedApparent`` [m/s]:
      the apparent wind (both fresh).
    * ``steering.rudderAngle`` [rad, positive to starboard]; ``propulsion.<id>.revolutions`` [Hz]
      per propeller (astern when ``propulsion.<id>.transmission.gear`` is ``reverse``).

Other vessels (contexts ``vessels.urn:mrn:imo:mmsi:<MMSI>``)
    ``navigation.position``, ``courseOverGroundTrue``, ``speedOverGround``, ``headingTrue``,
    ``design.length`` ({overall} [m]) and ``name`` (a value of the empty path): a target per MMSI,
    posted once it has a position, ``t`` its position's timestamp. Without a course over ground yet
    it is posted at rest on its heading (or north), counted ``target_without_course``. A target not
    heard for ``ttl_s`` of vessel time is dropped.

Refused, each counted in ``stats`` and skipped (never an exception): ``not_a_delta`` (no
``updates`` list), ``bad_timestamp`` (no ISO 8601 time), ``null_value`` (Signal K's "not
available", e.g. an NMEA field left empty), ``bad_value`` (a value of the wrong type or not finite,
a position out of range, a negative speed), ``unknown_path`` (not read here).
"""

from __future__ import annotations

import datetime as dt
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from clients.constants import LAT_LIMIT_DEG, LON_LIMIT_DEG, NMEA_MAX_AGE_S, TARGET_TTL_S, WIND_SPEED_LIMIT_MPS
from clients.telemetry_mapping import ActuatorMap, Reading, Sample, SampleMapper, wrap_pi

_POSITION = "navigation.position"
#: the own vessel's context as a client names it
SELF_CONTEXT = "vessels.self"
#: the context prefix of the other vessels that become targets
MMSI_CONTEXT = "vessels.urn:mrn:imo:mmsi:"
#: what a delta may be refused for (counted)
REFUSALS = ("not_a_delta", "bad_timestamp", "null_value", "bad_value", "unknown_path")
#: the own vessel's paths read (the gateway subscribes to these)
SELF_PATHS = (
    "navigation.position",
    "navigation.headingTrue",
    "navigation.headingMagnetic",
    "navigation.magneticVariation",
    "navigation.rateOfTurn",
    "navigation.speedOverGround",
    "navigation.courseOverGroundTrue",
    "navigation.speedThroughWater",
    "navigation.speedThroughWaterTransverse",
    "environment.wind.angleApparent",
    "environment.wind.speedApparent",
    "steering.rudderAngle",
    "propulsion.*",
)
#: the other vessels' paths read ("" carries the name)
TARGET_PATHS = (
    "navigation.position",
    "navigation.courseOverGroundTrue",
    "navigation.speedOverGround",
    "navigation.headingTrue",
    "design.length",
    "name",
)


class BadValue(ValueError):
    """A value of the wrong type, not finite, or out of range."""


def unix_time(stamp: Any) -> float:
    """An ISO 8601 timestamp (``2014-08-15T19:00:07.470Z``) as unix time [s]; ValueError if it is none."""
    if not isinstance(stamp, str):
        raise ValueError(f"timestamp {stamp!r} is not a string")
    parsed = dt.datetime.fromisoformat(stamp.replace("Z", "+00:00"))
    if parsed.tzinfo is None:
        parsed = parsed.replace(tzinfo=dt.UTC)
    return parsed.timestamp()


def number(value: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A finite number within [lo, hi] (a bool is not one): else :class:`BadValue`."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise BadValue(f"{value!r} is not a finite number")
    if not lo <= value <= hi:
        raise BadValue(f"{value} is outside [{lo}, {hi}]")
    return float(value)


def position(value: Any) -> tuple[float, float]:
    """(lat, lon) [deg] of a Signal K position ``{"latitude", "longitude"}``."""
    if not isinstance(value, dict):
        raise BadValue(f"position {value!r} is not an object")
    return number(value.get("latitude"), -LAT_LIMIT_DEG, LAT_LIMIT_DEG), number(
        value.get("longitude"), -LON_LIMIT_DEG, LON_LIMIT_DEG
    )


@dataclass
class _Target:
    """One other vessel: its latest values, each with the vessel time it came."""

    mmsi: str
    t: float | None = None
    lat: float | None = None
    lon: float | None = None
    sog_mps: float | None = None
    cog_rad: float | None = None
    heading_rad: float | None = None
    length_m: float | None = None
    name: str | None = None
    refreshed_t: float | None = None


class SignalKTargets:
    """The other vessels of a Signal K server as the service's targets (the forwarder's
    :class:`clients.forwarder.TargetTable`); ``ttl_s`` [s of vessel time, > 0]."""

    SUMMARY_COUNTERS: ClassVar[tuple[str, ...]] = ("target_updates", "target_without_course", "expired")

    def __init__(self, ttl_s: float = TARGET_TTL_S, stats: Counter[str] | None = None) -> None:
        if not ttl_s > 0:
            raise ValueError(f"ttl_s must be > 0 s, got {ttl_s}")
        self.ttl_s = ttl_s
        self.stats: Counter[str] = stats if stats is not None else Counter()
        self.targets: dict[str, _Target] = {}
        self._updated: set[str] = set()

    def update(self, mmsi: str, path: str, value: Any, t: float) -> None:
        """One value of vessel ``mmsi`` at vessel time ``t``: :class:`BadValue` if it is not one."""
        target = self.targets.setdefault(mmsi, _Target(mmsi))
        target.refreshed_t = t
        if path == "navigation.position":
            target.lat, target.lon = position(value)
            target.t = t
        elif path == "navigation.speedOverGround":
            target.sog_mps = number(value, 0.0, 150.0)
        elif path == "navigation.courseOverGroundTrue":
            target.cog_rad = number(value) % (2.0 * math.pi)
        elif path == "navigation.headingTrue":
            target.heading_rad = number(value) % (2.0 * math.pi)
        elif path == "design.length":
            overall = value.get("overall") if isinstance(value, dict) else None
            target.length_m = number(overall, 0.0, 500.0) if overall is not None else None
        elif path in ("", "name"):
            name = value.get("name") if isinstance(value, dict) else value
            if isinstance(name, str) and name.strip():
                target.name = name.strip()[:64]
        else:
            return
        if target.t is not None:
            self.stats["target_updates"] += 1
            self._updated.add(mmsi)

    def expire(self, t: float) -> None:
        """Drop the targets not heard within ``ttl_s`` before vessel time ``t``."""
        for mmsi, target in list(self.targets.items()):
            if target.refreshed_t is not None and t - target.refreshed_t > self.ttl_s:
                del self.targets[mmsi]
                self._updated.discard(mmsi)
                self.stats["expired"] += 1

    def has_updates(self) -> bool:
        """Whether a target with a position was updated since the last :meth:`take_updated`."""
        return bool(self._updated)

    def take_updated(self) -> list[dict[str, Any]]:
        """The service's target JSON (``target_id`` the MMSI, ``t``, ``lat``, ``lon``, ``sog_mps``,
        ``cog_rad``, ``length_m`` and ``name`` when known) of the targets updated since the last call."""
        out = []
        for mmsi in sorted(self._updated):
            target = self.targets.get(mmsi)
            if target is None or target.t is None or target.lat is None or target.lon is None:
                continue
            sog, cog = target.sog_mps, target.cog_rad
            if sog is None or cog is None:
                self.stats["target_without_course"] += 1
                sog, cog = 0.0, target.heading_rad if target.heading_rad is not None else 0.0
            item: dict[str, Any] = {"target_id": mmsi, "t": target.t, "lat": target.lat, "lon": target.lon}
            item.update(sog_mps=sog, cog_rad=cog)
            if target.length_m:
                item["length_m"] = target.length_m
            if target.name:
                item["name"] = target.name
            out.append(item)
        self._updated.clear()
        return out


class SignalKMapping:
    """Deltas in, samples out (module docstring: every rule); the other vessels go to ``targets``.

    ``actuators`` and ``max_age_s`` as for ``gateway-nmea``, ``ttl_s`` the targets'; ``self_context``: the server's own
    vessel (its hello's ``self``; ``vessels.self`` is always it). ``stats`` counts every rule,
    approximation and refusal."""

    def __init__(
        self,
        actuators: ActuatorMap | None = None,
        max_age_s: float = NMEA_MAX_AGE_S,
        ttl_s: float = TARGET_TTL_S,
    ) -> None:
        self.stats: Counter[str] = Counter()
        self.mapper = SampleMapper(actuators, max_age_s, self.stats)
        self.targets = SignalKTargets(ttl_s, self.stats)
        self.self_context = SELF_CONTEXT
        self.last_t: float | None = None
        self._pending: tuple[float, float, float] | None = None  # (t, lat, lon) of the latest fix
        self._sog: Reading[float] | None = None
        self._cog: Reading[float] | None = None
        self._magnetic: Reading[float] | None = None
        self._variation: Reading[float] | None = None
        self._water_speed: Reading[float] | None = None
        self._water_transverse: Reading[float] | None = None
        self._wind_angle: Reading[float] | None = None
        self._wind_speed: Reading[float] | None = None
        self._reverse: dict[str, bool] = {}
        self._paths: dict[str, Callable[[Any, float], None]] = {
            "navigation.headingTrue": self._heading,
            "navigation.headingMagnetic": lambda v, t: self._set("_magnetic", number(v), t),
            "navigation.magneticVariation": lambda v, t: self._set("_variation", number(v, -math.pi, math.pi), t),
            "navigation.rateOfTurn": self._rate_of_turn,
            "navigation.speedOverGround": lambda v, t: self._set("_sog", number(v, 0.0, 150.0), t),
            "navigation.courseOverGroundTrue": lambda v, t: self._set("_cog", number(v), t),
            "navigation.speedThroughWater": lambda v, t: self._set("_water_speed", number(v, -10.0, 30.0), t),
            "navigation.speedThroughWaterTransverse": lambda v, t: self._set(
                "_water_transverse", number(v, -15.0, 15.0), t
            ),
            "environment.wind.angleApparent": lambda v, t: self._set("_wind_angle", wrap_pi(number(v)), t),
            "environment.wind.speedApparent": lambda v, t: self._set(
                "_wind_speed", number(v, 0.0, WIND_SPEED_LIMIT_MPS), t
            ),
            "steering.rudderAngle": self._rudder,
        }

    # --- deltas ----------------------------------------------------------------------------------
    def feed(self, delta: Any) -> list[Sample]:
        """One delta (parsed JSON); the samples its position updates completed (oldest first)."""
        if not isinstance(delta, dict) or not isinstance(delta.get("updates"), list):
            self.stats["not_a_delta"] += 1
            return []
        context = delta.get("context", SELF_CONTEXT)
        own = context in (SELF_CONTEXT, self.self_context)
        mmsi = context[len(MMSI_CONTEXT) :] if isinstance(context, str) and context.startswith(MMSI_CONTEXT) else None
        out: list[Sample] = []
        for update in delta["updates"]:
            values = update.get("values") if isinstance(update, dict) else None
            if not isinstance(values, list):
                self.stats["not_a_delta"] += 1
                continue
            try:
                t = unix_time(update.get("timestamp"))
            except ValueError:
                self.stats["bad_timestamp"] += 1
                continue
            positions_first = sorted(values, key=lambda v: not (isinstance(v, dict) and v.get("path") == _POSITION))
            for item in positions_first:
                if not isinstance(item, dict) or not isinstance(item.get("path"), str):
                    self.stats["bad_value"] += 1
                    continue
                if item.get("value") is None and item["path"] != "":
                    self.stats["null_value"] += 1  # Signal K's "not available"
                    continue
                try:
                    if own:
                        out.extend(self._own(item["path"], item.get("value"), t))
                    elif mmsi is not None:
                        self.targets.update(mmsi, item["path"], item.get("value"), t)
                except BadValue:
                    self.stats["bad_value"] += 1
        return out

    def finish(self) -> list[Sample]:
        """The end of the stream: the latest fix's sample (if complete)."""
        pending, self._pending = self._pending, None
        return self._sample(*pending) if pending is not None else []

    def _own(self, path: str, value: Any, t: float) -> list[Sample]:
        if path == _POSITION:
            return self._fix(*position(value), t)
        handler = self._paths.get(path)
        if handler is not None:
            handler(value, t)
        elif path.startswith("propulsion."):
            self._propulsion(path, value, t)
        else:
            self.stats["unknown_path"] += 1
        return []

    def _set(self, name: str, value: float, t: float) -> None:
        setattr(self, name, Reading(value, t))

    def _heading(self, value: Any, t: float) -> None:
        self.mapper.heading = Reading(number(value), t)

    def _rate_of_turn(self, value: Any, t: float) -> None:
        self.mapper.rate_of_turn = Reading(number(value, -3.0, 3.0), t)

    def _rudder(self, value: Any, t: float) -> None:
        self.mapper.rudder = Reading(number(value, -math.pi / 2, math.pi / 2), t)

    def _propulsion(self, path: str, value: Any, t: float) -> None:
        """``propulsion.<id>.revolutions`` [Hz] and ``propulsion.<id>.transmission.gear``."""
        parts = path.split(".")
        if len(parts) < 3:
            self.stats["unknown_path"] += 1
            return
        engine, leaf = parts[1], ".".join(parts[2:])
        if leaf == "transmission.gear":
            self._reverse[engine] = isinstance(value, str) and value.lower() == "reverse"
        elif leaf == "revolutions":
            hz = number(value, 0.0, 1000.0) * (-1.0 if self._reverse.get(engine) else 1.0)
            self.mapper.revolutions[("E", engine)] = Reading(hz, t)
        else:
            self.stats["unknown_path"] += 1

    # --- fixes -----------------------------------------------------------------------------------
    def _fix(self, lat: float, lon: float, t: float) -> list[Sample]:
        """A position update at vessel time ``t``: the previous fix's sample, this one pending."""
        self.targets.expire(t)
        if self.last_t is not None and t <= self.last_t:
            self.stats["non_increasing"] += 1
            return []
        self.last_t = t
        self.stats["fixes"] += 1
        out = self.finish()
        self._pending = (t, lat, lon)
        return out

    def _sample(self, t: float, lat: float, lon: float) -> list[Sample]:
        """The sample of the fix at vessel time ``t`` from the readings fresh then."""
        mapper = self.mapper
        if mapper.fresh(mapper.heading, t) is None:
            magnetic, variation = mapper.fresh(self._magnetic, t), mapper.fresh(self._variation, t)
            if magnetic is not None and variation is not None:
                mapper.heading = Reading(wrap_pi(magnetic + variation), t)
                self.stats["heading_from_magnetic"] += 1
        sog = mapper.fresh(self._sog, t)
        if sog is not None and self._sog is not None:
            mapper.course = Reading((sog, mapper.fresh(self._cog, t)), self._sog.stamp)
        water = mapper.fresh(self._water_speed, t)
        if water is not None and self._water_speed is not None:
            mapper.sensors.water_velocity = Reading((water, mapper.fresh(self._water_transverse, t)), t)
        angle, speed = mapper.fresh(self._wind_angle, t), mapper.fresh(self._wind_speed, t)
        if angle is not None and speed is not None:
            mapper.sensors.apparent = Reading((speed, angle), t)
        sample = mapper.sample(t, lat, lon)
        return [] if sample is None else [sample]
