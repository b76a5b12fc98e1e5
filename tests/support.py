"""Helpers the test tiers share (fixtures are in the conftest.py files)."""

from __future__ import annotations

import time
from collections.abc import Callable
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
