"""Fault injection, for tests and drills (as SQLite's test hooks make its I/O fail on purpose):
``ASV_TWIN_FAULTS="kind:vessel_id,kind:vessel_id"`` makes one part fail for one vessel, in the
worker processes (which inherit the environment). Kinds:

* ``estimator``: the DRL model estimator raises during that vessel's estimation;
* ``nmpc``: the NMPC solve raises in that vessel's predictions (passes and requests).

Unset (the default) nothing is injected. The faults that can be made for real are made for real
in the tests (a model that blows up, a locked database, a full disk, a killed process)."""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Any

KINDS = ("estimator", "nmpc")


class InjectedFault(RuntimeError):
    """The failure ``ASV_TWIN_FAULTS`` asked for."""


@lru_cache(maxsize=8)
def _parse(spec: str) -> frozenset[tuple[str, str]]:
    out = set()
    for item in filter(None, (x.strip() for x in spec.split(","))):
        kind, _, vessel = item.partition(":")
        if kind not in KINDS or not vessel:
            raise ValueError(f"ASV_TWIN_FAULTS: {item!r} is not kind:vessel_id with kind one of {KINDS}")
        out.add((kind, vessel))
    return frozenset(out)


def check(kind: str, vessel_id: str | None) -> None:
    """Raise :class:`InjectedFault` if ``kind`` is injected for ``vessel_id``."""
    spec = os.environ.get("ASV_TWIN_FAULTS", "")
    if spec and vessel_id is not None and (kind, vessel_id) in _parse(spec):
        raise InjectedFault(f"injected fault: {kind} for vessel {vessel_id!r} (ASV_TWIN_FAULTS)")


class FailingEstimator:
    """An estimator that raises for the vessels ``estimator`` is injected for."""

    def __init__(self, inner: Any, vessel_id: str | None) -> None:
        self.inner = inner
        self.vessel_id = vessel_id

    def update(self, window: Any) -> Any:
        """The inner estimator's estimate, or InjectedFault for an injected vessel."""
        check("estimator", self.vessel_id)
        return self.inner.update(window)

    def estimate(self, window: Any, route: Any) -> Any:
        """The inner estimator's :meth:`~twin_core.rl.policy.DRLEstimator.estimate`, or
        InjectedFault for an injected vessel."""
        check("estimator", self.vessel_id)
        return self.inner.estimate(window, route)
