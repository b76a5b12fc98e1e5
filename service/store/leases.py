"""Who runs each vessel's passes and estimations: one replica at a time, by a lease per vessel in
the store (``vessel_leases``), so that any number of replicas on one PostgreSQL never run the same
vessel twice and share the fleet.

Each replica (:class:`LeaseKeeper`, a thread) every ``renew_s``:

* beats its heart in ``replicas`` (the store's clock: replicas on hosts whose clocks disagree
  still agree on who is alive) and renews its leases for ``ttl_s``;
* works out its fair share, ``ceil(vessels / live replicas)``, and claims free or expired leases
  up to it (``FOR UPDATE SKIP LOCKED``: two replicas claiming at once take different vessels), or
  gives back the idle vessels beyond it (a replica that joins gets its share within a tick or
  two);
* hands what it gained to the worker (:meth:`take`: the vessel is resumed from the store) and
  takes away what it lost or gave back (:meth:`drop`).

A replica that dies (kill -9) stops renewing: its leases expire after ``ttl_s`` and the others
claim them at their next tick; the vessel is due at once (whatever its revisions have not seen).
A replica that lost a lease while a pass was in flight (it stalled past ``ttl_s``) cannot store
that pass: :meth:`service.store.revisions.RevisionRepository.add` checks the owner in the revision's
transaction (the fence). A replica that stops cleanly gives its leases back at once.

SQLite is for one process: :class:`StoreLock` refuses a second replica on the same file (the
single replica holds every lease, by the same code).
"""

from __future__ import annotations

import fcntl
import logging
import math
import os
import socket
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

from sqlalchemy import Connection, Table, and_, bindparam, delete, func, insert, or_, select, text, update
from sqlalchemy.dialects.postgresql import insert as postgresql_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.engine import Engine
from sqlalchemy.sql.dml import Insert

from service.store.tables import leases, replicas, vessels

log = logging.getLogger("asv_twin.leases")


def store_now(conn: Connection) -> float:
    """The store's clock (unix s): PostgreSQL's ``clock_timestamp()``, SQLite's ``julianday``."""
    if conn.dialect.name == "postgresql":
        q = text("SELECT EXTRACT(EPOCH FROM clock_timestamp())::float8")
    else:
        q = text("SELECT (julianday('now') - 2440587.5) * 86400.0")
    return float(conn.execute(q).scalar_one())


def default_replica_id() -> str:
    """``<host>-<pid>``: unique among the replicas that are alive at once."""
    return f"{socket.gethostname()[:40]}-{os.getpid()}"


def _insert_ignore(conn: Connection, table: Table) -> Insert:
    """INSERT ... ON CONFLICT DO NOTHING on the connection's dialect."""
    if conn.dialect.name == "postgresql":
        return postgresql_insert(table).on_conflict_do_nothing()
    return sqlite_insert(table).on_conflict_do_nothing()


class LeaseLost(RuntimeError):
    """A write for a vessel whose lease this replica no longer holds (another one runs it now)."""


class LeaseStore:
    """The SQL of the leases and heartbeats of replica ``replica_id`` (one transaction per call).
    ``exclusive``: no other replica can be alive (SQLite, under :class:`StoreLock`), so every
    lease not this replica's is free (a restart after kill -9 need not wait for them to expire)."""

    def __init__(self, engine: Engine, replica_id: str, ttl_s: float, exclusive: bool = False) -> None:
        self.engine = engine
        self.replica_id = replica_id
        self.ttl_s = ttl_s
        self.exclusive = exclusive

    def heartbeat(self, started_at: float) -> int:
        """Record that this replica is alive; the replicas alive now (this one included)."""
        with self.engine.begin() as conn:
            now = store_now(conn)
            n = conn.execute(
                update(replicas).where(replicas.c.replica_id == self.replica_id).values(seen_at=now)
            ).rowcount
            if n == 0:
                conn.execute(
                    insert(replicas).values(
                        replica_id=self.replica_id,
                        host=socket.gethostname()[:255],
                        pid=os.getpid(),
                        started_at=started_at,
                        seen_at=now,
                    )
                )
            # a replica not seen for a long while (stopped without giving back, long ago) is forgotten
            conn.execute(delete(replicas).where(replicas.c.seen_at < now - 100.0 * self.ttl_s))
            return int(conn.execute(select(func.count()).where(replicas.c.seen_at >= now - self.ttl_s)).scalar_one())

    def renew(self, statuses: dict[str, dict[str, Any]] | None = None) -> set[str]:
        """Extend this replica's leases by ``ttl_s``, and write the worker's status of the
        vessels in ``statuses`` (those whose status changed); the vessels it holds."""
        with self.engine.begin() as conn:
            now = store_now(conn)
            rows = conn.execute(
                update(leases)
                .where(leases.c.owner == self.replica_id)
                .values(expires_at=now + self.ttl_s)
                .returning(leases.c.vessel_id)
            ).all()
            if statuses:
                conn.execute(
                    update(leases)
                    .where(leases.c.owner == self.replica_id, leases.c.vessel_id == bindparam("vid"))
                    .values(status=bindparam("st")),
                    [{"vid": vid, "st": st} for vid, st in statuses.items()],
                )
        return {r[0] for r in rows}

    def worker_status(self, vessel_id: str) -> dict[str, Any] | None:
        """The worker's status of the vessel as the replica that runs it last wrote it (with
        ``replica``, that one's id), or None while no live replica runs it."""
        with self.engine.connect() as conn:
            now = store_now(conn)
            row = conn.execute(
                select(leases.c.owner, leases.c.expires_at, leases.c.status).where(leases.c.vessel_id == vessel_id)
            ).first()
        if row is None or row[0] is None or row[1] < now or row[2] is None:
            return None
        return {**row[2], "replica": row[0]}

    def add_missing(self) -> None:
        """A free lease row for every vessel without one (registered before the leases existed;
        a registration makes its vessel's row in its own transaction)."""
        with self.engine.begin() as conn:
            missing = select(vessels.c.vessel_id, text("NULL"), text("0.0")).where(
                vessels.c.vessel_id.not_in(select(leases.c.vessel_id))
            )
            conn.execute(_insert_ignore(conn, leases).from_select(["vessel_id", "owner", "expires_at"], missing))

    def vessel_count(self) -> int:
        """Registered vessels (one lease row each)."""
        with self.engine.connect() as conn:
            return int(conn.execute(select(func.count()).select_from(leases)).scalar_one())

    def claim(self, limit: int, vessel_id: str | None = None) -> list[str]:
        """Take up to ``limit`` free or expired leases (or only ``vessel_id``'s); the vessels
        taken. Rows another replica is claiming at this moment are skipped, not waited for."""
        if limit <= 0:
            return []
        with self.engine.begin() as conn:
            now = store_now(conn)
            free = or_(
                leases.c.owner.is_(None),
                leases.c.owner != self.replica_id if self.exclusive else leases.c.expires_at < now,
            )
            pick = select(leases.c.vessel_id).where(free)
            if vessel_id is not None:
                pick = pick.where(leases.c.vessel_id == vessel_id)
            pick = pick.order_by(leases.c.vessel_id).limit(limit).with_for_update(skip_locked=True)
            ids = [r[0] for r in conn.execute(pick).all()]
            if ids:
                conn.execute(
                    update(leases)
                    .where(and_(leases.c.vessel_id.in_(ids), free))
                    .values(owner=self.replica_id, expires_at=now + self.ttl_s)
                )
        return ids

    def release(self, vessel_ids: Iterable[str]) -> None:
        """Give these leases back (free at once)."""
        ids = list(vessel_ids)
        if not ids:
            return
        with self.engine.begin() as conn:
            conn.execute(
                update(leases)
                .where(leases.c.owner == self.replica_id, leases.c.vessel_id.in_(ids))
                .values(owner=None, expires_at=0.0)
            )

    def retire(self) -> None:
        """This replica stops: every lease back, its heartbeat gone."""
        with self.engine.begin() as conn:
            conn.execute(update(leases).where(leases.c.owner == self.replica_id).values(owner=None, expires_at=0.0))
            conn.execute(delete(replicas).where(replicas.c.replica_id == self.replica_id))

    def owners(self) -> dict[str, str | None]:
        """Every vessel's lease holder now (None: free or expired)."""
        with self.engine.connect() as conn:
            now = store_now(conn)
            rows = conn.execute(select(leases.c.vessel_id, leases.c.owner, leases.c.expires_at)).all()
        return {vid: (owner if expires >= now else None) for vid, owner, expires in rows}


class LeaseKeeper:
    """This replica's leases, kept by a thread (module docstring). ``take(vessel_id)``: the
    worker resumes a vessel it now holds; ``drop(vessel_id, force)``: it lets one go, False if it
    cannot now (a pass in flight) unless ``force`` (the lease is already lost); ``statuses()``:
    the worker's status of each vessel it runs (written to the lease rows when it changed, for
    the other replicas' GET .../twin)."""

    def __init__(
        self,
        store: LeaseStore,
        take: Callable[[str], None],
        drop: Callable[[str, bool], bool],
        renew_s: float,
        started_at: float,
        statuses: Callable[[], dict[str, dict[str, Any]]] = dict,
    ) -> None:
        self.store = store
        self.take = take
        self.drop = drop
        self.statuses = statuses
        self._written: dict[str, dict[str, Any]] = {}  # the statuses as last written
        self.renew_s = renew_s
        self.started_at = started_at
        self.held: set[str] = set()
        self.share = 0
        self._lock = threading.Lock()  # one tick (or offer) at a time
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="lease-keeper", daemon=True)

    def start(self) -> None:
        """One tick now (the vessels this replica runs are resumed before it serves), then the thread."""
        self.store.add_missing()
        self.tick()
        self._thread.start()

    def close(self) -> None:
        """Stop ticking and give every lease back."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.renew_s + 5.0)
        try:
            self.store.retire()
        except Exception as exc:  # noqa: BLE001 - the store may be gone; the leases then expire
            log.warning("could not give the leases back (they expire in %.0f s): %s", self.store.ttl_s, exc)

    def _loop(self) -> None:
        while not self._stop.wait(self.renew_s):
            try:
                self.tick()
            except Exception as exc:  # noqa: BLE001 - the store may be down: try again next tick
                log.error("lease tick failed: %s", exc)

    def tick(self) -> None:
        """Heartbeat, renew, rebalance (module docstring)."""
        with self._lock:
            self._fair_share()
            now = self.statuses()
            changed = {vid: st for vid, st in now.items() if self._written.get(vid) != st}
            mine = self.store.renew(changed)
            self._written = {vid: st for vid, st in now.items() if vid in mine}
            for vid in self.held - mine:  # expired and claimed by another, or the vessel is gone
                self.drop(vid, True)
            self.held &= mine
            self._gain(sorted(mine - self.held))  # (held under this id by a process before this one)
            if len(mine) > self.share:  # give back the idle ones beyond the share
                given: list[str] = []
                for vid in sorted(mine, reverse=True):
                    if len(given) >= len(mine) - self.share:
                        break
                    if self.drop(vid, False):
                        given.append(vid)
                self.store.release(given)
                self.held -= set(given)
            elif len(mine) < self.share:
                self._gain(self.store.claim(self.share - len(mine)))

    def offer(self, vessel_id: str) -> bool:
        """A vessel registered here: take its lease now if this replica is below its share (else
        the one that is takes it at its next tick). Whether this replica runs it."""
        with self._lock:
            self._fair_share()
            if len(self.held) >= self.share:
                return False
            return bool(self._gain(self.store.claim(1, vessel_id)))

    def _fair_share(self) -> None:
        """Heartbeat, and this replica's share now (``share``): ceil(vessels / live replicas)."""
        self.share = math.ceil(self.store.vessel_count() / max(self.store.heartbeat(self.started_at), 1))

    def _gain(self, ids: list[str]) -> list[str]:
        for vid in ids:
            try:
                self.take(vid)
            except Exception as exc:  # noqa: BLE001 - give it back: another replica (or the next tick) tries
                log.error("could not resume vessel %s: %s", vid, exc)
                self.store.release([vid])
                continue
            self.held.add(vid)
        return ids


class StoreInUse(RuntimeError):
    """Another process holds this SQLite store (SQLite is for one replica)."""


class StoreLock:
    """An exclusive lock on a SQLite store (``<file>.lock``, ``flock``: released when the process
    ends, however it ends): a second replica on the same file refuses to start (:class:`StoreInUse`)
    instead of running every vessel's passes twice."""

    def __init__(self, db_path: Path) -> None:
        self.path = db_path.with_name(db_path.name + ".lock")
        self._file: IO[str] | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`StoreInUse` naming the process that has it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+")  # noqa: SIM115 - held open for the process's life
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            f.close()
            raise StoreInUse(
                f"the SQLite store {self.path.with_suffix('')} is in use by {holder}: SQLite serves one "
                "replica; stop that one, or run every replica on PostgreSQL (ASV_TWIN_DATABASE_URL)"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"the asv-twin service, pid {os.getpid()} on {socket.gethostname()}\n")
        f.flush()
        self._file = f

    def release(self) -> None:
        """Let the store go (at close)."""
        if self._file is not None:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
            self._file.close()
            self._file = None
