"""Helpers the test tiers share (fixtures are in the conftest.py files)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout_s: float, what: str, step_s: float = 0.3) -> T:
    """Poll ``predicate`` until it returns something truthy (returned), or fail the test after
    ``timeout_s`` naming ``what`` was awaited. Tests wait for events with this, never for a count
    of events per unit of time: the timeout only bounds a hang, so choose it generously (a slow
    CI machine runs several times slower than a workstation)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(step_s)


# --- calls in other processes, ordered by handshakes ----------------------------------------------
def gated(folder: str, key: str, timeout_s: float = 600.0) -> str:
    """A call for another process (a Ray actor, a worker process) that says it started and then
    waits for the test to let it finish: it creates ``started-<key>-<its pid>`` in ``folder``
    and returns ``key`` once ``release-<key>`` (or ``release-all``) exists there; TimeoutError
    after ``timeout_s`` (that only bounds a hang). The test's side is :class:`Gates`. (A process
    that cannot import ``tests`` gets it pickled by value: see :meth:`Gates.by_value`.)"""
    here = Path(folder)
    (here / f"started-{key}-{os.getpid()}").touch()
    deadline = time.monotonic() + timeout_s
    while not ((here / f"release-{key}").exists() or (here / "release-all").exists()):
        if time.monotonic() >= deadline:
            raise TimeoutError(f"call {key!r} was not released within {timeout_s} s")
        time.sleep(0.01)
    return key


class Gates:
    """The test's side of the :func:`gated` calls in ``folder``: which have started, in which
    process, and letting each one finish."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def started(self) -> dict[str, list[int]]:
        """key -> the process ids that started a call of that key (one that is run again after its
        process died starts once more, in another process)."""
        out: dict[str, list[int]] = {}
        for path in sorted(self.folder.glob("started-*")):
            key, _, pid = path.name.removeprefix("started-").rpartition("-")
            out.setdefault(key, []).append(int(pid))
        return out

    def release(self, key: str = "all") -> None:
        """Let the call ``key`` finish (``all``: every one, now and later)."""
        (self.folder / f"release-{key}").touch()

    @staticmethod
    @contextmanager
    def by_value() -> Iterator[None]:
        """While in the block, Ray sends :func:`gated` (this module's functions) by value: a Ray
        worker imports only the installed packages, and ``tests`` is none of them."""
        import ray.cloudpickle

        module = sys.modules[__name__]
        ray.cloudpickle.register_pickle_by_value(module)
        try:
            yield
        finally:
            ray.cloudpickle.unregister_pickle_by_value(module)
