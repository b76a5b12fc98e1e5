"""The store on one engine: a repository per resource, as the typed records of
:mod:`service.store.records` (SQLite on one host, PostgreSQL on several; SQLAlchemy Core)."""

from __future__ import annotations

from sqlalchemy.engine import Engine

from service.store.revisions import RevisionRepository
from service.store.targets import TargetRepository
from service.store.telemetry import TelemetryRepository
from service.store.tokens import TokenRepository
from service.store.vessels import VesselRepository


class Store:
    """One object per process, safe to call from any thread; every write tells the other
    replicas as ``replica_id`` (:mod:`service.store.changes`); a ``ValueError`` for an engine
    that is neither SQLite nor PostgreSQL."""

    def __init__(self, engine: Engine, replica_id: str = "") -> None:
        self.vessels = VesselRepository(engine, replica_id)
        self.targets = TargetRepository(engine, replica_id)
        self.tokens = TokenRepository(engine, replica_id)
        self.telemetry = TelemetryRepository(engine, replica_id)
        self.revisions = RevisionRepository(engine, replica_id)
