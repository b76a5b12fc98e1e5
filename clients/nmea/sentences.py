"""NMEA 0183 sentences -> the service's telemetry samples (pynmea2): every rule of the mapping.

:class:`NmeaParser` takes one line at a time and returns the samples it completed; :class:`ActuatorMap`
turns engine rpm and rudder angle into the model's inputs. AIS lines are handed on untouched (to
:class:`clients.ais.AisTracker`, through ``on_ais``).

Sentences used
    RMC (UTC date + time, position, SOG knots, COG deg true, status A = valid, mode N = not valid),
    GGA (UTC time, position, quality 0 = no fix), GLL (position, UTC time, status A = valid, mode
    N = not valid), ZDA (UTC time with day, month, year: a date), HDT (true heading deg), ROT (rate of turn deg/min,
    status A), VTG (COG deg true, SOG knots, or km/h if knots are empty), RPM (source S = shaft /
    E = engine, number, rpm with "-" = astern, pitch %, status A), RSA (starboard or single rudder
    deg, "-" = to port, status A; port rudder, status A); for the optional sensor fields VHW and
    VBW (the speed log), MWV, VWT and MWD (the wind), mapped by :mod:`clients.nmea.sensors`. Any talker
    id. Encapsulated sentences (``!AIVDM``/``!AIVDO``: AIS) go to the AIS callback with the vessel
    clock (below).

Lines refused, each counted in ``stats`` by reason and skipped (never an exception)
    ``blank``; ``not_nmea`` (no ``$``/``!`` start: text, garbage); ``partial`` (a line that ends
    without a newline, i.e. a TCP connection or a file cut mid-sentence, unless it is a whole valid
    sentence; and the cut sentence before a new ``$``/``!`` on the same line: the new one is kept,
    since neither character can occur inside a sentence); ``no_checksum`` (real talkers always send
    ``*hh``, and a sentence without it cannot be told from a cut one: refused); ``bad_checksum``;
    ``unparsable`` (framing pynmea2 rejects, or a field that is not a finite number, a time or a
    coordinate, or a negative speed);
    ``unknown_type`` (valid, but not one of the sentences above); ``proprietary`` (``$P...``);
    ``void`` (a sentence that says its data is not valid: status V, GGA quality 0, empty fields).
    A line's leading NMEA 4 tag block (``\\...\\``) is dropped. ``lines`` counts every line read.

Samples: every rule of a sample is :mod:`clients.telemetry_mapping`'s (one mapping for both
gateways); the sentences give its readings, in SI units and radians
    * A fix is an RMC, GGA or GLL with a valid position. RMC gives date and time; GGA and GLL give
      only the time and take the date of the last RMC or dated ZDA (the next day when their time
      is more than 12 h before that sentence's: midnight passed). A ZDA without its date (many
      loggers leave day, month and year empty) is ``void``. A log with no date anywhere gives no
      samples (``no_date``) unless the parser is told the date the log starts on
      (``assume_date``, the command's ``--date``): its first fix then takes that date, and each
      sample dated so is counted ``date_assumed``, until a real date arrives. Sentences of one fix
      time are merged into one fix (position from the last of them); the fix becomes a sample when
      a newer fix time arrives or at the end of the input, so one sample per distinct fix time. A
      fix at or before the previous one (a repeat, or out of order) is dropped
      (``non_increasing``), so t increases strictly within and across batches.
    * The sentences without a time (HDT, ROT, VTG, RPM, RSA, the sensors') belong to the fix being
      assembled: a talker sends one block per fix, starting with RMC/GGA/GLL; a sample takes the
      latest of each received before the next fix time (stamped with the vessel clock: the
      mapping's ``max_age_s``).
    * The heading from HDT [deg -> rad]; the course from SOG [kn -> m/s: 1852/3600] and COG [deg
      -> rad] (RMC or VTG, as a pair from one sentence); the rate of turn from ROT [deg/min ->
      rad/s: pi / 180 / 60]; the revolutions from RPM [rpm / 60 -> Hz; source S = shaft / E =
      engine, pitch not used]; the rudder from RSA [deg -> rad; the mean of the starboard and port
      rudders when both are valid]. NMEA RSA and ROT are negative to port, as the mapping's.
    * A fix without a date yet (GGA before any RMC): ``no_date``, dropped.

The vessel clock
    ``NmeaParser.clock``: t of the latest fix sentence (None before the first dated one). AIS lines
    are stamped with it, since AIS reports carry only their UTC second.
"""

from __future__ import annotations

import datetime as dt
import functools
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import pynmea2
from pynmea2 import nmea_utils

from clients.constants import KNOT_MPS, LAT_LIMIT_DEG, LON_LIMIT_DEG, NMEA_CHECKSUM_RE, NMEA_MAX_AGE_S
from clients.nmea.fields import Void as _Void
from clients.nmea.fields import number as _number
from clients.nmea.fields import optional_number as _optional
from clients.nmea.fields import require_valid as _valid
from clients.nmea.fields import text_of as _field
from clients.nmea.sensors import SensorHandler, SensorSentences
from clients.telemetry_mapping import (
    ABSENT_INPUTS,
    MAPPING_APPROXIMATIONS,
    MAPPING_DROPS,
    ActuatorMap,
    Reading,
    Sample,
    SampleMapper,
    wrap_pi,
)

__all__ = [
    "ABSENT_INPUTS",
    "APPROXIMATIONS",
    "DROP_REASONS",
    "SKIP_REASONS",
    "ActuatorMap",
    "NmeaParser",
    "Sample",
    "wrap_pi",
]

#: counters of lines skipped, fixes dropped and samples approximated (``NmeaParser.stats`` keys)
SKIP_REASONS = (
    "blank",
    "not_nmea",
    "partial",
    "no_checksum",
    "bad_checksum",
    "unparsable",
    "unknown_type",
    "proprietary",
    "void",
)
DROP_REASONS = (*MAPPING_DROPS, "no_date", "non_increasing")
APPROXIMATIONS = (*MAPPING_APPROXIMATIONS, "date_assumed")
_HALF_DAY_S = 43200.0
#: a VTG speed in km/h per knot
_KMH_PER_KN = 1.852

T = TypeVar("T")


#: (SOG [m/s], COG [rad true] or None) of one RMC or VTG
_Course = tuple[float, float | None]


@dataclass
class _Fix:
    """The fix being assembled: its UTC time of day, unix time [s] (None while no RMC date is
    known) and the position [deg] of its latest sentence."""

    tod: dt.time
    t: float | None
    lat: float
    lon: float
    #: its date is the parser's ``assume_date`` (no RMC or ZDA date known)
    assumed: bool = False

    def same_time(self, tod: dt.time, t: float | None) -> bool:
        """Whether a sentence of time ``tod`` (unix time ``t``, if dated) belongs to this fix."""
        if self.t is not None and t is not None:
            return abs(self.t - t) < 1e-6
        return self.tod == tod


def _course(sog_kn: float | None, cog_deg: float | None) -> _Course | None:
    """(SOG [m/s], COG [rad] or None) of one sentence's knots and degrees; None without a speed."""
    if sog_kn is not None and sog_kn < 0:
        raise ValueError(f"speed over ground {sog_kn} kn is negative")
    if sog_kn is None:
        return None
    return sog_kn * KNOT_MPS, None if cog_deg is None else math.radians(cog_deg)


def _position(msg: pynmea2.NMEASentence) -> tuple[float, float]:
    """(lat, lon) [deg] from the lat/lat_dir/lon/lon_dir fields of RMC, GGA and GLL."""
    lat_s, lon_s = _field(msg, "lat"), _field(msg, "lon")
    ns, ew = _field(msg, "lat_dir"), _field(msg, "lon_dir")
    if not (lat_s and lon_s and ns and ew):
        raise _Void("position")
    if ns not in ("N", "S") or ew not in ("E", "W"):
        raise ValueError(f"hemisphere {ns!r}/{ew!r} is not N/S and E/W")
    lat = nmea_utils.dm_to_sd(lat_s) * (1.0 if ns == "N" else -1.0)
    lon = nmea_utils.dm_to_sd(lon_s) * (1.0 if ew == "E" else -1.0)
    if not (abs(lat) <= LAT_LIMIT_DEG and abs(lon) <= LON_LIMIT_DEG):
        raise ValueError(f"position {lat}, {lon} out of range")
    return lat, lon


def _parse(text: str) -> pynmea2.NMEASentence | str:
    """The sentence, or the reason it is refused (a ``stats`` key)."""
    if text.startswith("$P"):
        return "proprietary"
    if not NMEA_CHECKSUM_RE.search(text):
        return "no_checksum"
    try:
        return pynmea2.parse(text, check=True)
    except pynmea2.ChecksumError:
        return "bad_checksum"
    except pynmea2.SentenceTypeError:
        return "unknown_type"
    except (pynmea2.ParseError, ValueError):
        return "unparsable"


class NmeaParser:
    """NMEA 0183 lines -> telemetry samples (module docstring: every rule and counter).

    ``actuators``: the thrust/rudder map; ``max_age_s``: vessel time [s] a value of a sentence
    without a time stays usable (> 0, else ValueError); ``on_ais(sentence, clock)``: receives each
    AIS sentence with the vessel clock [s] (or None before the first fix); ``assume_date``: the
    UTC date a log without RMC or dated ZDA starts on (None: such fixes are ``no_date``). ``stats`` counts lines,
    sentences, fixes and samples, and every reason a line was refused or a fix dropped; ``clock``
    is the vessel clock [s]."""

    def __init__(
        self,
        actuators: ActuatorMap | None = None,
        max_age_s: float = NMEA_MAX_AGE_S,
        on_ais: Callable[[str, float | None], None] | None = None,
        assume_date: dt.date | None = None,
    ) -> None:
        self.stats: Counter[str] = Counter()
        self.mapping = SampleMapper(actuators, max_age_s, self.stats)  # every rule of a sample
        self.actuators, self.max_age_s = self.mapping.actuators, max_age_s
        self.on_ais = on_ais
        self.assume_date = assume_date
        self.clock: float | None = None
        self._fix: _Fix | None = None
        self._last_t: float | None = None  # t of the latest fix (emitted or dropped)
        self._dated: tuple[dt.date, float] | None = None  # (date, t) of the latest RMC or dated ZDA
        self._assumed: tuple[dt.date, float] | None = None  # (assume_date, t) of the first fix dated by it
        self._readings: dict[str, Callable[[pynmea2.NMEASentence], None]] = {
            "HDT": self._hdt,
            "ROT": self._rot_sentence,
            "VTG": self._vtg,
            "RPM": self._rpm_sentence,
            "RSA": self._rsa,
        }
        self.sensors = SensorSentences(self.mapping.sensors)  # the speed log and the anemometer
        for kind, handler in self.sensors.handlers.items():
            self._readings[kind] = functools.partial(self._sensor_sentence, handler)

    # --- lines ---------------------------------------------------------------------------------
    def feed(self, line: str, terminated: bool = True) -> list[Sample]:
        """One line (with or without its CR LF); ``terminated``: it ended with a newline (False: the
        end of a file or connection cut it). Returns the samples it completed (0 or 1); a line it
        refuses is counted in ``stats`` by reason, never raised."""
        self.stats["lines"] += 1
        text = line.strip()
        if text.startswith("\\"):  # NMEA 4 tag block
            end = text.find("\\", 1)
            text = text[end + 1 :] if end > 0 else ""
        if not text:
            self.stats["blank"] += 1
            return []
        start = max(text.rfind("$"), text.rfind("!"))
        if start < 0:
            self.stats["not_nmea"] += 1
            return []
        if start > 0:
            self.stats["partial"] += 1  # a cut sentence (or garbage) before a new one
            text = text[start:]
        if text.startswith("!"):
            self._ais(text, terminated)
            return []
        parsed = _parse(text)
        if isinstance(parsed, str):
            self.stats[parsed if terminated else "partial"] += 1
            return []
        try:
            return self._sentence(parsed)
        except _Void:
            self.stats["void"] += 1
        except ValueError:
            self.stats["unparsable"] += 1
        return []

    def finish(self) -> list[Sample]:
        """End of input: the fix being assembled as a sample (if complete)."""
        fix, self._fix = self._fix, None
        return self._emit(fix) if fix is not None else []

    def _ais(self, text: str, terminated: bool) -> None:
        """An encapsulated (AIS) sentence, to ``on_ais`` with the vessel clock; a cut one is partial."""
        if not terminated and not NMEA_CHECKSUM_RE.search(text):
            self.stats["partial"] += 1
            return
        self.stats["ais_lines"] += 1
        if self.on_ais is not None:
            self.on_ais(text, self.clock)

    # --- sentences -----------------------------------------------------------------------------
    def _sentence(self, msg: pynmea2.NMEASentence) -> list[Sample]:
        kind = getattr(msg, "sentence_type", None)
        if kind == "RMC":
            return self._rmc_sentence(msg)
        if kind == "GGA":
            return self._gga(msg)
        if kind == "GLL":
            return self._gll(msg)
        if kind == "ZDA":
            self._zda(msg)
            self.stats["sentences"] += 1
            return []
        reading = self._readings.get(kind) if isinstance(kind, str) else None
        if reading is None:
            self.stats["unknown_type"] += 1
            return []
        reading(msg)
        self.stats["sentences"] += 1
        return []

    def _rmc_sentence(self, msg: pynmea2.NMEASentence) -> list[Sample]:
        _valid(msg, "status")
        if _field(msg, "mode_indicator") == "N":
            raise _Void("mode_indicator")
        tod = nmea_utils.timestamp(_field(msg, "timestamp"))
        date = nmea_utils.datestamp(_field(msg, "datestamp"))
        lat, lon = _position(msg)
        t = dt.datetime.combine(date, tod).timestamp()
        course = _course(_optional(msg, "spd_over_grnd"), _optional(msg, "true_course"))
        out = self._fix_sentence(tod, t, lat, lon)
        if out is not None:
            self._dated = (date, t)
            if course is not None:
                self.mapping.course = Reading(course, self.clock)
        return out or []

    def _gga(self, msg: pynmea2.NMEASentence) -> list[Sample]:
        if _field(msg, "gps_qual") in ("", "0"):
            raise _Void("gps_qual")
        return self._timed_fix(nmea_utils.timestamp(_field(msg, "timestamp")), *_position(msg))

    def _gll(self, msg: pynmea2.NMEASentence) -> list[Sample]:
        _valid(msg, "status")
        if _field(msg, "faa_mode") == "N":
            raise _Void("faa_mode")
        return self._timed_fix(nmea_utils.timestamp(_field(msg, "timestamp")), *_position(msg))

    def _zda(self, msg: pynmea2.NMEASentence) -> None:
        day, month, year = (_field(msg, name) for name in ("day", "month", "year"))
        if not (day and month and year):
            raise _Void("date")
        tod = nmea_utils.timestamp(_field(msg, "timestamp"))
        date = dt.date(int(year), int(month), int(day))
        self._dated = (date, dt.datetime.combine(date, tod).timestamp())

    def _timed_fix(self, tod: dt.time, lat: float, lon: float) -> list[Sample]:
        """A fix of a sentence with a time of day only (GGA, GLL): dated by the latest RMC or ZDA,
        else by ``assume_date``, else undated (module docstring)."""
        reference, assumed = self._dated, False
        if reference is None and self.assume_date is not None:
            if self._assumed is None:
                self._assumed = (self.assume_date, dt.datetime.combine(self.assume_date, tod).timestamp())
            reference, assumed = self._assumed, True
        t: float | None = None
        if reference is not None:
            date, ref_t = reference
            t = dt.datetime.combine(date, tod).timestamp()
            if t < ref_t - _HALF_DAY_S:  # past midnight since the dating sentence
                t += 2 * _HALF_DAY_S
        out = self._fix_sentence(tod, t, lat, lon)
        if out is not None and assumed and t is not None and self._fix is not None and self._fix.t == t:
            self._fix.assumed = True
            self._assumed = (dt.datetime.fromtimestamp(t, dt.UTC).date(), t)  # the next day's rolls on
        return out or []

    def _sensor_sentence(self, handler: SensorHandler, msg: pynmea2.NMEASentence) -> None:
        handler(msg, self.clock)

    def _hdt(self, msg: pynmea2.NMEASentence) -> None:
        self.mapping.heading = Reading(math.radians(_number(msg, "heading")), self.clock)

    def _rot_sentence(self, msg: pynmea2.NMEASentence) -> None:
        _valid(msg, "status")
        self.mapping.rate_of_turn = Reading(math.radians(_number(msg, "rate_of_turn")) / 60.0, self.clock)

    def _vtg(self, msg: pynmea2.NMEASentence) -> None:
        knots, kmh = _optional(msg, "spd_over_grnd_kts"), _optional(msg, "spd_over_grnd_kmph")
        sog_kn = knots if knots is not None else kmh / _KMH_PER_KN if kmh is not None else None
        course = _course(sog_kn, _optional(msg, "true_track"))
        if course is None:
            raise _Void("spd_over_grnd")
        self.mapping.course = Reading(course, self.clock)

    def _rpm_sentence(self, msg: pynmea2.NMEASentence) -> None:
        _valid(msg, "status")
        source = _field(msg, "source")
        if source not in ("S", "E"):
            raise ValueError(f"RPM source {source!r} is not S or E")
        number = str(int(_field(msg, "engine_no") or 0))
        self.mapping.revolutions[(source, number)] = Reading(_number(msg, "speed") / 60.0, self.clock)

    def _rsa(self, msg: pynmea2.NMEASentence) -> None:
        angles = [
            _number(msg, a)
            for a, s in (("rsa_starboard", "rsa_starboard_status"), ("rsa_port", "rsa_port_status"))
            if _field(msg, s) == "A"
        ]
        if not angles:
            raise _Void("rsa status")
        self.mapping.rudder = Reading(math.radians(sum(angles) / len(angles)), self.clock)

    def _fix_sentence(self, tod: dt.time, t: float | None, lat: float, lon: float) -> list[Sample] | None:
        """A position at a fix time: merged, or a new fix (emitting the last). None if it is dropped."""
        fix = self._fix
        if fix is not None and fix.same_time(tod, t):
            self.stats["sentences"] += 1
            fix.lat, fix.lon = lat, lon
            if fix.t is None and t is not None:
                fix.t = t
                self._tick(t)
            return []
        newest = fix.t if fix is not None and fix.t is not None else self._last_t
        if t is not None and newest is not None and t <= newest:
            self.stats["non_increasing"] += 1
            return None
        self.stats["sentences"] += 1
        self._fix = _Fix(tod, t, lat, lon)
        self.stats["fixes"] += 1
        out = self._emit(fix) if fix is not None else []
        if t is not None:
            self._tick(t)
        return out

    def _tick(self, t: float) -> None:
        """The vessel clock moves to ``t``; values heard before the first clock count from now."""
        if self.clock is None:
            self.mapping.stamp_unstamped(t)
        self.clock = t

    # --- samples -------------------------------------------------------------------------------
    def _emit(self, fix: _Fix) -> list[Sample]:
        """The fix as a sample ([] if it is dropped: no date, or the mapping's rules)."""
        t = fix.t
        if t is None:
            self.stats["no_date"] += 1
            return []
        self._last_t = t
        sample = self.mapping.sample(t, fix.lat, fix.lon)
        if sample is None:
            return []
        if fix.assumed:
            self.stats["date_assumed"] += 1
        return [sample]
