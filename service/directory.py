"""What the hot paths (telemetry in, twin out, the worker's passes) read without a query: the
registered vessels, each one's latest revision and its AIS target reports. The store stays the
truth; this process is its only writer and keeps the two in step (a miss reads the store)."""

from __future__ import annotations

import threading
from typing import Any

from service.repository import Repository


class VesselDirectory:
    def __init__(self, repo: Repository) -> None:
        self.repo = repo
        self._lock = threading.Lock()
        self._vessels: dict[str, dict[str, Any]] = {v["vessel_id"]: v for v in repo.list_vessels()}
        self._twins: dict[str, dict[str, Any]] = {}
        self._targets: dict[str, list[dict[str, Any]]] = {}

    def vessel(self, vessel_id: str) -> dict[str, Any] | None:
        return self._vessels.get(vessel_id)

    def put_vessel(self, vessel: dict[str, Any]) -> None:
        with self._lock:
            self._vessels[vessel["vessel_id"]] = vessel

    def remove(self, vessel_id: str) -> None:
        with self._lock:
            self._vessels.pop(vessel_id, None)
            self._twins.pop(vessel_id, None)
            self._targets.pop(vessel_id, None)

    def targets(self, vessel_id: str) -> list[dict[str, Any]]:
        """The stored target reports of the vessel (the newest of each target)."""
        rows = self._targets.get(vessel_id)
        if rows is None:
            rows = self.repo.list_targets(vessel_id)
            self.put_targets(vessel_id, rows)
        return rows

    def put_targets(self, vessel_id: str, rows: list[dict[str, Any]]) -> None:
        with self._lock:
            if vessel_id in self._vessels:
                self._targets[vessel_id] = rows

    def twin(self, vessel_id: str) -> dict[str, Any] | None:
        """The latest revision row: revision, updated_at, t_s, body."""
        row = self._twins.get(vessel_id)
        if row is None and vessel_id in self._vessels:
            row = self.repo.latest_revision(vessel_id)
            if row is not None:
                self.set_twin(vessel_id, row)
        return row

    def set_twin(self, vessel_id: str, row: dict[str, Any]) -> None:
        with self._lock:
            if vessel_id not in self._vessels:
                return
            current = self._twins.get(vessel_id)
            if current is None or row["revision"] >= current["revision"]:
                self._twins[vessel_id] = row
