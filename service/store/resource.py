"""What every repository of the store shares: its engine, the replica it writes as, and the change
notice each write sends in its own transaction (:mod:`service.store.changes`)."""

from __future__ import annotations

import sqlite3
from typing import Any, Literal

from sqlalchemy import Connection
from sqlalchemy.engine import Engine
from sqlalchemy.pool import PoolProxiedConnection

from service.store.changes import Change, ChangeKind, notify

#: the databases the store runs on
Dialect = Literal["sqlite", "postgresql"]


def dialect_of(engine: Engine) -> Dialect:
    """The engine's database: SQLite or PostgreSQL (a ``ValueError`` for any other)."""
    name = engine.dialect.name
    if name == "sqlite":
        return "sqlite"
    if name == "postgresql":
        return "postgresql"
    raise ValueError(f"the store is SQLite or PostgreSQL, not {name}")


def sqlite_connection(raw: PoolProxiedConnection) -> sqlite3.Connection:
    """The DB-API connection under a pooled connection of a SQLite engine."""
    conn = raw.driver_connection
    if not isinstance(conn, sqlite3.Connection):
        raise TypeError(f"not a SQLite connection: {type(conn).__name__}")
    return conn


class Resource:
    """One resource's repository on an engine: safe to call from any thread (each call takes its
    own connection from the engine's pool; a write is one transaction, and tells the other
    replicas as ``replica_id``)."""

    def __init__(self, engine: Engine, replica_id: str = "") -> None:
        self.engine = engine
        self.replica_id = replica_id
        self.dialect = dialect_of(engine)

    def _tell(self, conn: Connection, kind: ChangeKind, vessel_id: str | None, **data: Any) -> None:
        """Tell the other replicas of a change, when ``conn``'s transaction commits."""
        notify(conn, Change(kind, vessel_id, self.replica_id, data))
