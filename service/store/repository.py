"""Persistence behind one small class: vessels, twin revisions, the telemetry log, AIS targets and
read-only tokens, as the typed records of :mod:`service.store.records`.

SQLite (one host) or PostgreSQL (several), through SQLAlchemy Core; the two hot paths, a batch of
telemetry in and a pass's telemetry window out, go to SQLite's DB-API directly. Every change is
told to the other replicas in its own transaction (:mod:`service.store.changes`)."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from sqlalchemy import Connection, bindparam, delete, func, insert, select, update
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.pool import PoolProxiedConnection

from service.store.changes import Change, notify
from service.store.leases import LeaseLost
from service.store.records import (
    IngestResult,
    ReadTokenRecord,
    RevisionRecord,
    StoredSample,
    TargetReport,
    TelemetryRow,
    VesselRecord,
)
from service.store.tables import leases, predictions, read_tokens, revisions, targets, telemetry, vessels
from twin_core.geodesy import Origin
from twin_core.telemetry import SAMPLE_COLUMNS
from twin_core.twin import TwinRevision

_SQLITE_INSERT = (
    f"INSERT OR IGNORE INTO telemetry (vessel_id, {', '.join(SAMPLE_COLUMNS)}, received_at) "
    f"VALUES ({', '.join('?' * (len(SAMPLE_COLUMNS) + 2))})"
)
#: what pads a row of the required fields only (9) to SAMPLE_COLUMNS: ``_ABSENT[len(row):]``
_ABSENT: tuple[None, ...] = (None,) * len(SAMPLE_COLUMNS)
#: PostgreSQL: any number of rows in one statement, a column an array each (``%b``: psycopg's
#: binary dumpers, no text per value, and a short query text that psycopg parses once and caches);
#: the rows actually inserted come back; a (vessel, t) stored before (or earlier in the arrays) is
#: left as it was
_PG_INSERT = (
    f"INSERT INTO telemetry (vessel_id, {', '.join(SAMPLE_COLUMNS)}, received_at) "
    f"SELECT u.*, %b::float8 FROM unnest(%b::varchar[], {', '.join(['%b::float8[]'] * len(SAMPLE_COLUMNS))}) AS u "
    "ON CONFLICT (vessel_id, t) DO NOTHING RETURNING vessel_id, t"
)


def _t_of(row: TelemetryRow) -> float:
    """A row's t (the first column, never absent: the schema requires it)."""
    t = row[0]
    if t is None:
        raise ValueError("a telemetry row without t")
    return float(t)


_SQLITE_WINDOW = f"SELECT {', '.join(SAMPLE_COLUMNS)} FROM telemetry WHERE vessel_id = ? AND t >= ? ORDER BY t"
_SQLITE_WINDOW_UNTIL = (
    f"SELECT {', '.join(SAMPLE_COLUMNS)} FROM telemetry WHERE vessel_id = ? AND t >= ? AND t <= ? ORDER BY t"
)


def _sqlite(raw: PoolProxiedConnection) -> sqlite3.Connection:
    """The DB-API connection under a pooled connection of a SQLite engine."""
    conn = raw.driver_connection
    if not isinstance(conn, sqlite3.Connection):
        raise TypeError(f"not a SQLite connection: {type(conn).__name__}")
    return conn


class UnknownVessel(LookupError):
    """A write for a vessel that is not registered (or was deleted meanwhile)."""


class OriginMoved(RuntimeError):
    """A batch converted from lat/lon about an origin that another replica has replaced since
    (nothing of it was stored: convert it again about the new one)."""


def store_error_reason(exc: BaseException) -> str:
    """A short label for why the store refused a write: locked, full, io or the exception type."""
    text = str(exc).lower()
    if "locked" in text or "busy" in text:
        return "locked"
    if "full" in text or "no space" in text or "quota" in text:
        return "full"
    if "i/o" in text or "disk" in text or "readonly" in text or "read-only" in text:
        return "io"
    return type(exc).__name__


#: the columns of a vessel's row that make its record (the token hash stays in the store)
_VESSEL_COLUMNS = tuple(c for c in vessels.c if c.name != "token_hash")


class Repository:
    """The store: one object per process, safe to call from any thread (each call takes its own
    connection from the engine's pool; writes are one transaction each, and tell the other
    replicas as ``replica_id``)."""

    def __init__(self, engine: Engine, replica_id: str = "") -> None:
        self.engine = engine
        self.replica_id = replica_id
        if engine.dialect.name not in ("sqlite", "postgresql"):
            raise ValueError(f"the store is SQLite or PostgreSQL, not {engine.dialect.name}")

    def _tell(self, conn: Connection, kind: str, vessel_id: str | None, **data: Any) -> None:
        """Tell the other replicas of a change, when ``conn``'s transaction commits."""
        notify(conn, Change(kind, vessel_id, self.replica_id, data))

    # --- vessels ------------------------------------------------------------------------------
    def create_vessel(
        self,
        vessel_id: str,
        name: str | None,
        model: str,
        params: dict[str, float],
        token_hash: str,
        initial_revision: TwinRevision,
        origin: Origin | None = None,
    ) -> VesselRecord:
        """Register a vessel with its first revision (number 1, ``t_s`` None); an
        ``IntegrityError`` if ``vessel_id`` (or the token hash) is taken."""
        now = time.time()
        with self.engine.begin() as conn:
            conn.execute(
                insert(vessels).values(
                    vessel_id=vessel_id,
                    name=name,
                    model=model,
                    params=params,
                    token_hash=token_hash,
                    route=None,
                    created_at=now,
                    origin=None if origin is None else origin.to_dict(),
                )
            )
            conn.execute(
                insert(revisions).values(
                    vessel_id=vessel_id, revision=1, updated_at=now, t_s=None, body=initial_revision.to_dict()
                )
            )
            conn.execute(insert(leases).values(vessel_id=vessel_id, owner=None, expires_at=0.0))
            self._tell(conn, "vessel", vessel_id)
        return VesselRecord(vessel_id, name, model, dict(params), None, now, origin)

    def get_vessel(self, vessel_id: str) -> VesselRecord | None:
        """The vessel, or None if it is not registered."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*_VESSEL_COLUMNS).where(vessels.c.vessel_id == vessel_id)).mappings().first()
        return VesselRecord.from_row(row) if row else None

    def list_vessels(self) -> list[VesselRecord]:
        """Every registered vessel, by id."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(*_VESSEL_COLUMNS).order_by(vessels.c.vessel_id)).mappings().all()
        return [VesselRecord.from_row(r) for r in rows]

    def delete_vessel(self, vessel_id: str) -> bool:
        """The vessel and everything stored of it (telemetry, revisions, targets, read-only
        tokens); False if it was not registered."""
        with self.engine.begin() as conn:
            conn.execute(delete(read_tokens).where(read_tokens.c.vessel_id == vessel_id))
            conn.execute(delete(targets).where(targets.c.vessel_id == vessel_id))
            conn.execute(delete(telemetry).where(telemetry.c.vessel_id == vessel_id))
            conn.execute(delete(revisions).where(revisions.c.vessel_id == vessel_id))
            conn.execute(delete(predictions).where(predictions.c.vessel_id == vessel_id))
            conn.execute(delete(leases).where(leases.c.vessel_id == vessel_id))
            n = conn.execute(delete(vessels).where(vessels.c.vessel_id == vessel_id)).rowcount
            self._tell(conn, "vessel", vessel_id)
        return n > 0

    def set_route(self, vessel_id: str, route: dict[str, Any]) -> None:
        """Store the vessel's route (``Route.to_dict()``; NED metres about its origin)."""
        with self.engine.begin() as conn:
            conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(route=route))
            self._tell(conn, "vessel", vessel_id)

    def set_origin(
        self,
        vessel_id: str,
        origin: Origin,
        move: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None,
    ) -> bool:
        """Set the vessel's origin. ``move`` (x, y) -> (x, y) re-expresses what is stored (telemetry,
        route, targets) in the new frame, in the same transaction; None leaves positions as they
        are. False if the vessel is gone."""
        with self.engine.begin() as conn:
            # (the row locked first: a lat/lon batch another replica converts about the old origin
            # is stored before, and re-expressed here, or refused after: OriginMoved)
            row = conn.execute(
                select(vessels.c.route).where(vessels.c.vessel_id == vessel_id).with_for_update()
            ).first()
            if row is None:
                return False
            if move is not None:
                for table in (telemetry, targets):
                    key = table.c.t if table is telemetry else table.c.target_id
                    rows = conn.execute(select(key, table.c.x, table.c.y).where(table.c.vessel_id == vessel_id)).all()
                    if rows:
                        x, y = move(np.array([r[1] for r in rows], float), np.array([r[2] for r in rows], float))
                        conn.execute(
                            update(table)
                            .where(table.c.vessel_id == vessel_id, key == bindparam("k"))
                            .values(x=bindparam("nx"), y=bindparam("ny")),
                            [{"k": r[0], "nx": float(a), "ny": float(b)} for r, a, b in zip(rows, x, y, strict=True)],
                        )
                route = row[0]
                if route:
                    wps = np.asarray(route["waypoints"], float)
                    x, y = move(wps[:, 0], wps[:, 1])
                    route = {**route, "waypoints": np.stack([x, y], axis=1).tolist()}
                    conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(route=route))
            conn.execute(update(vessels).where(vessels.c.vessel_id == vessel_id).values(origin=origin.to_dict()))
            self._tell(conn, "vessel", vessel_id)
        return True

    # --- targets ------------------------------------------------------------------------------
    def upsert_targets(self, vessel_id: str, reports: Sequence[TargetReport]) -> tuple[int, int]:
        """Keep each target's newest report: (accepted, stale) counts. A report not newer (by
        ``t``) than the stored one of its target, or superseded by a newer one of the same target
        in ``reports``, is stale; an ``IntegrityError`` if the vessel is not registered."""
        now = time.time()
        accepted = stale = 0
        with self.engine.begin() as conn:
            stored = dict(
                conn.execute(select(targets.c.target_id, targets.c.t).where(targets.c.vessel_id == vessel_id)).all()
            )
            newest: dict[str, TargetReport] = {}
            for r in reports:
                earlier = newest.get(r.target_id)
                seen = earlier.t if earlier is not None else stored.get(r.target_id)
                if seen is not None and not r.t > seen:
                    stale += 1
                    continue
                if earlier is not None:
                    stale += 1  # superseded within this request
                newest[r.target_id] = r
            for tid, r in newest.items():
                values = {k: v for k, v in r.to_dict().items() if k != "target_id"}
                if tid in stored:
                    conn.execute(
                        update(targets)
                        .where(targets.c.vessel_id == vessel_id, targets.c.target_id == tid)
                        .values(**values, received_at=now)
                    )
                else:
                    conn.execute(insert(targets).values(vessel_id=vessel_id, target_id=tid, **values, received_at=now))
                accepted += 1
            if accepted:
                self._tell(conn, "targets", vessel_id)
        return accepted, stale

    def list_targets(self, vessel_id: str) -> list[TargetReport]:
        """The vessel's stored target reports (the newest of each target), by target id."""
        with self.engine.connect() as conn:
            rows = (
                conn.execute(select(targets).where(targets.c.vessel_id == vessel_id).order_by(targets.c.target_id))
                .mappings()
                .all()
            )
        return [TargetReport.from_row(r) for r in rows]

    def delete_targets_before(self, vessel_id: str, t: float) -> int:
        """Forget the targets last reported before vessel time ``t``."""
        with self.engine.begin() as conn:
            n: int = conn.execute(delete(targets).where(targets.c.vessel_id == vessel_id, targets.c.t < t)).rowcount
            if n:
                self._tell(conn, "targets", vessel_id)
        return n

    # --- tokens -------------------------------------------------------------------------------
    def token_owner(self, token_hash: str) -> tuple[str, str | None] | None:
        """(role, vessel_id) of a token hash: ("gateway", id), ("reader", id or None), or None."""
        with self.engine.connect() as conn:
            vid = conn.execute(select(vessels.c.vessel_id).where(vessels.c.token_hash == token_hash)).scalar()
            if vid is not None:
                return "gateway", vid
            row = conn.execute(select(read_tokens.c.vessel_id).where(read_tokens.c.token_hash == token_hash)).first()
        return ("reader", row[0]) if row is not None else None

    def set_gateway_token(self, vessel_id: str, token_hash: str) -> bool:
        """Replace the vessel's gateway token (by its hash); False if the vessel is not registered."""
        with self.engine.begin() as conn:
            n = conn.execute(
                update(vessels).where(vessels.c.vessel_id == vessel_id).values(token_hash=token_hash)
            ).rowcount
            self._tell(conn, "token", vessel_id)
        return n > 0

    def create_read_token(
        self, token_id: str, token_hash: str, vessel_id: str | None, label: str | None
    ) -> ReadTokenRecord:
        """Store a read-only token (by its hash) for ``vessel_id``, or the fleet (None)."""
        record = ReadTokenRecord(token_id, token_hash, vessel_id, label, time.time())
        with self.engine.begin() as conn:
            conn.execute(
                insert(read_tokens).values(
                    token_id=token_id,
                    token_hash=token_hash,
                    vessel_id=vessel_id,
                    label=label,
                    created_at=record.created_at,
                )
            )
        return record

    def list_read_tokens(self) -> list[ReadTokenRecord]:
        """Every read-only token, oldest first."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(read_tokens).order_by(read_tokens.c.created_at)).mappings().all()
        return [ReadTokenRecord.from_row(r) for r in rows]

    def delete_read_token(self, token_id: str) -> str | None:
        """The deleted token's hash, or None if there was none."""
        with self.engine.begin() as conn:
            h = conn.execute(select(read_tokens.c.token_hash).where(read_tokens.c.token_id == token_id)).scalar()
            if h is not None:
                conn.execute(delete(read_tokens).where(read_tokens.c.token_id == token_id))
                self._tell(conn, "token", None, token_hash=h)
        return h

    # --- telemetry ----------------------------------------------------------------------------
    def insert_telemetry_many(
        self, batches: Sequence[tuple[str, Sequence[TelemetryRow]] | tuple[str, Sequence[TelemetryRow], Origin]]
    ) -> list[IngestResult | UnknownVessel | OriginMoved]:
        """Rows of SAMPLE_COLUMNS per vessel (None for a sensor field the sample lacks; a row of
        the 9 required fields only has none), several batches in one transaction (one fsync),
        committed before this returns, each counted on its own: a (vessel, t) already stored is a
        duplicate and left as it was. A batch for a vessel that is gone fails alone. A batch
        converted from lat/lon names the origin it was converted about (a third element): on
        PostgreSQL it fails alone (:class:`OriginMoved`) if the vessel's origin is another one
        now, and an origin change waits for it (the vessel's row is shared-locked); on SQLite the
        one replica's lock per vessel (:func:`service.api.deps.origin_lock`) keeps the two apart."""
        now = time.time()
        if self.engine.dialect.name == "sqlite":
            # the DB-API directly: executemany of tuples is about 3x cheaper than the Core insert
            raw = self.engine.raw_connection()
            try:
                conn = _sqlite(raw)
                cur = conn.cursor()
                out: list[IngestResult | UnknownVessel | OriginMoved] = []
                for vessel_id, rows, *_about in batches:
                    before = conn.total_changes
                    try:
                        cur.executemany(_SQLITE_INSERT, [(vessel_id, *r, *_ABSENT[len(r) :], now) for r in rows])
                    except sqlite3.IntegrityError as exc:  # the vessel was deleted meanwhile: only this batch
                        out.append(UnknownVessel(f"vessel {vessel_id!r} is not registered ({exc})"))
                        continue
                    accepted = conn.total_changes - before
                    out.append(IngestResult(accepted, len(rows) - accepted, _t_of(rows[-1])))
                conn.commit()
                return out
            except BaseException:
                _sqlite(raw).rollback()
                raise
            finally:
                raw.close()
        results: list[IngestResult | UnknownVessel | OriginMoved | None] = [None] * len(batches)
        with self.engine.begin() as db:
            converted = {b[0]: b[2] for b in batches if len(b) > 2}
            if converted:  # the origins of the lat/lon batches, in one query (the rows shared-locked)
                now_origin = dict(
                    db.execute(
                        select(vessels.c.vessel_id, vessels.c.origin)
                        .where(vessels.c.vessel_id.in_(sorted(converted)))
                        .with_for_update(read=True)
                    ).all()
                )
                for i, batch in enumerate(batches):
                    if len(batch) > 2 and batch[0] in now_origin and now_origin[batch[0]] != batch[2].to_dict():
                        results[i] = OriginMoved(f"vessel {batch[0]!r} has a new origin")
            todo = [i for i, r in enumerate(results) if r is None]
            try:  # the whole group in one statement
                with db.begin_nested():
                    stored = self._insert_pg(db, [batches[i] for i in todo], now)
            except IntegrityError:  # a vessel is gone: each batch on its own, that one fails alone
                stored = set()
                for i in todo:
                    try:
                        with db.begin_nested():
                            stored |= self._insert_pg(db, [batches[i]], now)
                    except IntegrityError as exc:
                        results[i] = UnknownVessel(f"vessel {batches[i][0]!r} is not registered ({exc.orig})")
            # each row inserted counts for the first batch of the group that holds its (vessel, t)
            for i in todo:
                if results[i] is not None:
                    continue
                vessel_id, rows = batches[i][0], batches[i][1]
                accepted = 0
                for r in rows:
                    key = (vessel_id, _t_of(r))
                    if key in stored:
                        stored.discard(key)
                        accepted += 1
                results[i] = IngestResult(accepted, len(rows) - accepted, _t_of(rows[-1]))
            newest: dict[str, float] = {}
            for batch, res in zip(batches, results, strict=True):
                if isinstance(res, IngestResult) and res.accepted and res.last_t is not None:
                    newest[batch[0]] = max(newest.get(batch[0], res.last_t), res.last_t)
            for vessel_id, last_t in newest.items():  # the replica that runs the vessel schedules
                self._tell(db, "telemetry", vessel_id, last_t=last_t)
        return [r for r in results if r is not None]

    @staticmethod
    def _insert_pg(
        db: Connection,
        batches: Sequence[tuple[str, Sequence[TelemetryRow]] | tuple[str, Sequence[TelemetryRow], Origin]],
        now: float,
    ) -> set[tuple[str, float]]:
        """PostgreSQL: the batches' rows in one INSERT ... SELECT FROM unnest (:data:`_PG_INSERT`);
        the (vessel, t) of the rows inserted."""
        if not batches:
            return set()
        ids: list[str] = []
        padded: list[Sequence[float | None]] = []
        for vessel_id, rows, *_about in batches:
            ids.extend([vessel_id] * len(rows))
            padded.extend(r if len(r) == len(SAMPLE_COLUMNS) else (*r, *_ABSENT[len(r) :]) for r in rows)
        columns = [list(c) for c in zip(*padded, strict=True)]  # rows -> columns, at C speed
        cur = db.exec_driver_sql(_PG_INSERT, (now, ids, *columns))
        return {(v, float(t)) for v, t in cur.all()}

    def telemetry_stats(self, vessel_id: str) -> tuple[int, float | None]:
        """(samples stored, the newest t or None) of the vessel."""
        with self.engine.connect() as conn:
            n, last = conn.execute(
                select(func.count(), func.max(telemetry.c.t)).where(telemetry.c.vessel_id == vessel_id)
            ).one()
        return int(n), (float(last) if last is not None else None)

    def telemetry_page(
        self, vessel_id: str, since: float | None, until: float | None, limit: int
    ) -> list[StoredSample]:
        """Up to ``limit`` samples with ``since < t <= until`` (either bound None: open), oldest first."""
        q = select(*(telemetry.c[c] for c in SAMPLE_COLUMNS)).where(telemetry.c.vessel_id == vessel_id)
        if since is not None:
            q = q.where(telemetry.c.t > since)
        if until is not None:
            q = q.where(telemetry.c.t <= until)
        with self.engine.connect() as conn:
            rows = conn.execute(q.order_by(telemetry.c.t).limit(limit)).all()
        return [StoredSample(*r) for r in rows]

    def latest_sample(self, vessel_id: str) -> StoredSample | None:
        """The vessel's newest sample, or None before its first."""
        q = (
            select(*(telemetry.c[c] for c in SAMPLE_COLUMNS))
            .where(telemetry.c.vessel_id == vessel_id)
            .order_by(telemetry.c.t.desc())
            .limit(1)
        )
        with self.engine.connect() as conn:
            row = conn.execute(q).first()
        return StoredSample(*row) if row else None

    def telemetry_window(self, vessel_id: str, since: float, until: float | None = None) -> np.ndarray:
        """(n, 14) array of SAMPLE_COLUMNS with ``since <= t <= until`` (None: no upper bound),
        oldest first; NaN for the sensor fields a sample lacks."""
        if self.engine.dialect.name == "sqlite":
            # the DB-API directly: the Core's row objects cost 10x more on the 3,000 rows of a
            # pass window, in the API's process, ten times a second with a hundred vessels
            raw = self.engine.raw_connection()
            try:
                db = _sqlite(raw)
                if until is None:
                    raw_rows = db.execute(_SQLITE_WINDOW, (vessel_id, since)).fetchall()
                else:
                    raw_rows = db.execute(_SQLITE_WINDOW_UNTIL, (vessel_id, since, until)).fetchall()
            finally:
                raw.close()
            # (NULL comes back as None, which a float array holds as NaN)
            return np.array(raw_rows, dtype=float).reshape(-1, len(SAMPLE_COLUMNS))
        q = select(*(telemetry.c[c] for c in SAMPLE_COLUMNS)).where(
            telemetry.c.vessel_id == vessel_id, telemetry.c.t >= since
        )
        if until is not None:
            q = q.where(telemetry.c.t <= until)
        with self.engine.connect() as conn:
            rows = conn.execute(q.order_by(telemetry.c.t)).all()
        return np.array(rows, dtype=float).reshape(-1, len(SAMPLE_COLUMNS))

    # --- twin revisions -----------------------------------------------------------------------
    def add_revision(
        self,
        vessel_id: str,
        body: dict[str, Any],
        t_s: float | None,
        prediction: dict[str, Any] | None = None,
        fenced: bool = False,
    ) -> tuple[int, float] | None:
        """Store the next revision (``body``: the JSON document, ``TwinRevision.to_dict()`` and
        its ``position``; ``t_s``: the vessel time it has seen up to) and the pass's
        ``prediction`` (``Prediction.to_dict()``) as the vessel's latest: (its number, updated_at),
        or None if the vessel is gone. ``fenced``: only while this replica holds the vessel's
        lease (:class:`service.store.leases.LeaseLost` if another one has it now)."""
        now = time.time()
        with self.engine.begin() as conn:
            if fenced:
                owner = conn.execute(
                    select(leases.c.owner).where(leases.c.vessel_id == vessel_id).with_for_update()
                ).scalar()
                if owner != self.replica_id:
                    if conn.execute(select(vessels.c.vessel_id).where(vessels.c.vessel_id == vessel_id)).first():
                        raise LeaseLost(f"vessel {vessel_id!r} is run by replica {owner!r} now")
                    return None
            elif conn.execute(select(vessels.c.vessel_id).where(vessels.c.vessel_id == vessel_id)).first() is None:
                return None
            last = conn.execute(
                select(func.max(revisions.c.revision)).where(revisions.c.vessel_id == vessel_id)
            ).scalar()
            rev = int(last or 0) + 1
            conn.execute(
                insert(revisions).values(vessel_id=vessel_id, revision=rev, updated_at=now, t_s=t_s, body=body)
            )
            conn.execute(delete(predictions).where(predictions.c.vessel_id == vessel_id))
            if prediction is not None:
                conn.execute(insert(predictions).values(vessel_id=vessel_id, revision=rev, body=prediction))
            self._tell(conn, "revision", vessel_id, revision=rev)
        return rev, now

    def latest_prediction(self, vessel_id: str) -> tuple[int, dict[str, Any]] | None:
        """The vessel's latest pass's prediction: (the revision it came with, its
        ``Prediction.to_dict()``), or None (no pass has made one since the latest revision)."""
        with self.engine.connect() as conn:
            row = conn.execute(
                select(predictions.c.revision, predictions.c.body).where(predictions.c.vessel_id == vessel_id)
            ).first()
        return (int(row[0]), dict(row[1])) if row else None

    def last_sample_t(self, vessel_id: str) -> float | None:
        """The vessel's newest sample's t (s), or None before its first (an index lookup)."""
        with self.engine.connect() as conn:
            t = conn.execute(select(func.max(telemetry.c.t)).where(telemetry.c.vessel_id == vessel_id)).scalar()
        return float(t) if t is not None else None

    def latest_revision_number(self, vessel_id: str) -> int | None:
        """The number of the vessel's newest revision (without reading its body), or None."""
        with self.engine.connect() as conn:
            n = conn.execute(select(func.max(revisions.c.revision)).where(revisions.c.vessel_id == vessel_id)).scalar()
        return int(n) if n is not None else None

    def latest_revision(self, vessel_id: str) -> RevisionRecord | None:
        """The vessel's newest revision, or None if it is not registered."""
        q = select(revisions).where(revisions.c.vessel_id == vessel_id).order_by(revisions.c.revision.desc()).limit(1)
        with self.engine.connect() as conn:
            row = conn.execute(q).mappings().first()
        return RevisionRecord.from_row(row) if row else None

    def revision_history(self, vessel_id: str, since: int | None, limit: int) -> list[RevisionRecord]:
        """Up to ``limit`` revisions numbered after ``since`` (None: from the first), oldest first."""
        q = select(revisions).where(revisions.c.vessel_id == vessel_id)
        if since is not None:
            q = q.where(revisions.c.revision > since)
        with self.engine.connect() as conn:
            rows = conn.execute(q.order_by(revisions.c.revision).limit(limit)).mappings().all()
        return [RevisionRecord.from_row(r) for r in rows]
