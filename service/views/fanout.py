"""Fan-out of twin revisions and predictions to WebSocket clients: one bounded queue per client,
the oldest message dropped (and counted) when a client does not keep up, so that no client can
slow the service down."""

from __future__ import annotations

import asyncio
from collections import defaultdict
from typing import Any

from service.views.prometheus import Metrics


class StreamHub:
    """Per vessel, the queues of its WebSocket clients (module docstring), on the event loop
    ``loop``; ``queue_size`` messages per client at most."""

    def __init__(self, loop: asyncio.AbstractEventLoop, metrics: Metrics, queue_size: int = 256) -> None:
        self.loop = loop
        self.metrics = metrics
        self.queue_size = queue_size
        self._subscribers: dict[str, set[asyncio.Queue[dict[str, Any]]]] = defaultdict(set)

    def subscribe(self, vessel_id: str) -> asyncio.Queue[dict[str, Any]]:
        """A new client's queue of the vessel's messages (on the loop's thread)."""
        q: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=self.queue_size)
        self._subscribers[vessel_id].add(q)
        self.metrics.set("asv_twin_stream_clients", self.clients())
        return q

    def unsubscribe(self, vessel_id: str, q: asyncio.Queue[dict[str, Any]]) -> None:
        """A client gone (on the loop's thread)."""
        self._subscribers.get(vessel_id, set()).discard(q)
        self.metrics.set("asv_twin_stream_clients", self.clients())

    def watched(self, vessel_id: str) -> bool:
        """Has the vessel a client connected here?"""
        return bool(self._subscribers.get(vessel_id))

    def clients(self) -> int:
        """Clients connected, all vessels together."""
        return sum(len(s) for s in self._subscribers.values())

    def publish_threadsafe(self, vessel_id: str, message: dict[str, Any]) -> None:
        """From any thread."""
        if not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self._publish, vessel_id, message)

    def _publish(self, vessel_id: str, message: dict[str, Any]) -> None:
        for q in list(self._subscribers.get(vessel_id, ())):
            if q.full():
                try:
                    q.get_nowait()
                except asyncio.QueueEmpty:
                    pass
                self.metrics.inc("asv_twin_stream_messages_dropped_total")
            q.put_nowait(message)
