"""The other replicas' changes applied to this one's state (what :class:`service.store.changes.
ChangeListener` receives): its directory, token cache, worker and stream clients then answer
as the replica that made the change does."""

from __future__ import annotations

import logging

from service.api.auth import TokenBook
from service.compute.worker import TwinWorker
from service.store.changes import Change, ChangeKind
from service.store.directory import VesselDirectory
from service.store.repositories import Store
from service.views.fanout import StreamHub
from service.views.twin import stored_prediction_message, twin_stream_message

log = logging.getLogger("asv_twin.replication")


class Replication:
    """Applies changes (module docstring) to the parts of one replica."""

    def __init__(
        self, store: Store, directory: VesselDirectory, tokens: TokenBook, worker: TwinWorker, hub: StreamHub
    ) -> None:
        self.store = store
        self.directory = directory
        self.tokens = tokens
        self.worker = worker
        self.hub = hub

    def apply(self, change: Change) -> None:
        """One change of another replica."""
        vid = change.vessel_id
        if change.kind == ChangeKind.TELEMETRY and vid is not None:
            self.worker.notify(vid, float(change.data["last_t"]))
        elif change.kind == ChangeKind.REVISION and vid is not None:
            self._revision(vid, int(change.data["revision"]))
        elif change.kind == ChangeKind.VESSEL and vid is not None:
            if self.directory.reload_vessel(vid) is None:  # deleted
                self.tokens.forget(vessel_id=vid)
                self.worker.remove_vessel(vid)
        elif change.kind == ChangeKind.TOKEN:
            self.tokens.forget(token_hash=change.data.get("token_hash"), vessel_id=vid)
        elif change.kind == ChangeKind.TARGETS and vid is not None:
            self.directory.forget_targets(vid)

    def _revision(self, vessel_id: str, revision: int) -> None:
        """Another replica's worker stored revision ``revision``: the directory's is stale; this
        replica's stream clients of the vessel get that revision (and its prediction, if it is
        still the latest: only the latest pass's is stored), as the other's do. (This one, not
        the newest: a listener that fell behind still sends each revision once, in order.)"""
        self.directory.announce(vessel_id, revision)
        if not self.hub.watched(vessel_id):
            return
        rows = self.store.revisions.history(vessel_id, revision - 1, 1)
        if not rows or rows[0].revision != revision:
            return  # (deleted meanwhile)
        record = rows[0]
        vessel = self.directory.vessel(vessel_id)
        origin = vessel.origin if vessel is not None else None
        self.hub.publish_threadsafe(vessel_id, twin_stream_message(record, origin))
        stored = self.store.revisions.latest_prediction(vessel_id)
        if stored is not None and stored[0] == revision:
            self.hub.publish_threadsafe(vessel_id, stored_prediction_message(revision, stored[1], origin))

    def resync(self) -> None:
        """After changes may have been missed (the LISTEN connection was lost): read the
        directory again, forget every cached token, and bring the worker's vessels up to their
        newest stored samples."""
        self.directory.reload()
        self.tokens.forget_all()
        for vid in self.directory.vessel_ids():
            if self.worker.runs(vid):
                self.worker.notify(vid, self.store.telemetry.last_t(vid))
        log.info("resynchronised with the store after a lost LISTEN connection")
