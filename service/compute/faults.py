"""Fault injection, for tests and drills (as SQLite's test hooks make its I/O fail on purpose):
``ASV_TWIN_FAULTS="kind:vessel_id,kind:vessel_id"`` (:attr:`service.settings.Settings.faults`) makes
one part fail for one vessel, in the compute processes (they are told at start:
:class:`service.compute.passes.ProcessSetup`). Kinds (:class:`FaultKind`):

* ``estimator``: the DRL model estimator raises during that vessel's estimation;
* ``nmpc``: the NMPC solve raises in that vessel's predictions (passes and requests).

Empty (the default) nothing is injected. The faults that can be made for real are made for real
in the tests (a model that blows up, a locked database, a full disk, a killed process)."""

from __future__ import annotations

from enum import StrEnum

from twin_core.guidance import Route
from twin_core.identification.estimate import Estimate, RouteEstimator
from twin_core.telemetry import TelemetryWindow


class FaultKind(StrEnum):
    """The parts a fault can be injected into."""

    ESTIMATOR = "estimator"
    NMPC = "nmpc"


#: the faults of a process: (kind, vessel id) pairs
Faults = frozenset[tuple[FaultKind, str]]
_injected: Faults = frozenset()


class InjectedFault(RuntimeError):
    """The failure ``ASV_TWIN_FAULTS`` asked for."""


def parse(spec: str) -> Faults:
    """The faults of a ``kind:vessel_id,...`` spec (a ``ValueError`` naming the item that is not one)."""
    out = set()
    for item in filter(None, (x.strip() for x in spec.split(","))):
        kind, _, vessel = item.partition(":")
        if kind not in {k.value for k in FaultKind} or not vessel:
            raise ValueError(
                f"ASV_TWIN_FAULTS: {item!r} is not kind:vessel_id with kind one of {[k.value for k in FaultKind]}"
            )
        out.add((FaultKind(kind), vessel))
    return frozenset(out)


def configure(faults: Faults) -> None:
    """Inject ``faults`` in this process from now on (a compute process, when it starts)."""
    global _injected
    _injected = faults


def check(kind: FaultKind, vessel_id: str | None) -> None:
    """Raise :class:`InjectedFault` if ``kind`` is injected for ``vessel_id``."""
    if vessel_id is not None and (kind, vessel_id) in _injected:
        raise InjectedFault(f"injected fault: {kind} for vessel {vessel_id!r} (ASV_TWIN_FAULTS)")


class FailingEstimator:
    """An estimator that raises for the vessels ``estimator`` is injected for."""

    def __init__(self, inner: RouteEstimator, vessel_id: str | None) -> None:
        self.inner = inner
        self.vessel_id = vessel_id

    def update(self, window: TelemetryWindow, route: Route) -> Estimate:
        """The inner estimator's estimate (:meth:`~twin_core.rl.policy.DRLEstimator.update`), or
        InjectedFault for an injected vessel."""
        check(FaultKind.ESTIMATOR, self.vessel_id)
        return self.inner.update(window, route)
