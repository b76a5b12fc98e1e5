"""The speed log's and the anemometer's NMEA 0183 sentences -> the readings of
:class:`clients.telemetry_mapping.SensorReadings` (stamped with the vessel clock, like the other
sentences without a time), which give a sample its optional sensor fields: every rule of reading
them. :class:`SensorSentences` holds a handler per sentence; :class:`clients.nmea.NmeaParser` feeds it.

Fields (the service's, SI units and radians; each only when a fresh reading gives it)
    ``u_w``, ``v_w`` [m/s]: the body velocity relative to the water (surge, sway positive to
    starboard); ``wind_speed_mps`` [m/s] and ``wind_angle_rad`` [rad, [-pi, pi)]: the apparent wind,
    the angle it comes FROM off the bow, positive to starboard.

Sentences (any talker id)
    * VHW: ``water_speed_knots`` (kn x 1852/3600), or ``water_speed_km`` (km/h / 3.6) when the knots
      are empty: u_w, the speed through the water along the hull. Both empty: void.
    * VBW: ``lon_water_spd`` and ``trans_water_spd`` (kn, negative = port): u_w and v_w (v_w
      only if the transverse speed is given); only with ``data_validity_water_spd`` A, else void.
      A fresh VBW is used before a fresh VHW (it has both axes).
    * MWV, ``reference`` R (relative): the apparent wind itself. ``wind_angle`` deg clockwise from
      the bow (0-359) -> rad wrapped to [-pi, pi); ``wind_speed`` in ``wind_speed_units`` K (km/h),
      M (m/s) or N (kn) -> m/s; only with ``status`` A, else void.
    * VWT (the older relative wind): ``wind_angle_vessel`` 0-180 deg off the bow to ``direction``
      L (port: negative) or R (starboard), at ``wind_speed_meters`` (m/s), else
      ``wind_speed_knots``, else ``wind_speed_km`` (km/h): the apparent wind, used where no fresh
      MWV R gives one.
    * MWV, ``reference`` T (theoretical, true): the true wind, its angle off the bow; MWD: the true
      wind FROM ``direction_true`` (deg from north; the magnetic direction is not used) at
      ``wind_speed_meters`` (m/s), or ``wind_speed_knots`` when that is empty. Converted to the
      apparent wind with the sample's own heading psi and body velocities u, v over ground (the
      same fix): in body axes the air moves at ``-V (cos b, sin b)`` over ground, ``b`` the true
      wind's angle off the bow (MWD: its direction minus psi), so relative to the hull at
      ``(a_u, a_v) = (-V cos b - u, -V sin b - v)``, i.e. ``wind_speed_mps = hypot(a_u, a_v)``
      FROM ``wind_angle_rad = atan2(-a_v, -a_u)`` (:func:`apparent_of_true`). Counted
      ``wind_from_true``. A fresh apparent wind (MWV R, else VWT) is used before a true one; of MWV T and
      MWD the latest. (Instruments that compute the true wind from the speed through the water
      give the wind over the water: the conversion then differs by the current.)

    A reading older than ``max_age_s`` of vessel time at the fix is not attached (as for the other
    sentences). A value outside the service's ranges (u_w in [-10, 30], |v_w| <= 15, wind speed in
    [0, 80] m/s) or a unit or reference not listed is ``unparsable``; a converted apparent wind
    beyond 80 m/s is not attached.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pynmea2

from clients.constants import KNOT_MPS, U_W_RANGE_MPS, V_W_LIMIT_MPS, WIND_SPEED_LIMIT_MPS
from clients.nmea.fields import Void, number, optional_number, require_valid, text_of
from clients.telemetry_mapping import SENSOR_KEYS, Reading, SensorReadings, TrueWind, apparent_of_true, wrap_pi

__all__ = ["SENSOR_KEYS", "WIND_UNITS_MPS", "SensorHandler", "SensorSentences", "apparent_of_true"]

#: m/s per unit of a wind speed (MWV ``wind_speed_units``)
WIND_UNITS_MPS = {"K": 1.0 / 3.6, "M": 1.0, "N": KNOT_MPS}
#: ``handler(msg, stamp)``: takes a sentence heard at vessel clock ``stamp`` (None: before any fix)
SensorHandler = Callable[[pynmea2.NMEASentence, float | None], None]


def _in_range(name: str, value: float, lo: float, hi: float) -> float:
    if not lo <= value <= hi:
        raise ValueError(f"{name} {value} is outside [{lo}, {hi}]")
    return value


def _wind_speed(value: float) -> float:
    return _in_range("wind speed [m/s]", value, 0.0, WIND_SPEED_LIMIT_MPS)


class SensorSentences:
    """The speed-log and wind sentences into ``readings`` (module docstring). ``handlers``: sentence
    type -> ``handler(msg, stamp)``, the vessel clock when it came (None before the first fix);
    a handler raises :class:`clients.nmea.fields.Void` or ValueError as the parser's do. VHW sets
    ``water_speed``, VBW ``water_velocity``, MWV R ``apparent``, VWT ``apparent_alt``, MWV T and
    MWD ``true``."""

    def __init__(self, readings: SensorReadings) -> None:
        self.readings = readings
        self.handlers: dict[str, SensorHandler] = {
            "VHW": self._vhw,
            "VBW": self._vbw,
            "MWV": self._mwv,
            "VWT": self._vwt,
            "MWD": self._mwd,
        }

    def _vhw(self, msg: pynmea2.NMEASentence, stamp: float | None) -> None:
        knots, kmh = optional_number(msg, "water_speed_knots"), optional_number(msg, "water_speed_km")
        if knots is None and kmh is None:
            raise Void("water_speed_knots")
        u_w = knots * KNOT_MPS if knots is not None else (kmh or 0.0) / 3.6
        self.readings.water_speed = Reading(_in_range("water speed [m/s]", u_w, *U_W_RANGE_MPS), stamp)

    def _vbw(self, msg: pynmea2.NMEASentence, stamp: float | None) -> None:
        require_valid(msg, "data_validity_water_spd")
        u_w = _in_range("longitudinal water speed [m/s]", number(msg, "lon_water_spd") * KNOT_MPS, *U_W_RANGE_MPS)
        trans = optional_number(msg, "trans_water_spd")
        v_w = None
        if trans is not None:
            v_w = _in_range("transverse water speed [m/s]", trans * KNOT_MPS, -V_W_LIMIT_MPS, V_W_LIMIT_MPS)
        self.readings.water_velocity = Reading((u_w, v_w), stamp)

    def _mwv(self, msg: pynmea2.NMEASentence, stamp: float | None) -> None:
        require_valid(msg, "status")
        reference, unit = text_of(msg, "reference"), text_of(msg, "wind_speed_units")
        if reference not in ("R", "T"):
            raise ValueError(f"MWV reference {reference!r} is not R or T")
        if unit not in WIND_UNITS_MPS:
            raise ValueError(f"MWV wind speed unit {unit!r} is not K, M or N")
        angle_deg = number(msg, "wind_angle")
        speed = _wind_speed(number(msg, "wind_speed") * WIND_UNITS_MPS[unit])
        if reference == "R":
            self.readings.apparent = Reading((speed, wrap_pi(math.radians(angle_deg))), stamp)
        else:
            self.readings.true = Reading(TrueWind(speed, math.radians(angle_deg), north=False), stamp)

    def _vwt(self, msg: pynmea2.NMEASentence, stamp: float | None) -> None:
        side = text_of(msg, "direction")
        if side not in ("L", "R"):
            raise ValueError(f"VWT direction {side!r} is not L or R")
        angle_deg = number(msg, "wind_angle_vessel")
        if not 0.0 <= angle_deg <= 180.0:
            raise ValueError(f"VWT angle {angle_deg} deg is not within 0-180")
        speeds = [
            (optional_number(msg, field), scale)
            for field, scale in (("wind_speed_meters", 1.0), ("wind_speed_knots", KNOT_MPS), ("wind_speed_km", 1 / 3.6))
        ]
        given = [value * scale for value, scale in speeds if value is not None]
        if not given:
            raise Void("wind_speed_meters")
        angle = math.radians(angle_deg) * (-1.0 if side == "L" else 1.0)
        self.readings.apparent_alt = Reading((_wind_speed(given[0]), wrap_pi(angle)), stamp)

    def _mwd(self, msg: pynmea2.NMEASentence, stamp: float | None) -> None:
        direction = number(msg, "direction_true")
        mps, knots = optional_number(msg, "wind_speed_meters"), optional_number(msg, "wind_speed_knots")
        if mps is None and knots is None:
            raise Void("wind_speed_meters")
        speed = mps if mps is not None else (knots or 0.0) * KNOT_MPS
        self.readings.true = Reading(TrueWind(_wind_speed(speed), math.radians(direction), north=True), stamp)
