"""Tables (SQLAlchemy Core) and the engine. SQLite by default (WAL); any SQLAlchemy URL works."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import JSON, Column, Float, ForeignKey, Integer, MetaData, String, Table, create_engine, event
from sqlalchemy.engine import Engine

from twin_core.telemetry import SENSOR_FIELDS, TELEMETRY_FIELDS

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

#: the telemetry log: the fields of TELEMETRY_FIELDS, then the optional sensor fields of
#: SENSOR_FIELDS (NULL where a sample had none; a store of an earlier version gains them at start)
telemetry = Table(
    "telemetry",
    metadata,
    Column("vessel_id", String(64), ForeignKey("vessels.vessel_id", ondelete="CASCADE"), primary_key=True),
    Column("t", Float, primary_key=True),
    *(Column(name, Float, nullable=False) for name in TELEMETRY_FIELDS[1:]),
    Column("received_at", Float, nullable=False),
    *(Column(name, Float, nullable=True) for name in SENSOR_FIELDS),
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
)

def make_engine(url: str, synchronous: str = "FULL", busy_timeout_s: float = 5.0, max_bytes: int = 0) -> Engine:
    """The engine of the store at ``url``, its tables created (and the columns a store of an
    earlier version lacks added). SQLite: WAL, ``synchronous``, foreign keys, a busy timeout of
    ``busy_timeout_s`` and a quota of ``max_bytes`` (0: none)."""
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
            cur.execute("PRAGMA journal_mode=WAL")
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
    metadata.create_all(engine)
    _add_missing_columns(engine)
    return engine


def _add_missing_columns(engine: Engine) -> None:
    """A store made by an earlier version: add the columns it lacks (nullable ones only), so that
    upgrading keeps every vessel and sample."""
    from sqlalchemy import inspect, text

    inspector = inspect(engine)
    for table in metadata.sorted_tables:
        present = {c["name"] for c in inspector.get_columns(table.name)}
        for column in table.columns:
            if column.name not in present and column.nullable:
                kind = column.type.compile(dialect=engine.dialect)
                with engine.begin() as conn:
                    conn.execute(text(f'ALTER TABLE {table.name} ADD COLUMN "{column.name}" {kind}'))
