"""The telemetry log: batches in (idempotent per vessel and ``t``), pages, the newest sample, and
a pass's window as an array.

The two hot paths, a group of batches in and a pass's window out, go to SQLite's DB-API directly
(the Core's statement and row objects are most of their cost there); on PostgreSQL a group is one
``INSERT ... SELECT FROM unnest`` of column arrays. One insert per dialect: :meth:`TelemetryRepository.
_insert_sqlite` and :meth:`TelemetryRepository._insert_postgresql`."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Sequence

import numpy as np
from sqlalchemy import Connection, func, select
from sqlalchemy.exc import IntegrityError

from service.store.changes import ChangeKind
from service.store.errors import OriginMoved, UnknownVessel
from service.store.records import IngestBatch, IngestResult, StoredSample, TelemetryRow
from service.store.resource import Resource, sqlite_connection
from service.store.tables import telemetry, vessels
from twin_core.telemetry import SAMPLE_COLUMNS

#: what pads a row of the required fields only (9) to SAMPLE_COLUMNS: ``_ABSENT[len(row):]``
_ABSENT: tuple[None, ...] = (None,) * len(SAMPLE_COLUMNS)
_COLUMNS = ", ".join(SAMPLE_COLUMNS)
_SQLITE_INSERT = (
    f"INSERT OR IGNORE INTO telemetry (vessel_id, {_COLUMNS}, received_at) "
    f"VALUES ({', '.join('?' * (len(SAMPLE_COLUMNS) + 2))})"
)
#: PostgreSQL: any number of rows in one statement, a column an array each (``%b``: psycopg's
#: binary dumpers, and a short query text that psycopg parses once); the rows inserted come back;
#: a (vessel, t) stored before (or earlier in the arrays) is left as it was
_PG_INSERT = (
    f"INSERT INTO telemetry (vessel_id, {_COLUMNS}, received_at) "
    f"SELECT u.*, %b::float8 FROM unnest(%b::varchar[], {', '.join(['%b::float8[]'] * len(SAMPLE_COLUMNS))}) AS u "
    "ON CONFLICT (vessel_id, t) DO NOTHING RETURNING vessel_id, t"
)
_SQLITE_WINDOW = f"SELECT {_COLUMNS} FROM telemetry WHERE vessel_id = ? AND t >= ? ORDER BY t"
_SQLITE_WINDOW_UNTIL = f"SELECT {_COLUMNS} FROM telemetry WHERE vessel_id = ? AND t >= ? AND t <= ? ORDER BY t"

#: a batch's outcome: what the store took, or why it took none of it
BatchResult = IngestResult | UnknownVessel | OriginMoved


def _t_of(row: TelemetryRow) -> float:
    """A row's t (the first column, never absent: the schema requires it)."""
    t = row[0]
    if t is None:
        raise ValueError("a telemetry row without t")
    return float(t)


def _padded(row: TelemetryRow) -> TelemetryRow:
    """The row with None for the sensor fields after its last one (SAMPLE_COLUMNS long)."""
    return row if len(row) == len(SAMPLE_COLUMNS) else (*row, *_ABSENT[len(row) :])


class TelemetryRepository(Resource):
    """Telemetry rows of SAMPLE_COLUMNS per vessel (:class:`service.store.records.StoredSample`)."""

    def insert_many(self, batches: Sequence[IngestBatch]) -> list[BatchResult]:
        """Rows of SAMPLE_COLUMNS per vessel (None for a sensor field the sample lacks; a row of
        the 9 required fields only has none), several batches in one transaction (one fsync),
        committed before this returns, each counted on its own: a (vessel, t) already stored is a
        duplicate and left as it was. A batch for a vessel that is gone fails alone. A batch
        converted from lat/lon names the origin it was converted ``about``: on PostgreSQL it
        fails alone (:class:`OriginMoved`) if the vessel's origin is another one now, and an
        origin change waits for it (the vessel's row is shared-locked); on SQLite the one
        replica's lock per vessel (:func:`service.api.deps.origin_lock`) keeps the two apart."""
        if self.dialect == "sqlite":
            return self._insert_sqlite(batches, time.time())
        return self._insert_postgresql(batches, time.time())

    def _insert_sqlite(self, batches: Sequence[IngestBatch], now: float) -> list[BatchResult]:
        """SQLite: an executemany of tuples per batch on the DB-API connection, one commit."""
        raw = self.engine.raw_connection()
        try:
            conn = sqlite_connection(raw)
            cur = conn.cursor()
            out: list[BatchResult] = []
            for vessel_id, rows, _about in batches:
                before = conn.total_changes
                try:
                    cur.executemany(_SQLITE_INSERT, [(vessel_id, *_padded(r), now) for r in rows])
                except sqlite3.IntegrityError as exc:  # the vessel was deleted meanwhile: only this batch
                    out.append(UnknownVessel(f"vessel {vessel_id!r} is not registered ({exc})"))
                    continue
                accepted = conn.total_changes - before
                out.append(IngestResult(accepted, len(rows) - accepted, _t_of(rows[-1])))
            conn.commit()
            return out
        except BaseException:
            sqlite_connection(raw).rollback()
            raise
        finally:
            raw.close()

    def _insert_postgresql(self, batches: Sequence[IngestBatch], now: float) -> list[BatchResult]:
        """PostgreSQL: the batches whose origin still holds, in one statement (each on its own
        if a vessel is gone); each row inserted counts for the first batch that holds it."""
        with self.engine.begin() as db:
            results = _origins_moved(db, batches)
            todo = [i for i, r in enumerate(results) if r is None]
            try:  # the whole group in one statement
                with db.begin_nested():
                    stored = _insert_unnest(db, [batches[i] for i in todo], now)
            except IntegrityError:  # a vessel is gone: each batch on its own, that one fails alone
                stored = set()
                for i in todo:
                    try:
                        with db.begin_nested():
                            stored |= _insert_unnest(db, [batches[i]], now)
                    except IntegrityError as exc:
                        results[i] = UnknownVessel(f"vessel {batches[i].vessel_id!r} is not registered ({exc.orig})")
            for i in todo:
                if results[i] is None:
                    results[i] = _counted(batches[i], stored)
            done = [r for r in results if r is not None]
            newest: dict[str, float] = {}
            for batch, res in zip(batches, done, strict=True):
                if isinstance(res, IngestResult) and res.accepted and res.last_t is not None:
                    newest[batch.vessel_id] = max(newest.get(batch.vessel_id, res.last_t), res.last_t)
            for vessel_id, last_t in newest.items():  # the replica that runs the vessel schedules
                self._tell(db, ChangeKind.TELEMETRY, vessel_id, last_t=last_t)
        return done

    def stats(self, vessel_id: str) -> tuple[int, float | None]:
        """(samples stored, the newest t or None) of the vessel."""
        with self.engine.connect() as conn:
            n, last = conn.execute(
                select(func.count(), func.max(telemetry.c.t)).where(telemetry.c.vessel_id == vessel_id)
            ).one()
        return int(n), (float(last) if last is not None else None)

    def page(self, vessel_id: str, since: float | None, until: float | None, limit: int) -> list[StoredSample]:
        """Up to ``limit`` samples with ``since < t <= until`` (either bound None: open), oldest first."""
        q = select(*(telemetry.c[c] for c in SAMPLE_COLUMNS)).where(telemetry.c.vessel_id == vessel_id)
        if since is not None:
            q = q.where(telemetry.c.t > since)
        if until is not None:
            q = q.where(telemetry.c.t <= until)
        with self.engine.connect() as conn:
            rows = conn.execute(q.order_by(telemetry.c.t).limit(limit)).all()
        return [StoredSample(*r) for r in rows]

    def latest(self, vessel_id: str) -> StoredSample | None:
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

    def last_t(self, vessel_id: str) -> float | None:
        """The vessel's newest sample's t (s), or None before its first (an index lookup)."""
        with self.engine.connect() as conn:
            t = conn.execute(select(func.max(telemetry.c.t)).where(telemetry.c.vessel_id == vessel_id)).scalar()
        return float(t) if t is not None else None

    def window(self, vessel_id: str, since: float, until: float | None = None) -> np.ndarray:
        """(n, 14) array of SAMPLE_COLUMNS with ``since <= t <= until`` (None: no upper bound),
        oldest first; NaN for the sensor fields a sample lacks."""
        rows: Sequence[Sequence[float | None]]
        if self.dialect == "sqlite":
            rows = self._window_sqlite(vessel_id, since, until)
        else:
            q = select(*(telemetry.c[c] for c in SAMPLE_COLUMNS)).where(
                telemetry.c.vessel_id == vessel_id, telemetry.c.t >= since
            )
            if until is not None:
                q = q.where(telemetry.c.t <= until)
            with self.engine.connect() as conn:
                rows = conn.execute(q.order_by(telemetry.c.t)).all()
        # (NULL comes back as None, which a float array holds as NaN)
        return np.array(rows, dtype=float).reshape(-1, len(SAMPLE_COLUMNS))

    def _window_sqlite(self, vessel_id: str, since: float, until: float | None) -> list[tuple[float | None, ...]]:
        """SQLite: the window's rows as DB-API tuples (a pass window is thousands of rows, read in
        the API's process for every pass)."""
        raw = self.engine.raw_connection()
        try:
            db = sqlite_connection(raw)
            if until is None:
                return db.execute(_SQLITE_WINDOW, (vessel_id, since)).fetchall()
            return db.execute(_SQLITE_WINDOW_UNTIL, (vessel_id, since, until)).fetchall()
        finally:
            raw.close()


def _origins_moved(db: Connection, batches: Sequence[IngestBatch]) -> list[BatchResult | None]:
    """Per batch, :class:`OriginMoved` if it was converted about an origin its vessel no longer
    has (the vessels' rows shared-locked until the transaction ends), else None."""
    results: list[BatchResult | None] = [None] * len(batches)
    converted = sorted({b.vessel_id for b in batches if b.about is not None})
    if not converted:
        return results
    now_origin = dict(
        db.execute(
            select(vessels.c.vessel_id, vessels.c.origin)
            .where(vessels.c.vessel_id.in_(converted))
            .with_for_update(read=True)
        ).all()
    )
    for i, b in enumerate(batches):
        if b.about is not None and b.vessel_id in now_origin and now_origin[b.vessel_id] != b.about.to_dict():
            results[i] = OriginMoved(f"vessel {b.vessel_id!r} has a new origin")
    return results


def _insert_unnest(db: Connection, batches: Sequence[IngestBatch], now: float) -> set[tuple[str, float]]:
    """PostgreSQL: the batches' rows in one INSERT ... SELECT FROM unnest (:data:`_PG_INSERT`);
    the (vessel, t) of the rows inserted."""
    if not batches:
        return set()
    ids: list[str] = []
    padded: list[TelemetryRow] = []
    for vessel_id, rows, _about in batches:
        ids.extend([vessel_id] * len(rows))
        padded.extend(_padded(r) for r in rows)
    columns = [list(c) for c in zip(*padded, strict=True)]  # rows -> columns, at C speed
    cur = db.exec_driver_sql(_PG_INSERT, (now, ids, *columns))
    return {(v, float(t)) for v, t in cur.all()}


def _counted(batch: IngestBatch, stored: set[tuple[str, float]]) -> IngestResult:
    """The batch's accepted and duplicate rows: a row counts as accepted if its (vessel, t) was
    inserted and no earlier batch of the group has counted it (it is taken from ``stored``)."""
    accepted = 0
    for r in batch.rows:
        key = (batch.vessel_id, _t_of(r))
        if key in stored:
            stored.discard(key)
            accepted += 1
    return IngestResult(accepted, len(batch.rows) - accepted, _t_of(batch.rows[-1]))
