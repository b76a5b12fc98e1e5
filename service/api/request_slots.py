"""Costly requests in a bounded pool: what-if replays and on-demand predictions, whose cost grows
with their size, run at most ``ASV_TWIN_REQUEST_SLOTS`` at once on this replica, in the worker's
prediction process (never on the event loop, nor in a thread of the API's process). A request
beyond them is refused at once with 503 and ``Retry-After`` (it waits for nothing), naming the
kind of request; a slot is free again when its computation has ended, also when its client went
away before (the computation is not abandoned midway).

While every slot is taken, :func:`costly_kind` lets the ASGI middleware (:mod:`service.api.middleware`)
refuse such a request before anything else is done for it (its body read and parsed, its token
checked): a client that asks again and again, ignoring Retry-After, costs the API's process as
little as a request can."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

from service.api.errors import FieldError
from service.views.prometheus import Metrics

J = TypeVar("J")
R = TypeVar("R")

#: what a refused client is told to wait (s): about one worst-case request's compute
RETRY_AFTER_S = 1


class RequestSlots:
    """``size`` slots for costly requests (see the module docstring), counted in ``metrics``:
    ``asv_twin_request_slots_in_use`` and ``asv_twin_requests_refused_busy_total{kind}``."""

    def __init__(self, size: int, metrics: Metrics | None = None) -> None:
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self.size = size
        self.metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._in_use = 0

    @property
    def in_use(self) -> int:
        """Slots taken now."""
        with self._lock:
            return self._in_use

    @property
    def full(self) -> bool:
        """Every slot taken (a request now would be refused)."""
        with self._lock:
            return self._in_use >= self.size

    def busy(self, kind: str) -> FieldError:
        """The refusal of a ``kind`` request while every slot is taken (counted)."""
        self.metrics.inc("asv_twin_requests_refused_busy_total", kind=kind)
        return FieldError(
            503,
            kind,
            f"this replica runs {self.size} simulate and prediction requests at once, all busy: "
            f"retry after {RETRY_AFTER_S} s (ASV_TWIN_REQUEST_SLOTS)",
            headers={"Retry-After": str(RETRY_AFTER_S)},
        )

    def try_acquire(self) -> bool:
        """Take a slot if one is free (never waits)."""
        with self._lock:
            if self._in_use >= self.size:
                return False
            self._in_use += 1
            in_use = self._in_use
        self.metrics.set("asv_twin_request_slots_in_use", in_use)
        return True

    def release(self) -> None:
        """Give a slot back."""
        with self._lock:
            self._in_use = max(self._in_use - 1, 0)
            in_use = self._in_use
        self.metrics.set("asv_twin_request_slots_in_use", in_use)

    async def run(self, kind: str, submit: Callable[[J], Future[R]], job: J) -> R:
        """``submit(job)``'s result, in a slot: 503 naming ``kind`` with ``Retry-After`` when
        none is free. The slot is held until the computation ends."""
        if not self.try_acquire():
            raise self.busy(kind)
        try:
            future = submit(job)
        except BaseException:
            self.release()
            raise
        future.add_done_callback(lambda _f: self.release())
        return await asyncio.wrap_future(future)


def costly_kind(method: str, path: str) -> str | None:
    """``simulate`` or ``prediction`` for the requests that take a slot (``POST
    /v1/vessels/{id}/simulate``, ``GET /v1/vessels/{id}/prediction``), else None."""
    if not path.startswith("/v1/vessels/"):
        return None
    if method == "POST" and path.endswith("/simulate"):
        return "simulate"
    if method == "GET" and path.endswith("/prediction"):
        return "prediction"
    return None
