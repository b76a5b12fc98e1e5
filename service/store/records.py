"""The rows the store holds, as the layers above it see them: typed, immutable records.

The repository (:mod:`service.store.repositories`) returns these and the directory
(:mod:`service.store.directory`) caches them; the worker, the routes, :mod:`service.compute.obstacles` and
:mod:`service.views.positions` read them. Units as in the tables of :mod:`service.store.tables`: times in
seconds (``created_at``, ``updated_at``, ``received_at``: unix time; ``t``, ``t_s``: the
vessel's telemetry clock), positions in NED metres about the vessel's origin, angles in rad.

The one hot path that does not make records is the telemetry window of a pass
(:meth:`service.store.telemetry.TelemetryRepository.window`, an ``(n, 14)`` array in
:data:`twin_core.telemetry.SAMPLE_COLUMNS` order, NaN for the sensor fields a sample lacks).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal, NamedTuple

from twin_core.geodesy import Origin
from twin_core.telemetry import SAMPLE_COLUMNS
from twin_core.twin import TwinRevision

#: who a stored token is: a vessel's gateway, or a read-only token (one vessel's or the fleet's)
TokenRole = Literal["gateway", "reader"]


@dataclass(frozen=True, slots=True)
class VesselRecord:
    """A registered vessel (the ``vessels`` table, without its token hash).

    ``params`` is the registered (clean-hull) model by :data:`twin_core.vessel.PARAM_NAMES`;
    ``route`` the stored route document (``twin_core.guidance.Route.to_dict()``: ``waypoints``
    [[x, y], ...] m, ``speeds`` m/s per leg) or None; ``origin`` the geodetic point of the
    vessel's NED frame, or None (positions are x/y only)."""

    vessel_id: str
    name: str | None
    model: str
    params: dict[str, float]
    route: dict[str, Any] | None
    created_at: float
    origin: Origin | None = None

    @classmethod
    def from_row(cls, row: Mapping[Any, Any]) -> VesselRecord:
        """From a row of the ``vessels`` table (origin as stored, ``{"lat", "lon"}`` or NULL)."""
        return cls(
            vessel_id=row["vessel_id"],
            name=row["name"],
            model=row["model"],
            params=dict(row["params"]),
            route=row["route"],
            created_at=float(row["created_at"]),
            origin=Origin.from_dict(row["origin"]),
        )

    @property
    def origin_dict(self) -> dict[str, float] | None:
        """The origin as the API and the store spell it: ``{"lat": deg, "lon": deg}``, or None."""
        return None if self.origin is None else self.origin.to_dict()


#: what parsing a stored revision body that is no valid twin state raises (a body written by hand
#: or by another version of the service): it is shown as stored, but no pass or prediction starts
#: from it (they fail with this error, counted, or answered 409)
INVALID_REVISION = (KeyError, TypeError, ValueError)


@dataclass(frozen=True)
class RevisionRecord:
    """One stored twin revision (the ``twin_revisions`` table).

    ``revision`` counts from 1 per vessel (1: the registered model); ``updated_at`` unix time, s;
    ``t_s`` the vessel time of the last sample the revision has seen (None for revision 1);
    ``body`` the stored JSON document (``TwinRevision.to_dict()`` and, from revision 2 on, the
    ``position`` of that sample). :attr:`twin` is the body as a
    :class:`twin_core.twin.TwinRevision`, parsed once."""

    vessel_id: str
    revision: int
    updated_at: float
    t_s: float | None
    body: dict[str, Any]

    @classmethod
    def from_row(cls, row: Mapping[Any, Any]) -> RevisionRecord:
        """From a row of the ``twin_revisions`` table."""
        return cls(row["vessel_id"], int(row["revision"]), float(row["updated_at"]), row["t_s"], row["body"])

    @classmethod
    def of(
        cls, vessel_id: str, revision: int, updated_at: float, body: dict[str, Any], twin: TwinRevision
    ) -> RevisionRecord:
        """A revision just stored: ``body`` as stored, ``twin`` the TwinRevision it is of."""
        record = cls(vessel_id, revision, updated_at, twin.t_s, body)
        record.__dict__["twin"] = twin  # (what the cached property would parse from the body)
        return record

    @cached_property
    def twin(self) -> TwinRevision:
        """The body as a TwinRevision (one of :data:`INVALID_REVISION` if it is not a valid one)."""
        return TwinRevision.from_dict(self.body)

    @property
    def position(self) -> dict[str, Any] | None:
        """The last sample the revision has seen as :func:`service.views.positions.position_at` stored
        it (``t``, ``x``, ``y``, ``psi``, the ``origin`` x/y are about, and ``lat``/``lon`` when
        there was one), or None (revision 1)."""
        position: dict[str, Any] | None = self.body.get("position")
        return position


@dataclass(frozen=True, slots=True)
class TargetReport:
    """The newest report of another ship (an AIS target) to a vessel: where it was at ``t``
    (the vessel's telemetry clock, s; NED ``x``/``y`` m about the vessel's origin), its speed
    (``sog_mps``) and course (``cog_rad``, clockwise from north) over ground, its length."""

    target_id: str
    t: float
    x: float
    y: float
    sog_mps: float
    cog_rad: float
    length_m: float
    name: str | None = None

    @classmethod
    def from_row(cls, row: Mapping[Any, Any]) -> TargetReport:
        """From a row of the ``targets`` table (or any mapping with these keys)."""
        return cls(
            target_id=row["target_id"],
            t=row["t"],
            x=row["x"],
            y=row["y"],
            sog_mps=row["sog_mps"],
            cog_rad=row["cog_rad"],
            length_m=row["length_m"],
            name=row["name"],
        )

    def to_dict(self) -> dict[str, Any]:
        """The report's fields, in the order the API lists them."""
        return {
            "target_id": self.target_id,
            "t": self.t,
            "x": self.x,
            "y": self.y,
            "sog_mps": self.sog_mps,
            "cog_rad": self.cog_rad,
            "length_m": self.length_m,
            "name": self.name,
        }


@dataclass(frozen=True, slots=True)
class ReadTokenRecord:
    """A read-only token (stored only as its SHA-256 ``token_hash``): for one vessel
    (``vessel_id``) or for the whole fleet (None); ``created_at`` unix time, s."""

    token_id: str
    token_hash: str
    vessel_id: str | None
    label: str | None
    created_at: float

    @classmethod
    def from_row(cls, row: Mapping[Any, Any]) -> ReadTokenRecord:
        """From a row of the ``read_tokens`` table."""
        return cls(row["token_id"], row["token_hash"], row["vessel_id"], row["label"], float(row["created_at"]))

    def to_out(self) -> dict[str, Any]:
        """What the API shows of it (never the hash): token_id, vessel_id, label, created_at."""
        return {
            "token_id": self.token_id,
            "vessel_id": self.vessel_id,
            "label": self.label,
            "created_at": self.created_at,
        }


#: one telemetry row as the store takes it: SAMPLE_COLUMNS (or the required fields first), None
#: where a sample lacks a field
TelemetryRow = Sequence[float | None]


@dataclass(frozen=True, slots=True)
class StoredSample:
    """One stored telemetry sample, in :data:`twin_core.telemetry.SAMPLE_COLUMNS` order: ``t``
    (s, vessel clock), ``x``, ``y`` (m NED), ``psi`` (rad, wrapped to [-pi, pi)), ``u``, ``v``
    (m/s over ground, body frame), ``r`` (rad/s), ``tau_u`` (N), ``tau_r`` (N m) (None: the vessel
    did not report it), then the optional sensor fields, None where the sample had none: ``u_w``,
    ``v_w`` (m/s relative to the water, body frame: a speed log), ``wind_speed_mps`` (m/s) and
    ``wind_angle_rad`` (rad FROM off the bow, positive to starboard, [-pi, pi)): the apparent wind
    of an anemometer; and ``heading_from_cog`` (1.0: psi is the course over ground; None: measured)."""

    t: float
    x: float
    y: float
    psi: float
    u: float
    v: float
    r: float
    tau_u: float | None
    tau_r: float | None
    u_w: float | None = None
    v_w: float | None = None
    wind_speed_mps: float | None = None
    wind_angle_rad: float | None = None
    heading_from_cog: float | None = None

    @property
    def state(self) -> list[float]:
        """The vessel state [x, y, psi, u, v, r] of the sample."""
        return [self.x, self.y, self.psi, self.u, self.v, self.r]

    def to_dict(self) -> dict[str, float | None]:
        """By field name, in SAMPLE_COLUMNS order (the inputs and sensor fields None where absent,
        the flag a bool)."""
        return {
            "t": self.t,
            "x": self.x,
            "y": self.y,
            "psi": self.psi,
            "u": self.u,
            "v": self.v,
            "r": self.r,
            "tau_u": self.tau_u,
            "tau_r": self.tau_r,
            "u_w": self.u_w,
            "v_w": self.v_w,
            "wind_speed_mps": self.wind_speed_mps,
            "wind_angle_rad": self.wind_angle_rad,
            "heading_from_cog": bool(self.heading_from_cog),
        }


assert tuple(StoredSample.__dataclass_fields__) == tuple(SAMPLE_COLUMNS), "StoredSample follows the sample layout"


class IngestBatch(NamedTuple):
    """One vessel's telemetry rows to store, and the origin they were converted from lat/lon
    about (None: sent as x/y)."""

    vessel_id: str
    rows: Sequence[TelemetryRow]
    about: Origin | None = None


@dataclass(frozen=True, slots=True)
class IngestResult:
    """One telemetry batch as the store took it: samples ``accepted`` (new) and ``duplicates``
    (a ``t`` already stored, left as it was), and the batch's last ``t`` (s)."""

    accepted: int
    duplicates: int
    last_t: float | None
