"""What the hot paths (telemetry in, twin out, the worker's passes) read without a query: the
registered vessels, each one's latest revision and its AIS target reports. The store stays the
truth: this replica updates the directory with what it writes itself, and on the other
replicas' changes (:mod:`service.store.changes`) reads again what they changed (a miss reads the
store)."""

from __future__ import annotations

import threading

from service.store.records import RevisionRecord, TargetReport, VesselRecord
from service.store.repositories import Store


class VesselDirectory:
    """The registered vessels, their latest revisions and target reports, in memory (records
    are immutable, so a reader never sees one half-updated)."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._lock = threading.Lock()
        self._vessels: dict[str, VesselRecord] = {v.vessel_id: v for v in store.vessels.list()}
        self._twins: dict[str, RevisionRecord] = {}
        #: per vessel, the newest revision number another replica announced: a cached one older
        #: than it is a miss (a read of the store that raced the announcement cannot stick)
        self._announced: dict[str, int] = {}
        self._targets: dict[str, list[TargetReport]] = {}

    def vessel(self, vessel_id: str) -> VesselRecord | None:
        """The registered vessel, or None."""
        return self._vessels.get(vessel_id)

    def put_vessel(self, vessel: VesselRecord) -> None:
        """A vessel registered or changed (route, origin)."""
        with self._lock:
            self._vessels[vessel.vessel_id] = vessel

    def remove(self, vessel_id: str) -> None:
        """Forget a deleted vessel, its revision and its targets."""
        with self._lock:
            self._vessels.pop(vessel_id, None)
            self._twins.pop(vessel_id, None)
            self._targets.pop(vessel_id, None)
            self._announced.pop(vessel_id, None)

    def reload_vessel(self, vessel_id: str) -> VesselRecord | None:
        """Another replica registered, changed or deleted the vessel: read it again (its targets
        too, which an origin change re-expresses); the record now, None if it is gone."""
        vessel = self.store.vessels.get(vessel_id)
        if vessel is None:
            self.remove(vessel_id)
            return None
        with self._lock:
            self._vessels[vessel_id] = vessel
            self._targets.pop(vessel_id, None)
        return vessel

    def announce(self, vessel_id: str, revision: int) -> None:
        """Another replica stored revision ``revision`` of the vessel: the cached one, if older,
        is stale."""
        with self._lock:
            self._announced[vessel_id] = max(self._announced.get(vessel_id, 0), revision)

    def forget_targets(self, vessel_id: str) -> None:
        """Another replica changed the vessel's targets: the next read reads them again."""
        with self._lock:
            self._targets.pop(vessel_id, None)

    def reload(self) -> None:
        """Read every vessel again and forget every cached revision and target (after changes
        may have been missed)."""
        fresh = {v.vessel_id: v for v in self.store.vessels.list()}
        with self._lock:
            self._vessels = fresh
            self._twins.clear()
            self._targets.clear()
            self._announced.clear()

    def vessel_ids(self) -> list[str]:
        """The registered vessels' ids."""
        return list(self._vessels)

    def targets(self, vessel_id: str) -> list[TargetReport]:
        """The stored target reports of the vessel (the newest of each target)."""
        rows = self._targets.get(vessel_id)
        if rows is None:
            rows = self.store.targets.list(vessel_id)
            self.put_targets(vessel_id, rows)
        return rows

    def put_targets(self, vessel_id: str, rows: list[TargetReport]) -> None:
        """The vessel's target reports as now stored (ignored for a vessel not registered)."""
        with self._lock:
            if vessel_id in self._vessels:
                self._targets[vessel_id] = rows

    def twin(self, vessel_id: str) -> RevisionRecord | None:
        """The latest revision, or None for a vessel not registered."""
        row = self._twins.get(vessel_id)
        if row is not None and row.revision < self._announced.get(vessel_id, 0):
            row = None
        if row is None and vessel_id in self._vessels:
            row = self.store.revisions.latest(vessel_id)
            if row is not None:
                self.set_twin(vessel_id, row)
        return row

    def set_twin(self, vessel_id: str, row: RevisionRecord) -> None:
        """A newly stored revision (an older one than the cached never replaces it)."""
        with self._lock:
            if vessel_id not in self._vessels:
                return
            current = self._twins.get(vessel_id)
            if current is None or row.revision >= current.revision:
                self._twins[vessel_id] = row
