"""When each vessel's online-twin pass is due, and which passes may estimate: the decisions of
the worker (:mod:`service.worker`), with no threads, processes or clocks of their own. Every
method takes the time (``now``, monotonic seconds of the wall clock) it decides at; the worker
calls them under its lock.

The rules:

* a vessel is due once per ``update_interval_s`` of vessel time, when its newest sample crosses
  its next pass time (at a phase of its own in the interval, spread by its id), or when new data
  have stopped coming for ``STALL_S`` (whatever is unprocessed is then processed); never before
  it has data, never with a pass in flight (one per vessel), never within ``min_pass_gap_s`` of
  wall time of its previous pass, and at once for a vessel with data but no revision of them yet;
* estimations are the costly part of a pass (about 1 s against 50 ms): at most
  ``estimation_slots`` passes in flight may estimate (one in three worker processes, at least
  one), and after an estimation of e s the next may start (1 / ``estimation_share`` - 1) e
  later (no wait when the share is 1);
* the due passes that want an estimation (:func:`twin_core.twin.estimation_due`, or drift), and
  the vessels whose estimation was put off before, get the free slots longest-waiting first; a
  due pass without a slot tracks only (its estimation is deferred, counted), and its vessel gets
  an estimation-only pass (a catch-up) as soon as a slot is free, also when no new data came;
  slots left over go to the other due passes, which may estimate if they find drift.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: wall time (s) without new data after which whatever is unprocessed is due
STALL_S = 2.0


@dataclass(frozen=True, slots=True)
class WorkerStatus:
    """A vessel's worker state as the API shows it (``worker`` of GET .../twin): a pass in
    flight, passes and faults so far, the last fault's message, the lag (s of vessel time
    between the newest sample and the newest revision), the last pass's compute time (s), why
    the last pass has no prediction, and the due estimations put off in a row."""

    in_flight: bool
    passes: int
    faults: int
    last_error: str | None
    lag_s: float | None
    last_pass_s: float | None
    prediction_error: str | None
    estimations_deferred: int

    def to_dict(self) -> dict[str, Any]:
        """By field name, in the order the API lists them."""
        return {
            "in_flight": self.in_flight,
            "passes": self.passes,
            "faults": self.faults,
            "last_error": self.last_error,
            "lag_s": self.lag_s,
            "last_pass_s": self.last_pass_s,
            "prediction_error": self.prediction_error,
            "estimations_deferred": self.estimations_deferred,
        }


@dataclass
class VesselWork:
    """The scheduler's bookkeeping of one vessel (times: ``*_t`` vessel time, ``*_wall``
    and ``dispatched_at`` monotonic wall time, s)."""

    last_t: float | None = None  # newest stored sample
    processed_t: float | None = None  # newest sample a revision has seen
    last_data_wall: float = 0.0
    last_pass_wall: float = 0.0
    in_flight: bool = False
    faults: int = 0
    last_error: str | None = None
    last_pass_s: float | None = None
    passes: int = 0
    prediction_error: str | None = None  # why the last pass has no prediction
    dispatched_at: float = 0.0  # when the pass in flight fell due
    estimating: bool = False  # the pass in flight holds an estimation slot
    deferred: int = 0  # due estimations put off in a row

    @property
    def lag_s(self) -> float | None:
        """Vessel time (s) between the newest sample and the newest one a revision has seen
        (all of it before the first revision); None before any data."""
        if self.last_t is None:
            return None
        return max(self.last_t - (self.processed_t if self.processed_t is not None else self.last_t), 0.0)

    def status(self) -> WorkerStatus:
        """The part the API shows."""
        return WorkerStatus(
            self.in_flight,
            self.passes,
            self.faults,
            self.last_error,
            self.lag_s,
            self.last_pass_s,
            self.prediction_error,
            self.deferred,
        )


@dataclass(frozen=True, slots=True)
class Dispatch:
    """A pass to start now: may it estimate (it holds a slot), must it (a deferred estimation
    catching up, also without new data)."""

    vessel_id: str
    allow_estimation: bool
    force_estimation: bool


@dataclass(frozen=True, slots=True)
class Plan:
    """What :meth:`Scheduler.plan` decided: the passes to start, those holding an estimation
    slot first; how many due estimations it put off; the passes in flight after it."""

    dispatches: tuple[Dispatch, ...]
    deferred: int
    in_flight: int


class Scheduler:
    """Per vessel, when its pass is due and whether it may estimate (module docstring: the rules).

    ``workers`` is the number of worker processes (a third of them, at least one, are the
    estimation slots); ``update_interval_s`` vessel time between passes; ``min_pass_gap_s``
    wall time between two passes of one vessel; ``estimation_share`` in (0, 1]."""

    def __init__(self, update_interval_s: float, min_pass_gap_s: float, workers: int, estimation_share: float) -> None:
        if not update_interval_s > 0.0:
            raise ValueError(f"update_interval_s must be > 0, got {update_interval_s}")
        if not 0.0 < estimation_share <= 1.0:
            raise ValueError(f"estimation_share must be in (0, 1], got {estimation_share}")
        self.update_interval_s = update_interval_s
        self.min_pass_gap_s = min_pass_gap_s
        self.estimation_share = estimation_share
        #: passes in flight that may estimate: the other processes are left for the light passes
        self.estimation_slots = max(workers // 3, 1)
        #: no estimation starts before this (monotonic s): the share's pause after the last one
        self.next_estimation_at = 0.0
        self.work: dict[str, VesselWork] = {}

    # --- vessels and their data --------------------------------------------------------------
    def add(self, vessel_id: str) -> None:
        """A newly registered vessel (no data yet)."""
        self.work[vessel_id] = VesselWork()

    def remove(self, vessel_id: str) -> None:
        """A deleted vessel (a pass of it in flight is then ignored when it finishes)."""
        self.work.pop(vessel_id, None)

    def resume(self, vessel_id: str, last_t: float | None, processed_t: float | None) -> None:
        """A stored vessel at start: its newest sample and the newest one a revision has seen;
        whatever is unprocessed is due at once."""
        w = self.work.setdefault(vessel_id, VesselWork())
        w.last_t = last_t
        w.processed_t = processed_t
        w.last_data_wall = 0.0

    def notify(self, vessel_id: str, last_t: float | None, now: float) -> VesselWork:
        """New telemetry of the vessel stored up to ``last_t`` (an older one changes nothing
        but the time data last came)."""
        w = self.work.setdefault(vessel_id, VesselWork())
        if last_t is not None and (w.last_t is None or last_t > w.last_t):
            w.last_t = last_t
        w.last_data_wall = now
        return w

    def status(self, vessel_id: str) -> WorkerStatus | None:
        """The vessel's status, or None for a vessel the scheduler does not know."""
        w = self.work.get(vessel_id)
        return w.status() if w else None

    def in_flight(self) -> int:
        """Passes in flight."""
        return sum(w.in_flight for w in self.work.values())

    # --- the decisions -------------------------------------------------------------------------
    def phase_s(self, vessel_id: str) -> float:
        """Where in the update interval this vessel's passes fall (s; spread by its id, so that a
        fleet that started, or resumed after a restart, together does not come due together)."""
        return (zlib.crc32(vessel_id.encode()) % 1000) / 1000.0 * self.update_interval_s

    def due(self, vessel_id: str, now: float) -> bool:
        """Is a pass of the vessel due at ``now`` (the first rule of the module docstring)?"""
        w = self.work[vessel_id]
        if w.in_flight or w.last_t is None:
            return False
        if now - w.last_pass_wall < self.min_pass_gap_s:
            return False
        if w.processed_t is None:
            return True
        if w.last_t <= w.processed_t:
            return False
        # the vessel's clock crossed its next pass time (one per update interval, at its own
        # phase), or the stream paused (process what there is)
        interval, phase = self.update_interval_s, self.phase_s(vessel_id)
        crossed = math.floor((w.last_t + phase) / interval) > math.floor((w.processed_t + phase) / interval)
        return crossed or now - w.last_data_wall > STALL_S

    def plan(self, now: float, estimation_due: Callable[[str, float], bool]) -> Plan:
        """The passes to start at ``now``, each marked in flight. ``estimation_due(vessel_id,
        last_t)``: would that vessel's pass estimate (interval passed, drift, never estimated)?"""
        due = [vid for vid in self.work if self.due(vid, now)]
        free = self.estimation_slots - sum(w.estimating for w in self.work.values())
        if now < self.next_estimation_at:
            free = 0
        waiting = [vid for vid, w in self.work.items() if w.deferred and not w.in_flight and vid not in due]
        wants = sorted(
            [vid for vid in due if estimation_due(vid, self.work[vid].last_t or 0.0)] + waiting,
            key=lambda vid: -self.work[vid].deferred,
        )
        granted = set(wants[: max(free, 0)])
        # slots left over go to the other due passes: they may estimate if they find drift
        granted |= set([vid for vid in due if vid not in wants][: max(free - len(granted), 0)])
        catch_up = [vid for vid in waiting if vid in granted]
        deferred = 0
        for vid in due + catch_up:
            w = self.work[vid]
            w.in_flight = True
            w.last_pass_wall = w.dispatched_at = now
            w.estimating = vid in granted
            if w.estimating:
                w.deferred = 0
            elif vid in wants:
                w.deferred += 1
                deferred += 1
        # (only a pass with a slot estimates: one without that finds drift flags it, and the
        # vessel's next pass asks for a slot)
        order = sorted(due + catch_up, key=lambda vid: not self.work[vid].estimating)
        dispatches = tuple(Dispatch(vid, self.work[vid].estimating, vid in catch_up) for vid in order)
        return Plan(dispatches, deferred, self.in_flight())

    # --- passes that ended -------------------------------------------------------------------
    def release(self, vessel_id: str) -> None:
        """The vessel's pass ended without a revision (too little data, nothing new)."""
        w = self.work.get(vessel_id)
        if w:
            w.in_flight = w.estimating = False

    def finished(
        self,
        vessel_id: str,
        now: float,
        processed_t: float | None,
        elapsed_s: float,
        estimated: bool,
        prediction_error: str | None,
    ) -> float | None:
        """The vessel's pass published a revision that has seen up to ``processed_t``, in
        ``elapsed_s`` of compute; an estimation starts the share's pause. Returns the wall time
        (s) from the pass falling due to now, or None for a vessel removed meanwhile."""
        w = self.work.get(vessel_id)
        if w is None:
            return None
        if estimated:
            pause_s = elapsed_s * (1.0 / self.estimation_share - 1.0)
            self.next_estimation_at = max(self.next_estimation_at, now + pause_s)
        w.in_flight = w.estimating = False
        w.processed_t = processed_t
        w.passes += 1
        w.last_error = None
        w.prediction_error = prediction_error
        w.last_pass_s = elapsed_s
        return now - w.dispatched_at

    def fault(self, vessel_id: str, error: str) -> None:
        """The vessel's pass failed with ``error``: counted, and the vessel tried again after the
        next interval of data (not in a tight loop)."""
        w = self.work.get(vessel_id)
        if w is not None:
            w.in_flight = w.estimating = False
            w.faults += 1
            w.last_error = error[:500]
            w.processed_t = w.last_t
