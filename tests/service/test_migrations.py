"""The store's schema migrations (service.store.migrations, run by service.store.tables.make_engine), on SQLite
and on PostgreSQL: an empty store migrated matches service.store.tables.metadata exactly (the test that
keeps the tables and the revisions in step); revision 0001 is the schema commit 8701d73 made; a
store made by that code (tests/service/data: dumps of one, made once with its code) upgrades and
keeps every row; a store older than the sensor fields gains them; one made by the code of the
replica tables before Alembic is adopted; replicas starting at once migrate one at a time.

The dumps: a vessel (origin, name), four samples (two without sensor fields, one with all four,
one with u_w only), revisions 1 and 2, an AIS target, a vessel's and a fleet read token; made by
``make_engine`` and ``Store`` of commit 8701d73, then SQLite's ``iterdump`` and
``pg_dump --inserts --no-owner --no-privileges``."""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, inspect, make_url, text
from sqlalchemy.engine import Engine

from service.store import migrations
from service.store.records import IngestBatch, StoredSample, TargetReport
from service.store.repositories import Store
from service.store.tables import MIGRATION_LOCK_KEY, make_engine, metadata
from tests.support import wait_until
from twin_core.geodesy import Origin

DATA = Path(__file__).parent / "data"
HEAD = ScriptDirectory.from_config(migrations.config()).get_current_head()
#: the tables the revisions after 0001 add
NEW_TABLES = {"twin_predictions", "replicas", "vessel_leases"}


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty store: a SQLite file under tmp_path, or a database on the session's cluster."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'store.db'}"
    return str(request.getfixturevalue("postgres").database())


@pytest.fixture()
def engines() -> Iterator[list[Engine]]:
    """Engines the test makes, disposed at its end."""
    made: list[Engine] = []
    yield made
    for engine in made:
        engine.dispose()


def opened(engines: list[Engine], url: str) -> Engine:
    engine = make_engine(url)
    engines.append(engine)
    return engine


def libpq(url: str) -> str:
    """The libpq URL of a SQLAlchemy PostgreSQL URL (for psycopg directly)."""
    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)


def execute_raw(url: str, sql: str) -> None:
    """Run a script of SQL on the store at ``url`` outside SQLAlchemy, in one transaction."""
    if url.startswith("sqlite"):
        con = sqlite3.connect(str(make_url(url).database))
        try:
            con.executescript(sql)
        finally:
            con.close()
    else:
        with psycopg.connect(libpq(url)) as con:  # commits at the end of the block
            con.execute(sql.encode())


def load_8701d73(url: str) -> None:
    """The store of commit 8701d73 from its dump, into the empty store at ``url``. pg_dump's
    psql meta-commands (``\\restrict``) and comments are left out; its ``SET`` and ``set_config``
    lines are session settings of the loading connection only (closed after)."""
    if url.startswith("sqlite"):
        execute_raw(url, (DATA / "store_8701d73.sqlite.sql").read_text())
    else:
        lines = (DATA / "store_8701d73.postgresql.sql").read_text().splitlines()
        execute_raw(url, "\n".join(line for line in lines if not line.startswith(("--", "\\"))))


def current(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def schema_diff(engine: Engine) -> list[Any]:
    """What autogenerate finds between the store and service.store.tables.metadata (empty: in step)."""
    with engine.connect() as conn:
        return list(compare_metadata(MigrationContext.configure(conn), metadata))


def reflected(engine: Engine) -> dict[str, Any]:
    """The store's schema as reflected (alembic_version left out): per table the columns (name,
    type, nullable), the primary key, the foreign keys (with ON DELETE) and the indexes; on
    SQLite also each table's and index's CREATE statement (WITHOUT ROWID is only there)."""
    insp = inspect(engine)
    out: dict[str, Any] = {}
    for name in sorted(set(insp.get_table_names()) - {"alembic_version"}):
        out[name] = {
            "columns": [(c["name"], str(c["type"]), c["nullable"]) for c in insp.get_columns(name)],
            "pk": insp.get_pk_constraint(name)["constrained_columns"],
            "fks": sorted(
                (
                    tuple(f["constrained_columns"]),
                    f["referred_table"],
                    tuple(f["referred_columns"]),
                    f["options"].get("ondelete"),
                )
                for f in insp.get_foreign_keys(name)
            ),
            "indexes": sorted((i["name"], tuple(i["column_names"]), i["unique"]) for i in insp.get_indexes(name)),
        }
    if engine.dialect.name == "sqlite":
        with engine.connect() as conn:
            rows = conn.exec_driver_sql(
                "SELECT name, sql FROM sqlite_master WHERE name != 'alembic_version' AND sql IS NOT NULL ORDER BY name"
            ).all()
        out["sqlite_master"] = {name: " ".join(sql.split()) for name, sql in rows}
    return out


def test_an_empty_store_migrates_to_head_and_matches_the_tables(url: str, engines: list[Engine]):
    engine = opened(engines, url)
    assert current(engine) == HEAD
    assert set(inspect(engine).get_table_names()) == set(metadata.tables) | {"alembic_version"}
    assert schema_diff(engine) == []
    opened(engines, url)  # and again: at head, nothing to do
    assert current(engine) == HEAD


def test_revision_0001_is_the_schema_commit_8701d73_made(url: str, engines: list[Engine], tmp_path: Path, request):
    if url.startswith("sqlite"):
        legacy_url = f"sqlite:///{tmp_path / 'legacy.db'}"
    else:
        legacy_url = request.getfixturevalue("postgres").database()
    load_8701d73(legacy_url)
    migrated = create_engine(url)
    engines.append(migrated)
    with migrated.begin() as conn:
        command.upgrade(migrations.config(conn), "0001")
    legacy = create_engine(legacy_url)
    engines.append(legacy)
    assert reflected(migrated) == reflected(legacy)


def test_a_store_of_commit_8701d73_upgrades_and_keeps_every_row(url: str, engines: list[Engine]):
    load_8701d73(url)
    engine = opened(engines, url)
    assert current(engine) == HEAD
    assert set(inspect(engine).get_table_names()) >= NEW_TABLES
    assert schema_diff(engine) == []
    repo = Store(engine)
    vessel = repo.vessels.get("legacy-1")
    assert vessel is not None and [v.vessel_id for v in repo.vessels.list()] == ["legacy-1"]
    assert (vessel.name, vessel.model, vessel.origin) == ("Old Store", "telemetron", Origin(63.4305, 10.3951))
    assert vessel.params["m11"] == 3980.0
    assert repo.telemetry.page("legacy-1", None, None, 10) == [
        StoredSample(1.0, 2.0, -1.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0),
        StoredSample(1.5, 3.0, -1.5, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0),
        StoredSample(2.0, 4.0, -2.0, 0.1, 5.0, 0.1, 0.01, 3000.0, 10.0, 4.8, 0.2, 7.5, -1.25),
        StoredSample(2.5, 5.0, -2.5, 0.1, 5.0, 0.1, 0.01, 3000.0, 10.0, 4.9, None, None, None),
    ]
    history = repo.revisions.history("legacy-1", None, 10)
    assert [(r.revision, r.t_s) for r in history] == [(1, None), (2, 2.5)]
    assert history[1].body["position"] == {"x": 5.0, "y": -2.5, "psi": 0.1}
    assert history[1].twin.to_dict() == history[0].twin.to_dict()  # both parse (the same model)
    assert repo.targets.list("legacy-1") == [TargetReport("257000001", 2.0, 100.0, -50.0, 3.5, 1.2, 24.0, "FERRY")]
    assert repo.tokens.owner("gatewayhash-legacy-1") == ("gateway", "legacy-1")
    assert repo.tokens.owner("readhash-legacy-1") == ("reader", "legacy-1")
    assert repo.tokens.owner("readhash-fleet") == ("reader", None)
    assert [(t.token_id, t.label) for t in repo.tokens.list_readers()] == [
        ("a" * 32, "bridge display"),
        ("b" * 32, None),
    ]
    # and it takes new rows, sensor fields and all; a vessel's delete still cascades
    repo.telemetry.insert_many(
        [IngestBatch("legacy-1", [(3.0, 6.0, -3.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0, 5.0, 0.1, 6.0, 1.0)])]
    )
    assert repo.telemetry.page("legacy-1", 2.5, None, 10)[0].wind_angle_rad == 1.0
    # and, since 0004, samples without inputs (absent, not 0) and the heading-from-COG flag
    row = (3.5, 6.0, -3.0, 0.1, 5.0, 0.0, 0.0, None, None, None, None, None, None, 1.0)
    repo.telemetry.insert_many([IngestBatch("legacy-1", [row])])
    assert repo.telemetry.page("legacy-1", 3.0, None, 10) == [StoredSample(*row)]
    assert repo.vessels.delete("legacy-1") is True
    assert repo.targets.list("legacy-1") == [] and repo.tokens.list_readers()[0].vessel_id is None


#: the telemetry table of a store older than the sensor fields (SQLite's, as it was made)
_TELEMETRY_BEFORE_SENSORS = """
DROP TABLE telemetry;
CREATE TABLE telemetry (
    vessel_id VARCHAR(64) NOT NULL, t FLOAT NOT NULL, x FLOAT NOT NULL, y FLOAT NOT NULL, psi FLOAT NOT NULL,
    u FLOAT NOT NULL, v FLOAT NOT NULL, r FLOAT NOT NULL, tau_u FLOAT NOT NULL, tau_r FLOAT NOT NULL,
    received_at FLOAT NOT NULL, PRIMARY KEY (vessel_id, t),
    FOREIGN KEY(vessel_id) REFERENCES vessels (vessel_id) ON DELETE CASCADE
) WITHOUT ROWID;
INSERT INTO telemetry VALUES ('legacy-1', 1.0, 2.0, -1.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0, 0.0);
"""


def test_a_store_older_than_the_sensor_fields_gains_them(url: str, engines: list[Engine]):
    load_8701d73(url)
    if url.startswith("sqlite"):
        execute_raw(url, _TELEMETRY_BEFORE_SENSORS)
    else:
        execute_raw(
            url,
            "DELETE FROM telemetry WHERE t > 1.0; ALTER TABLE telemetry DROP COLUMN u_w, DROP COLUMN v_w, "
            "DROP COLUMN wind_speed_mps, DROP COLUMN wind_angle_rad",
        )
    engine = opened(engines, url)
    assert current(engine) == HEAD
    assert [c["name"] for c in inspect(engine).get_columns("telemetry")][-5:] == [
        "u_w",
        "v_w",
        "wind_speed_mps",
        "wind_angle_rad",
        "heading_from_cog",  # (0004)
    ]
    assert schema_diff(engine) == []
    repo = Store(engine)
    assert repo.telemetry.page("legacy-1", None, None, 10) == [
        StoredSample(1.0, 2.0, -1.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0)
    ]
    repo.telemetry.insert_many(
        [IngestBatch("legacy-1", [(2.0, 4.0, -2.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0, 4.8, -0.2, 7.5, -1.0)])]
    )
    assert repo.telemetry.window("legacy-1", since=0.0)[1, 9:13].tolist() == [4.8, -0.2, 7.5, -1.0]
    opened(engines, url)  # and again: nothing left to add
    assert current(engine) == HEAD


def test_a_store_with_the_replica_tables_made_before_alembic_is_stamped_at_0002(url: str, engines: list[Engine]):
    """Commit 8084775 made today's tables with create_all (no alembic_version)."""
    plain = create_engine(url)
    engines.append(plain)
    metadata.create_all(plain)
    with plain.begin() as conn:  # (vessel_leases.status came with 0003, telemetry.heading_from_cog with 0004)
        conn.execute(text("ALTER TABLE vessel_leases DROP COLUMN status"))
        conn.execute(text("ALTER TABLE telemetry DROP COLUMN heading_from_cog"))
    Store(plain).tokens.create_reader("c" * 32, "h", None, "kept")
    engine = opened(engines, url)
    assert current(engine) == HEAD
    assert schema_diff(engine) == []
    assert Store(engine).tokens.owner("h") == ("reader", None)


def test_replicas_starting_at_once_on_one_store_both_succeed(url: str, engines: list[Engine]):
    barrier = threading.Barrier(2)
    errors: list[BaseException] = []

    def start() -> None:
        barrier.wait()
        try:
            opened(engines, url)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=start) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert errors == [] and len(engines) == 2
    assert current(engines[0]) == HEAD and schema_diff(engines[0]) == []


def waiting_for_the_migration_lock(conn: psycopg.Connection[Any]) -> int:
    """The sessions of this database that wait for the advisory lock MIGRATION_LOCK_KEY (a
    bigint key: its high 32 bits in ``classid``, its low ones in ``objid``, ``objsubid`` 1)."""
    row = conn.execute(
        "SELECT count(*) FROM pg_locks l JOIN pg_database d ON d.oid = l.database"
        " WHERE l.locktype = 'advisory' AND NOT l.granted AND d.datname = current_database()"
        " AND l.classid::bigint = %s AND l.objid::bigint = %s AND l.objsubid = 1",
        (MIGRATION_LOCK_KEY >> 32, MIGRATION_LOCK_KEY & 0xFFFF_FFFF),
    ).fetchone()
    assert row is not None
    return int(row[0])


def test_postgresql_migration_waits_for_the_advisory_lock_another_replica_holds(postgres: Any, engines: list[Engine]):
    """While another session holds the migration lock, a replica starting on the store waits for
    it (PostgreSQL shows its session waiting for that lock) and has migrated nothing; once the lock
    is let go it migrates to the head."""
    url = postgres.database()
    done = threading.Event()

    def start() -> None:
        opened(engines, url)
        done.set()

    with psycopg.connect(libpq(url), autocommit=True) as other:
        other.execute("SELECT pg_advisory_lock(%s)", (MIGRATION_LOCK_KEY,))
        thread = threading.Thread(target=start)
        thread.start()
        wait_until(lambda: waiting_for_the_migration_lock(other) == 1, 60, "the replica waiting for the lock")
        assert not done.is_set()  # (it waits for the lock: make_engine has not returned)
        assert other.execute("SELECT to_regclass('public.alembic_version')").fetchone() == (None,)
        other.execute("SELECT pg_advisory_unlock(%s)", (MIGRATION_LOCK_KEY,))
        thread.join(30)
    assert done.is_set() and current(engines[0]) == HEAD
