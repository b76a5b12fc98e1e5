"""AIS (AIVDM/AIVDO) decoding into a table of targets, for the NMEA gateway (pyais).

:class:`AisTracker` takes one NMEA 0183 AIS sentence at a time (``!AIVDM`` heard from other
stations, ``!AIVDO`` the vessel's own transponder) and keeps a table of targets by MMSI, which the
gateway posts to ``POST /v1/vessels/{id}/targets``.

Sentences
    A sentence must end with a checksum ``*hh`` (real AIS receivers always send one): a missing
    (``no_checksum``) or wrong one (``bad_checksum``) is counted and the sentence skipped; so is a
    sentence pyais cannot frame (``unparsable``). Multi-fragment messages (type 5 comes in two)
    are assembled per (VDM/VDO, channel, sequential message id). A fragment that cannot complete
    its message is dropped and counted (``fragments_dropped``, in fragments): a lone later fragment,
    a fragment out of order, a message whose first fragment arrives again before it is complete
    (a new sequence starts), one that waits longer than ``fragment_timeout_s`` (wall time, by
    ``clock``) and what is still waiting at :meth:`AisTracker.finish`. Fragments are not reordered:
    receivers send them in order, and a message whose fragments are mixed up is lost.

Position reports (types 1, 2, 3: class A; 18, 19: class B; 27: long range)
    give lat/lon (deg), speed over ground (knots) and course over ground (deg true). AIS carries
    only the UTC second of a report, so each report is stamped with the vessel clock ``t`` given
    to :meth:`AisTracker.feed` (the gateway gives the time of its latest NMEA fix, the telemetry's
    clock); a report with no clock yet is skipped (``no_clock``). Not-available values: lat 91 or
    lon 181 -> the report is skipped; SOG 102.3 (type 27: 63) -> skipped; COG 360 (type 27: 511)
    with SOG < 0.2 kn -> the target is stationary (velocity 0, course its true heading if it gives
    one, else 0), with a higher SOG -> skipped. All three count as ``not_available``. True heading
    511 = not available (kept as None; the service's target has no heading).

Static data (type 5; type 24 part A: name, part B: dimensions; type 19 carries both)
    give ``name`` and ``length_m`` = to_bow + to_stern (m; 0 + 0 = not available, and so is a sum
    over 500 m: the fields' 511 means "511 m or more", and the service takes at most 500 m). Static data
    may come before the first position report; a target is posted only once it has a position.

Own ship
    AIVDO sentences, and AIVDM ones from ``own_mmsi`` (given, or learned from the first AIVDO
    message), are the vessel itself, not a target (``own_ship``).

Expiry
    A target not refreshed for ``ttl_s`` of vessel time (a position report refreshes it; static
    data refreshes a target without a position yet) is dropped from the table (``expired``).

Counters (``stats``, a Counter): ``lines``, ``messages`` (whole messages decoded), ``position_reports``,
``static_reports``, ``other_types`` and the skip reasons above plus ``undecodable`` (pyais could not
decode the payload, or it is too short for the fields a target needs).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from pyais.exceptions import AISBaseException
from pyais.messages import NMEAMessage

from clients.constants import (
    KNOT_MPS,
    LAT_LIMIT_DEG,
    LON_LIMIT_DEG,
    NMEA_CHECKSUM_RE,
    STATIONARY_SOG_KN,
    TARGET_TTL_S,
)

POSITION_TYPES = frozenset({1, 2, 3, 18, 19, 27})
STATIC_TYPES = frozenset({5, 19, 24})
#: longer is not a ship (to_bow and to_stern 511 mean "511 m or more"): the length is taken as unknown
MAX_LENGTH_M = 500.0
#: (SOG n/a [kn], COG n/a [deg]) by message type: type 27 has its own coarse fields
_SOG_COG_NA = {27: (63.0, 511.0)}
_SOG_COG_NA_DEFAULT = (102.3, 360.0)


@dataclass
class Target:
    """One AIS target. Positions in deg, ``sog_kn`` knots, ``cog_deg`` deg true, ``t`` and
    ``refreshed_t`` vessel clock [s] (None: no position report yet / no clock yet)."""

    mmsi: int
    t: float | None = None
    lat: float | None = None
    lon: float | None = None
    sog_kn: float | None = None
    cog_deg: float | None = None
    heading_deg: float | None = None
    name: str | None = None
    length_m: float | None = None
    refreshed_t: float | None = None

    @property
    def has_position(self) -> bool:
        """Whether a position report has been heard (only then is the target posted)."""
        return self.t is not None

    def to_json(self) -> dict[str, Any]:
        """The service's target JSON (``POST /v1/vessels/{id}/targets``): ``target_id`` (the MMSI),
        ``t`` [s], ``lat``/``lon`` [deg], ``sog_mps`` [m/s], ``cog_rad`` [rad from north, clockwise,
        in [0, 2 pi)], and ``length_m`` [m] and ``name`` when known. A target without a position
        report yet has no JSON: ValueError."""
        if self.t is None or self.lat is None or self.lon is None or self.sog_kn is None or self.cog_deg is None:
            raise ValueError(f"AIS target {self.mmsi} has no position report yet")
        out: dict[str, Any] = {
            "target_id": str(self.mmsi),
            "t": self.t,
            "lat": self.lat,
            "lon": self.lon,
            "sog_mps": self.sog_kn * KNOT_MPS,
            "cog_rad": math.radians(self.cog_deg % 360.0),
        }
        if self.length_m is not None:
            out["length_m"] = self.length_m
        if self.name:
            out["name"] = self.name
        return out


@dataclass
class _Group:
    """The fragments of one multi-fragment message received so far."""

    count: int
    parts: list[NMEAMessage]
    started: float


class AisTracker:
    """AIS sentences in, a target table out (see the module docstring for every rule).

    ``own_mmsi``: the vessel's own MMSI (None: learned from AIVDO); ``ttl_s``: vessel time [s] after
    which a target not refreshed is dropped; ``fragment_timeout_s``: wall time [s] a multi-fragment
    message may take to complete; ``clock``: that wall clock [s]. Both times must be > 0 (else
    ValueError). ``targets``: the table by MMSI; ``stats``: the counters of the module docstring."""

    #: the counters the gateway's summary reports, in this order
    SUMMARY_COUNTERS: ClassVar[tuple[str, ...]] = (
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
    )

    def __init__(
        self,
        own_mmsi: int | None = None,
        ttl_s: float = TARGET_TTL_S,
        fragment_timeout_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not ttl_s > 0 or not fragment_timeout_s > 0:
            raise ValueError(f"ttl_s and fragment_timeout_s must be > 0 s, got {ttl_s} and {fragment_timeout_s}")
        self.own_mmsi = own_mmsi
        self.ttl_s = ttl_s
        self.fragment_timeout_s = fragment_timeout_s
        self.clock = clock
        self.targets: dict[int, Target] = {}
        self.stats: Counter[str] = Counter()
        self._groups: dict[tuple[str, str, Any], _Group] = {}
        self._updated: set[int] = set()
        self._expired_at: float | None = None

    # --- sentences -----------------------------------------------------------------------------
    def feed(self, sentence: str, t: float | None) -> None:
        """One ``!AIVDM``/``!AIVDO`` sentence (no line terminator); ``t``: the vessel clock now [s],
        or None before the first fix. A sentence it cannot use is counted in ``stats``, never raised."""
        self.stats["lines"] += 1
        if t is not None:
            self.expire(t)
        sentence = sentence.strip()
        if not NMEA_CHECKSUM_RE.search(sentence):
            self.stats["no_checksum"] += 1
            return
        try:
            msg = NMEAMessage(sentence.encode("ascii"))
        except (AISBaseException, UnicodeEncodeError, ValueError):
            self.stats["unparsable"] += 1
            return
        if not msg.is_valid:
            self.stats["bad_checksum"] += 1
            return
        parts = self._assemble(msg)
        if parts is not None:
            self._message(parts, t)

    def finish(self) -> None:
        """End of input: fragments still waiting for the rest of their message are dropped."""
        for group in self._groups.values():
            self.stats["fragments_dropped"] += len(group.parts)
        self._groups.clear()

    def _assemble(self, msg: NMEAMessage) -> list[NMEAMessage] | None:
        """The fragments of a whole message once its last one is in; None while some are missing."""
        now = self.clock()
        for key in [k for k, g in self._groups.items() if now - g.started > self.fragment_timeout_s]:
            self.stats["fragments_dropped"] += len(self._groups.pop(key).parts)
        if msg.frag_cnt == 1:
            return [msg]
        key = (msg.type, msg.channel, msg.seq_id)
        if msg.frag_num == 1:
            if key in self._groups:  # a new sequence starts before the last one was complete
                self.stats["fragments_dropped"] += len(self._groups.pop(key).parts)
            self._groups[key] = _Group(msg.frag_cnt, [msg], now)
            return None
        group = self._groups.get(key)
        if group is None or group.count != msg.frag_cnt or len(group.parts) + 1 != msg.frag_num:
            # a lone later fragment, or one out of order (its message can no longer complete)
            self.stats["fragments_dropped"] += 1 + (len(self._groups.pop(key).parts) if group else 0)
            return None
        group.parts.append(msg)
        if msg.frag_num < group.count:
            return None
        del self._groups[key]
        return group.parts

    # --- messages ------------------------------------------------------------------------------
    def _message(self, parts: list[NMEAMessage], t: float | None) -> None:
        msg = parts[0]
        try:
            data = (msg if len(parts) == 1 else NMEAMessage.assemble_from_iterable(parts)).decode()
        except (AISBaseException, ValueError, IndexError):
            self.stats["undecodable"] += 1
            return
        mmsi = getattr(data, "mmsi", None)
        if mmsi is None:
            self.stats["undecodable"] += 1
            return
        self.stats["messages"] += 1
        own = msg.type == "VDO"
        if own and self.own_mmsi is None:
            self.own_mmsi = int(mmsi)
        if own or mmsi == self.own_mmsi:
            self.stats["own_ship"] += 1
            return
        kind = data.msg_type
        if kind not in POSITION_TYPES and kind not in STATIC_TYPES:
            self.stats["other_types"] += 1
            return
        if kind in STATIC_TYPES and not self._static(int(mmsi), data, t):
            return
        if kind in POSITION_TYPES:
            self._position(int(mmsi), data, t)

    def _static(self, mmsi: int, data: Any, t: float | None) -> bool:
        """Name and length from types 5, 19 and 24; False if the payload lacks them."""
        name = getattr(data, "shipname", None)
        bow, stern = getattr(data, "to_bow", None), getattr(data, "to_stern", None)
        part_a = data.msg_type == 24 and getattr(data, "partno", None) == 0
        if (name is None and part_a) or (not part_a and (bow is None or stern is None)):
            self.stats["undecodable"] += 1
            return False
        self.stats["static_reports"] += 1
        target = self.targets.get(mmsi)
        if target is None:
            target = self.targets[mmsi] = Target(mmsi, refreshed_t=t)
        elif not target.has_position:
            target.refreshed_t = t
        if name is not None and name.strip():
            target.name = name.strip()
        if bow is not None and stern is not None and 0 < bow + stern <= MAX_LENGTH_M:
            target.length_m = float(bow + stern)
        if target.has_position:
            self._updated.add(mmsi)
        return True

    def _position(self, mmsi: int, data: Any, t: float | None) -> None:
        lat, lon, sog, cog = data.lat, data.lon, data.speed, data.course
        if lat is None or lon is None or sog is None or cog is None:
            self.stats["undecodable"] += 1
            return
        self.stats["position_reports"] += 1
        if t is None:
            self.stats["no_clock"] += 1
            return
        sog_na, cog_na = _SOG_COG_NA.get(data.msg_type, _SOG_COG_NA_DEFAULT)
        heading = getattr(data, "heading", None)
        heading = float(heading) if heading is not None and 0 <= heading < 360 else None  # 511: n/a
        if abs(lat) > LAT_LIMIT_DEG or abs(lon) > LON_LIMIT_DEG or sog >= sog_na:  # lat 91, lon 181: n/a
            self.stats["not_available"] += 1
            return
        if cog >= cog_na:
            if sog >= STATIONARY_SOG_KN:
                self.stats["not_available"] += 1
                return
            sog, cog = 0.0, heading if heading is not None else 0.0
        target = self.targets.setdefault(mmsi, Target(mmsi))
        target.t, target.refreshed_t = t, t
        target.lat, target.lon, target.sog_kn, target.cog_deg = float(lat), float(lon), float(sog), float(cog)
        target.heading_deg = heading
        self._updated.add(mmsi)

    # --- the table -----------------------------------------------------------------------------
    def expire(self, t: float) -> None:
        """Drop the targets not refreshed within ``ttl_s`` before vessel time ``t`` [s]."""
        if self._expired_at is not None and t <= self._expired_at:
            return
        self._expired_at = t
        for mmsi, target in list(self.targets.items()):
            if target.refreshed_t is None:  # static data heard before the clock: it counts from now
                target.refreshed_t = t
            elif t - target.refreshed_t > self.ttl_s:
                del self.targets[mmsi]
                self._updated.discard(mmsi)
                self.stats["expired"] += 1

    def has_updates(self) -> bool:
        """Whether a target with a position was reported since the last :meth:`take_updated`."""
        return bool(self._updated)

    def take_updated(self) -> list[dict[str, Any]]:
        """The service's JSON of the targets updated since the last call (by MMSI), and forget them."""
        out = [self.targets[m].to_json() for m in sorted(self._updated) if m in self.targets]
        self._updated.clear()
        return out
