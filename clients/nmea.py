"""NMEA 0183 gateway: vessel sentences (and AIS) from a file, stdin, TCP or UDP to the service.

:class:`NmeaParser` turns NMEA 0183 lines into the service's telemetry samples (pynmea2),
:class:`FileSource`, :class:`TcpSource` and :class:`UdpSource` read lines, and :class:`NmeaGateway`
posts samples and AIS targets (:mod:`clients.ais`) through :class:`clients.gateway.GatewayClient`.
``asv-twin gateway-nmea`` (clients/cli.py) runs it.

Sentences used
    RMC (UTC date + time, position, SOG knots, COG deg true, status A = valid, mode N = not valid),
    GGA (UTC time, position, quality 0 = no fix), HDT (true heading deg), ROT (rate of turn deg/min,
    status A), VTG (COG deg true, SOG knots, or km/h if knots are empty), RPM (source S = shaft /
    E = engine, number, rpm with "-" = astern, pitch %, status A), RSA (starboard or single rudder
    deg, "-" = to port, status A; port rudder, status A). Any talker id. Encapsulated sentences
    (``!AIVDM``/``!AIVDO``: AIS) go to the AIS callback with the vessel clock (below).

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

Samples (the service's JSON, SI units and radians)
    ``{"t", "lat", "lon", "psi", "u", "v", "r", "tau_u", "tau_r"}``: t [s] UTC unix time, lat/lon
    [deg], psi [rad, wrapped to [-pi, pi)], u/v [m/s] body surge/sway, r [rad/s], tau_u [N],
    tau_r [N m].

    * A fix is an RMC or GGA with a valid position. RMC gives date and time; GGA gives only the time
      and takes the date of the last RMC (the next day when its time is more than 12 h before that
      RMC's: midnight passed). Sentences of one fix time are merged into one fix (position from
      the last of them); the fix becomes a sample when a newer fix time arrives or at the end of
      the input, so one sample per distinct fix time. A fix at or before the previous one (a
      repeat, or out of order) is dropped (``non_increasing``), so t increases strictly within and
      across batches.
    * The sentences without a time (HDT, ROT, VTG, RPM, RSA) belong to the fix being assembled: a
      talker sends one block per fix, starting with RMC/GGA; a sample takes the latest of each
      received before the next fix time. A value is used only if received within ``max_age_s`` of
      vessel time (default 5 s) before the fix; a talker that stops sending one does not leave it
      frozen in the samples.
    * psi from HDT. Without a (fresh) heading the fix is incomplete: dropped, ``no_heading``.
    * Body velocities from the latest SOG U [kn -> m/s: 1852/3600] and COG chi (RMC or VTG, as a
      pair from one sentence): u = U cos(chi - psi), v = U sin(chi - psi). A COG left empty with
      U < 0.2 kn is a vessel at rest (u = v = 0); no SOG, or no COG while moving: ``no_velocity``,
      dropped. A fix without a date yet (GGA before any RMC): ``no_date``, dropped.
    * r from ROT [deg/min -> rad/s: pi / 180 / 60]. Without a fresh ROT, r is the wrapped heading
      difference to the previous sample over their time difference (a backward difference: it lags
      half a fix interval), counted ``r_from_heading``; without a previous sample within
      ``max_age_s`` either, r = 0, counted ``r_unknown``.
    * tau from the vessel's actuators through :class:`ActuatorMap` (below); without a fresh RPM
      tau_u = 0 (``tau_u_zero``), without a fresh RSA tau_r = 0 (``tau_r_zero``).

The thrust/rudder map (:class:`ActuatorMap`, every field overridable on the command line)
    tau_u = TAU_U_MAX * (n / RPM_MAX)^2 for n >= 0 (ahead), tau_u = -TAU_U_ASTERN_MAX * (n / RPM_MAX)^2
    for n < 0 (astern: the propeller's astern thrust has its own, lower limit), |n| clipped to
    RPM_MAX; TAU_U_MAX = 13100 N and TAU_U_ASTERN_MAX = 6550 N (the Telemetron's surge-force
    limits, ../shared/reference/telemetron.md), RPM_MAX = 3000 rpm. With several engines, tau_u is
    the mean of the map over the latest reading of each (equal rpm on all gives the map's value);
    shaft readings (S) are used when there are any, else engine readings (E), so RPM_MAX is the
    maximum of whichever the vessel sends. Pitch is not used (a fixed-pitch propeller).
    tau_r = TAU_R_MAX * clip(delta / DELTA_MAX, -1, 1), TAU_R_MAX = 2580 N m (the Telemetron's
    yaw-moment limit), DELTA_MAX = 35 deg; delta is the RSA angle (the mean of the starboard and
    port rudders when both are valid). Signs: NMEA RSA and ROT are negative to port, so a
    starboard rudder (delta > 0) gives tau_r > 0, the yaw moment that turns the bow to starboard
    (r > 0: clockwise seen from above, the NED convention of twin_core).

The vessel clock
    ``NmeaParser.clock``: t of the latest fix sentence (None before the first dated one). AIS lines
    are stamped with it, since AIS reports carry only their UTC second.

Sources (``open_source``)
    a file path (read to its end), ``-`` (stdin, to its end), ``tcp://HOST:PORT`` (a client of an
    NMEA server: lines are buffered across reads; when the connection drops it reconnects with
    exponential backoff, 0.5 s doubling up to 10 s, or with ``once`` it stops), ``udp://HOST:PORT``
    (binds and receives datagrams; each carries one or more lines, the end of a datagram ends a
    line). A line longer than 1024 characters without a newline is cut there (``partial``).

The gateway (:class:`NmeaGateway`)
    posts a batch every ``batch_size`` samples or every ``batch_interval_s`` of wall time. If the
    vessel has no origin, it is set from the first sample's position (before that sample is
    posted). The AIS targets updated since the last post go with each batch (once the vessel has an
    origin). A batch not acknowledged in full (after the client's retries) stops the gateway with
    the service's message, a stream too (the command exits 1: run a long-lived gateway under a
    supervisor that restarts it; the service is idempotent on t, so a resent batch never doubles).
    At the end of the input, or when ``stop`` is set (SIGINT/SIGTERM), the
    pending fix and samples are posted before it returns.
"""

from __future__ import annotations

import datetime as dt
import math
import os
import re
import select
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple
from urllib.parse import urlsplit

import pynmea2
from pynmea2 import nmea_utils

if TYPE_CHECKING:
    from clients.ais import AisTracker
    from clients.gateway import GatewayClient

KNOT_MPS = 1852.0 / 3600.0
#: a vessel slower than this without a course over ground is at rest [kn]
STATIONARY_SOG_KN = 0.2
#: a sentence ends with ``*hh``: two hex digits, the XOR of the characters between ``$``/``!`` and ``*``
CHECKSUM_RE = re.compile(r"\*[0-9A-Fa-f]{2}$")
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
DROP_REASONS = ("no_heading", "no_velocity", "no_date", "non_increasing")
APPROXIMATIONS = ("r_from_heading", "r_unknown", "tau_u_zero", "tau_r_zero")
MAX_LINE_CHARS = 1024
#: the service takes at most this many targets in one POST
MAX_TARGETS_PER_POST = 1000
_HALF_DAY_S = 43200.0


def wrap_pi(a: float) -> float:
    """An angle [rad] wrapped to [-pi, pi)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w


@dataclass(frozen=True)
class ActuatorMap:
    """Engine rpm and rudder angle -> the model's inputs tau_u [N], tau_r [N m] (module docstring)."""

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
        """Surge force [N] at ``rpm`` (negative: astern)."""
        k = min(abs(rpm) / self.rpm_max, 1.0) ** 2
        return self.tau_u_max_n * k if rpm >= 0 else -self.tau_u_astern_max_n * k

    def tau_r(self, rudder_deg: float) -> float:
        """Yaw moment [N m] at rudder angle ``rudder_deg`` (positive: starboard)."""
        return self.tau_r_max_nm * max(-1.0, min(1.0, rudder_deg / self.rudder_max_deg))


class _Void(Exception):
    """A sentence that says its data is not valid (or leaves the data empty)."""


@dataclass
class _Value:
    """A value from a sentence without a time, with the vessel clock when it came (None: before any)."""

    value: Any
    stamp: float | None


@dataclass
class _Fix:
    tod: dt.time  # UTC time of day
    t: float | None  # unix time [s]; None while no RMC date is known
    lat: float
    lon: float

    def same_time(self, tod: dt.time, t: float | None) -> bool:
        if self.t is not None and t is not None:
            return abs(self.t - t) < 1e-6
        return self.tod == tod


def _field(msg: pynmea2.NMEASentence, name: str) -> str:
    i = msg.name_to_idx[name]
    return msg.data[i].strip() if i < len(msg.data) else ""


def _optional(msg: pynmea2.NMEASentence, name: str) -> float | None:
    """A numeric field, None if empty; a malformed or non-finite one is a ValueError (unparsable)."""
    text = _field(msg, name)
    if not text:
        return None
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {text!r} is not a finite number")
    return value


def _number(msg: pynmea2.NMEASentence, name: str) -> float:
    """A numeric field that must be there (an empty one is void)."""
    value = _optional(msg, name)
    if value is None:
        raise _Void(name)
    return value


def _course(sog_kn: float | None, cog_deg: float | None) -> tuple[float, float | None] | None:
    """(SOG [kn], COG [deg] or None) of one sentence; None without a speed."""
    if sog_kn is not None and sog_kn < 0:
        raise ValueError(f"speed over ground {sog_kn} kn is negative")
    return None if sog_kn is None else (sog_kn, cog_deg)


def _valid(msg: pynmea2.NMEASentence, name: str) -> None:
    if _field(msg, name) != "A":
        raise _Void(name)


def _position(msg: pynmea2.NMEASentence) -> tuple[float, float]:
    """(lat, lon) [deg] from the lat/lat_dir/lon/lon_dir fields of RMC and GGA."""
    lat_s, lon_s = _field(msg, "lat"), _field(msg, "lon")
    ns, ew = _field(msg, "lat_dir"), _field(msg, "lon_dir")
    if not (lat_s and lon_s and ns and ew):
        raise _Void("position")
    if ns not in ("N", "S") or ew not in ("E", "W"):
        raise ValueError(f"hemisphere {ns!r}/{ew!r} is not N/S and E/W")
    lat = nmea_utils.dm_to_sd(lat_s) * (1.0 if ns == "N" else -1.0)
    lon = nmea_utils.dm_to_sd(lon_s) * (1.0 if ew == "E" else -1.0)
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise ValueError(f"position {lat}, {lon} out of range")
    return lat, lon


class NmeaParser:
    """NMEA 0183 lines -> telemetry samples (module docstring: every rule and counter).

    ``actuators``: the thrust/rudder map; ``max_age_s``: vessel time [s] a value of a sentence
    without a time stays usable; ``on_ais(sentence, clock)``: receives each AIS sentence with the
    vessel clock [s] (or None before the first fix)."""

    def __init__(
        self,
        actuators: ActuatorMap | None = None,
        max_age_s: float = 5.0,
        on_ais: Callable[[str, float | None], None] | None = None,
    ) -> None:
        if not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s}")
        self.actuators = actuators or ActuatorMap()
        self.max_age_s = max_age_s
        self.on_ais = on_ais
        self.stats: Counter[str] = Counter()
        self.clock: float | None = None
        self._fix: _Fix | None = None
        self._last_t: float | None = None  # t of the latest fix (emitted or dropped)
        self._prev: tuple[float, float] | None = None  # (t, psi) of the latest sample
        self._rmc: tuple[dt.date, float] | None = None  # (date, t) of the latest RMC
        self._values: dict[str, _Value] = {}
        self._rpm: dict[tuple[str, int], _Value] = {}

    # --- lines ---------------------------------------------------------------------------------
    def feed(self, line: str, terminated: bool = True) -> list[dict[str, float]]:
        """One line (with or without its CR LF); ``terminated``: it ended with a newline (False: the
        end of a file or connection cut it). Returns the samples it completed (0 or 1)."""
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
            if not terminated and not CHECKSUM_RE.search(text):
                self.stats["partial"] += 1
                return []
            self.stats["ais_lines"] += 1
            if self.on_ais is not None:
                self.on_ais(text, self.clock)
            return []
        reason, msg = self._parse(text)
        if reason is not None:
            self.stats[reason if terminated else "partial"] += 1
            return []
        try:
            return self._sentence(msg)
        except _Void:
            self.stats["void"] += 1
        except ValueError:
            self.stats["unparsable"] += 1
        return []

    def finish(self) -> list[dict[str, float]]:
        """End of input: the fix being assembled as a sample (if complete)."""
        fix, self._fix = self._fix, None
        return self._emit(fix) if fix is not None else []

    @staticmethod
    def _parse(text: str) -> tuple[str | None, Any]:
        """(None, sentence), or (the reason it is refused, None)."""
        if text.startswith("$P"):
            return "proprietary", None
        if not CHECKSUM_RE.search(text):
            return "no_checksum", None
        try:
            return None, pynmea2.parse(text, check=True)
        except pynmea2.ChecksumError:
            return "bad_checksum", None
        except pynmea2.SentenceTypeError:
            return "unknown_type", None
        except (pynmea2.ParseError, ValueError):
            return "unparsable", None

    # --- sentences -----------------------------------------------------------------------------
    def _sentence(self, msg: pynmea2.NMEASentence) -> list[dict[str, float]]:
        kind = getattr(msg, "sentence_type", None)
        if kind == "RMC":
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
                self._rmc = (date, t)
                if course is not None:
                    self._set("course", course)
            return out or []
        if kind == "GGA":
            if _field(msg, "gps_qual") in ("", "0"):
                raise _Void("gps_qual")
            tod = nmea_utils.timestamp(_field(msg, "timestamp"))
            lat, lon = _position(msg)
            t = None
            if self._rmc is not None:
                date, rmc_t = self._rmc
                t = dt.datetime.combine(date, tod).timestamp()
                if t < rmc_t - _HALF_DAY_S:  # past midnight since that RMC
                    t += 2 * _HALF_DAY_S
            return self._fix_sentence(tod, t, lat, lon) or []
        if kind == "HDT":
            self._set("heading", _number(msg, "heading"))
        elif kind == "ROT":
            _valid(msg, "status")
            self._set("rot", _number(msg, "rate_of_turn"))
        elif kind == "VTG":
            knots, kmh = _optional(msg, "spd_over_grnd_kts"), _optional(msg, "spd_over_grnd_kmph")
            course = _course(
                knots if knots is not None else kmh / 1.852 if kmh is not None else None, _optional(msg, "true_track")
            )
            if course is None:
                raise _Void("spd_over_grnd")
            self._set("course", course)
        elif kind == "RPM":
            _valid(msg, "status")
            source = _field(msg, "source")
            if source not in ("S", "E"):
                raise ValueError(f"RPM source {source!r} is not S or E")
            number = int(_field(msg, "engine_no") or 0)
            self._rpm[(source, number)] = _Value(_number(msg, "speed"), self.clock)
        elif kind == "RSA":
            angles = [
                _number(msg, a)
                for a, s in (("rsa_starboard", "rsa_starboard_status"), ("rsa_port", "rsa_port_status"))
                if _field(msg, s) == "A"
            ]
            if not angles:
                raise _Void("rsa status")
            self._set("rudder", sum(angles) / len(angles))
        else:
            self.stats["unknown_type"] += 1
            return []
        self.stats["sentences"] += 1
        return []

    def _set(self, key: str, value: Any) -> None:
        self._values[key] = _Value(value, self.clock)

    def _fix_sentence(self, tod: dt.time, t: float | None, lat: float, lon: float) -> list[dict[str, float]] | None:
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
            for v in [*self._values.values(), *self._rpm.values()]:
                v.stamp = t
        self.clock = t

    # --- samples -------------------------------------------------------------------------------
    def _fresh(self, value: _Value | None, t: float) -> Any:
        if value is None or (value.stamp is not None and t - value.stamp > self.max_age_s):
            return None
        return value.value

    def _emit(self, fix: _Fix) -> list[dict[str, float]]:
        t = fix.t
        if t is None:
            self.stats["no_date"] += 1
            return []
        self._last_t = t
        heading = self._fresh(self._values.get("heading"), t)
        if heading is None:
            self.stats["no_heading"] += 1
            return []
        psi = wrap_pi(math.radians(heading))
        course = self._fresh(self._values.get("course"), t)
        if course is None or (course[1] is None and course[0] >= STATIONARY_SOG_KN):
            self.stats["no_velocity"] += 1
            return []
        sog_kn, cog_deg = course
        if cog_deg is None:
            u = v = 0.0
        else:
            speed, beta = sog_kn * KNOT_MPS, math.radians(cog_deg - heading)
            u, v = speed * math.cos(beta), speed * math.sin(beta)
        rot = self._fresh(self._values.get("rot"), t)
        if rot is not None:
            r = math.radians(rot) / 60.0
        elif self._prev is not None and t - self._prev[0] <= self.max_age_s:
            r = wrap_pi(psi - self._prev[1]) / (t - self._prev[0])
            self.stats["r_from_heading"] += 1
        else:
            r = 0.0
            self.stats["r_unknown"] += 1
        self._prev = (t, psi)
        self.stats["samples"] += 1
        return [
            {
                "t": t,
                "lat": fix.lat,
                "lon": fix.lon,
                "psi": psi,
                "u": u,
                "v": v,
                "r": r,
                "tau_u": self._tau_u(t),
                "tau_r": self._tau_r(t),
            }
        ]

    def _tau_u(self, t: float) -> float:
        readings = {key: self._fresh(v, t) for key, v in self._rpm.items()}
        readings = {key: rpm for key, rpm in readings.items() if rpm is not None}
        source = "S" if any(s == "S" for s, _ in readings) else "E"
        rpms = [rpm for (s, _), rpm in readings.items() if s == source]
        if not rpms:
            self.stats["tau_u_zero"] += 1
            return 0.0
        return sum(self.actuators.tau_u(n) for n in rpms) / len(rpms)

    def _tau_r(self, t: float) -> float:
        rudder = self._fresh(self._values.get("rudder"), t)
        if rudder is None:
            self.stats["tau_r_zero"] += 1
            return 0.0
        return self.actuators.tau_r(rudder)


# --- sources -------------------------------------------------------------------------------------
class Line(NamedTuple):
    """A line of text without its newline; ``terminated``: False where the input ended (or a line
    over MAX_LINE_CHARS was cut) before a newline."""

    text: str
    terminated: bool


class LineSplitter:
    """Bytes as they arrive (any chunks) -> whole lines; the rest is kept for the next chunk."""

    def __init__(self) -> None:
        self._buf = b""

    def feed(self, data: bytes) -> list[Line]:
        self._buf += data
        *whole, self._buf = self._buf.split(b"\n")
        out = [Line(w.decode("ascii", "replace"), True) for w in whole]
        if len(self._buf) > MAX_LINE_CHARS:
            out.append(Line(self._buf.decode("ascii", "replace"), False))
            self._buf = b""
        return out

    def rest(self) -> Line | None:
        """What is left without a newline (cleared), or None."""
        rest, self._buf = self._buf, b""
        return Line(rest.decode("ascii", "replace"), False) if rest.strip() else None


class Source:
    """Lines from somewhere: ``lines(stop)`` yields :class:`Line` and, when nothing came for
    ``tick_s``, None (so the caller can post on time and see ``stop``), until the input ends or
    ``stop`` is set. ``stats`` counts connections and datagrams."""

    def __init__(self, tick_s: float = 0.2) -> None:
        self.tick_s = tick_s
        self.stats: Counter[str] = Counter()

    def lines(self, stop: threading.Event) -> Iterator[Line | None]:
        raise NotImplementedError


class FileSource(Source):
    """A file read to its end, or stdin (``path`` = ``-``) to its end."""

    def __init__(self, path: str, tick_s: float = 0.2) -> None:
        super().__init__(tick_s)
        self.path = path

    def lines(self, stop: threading.Event) -> Iterator[Line | None]:
        stream = sys.stdin.buffer if self.path == "-" else open(self.path, "rb")  # noqa: SIM115 - closed in the finally below
        splitter = LineSplitter()
        try:
            fd = stream.fileno()
            while not stop.is_set():
                if not select.select([fd], [], [], self.tick_s)[0]:
                    yield None
                    continue
                data = os.read(fd, 65536)
                if not data:
                    break
                yield from splitter.feed(data)
            rest = splitter.rest()
            if rest is not None:
                yield rest
        finally:
            if stream is not sys.stdin.buffer:
                stream.close()


class TcpSource(Source):
    """A client of an NMEA server on ``host:port``. When the connection drops (or cannot be made)
    it reconnects with exponential backoff (``backoff_s`` doubling up to ``max_backoff_s``; reset
    once data arrives); with ``once`` it stops at the end of the first connection instead (and a
    failed connect raises ConnectionError)."""

    def __init__(
        self,
        host: str,
        port: int,
        once: bool = False,
        tick_s: float = 0.2,
        backoff_s: float = 0.5,
        max_backoff_s: float = 10.0,
        connect_timeout_s: float = 5.0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__(tick_s)
        self.host, self.port, self.once = host, port, once
        self.backoff_s, self.max_backoff_s, self.connect_timeout_s = backoff_s, max_backoff_s, connect_timeout_s
        self.log = log or (lambda _text: None)

    def lines(self, stop: threading.Event) -> Iterator[Line | None]:
        delay = self.backoff_s
        while not stop.is_set():
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
            except OSError as exc:
                self.stats["connect_failures"] += 1
                if self.once:
                    raise ConnectionError(f"tcp://{self.host}:{self.port}: {exc}") from exc
                self.log(f"tcp://{self.host}:{self.port}: {exc}; trying again in {delay:g} s")
            else:
                self.stats["connects"] += 1
                self.log(f"connected to tcp://{self.host}:{self.port}")
                splitter = LineSplitter()
                with sock:
                    sock.settimeout(self.tick_s)
                    while not stop.is_set():
                        try:
                            data = sock.recv(65536)
                        except TimeoutError:
                            yield None
                            continue
                        except OSError:
                            data = b""
                        if not data:
                            self.stats["disconnects"] += 1
                            break
                        delay = self.backoff_s
                        yield from splitter.feed(data)
                rest = splitter.rest()
                if rest is not None:
                    yield rest
                if self.once:
                    return
                self.log(f"tcp://{self.host}:{self.port}: the connection ended; reconnecting in {delay:g} s")
            deadline = time.monotonic() + delay
            while not stop.is_set() and time.monotonic() < deadline:
                stop.wait(min(self.tick_s, max(0.0, deadline - time.monotonic())))
                yield None
            delay = min(2.0 * delay, self.max_backoff_s)


class UdpSource(Source):
    """Datagrams received on ``host:port`` (bound here; port 0: any free port, see ``address``
    once ``ready`` is set). Each datagram holds whole lines: its end ends a line."""

    def __init__(self, host: str, port: int, tick_s: float = 0.2) -> None:
        super().__init__(tick_s)
        self.host, self.port = host, port
        self.address: tuple[str, int] | None = None
        self.ready = threading.Event()

    def lines(self, stop: threading.Event) -> Iterator[Line | None]:
        family, kind, proto, _name, addr = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(addr)
            sock.settimeout(self.tick_s)
            self.address = sock.getsockname()[:2]
            self.ready.set()
            while not stop.is_set():
                try:
                    data, _peer = sock.recvfrom(65535)
                except TimeoutError:
                    yield None
                    continue
                self.stats["datagrams"] += 1
                splitter = LineSplitter()
                yield from splitter.feed(data)
                rest = splitter.rest()
                if rest is not None:
                    yield Line(rest.text, True)


def open_source(spec: str, once: bool = False, log: Callable[[str], None] | None = None) -> Source:
    """``FILE``, ``-``, ``tcp://HOST:PORT`` or ``udp://HOST:PORT`` -> a :class:`Source` (``once`` and
    ``log``, for its connections: :class:`TcpSource`)."""
    if spec.startswith(("tcp://", "udp://")):
        url = urlsplit(spec)
        try:
            port = url.port
        except ValueError as exc:
            raise ValueError(f"--source {spec!r}: {exc}") from exc
        if not url.hostname or port is None:
            raise ValueError(f"--source {spec!r}: give {url.scheme}://HOST:PORT")
        return (
            TcpSource(url.hostname, port, once=once, log=log) if url.scheme == "tcp" else UdpSource(url.hostname, port)
        )
    if spec != "-" and not os.path.isfile(spec):
        raise ValueError(f"--source {spec!r}: no such file (or give -, tcp://HOST:PORT or udp://HOST:PORT)")
    return FileSource(spec)


# --- the gateway ---------------------------------------------------------------------------------
@dataclass
class GatewayReport:
    """What a gateway run did. ``origin``: (lat, lon) [deg] if this run set the vessel's origin;
    ``error``: why it stopped early (None: the input ended or it was stopped)."""

    batches: int = 0
    samples_posted: int = 0
    accepted: int = 0
    duplicates: int = 0
    targets_posted: int = 0
    origin: tuple[float, float] | None = None
    error: str | None = None


class NmeaGateway:
    """Lines from a :class:`Source` through ``parser`` (and AIS through ``tracker``) to the
    service: a batch every ``batch_size`` samples or ``batch_interval_s`` [s] of wall time."""

    def __init__(
        self,
        client: GatewayClient,
        vessel_id: str,
        parser: NmeaParser,
        tracker: AisTracker,
        batch_size: int = 50,
        batch_interval_s: float = 1.0,
        log: Callable[[str], None] = print,
    ) -> None:
        if batch_size < 1 or not batch_interval_s > 0:
            raise ValueError(f"batch_size must be >= 1 and batch_interval_s > 0, got {batch_size}, {batch_interval_s}")
        self.client, self.vessel_id, self.parser, self.tracker = client, vessel_id, parser, tracker
        self.batch_size, self.batch_interval_s, self.log = batch_size, batch_interval_s, log
        self.report = GatewayReport()
        self._has_origin = False
        self._doing = ""

    def run(self, source: Source, stop: threading.Event | None = None) -> GatewayReport:
        """Reads ``source`` to its end (or until ``stop``), posting as it goes; returns the report
        (``error`` set if a request failed after the client's retries, or the source failed)."""
        import httpx  # (here: the asv-twin command line does not pay for httpx unless it posts)

        from clients.gateway import ServiceError

        stop = stop or threading.Event()
        lines = source.lines(stop)
        try:
            self._doing = f"reading vessel {self.vessel_id}"
            self._has_origin = self.client.get_vessel(self.vessel_id).get("origin") is not None
            pending: list[dict[str, float]] = []
            last_post = time.monotonic()
            for item in lines:
                if item is not None:
                    pending.extend(self.parser.feed(item.text, item.terminated))
                late = time.monotonic() - last_post >= self.batch_interval_s
                if len(pending) >= self.batch_size or (late and (pending or self.tracker.has_updates())):
                    self._post(pending)
                    pending, last_post = [], time.monotonic()
            pending.extend(self.parser.finish())
            self.tracker.finish()
            self._post(pending)
        except ServiceError as exc:
            self.report.error = f"{self._doing}: {exc.status}: {exc.message}"
        except httpx.HTTPError as exc:
            self.report.error = f"{self._doing}: the service did not answer (after retries): {exc}"
        except _Unacknowledged as exc:
            self.report.error = str(exc)
        except ConnectionError as exc:
            self.report.error = f"the source: {exc}"
        finally:
            lines.close()
        return self.report

    def _post(self, samples: list[dict[str, float]]) -> None:
        if samples and not self._has_origin:
            lat, lon = samples[0]["lat"], samples[0]["lon"]
            self._doing = "setting the vessel's origin"
            self.client.set_origin(self.vessel_id, lat, lon)
            self._has_origin = True
            self.report.origin = (lat, lon)
            self.log(f"vessel {self.vessel_id} had no origin: set it to the first fix, lat {lat:.7f} lon {lon:.7f}")
        if samples:
            self._doing = f"posting {len(samples)} samples (t {samples[0]['t']:.3f} .. {samples[-1]['t']:.3f})"
            ack = self.client.post_telemetry(self.vessel_id, samples)
            self.report.batches += 1
            self.report.samples_posted += len(samples)
            self.report.accepted += ack["accepted"]
            self.report.duplicates += ack["duplicates"]
            if ack["accepted"] + ack["duplicates"] != len(samples):
                raise _Unacknowledged(
                    f"{self._doing}: the service acknowledged {ack['accepted'] + ack['duplicates']} of them"
                )
        if self._has_origin and self.tracker.has_updates():
            targets = self.tracker.take_updated()
            for i in range(0, len(targets), MAX_TARGETS_PER_POST):
                chunk = targets[i : i + MAX_TARGETS_PER_POST]
                self._doing = f"posting {len(chunk)} AIS targets"
                self.client.post_targets(self.vessel_id, chunk)
                self.report.targets_posted += len(chunk)


class _Unacknowledged(Exception):
    """The service took a batch but did not acknowledge every sample of it."""


def summary(report: GatewayReport, parser: NmeaParser, tracker: AisTracker, source: Source) -> str:
    """The end-of-run summary: samples and targets posted, lines skipped and fixes dropped by reason."""
    s, a = parser.stats, tracker.stats

    def counts(stats: Counter[str], keys: tuple[str, ...] | list[str]) -> str:
        items = [f"{k} {stats[k]}" for k in keys if stats[k]]
        return ", ".join(items) if items else "none"

    ack = report.accepted + report.duplicates
    lines = [
        f"samples posted: {report.samples_posted} in {report.batches} batches, acknowledged {ack} "
        f"({report.accepted} new, {report.duplicates} already stored)",
        f"AIS target reports posted: {report.targets_posted} (targets in the table now: {len(tracker.targets)})",
        f"lines read: {s['lines']} ({s['sentences']} NMEA sentences used, {s['ais_lines']} AIS); "
        f"skipped: {counts(s, SKIP_REASONS)}",
        f"fixes: {s['fixes']}, samples {s['samples']}; dropped: {counts(s, DROP_REASONS)}",
        f"approximated: {counts(s, APPROXIMATIONS)}",
        "AIS: "
        + counts(
            a,
            [
                "messages",
                "position_reports",
                "static_reports",
                "other_types",
                "own_ship",
                "no_clock",
                "not_available",
                "expired",
                "no_checksum",
                "bad_checksum",
                "unparsable",
                "undecodable",
                "fragments_dropped",
            ],
        ),
    ]
    if source.stats:
        lines.append("source: " + counts(source.stats, sorted(source.stats)))
    return "\n".join(lines)
