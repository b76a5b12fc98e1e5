"""The store's writer: one thread that owns the hot writes, telemetry and twin revisions. Every
telemetry batch waiting at a moment is committed in one transaction (group commit); a request
hands its rows over and gets its acknowledgement once that transaction is on disk. An error in
the transaction fails every batch in it (none is acknowledged, so the gateways send them again).
Revisions go through the same thread, between groups: with one writer in the process no write
waits on SQLite's lock, whose busy handler backs off by up to 100 ms at a time (what a second
writer cost: docs/design-notes.md)."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Any

from service.store.records import IngestBatch, TelemetryRow
from service.store.repositories import Store
from twin_core.geodesy import Origin

log = logging.getLogger("asv_twin.ingest")


class TelemetryWriter:
    """The writer thread (module docstring); ``max_group``: batches committed together at most."""

    def __init__(self, store: Store, max_group: int = 64) -> None:
        self.store = store
        self.max_group = max_group
        #: telemetry batches and calls in turn, each with its future; None: close
        self._queue: queue.Queue[tuple[IngestBatch | Callable[[], Any], Future] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="store-writer", daemon=True)
        self._thread.start()

    def submit(self, vessel_id: str, rows: Sequence[TelemetryRow], about: Origin | None = None) -> Future:
        """Telemetry rows of one vessel (SAMPLE_COLUMNS, None for a sensor field a sample lacks;
        ``about``: the origin they were converted from lat/lon about); the future's result is an
        IngestResult (or the batch's exception: UnknownVessel, OriginMoved)."""
        fut: Future = Future()
        self._queue.put((IngestBatch(vessel_id, rows, about), fut))
        return fut

    def call(self, fn: Callable[[], Any]) -> Future:
        """Any other write, run on the writer thread in turn (``fn()``'s result or exception)."""
        fut: Future = Future()
        self._queue.put((fn, fut))
        return fut

    def close(self, timeout_s: float = 10.0) -> None:
        """Commit what was handed over, then stop the thread (waiting up to ``timeout_s``)."""
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)

    def _commit(self, group: list[tuple[IngestBatch, Future]]) -> None:
        try:
            results = self.store.telemetry.insert_many([b for b, _f in group])
        except Exception as exc:  # noqa: BLE001 - reported to every waiting request
            log.error("telemetry transaction of %d batches failed: %s", len(group), exc)
            for _b, fut in group:
                fut.set_exception(exc)
        else:
            for (_b, fut), res in zip(group, results, strict=True):
                if isinstance(res, Exception):
                    fut.set_exception(res)
                else:
                    fut.set_result(res)

    def _run(self) -> None:
        pending = None
        while True:
            item = pending if pending is not None else self._queue.get()
            pending = None
            if item is None:
                return
            payload, fut = item
            if not isinstance(payload, IngestBatch):  # a call
                try:
                    fut.set_result(payload())
                except Exception as exc:  # noqa: BLE001
                    fut.set_exception(exc)
                continue
            group = [(payload, fut)]
            while len(group) < self.max_group:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:  # closing: commit what is here, then stop
                    self._commit(group)
                    return
                batch, batch_fut = nxt
                if not isinstance(batch, IngestBatch):  # a call: after this group
                    pending = nxt
                    break
                group.append((batch, batch_fut))
            self._commit(group)
