"""The telemetry writer: one thread that owns the store's writes of telemetry, and commits every
batch waiting at that moment in one transaction (group commit). A request hands its rows over
and gets its acknowledgement once that transaction is on disk; an error in the transaction fails
every batch in it (none is acknowledged, so the gateways send them again)."""

from __future__ import annotations

import logging
import queue
import threading
from concurrent.futures import Future
from typing import Sequence

from service.repository import IngestResult, Repository, UnknownVessel

log = logging.getLogger("asv_twin.ingest")


class TelemetryWriter:
    def __init__(self, repo: Repository, max_group: int = 64) -> None:
        self.repo = repo
        self.max_group = max_group
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="telemetry-writer", daemon=True)
        self._thread.start()

    def submit(self, vessel_id: str, rows: Sequence[Sequence[float]]) -> Future:
        fut: Future = Future()
        self._queue.put((vessel_id, rows, fut))
        return fut

    def close(self, timeout_s: float = 10.0) -> None:
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            group = [item]
            stop = False
            while len(group) < self.max_group:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    stop = True
                    break
                group.append(nxt)
            try:
                results: list[IngestResult | UnknownVessel] = self.repo.insert_telemetry_many([(v, rows) for v, rows, _f in group])
            except Exception as exc:  # noqa: BLE001 - reported to every waiting request
                log.error("telemetry transaction of %d batches failed: %s", len(group), exc)
                for _v, _rows, fut in group:
                    fut.set_exception(exc)
            else:
                for (_v, _rows, fut), res in zip(group, results):
                    if isinstance(res, Exception):
                        fut.set_exception(res)
                    else:
                        fut.set_result(res)
            if stop:
                return
