"""Readiness: a replica is ready once its prediction process has its solvers (the NMPC's and the
replay kernel, compiled or loaded from the cache, ``ASV_TWIN_CACHE_DIR``) and policies loaded.

Until then ``/readyz`` answers 503 (``/healthz`` stays liveness), and the requests that need a
worker's solver (predictions, what-if replays) are refused at once with 503 naming their kind and
``Retry-After``, instead of waiting inside the request for a compile. The passes' processes warm
up beside it, loading from the cache what it builds (a pass waits for its process's warm-up, no
request does).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any

#: what a client is told to wait while the solvers are built (s)
BUILDING_RETRY_AFTER_S = 5


class Readiness:
    """The warm-up of a replica's worker pools and what it says of the replica (see the module)."""

    def __init__(self) -> None:
        self._done = threading.Event()
        self._error: str | None = None
        self._started = time.monotonic()
        self._ready_after_s: float | None = None
        self._thread: threading.Thread | None = None

    def start(
        self,
        requests: Executor,
        warm_up: Callable[[], Any],
        passes: Executor | None = None,
        n_passes: int = 0,
        wait: bool = False,
        passes_warm_up: Callable[[], Any] | None = None,
    ) -> None:
        """Warm the ``requests`` pool up with ``warm_up`` (ready once it is), and send ``passes``
        ``n_passes`` warm-ups (``passes_warm_up``, else ``warm_up``; not awaited; they load what
        the first builds, :mod:`twin_core.compiled` has one builder per file at a time). Submitted
        here, from the caller's thread: a process pool starts its processes in the thread that
        submits, and a worker process ends with that thread (``PR_SET_PDEATHSIG``). ``wait``: until
        ready, here (else on a thread of its own)."""
        self._started = time.monotonic()
        first = requests.submit(warm_up)
        if passes is not None:
            for _ in range(n_passes):
                passes.submit(passes_warm_up or warm_up)
        if wait:
            self._run(first)
            return
        self._thread = threading.Thread(target=self._run, args=(first,), name="twin-warm-up", daemon=True)
        self._thread.start()

    def _run(self, first: Future[Any]) -> None:
        try:
            first.result()
            self._ready_after_s = time.monotonic() - self._started
        except BaseException as exc:  # noqa: BLE001 - reported by /readyz, never raised into a thread
            self._error = f"{type(exc).__name__}: {exc}"[:300]
        finally:
            self._done.set()

    @property
    def ready(self) -> bool:
        """Every pool warm, without an error."""
        return self._done.is_set() and self._error is None

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the warm-up has ended (ready or failed) or ``timeout_s`` passed; ready?"""
        self._done.wait(timeout_s)
        return self.ready

    def state(self) -> dict[str, Any]:
        """The body of ``/readyz``: ``status`` (ready, starting or failed), ``detail`` and the
        seconds the warm-up took (``ready_after_s``) or has taken so far (``waiting_s``)."""
        if self.ready:
            return {
                "status": "ready",
                "detail": "the solvers and policies are loaded",
                "ready_after_s": self._ready_after_s,
            }
        if self._done.is_set():
            return {"status": "failed", "detail": f"the worker's warm-up failed: {self._error}"}
        return {
            "status": "starting",
            "detail": "building the solvers (compiled once, then loaded from the cache: ASV_TWIN_CACHE_DIR)",
            "waiting_s": round(time.monotonic() - self._started, 1),
        }

    @staticmethod
    def retry_after() -> dict[str, str]:
        """The Retry-After header of a refusal before ready."""
        return {"Retry-After": str(BUILDING_RETRY_AFTER_S)}

    def not_ready_reason(self) -> str:
        """Why a request that needs the solvers waits (the refusal's reason before ready)."""
        state = self.state()
        return (
            f"this replica is not ready ({state['status']}): {state['detail']}; retry after "
            f"{BUILDING_RETRY_AFTER_S} s or wait for /readyz"
        )
