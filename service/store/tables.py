"""Tables (SQLAlchemy Core) and the engine. SQLite by default (WAL); any SQLAlchemy URL works.

The schema is Alembic's (:mod:`service.store.migrations`): :func:`make_engine` upgrades the store to
the newest revision (:func:`migrate`), and a change to these tables comes with a revision."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from typing import Any

from alembic import command
from alembic.operations import Operations
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import (
    JSON,
    Column,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Table,
    create_engine,
    event,
    inspect,
    text,
)
from sqlalchemy.engine import Connection, Engine

from service.store import migrations
from twin_core.telemetry import FLAG_FIELDS, INPUT_FIELDS, SENSOR_FIELDS, TELEMETRY_FIELDS

metadata = MetaData()

vessels = Table(
    "vessels",
    metadata,
    Column("vessel_id", String(64), primary_key=True),
    Column("name", String(200), nullable=True),
    Column("model", String(32), nullable=False),
    Column("params", JSON, nullable=False),  # the registered (clean-hull) model, PARAM_NAMES dict
    Column("token_hash", String(64), nullable=False, unique=True, index=True),
    Column("route", JSON, nullable=True),
    Column("created_at", Float, nullable=False),  # unix time, s
    # the geodetic point of the vessel's NED origin, {"lat": deg, "lon": deg}; NULL: x/y only
    Column("origin", JSON, nullable=True),
)

#: other ships (AIS targets) per vessel, the newest report of each; positions NED about the
#: vessel's origin, ``t`` on the vessel's telemetry clock
targets = Table(
    "targets",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("target_id", String(64), primary_key=True),
    Column("t", Float, nullable=False),
    Column("x", Float, nullable=False),
    Column("y", Float, nullable=False),
    Column("sog_mps", Float, nullable=False),
    Column("cog_rad", Float, nullable=False),
    Column("length_m", Float, nullable=False),
    Column("name", String(64), nullable=True),
    Column("received_at", Float, nullable=False),
)

#: read-only tokens (the gateway token of a vessel is in ``vessels.token_hash``)
read_tokens = Table(
    "read_tokens",
    metadata,
    Column("token_id", String(32), primary_key=True),
    Column("token_hash", String(64), nullable=False, unique=True, index=True),
    # the one vessel the token may read; NULL: every vessel (and /metrics)
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), nullable=True),
    Column("label", String(200), nullable=True),
    Column("created_at", Float, nullable=False),
)

revisions = Table(
    "twin_revisions",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("revision", Integer, primary_key=True),
    Column("updated_at", Float, nullable=False),
    Column("t_s", Float, nullable=True),  # vessel time of the last sample the revision has seen
    Column("body", JSON, nullable=False),  # twin_core.twin.TwinRevision.to_dict()
)

#: the telemetry log: the fields of TELEMETRY_FIELDS (tau_u and tau_r NULL where the vessel did
#: not report them), then the optional sensor fields of SENSOR_FIELDS (NULL where a sample had
#: none) and the flags of FLAG_FIELDS (1.0 set, NULL not)
telemetry = Table(
    "telemetry",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("t", Float, primary_key=True),
    *(Column(name, Float, nullable=name in INPUT_FIELDS) for name in TELEMETRY_FIELDS[1:]),
    Column("received_at", Float, nullable=False),
    *(Column(name, Float, nullable=True) for name in SENSOR_FIELDS),
    *(Column(name, Float, nullable=True) for name in FLAG_FIELDS),
    sqlite_with_rowid=False,
)


#: the latest prediction of each vessel (the one its latest pass made, with that revision's
#: number): what a replica that did not make it streams, read from here on the revision's notice
predictions = Table(
    "twin_predictions",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("revision", Integer, nullable=False),
    Column("body", JSON, nullable=False),  # twin_core.twin.Prediction.to_dict()
)

#: the service's replicas on this store, each one's heartbeat (the store's clock, unix s)
replicas = Table(
    "replicas",
    metadata,
    Column("replica_id", String(64), primary_key=True),
    Column("host", String(255), nullable=False),
    Column("pid", Integer, nullable=False),
    Column("started_at", Float, nullable=False),
    Column("seen_at", Float, nullable=False),
)

#: which replica runs each vessel's passes and estimations, and until when (the store's clock,
#: unix s; renewed while the replica lives); ``owner`` NULL: free
leases = Table(
    "vessel_leases",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("owner", String(64), nullable=True),
    Column("expires_at", Float, nullable=False),
    # the worker's status of the vessel (WorkerStatus.to_dict()) as its runner last wrote it
    Column("status", JSON, nullable=True),
)


def make_engine(url: str, synchronous: str = "FULL", busy_timeout_s: float = 5.0, max_bytes: int = 0) -> Engine:
    """The engine of the store at ``url``, the store migrated to the newest revision
    (:func:`migrate`: an empty one created, one made before Alembic adopted). SQLite: WAL,
    ``synchronous``, foreign keys, a busy timeout of ``busy_timeout_s`` and a quota of
    ``max_bytes`` (0: none)."""
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///") :])
        if str(path) not in ("", ":memory:"):
            path.parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": busy_timeout_s}, pool_size=8, max_overflow=8
        )

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record) -> None:
            cur = dbapi_conn.cursor()
            _enter_wal(cur, busy_timeout_s)
            cur.execute(f"PRAGMA synchronous={synchronous}")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
            if max_bytes > 0:
                page = cur.execute("PRAGMA page_size").fetchone()[0]
                # SQLite then answers SQLITE_FULL ("database or disk is full"), as on a full disk
                cur.execute(f"PRAGMA max_page_count={max(int(max_bytes // page), 1)}")
            cur.close()
    else:
        engine = create_engine(url, pool_pre_ping=True)
    migrate(engine)
    return engine


def _enter_wal(cur: Any, busy_timeout_s: float) -> None:
    """Put the store in WAL mode (persistent: a no-op once any connection did). Changing the journal
    mode takes the exclusive lock without SQLite's busy handler, so a connection that races another
    one's first transaction on a new file gets "database is locked" at once: it tries again until
    ``busy_timeout_s`` has passed, as the busy handler would have waited."""
    deadline = time.monotonic() + busy_timeout_s
    while True:
        try:
            cur.execute("PRAGMA journal_mode=WAL")  # (an in-memory store stays "memory")
            return
        except sqlite3.OperationalError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.01)


#: the key of the PostgreSQL advisory lock a store is migrated under: replicas starting at once on
#: one database migrate one at a time (the others wait, then find it at head)
MIGRATION_LOCK_KEY = 0x6173_762D_7477_696E  # "asv-twin"

#: the revisions whose schema the versions before Alembic made with ``metadata.create_all``:
#: 0001 (commit 8701d73 and earlier), 0002 (commit 8084775, the tables of several replicas)
PRE_ALEMBIC = ("0001", "0002")


def migrate(engine: Engine) -> None:
    """Upgrade the store to the newest revision (``alembic upgrade head``) in one transaction: an
    empty store gets every table; one made before Alembic (``vessels`` but no ``alembic_version``)
    is first adopted (:func:`_adopt`: what the old start did to it, then stamped with the
    revision it then matches). A store already at head is left alone without a write lock.

    One at a time per store: on PostgreSQL under the advisory lock :data:`MIGRATION_LOCK_KEY`
    (held to the end of the transaction), on SQLite under ``BEGIN IMMEDIATE`` (the write lock;
    SQLite's DDL is transactional too)."""
    script = ScriptDirectory.from_config(migrations.config())
    head = script.get_current_head()
    with engine.connect() as conn:
        if MigrationContext.configure(conn).get_current_revision() == head:
            return
    with engine.connect() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        elif conn.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        cfg = migrations.config(conn)
        present = set(inspect(conn).get_table_names())
        if "vessels" in present and "alembic_version" not in present:
            command.stamp(cfg, _adopt(conn, present, script))
        command.upgrade(cfg, "head")
        conn.commit()


def _adopt(conn: Connection, present: set[str], script: ScriptDirectory) -> str:
    """A store made before Alembic: the newest of :data:`PRE_ALEMBIC` it has a table of (0001 at
    least: it has ``vessels``), and that revision's schema and its predecessors' completed as the
    old start completed it (:func:`_add_missing_columns`), so that it can be stamped with it."""
    modules = [script.get_revision(rev).module for rev in PRE_ALEMBIC]
    era = max(i for i, module in enumerate(modules) if i == 0 or present & set(module.TABLES))
    ops = Operations(MigrationContext.configure(conn))
    for module in modules[: era + 1]:
        _add_missing_columns(conn, ops, module.TABLES, present)
    return PRE_ALEMBIC[era]


def _add_missing_columns(conn: Connection, ops: Operations, tables: dict[str, Any], present: set[str]) -> None:
    """What the start before Alembic did to a store of an earlier version (``create_all``, then
    the columns it lacks added, nullable ones only), against a revision's frozen ``TABLES``: the
    tables it lacks created, the nullable columns it lacks added, so that every vessel and sample
    is kept."""
    inspector = inspect(conn)
    for name, (columns, options) in tables.items():
        if name not in present:
            ops.create_table(name, *columns(), **options)
            continue
        have = {c["name"] for c in inspector.get_columns(name)}
        for column in columns():
            if column.name not in have and column.nullable:
                ops.add_column(name, column)
