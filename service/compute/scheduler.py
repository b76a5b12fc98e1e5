"""When each vessel's online-twin pass is due, where its window ends, and which passes may
estimate: the decisions of the worker (:mod:`service.compute.worker`), with no threads, processes or
clocks of their own. Every method takes the time (``now``, monotonic seconds of the wall clock) it
decides at; the worker calls them under its lock.

The rules:

* a vessel is due once per ``update_interval_s`` of vessel time, when its newest sample crosses
  its next pass time (at a phase of its own in the interval, spread by its id), or when new data
  have stopped coming for ``STALL_S`` (whatever is unprocessed is then processed); never before
  it has data, never with a pass in flight (one per vessel), never within ``min_pass_gap_s`` of
  wall time of its previous pass (a backlog's catch-up passes excepted, below), and at once for
  a vessel with data but no revision of them yet;
* passes go in vessel-time order and never back: a pass's window ends at the newest sample while
  that is within one update interval after the vessel's next pass time (live: as soon as the
  pass time is crossed, everything there is); beyond that the vessel has a backlog (telemetry
  that came at once, store-and-forward), and the pass catches up one interval: its window ends
  at the first sample at or after the next pass time (:meth:`Scheduler.catch_up_until`), at most
  ``window_s`` long, so a backlog makes the revisions the same data streamed live make.
  Its first window (no revision has seen data yet) ends at the first pass time ``FIRST_WINDOW_S``
  or more after the first sample. Catch-up passes follow each other as fast as they run (each is
  one interval of vessel time, bounded work), not ``min_pass_gap_s`` apart, unless the last one
  failed: a failed catch-up pass skips its own window only (live, a failed pass skips to the
  newest sample). Late data (older than what a revision has seen) are stored and read by the
  later passes' windows, in t order; they make no pass of their own;
* estimations are the costly part of a pass (docs/design-notes.md: their cost): at most
  ``estimation_slots`` passes in flight may estimate (one in three worker processes, at least
  one), and after an estimation of e s the next may start (1 / ``estimation_share`` - 1) e
  later (no wait when the share is 1);
* the due passes that want an estimation (:func:`twin_core.twin.estimation_due`, or drift), and
  the vessels whose estimation was put off before, get the free slots longest-waiting first; a
  due pass without a slot tracks only (its estimation is deferred, counted), and its vessel gets
  an estimation-only pass (a catch-up) as soon as a slot is free, also when no new data came;
  slots left over go to the other due passes, which may estimate if they find drift. A backlog's
  catch-up pass without a slot waits for one instead (it keeps its place in vessel time, so the
  backlog's estimations fall where the stream's would), counted as put off once when it starts
  waiting and once more each time another vessel gets a slot before it; during the share's pause
  every catch-up pass waits (it may find drift and estimate: a backlog's passes come faster than
  a stream's, which the pause would otherwise catch more often); after half an update
  interval of wall time it goes on without (tracks, its estimation put off), so that a backlog is
  caught up at twice real time or faster even while estimations are oversubscribed.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: wall time (s) without new data after which whatever is unprocessed is due
STALL_S = 2.0
#: vessel time (s) of a backlog's first window at least (its first pass time comes after this
#: much of its data: a window of a sample or two is too short to decimate and observe)
FIRST_WINDOW_S = 1.0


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
    last_pass_wall: float = -math.inf
    in_flight: bool = False
    faults: int = 0
    last_error: str | None = None
    last_pass_s: float | None = None
    passes: int = 0
    prediction_error: str | None = None  # why the last pass has no prediction
    dispatched_at: float = 0.0  # when the pass in flight fell due
    estimating: bool = False  # the pass in flight holds an estimation slot
    deferred: int = 0  # due estimations put off in a row
    held_since: float | None = None  # since when a catch-up pass waits for an estimation slot
    until_t: float | None = None  # the catch-up pass in flight ends at this sample (None: live)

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
        #: wall time (s) a backlog's catch-up pass waits for an estimation slot at most: a vessel
        #: catches up at twice real time or faster even while the estimations are oversubscribed
        self.max_hold_s = update_interval_s / 2.0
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

    def next_pass_t(self, vessel_id: str, t: float) -> float:
        """The vessel's first pass time after vessel time ``t`` (strictly: t + phase crosses the
        next whole interval)."""
        interval, phase = self.update_interval_s, self.phase_s(vessel_id)
        k = math.floor((t + phase) / interval) + 1
        while k * interval - phase <= t:  # (rounding: a pass time is never the time it follows)
            k += 1
        return k * interval - phase

    def catch_up_until(self, vessel_id: str, first_t: float | None = None) -> float | None:
        """Where the vessel's next pass window ends (the second rule of the module docstring):
        None, at the newest sample (live: it is within one interval after the next pass time);
        or a pass time P, a backlog's catch-up: the window ends at the first sample at or after P.
        ``first_t``, the vessel's first sample, tells where a backlog starts before any revision
        has seen data: its first window ends at the first pass time ``FIRST_WINDOW_S`` or more
        after it (without ``first_t`` such a vessel is live)."""
        w = self.work[vessel_id]
        seen = w.processed_t
        if seen is None and first_t is not None:
            seen = first_t + FIRST_WINDOW_S
        if seen is None or w.last_t is None:
            return None
        until = self.next_pass_t(vessel_id, seen)
        return until if w.last_t >= self.next_pass_t(vessel_id, until) else None

    def estimation_t(self, vessel_id: str) -> float:
        """The vessel time the vessel's next pass sees up to, at most: its newest sample, or in a
        catch-up the pass time after the one it catches up to (the first sample at or after that
        one comes before it, unless the data have a gap)."""
        w = self.work[vessel_id]
        until = self.catch_up_until(vessel_id)
        return self.next_pass_t(vessel_id, until) if until is not None else (w.last_t or 0.0)

    def due(self, vessel_id: str, now: float) -> bool:
        """Is a pass of the vessel due at ``now`` (the first rule of the module docstring)?"""
        w = self.work[vessel_id]
        if w.in_flight or w.last_t is None:
            return False
        catching_up = self.catch_up_until(vessel_id) is not None and w.last_error is None
        if now - w.last_pass_wall < self.min_pass_gap_s and not catching_up:
            return False
        if w.processed_t is None:
            return True
        if w.last_t <= w.processed_t:
            return False
        # the vessel's clock crossed its next pass time (one per update interval, at its own
        # phase), or the stream paused (process what there is)
        crossed = w.last_t >= self.next_pass_t(vessel_id, w.processed_t)
        return crossed or now - w.last_data_wall > STALL_S

    def plan(self, now: float, estimation_due: Callable[[str, float], bool]) -> Plan:
        """The passes to start at ``now``, each marked in flight. ``estimation_due(vessel_id,
        t)``: would that vessel's pass, seeing up to ``t`` (:meth:`estimation_t`), estimate
        (interval passed, drift, never estimated)?"""
        due = [vid for vid in self.work if self.due(vid, now)]
        free = self.estimation_slots - sum(w.estimating for w in self.work.values())
        if now < self.next_estimation_at:
            free = 0
        waiting = [vid for vid, w in self.work.items() if w.deferred and not w.in_flight and vid not in due]
        wants = sorted(
            [vid for vid in due if estimation_due(vid, self.estimation_t(vid))] + waiting,
            key=lambda vid: -self.work[vid].deferred,
        )
        granted = set(wants[: max(free, 0)])
        # slots left over go to the other due passes: they may estimate if they find drift
        granted |= set([vid for vid in due if vid not in wants][: max(free - len(granted), 0)])
        catch_up = [vid for vid in waiting if vid in granted]
        catching_up = [vid for vid in due if vid not in granted and self.catch_up_until(vid) is not None]
        held, deferred = self._hold(
            [vid for vid in catching_up if vid in wants],
            [vid for vid in catching_up if now < self.next_estimation_at],
            bool(granted),
            now,
        )
        due = [vid for vid in due if vid not in held]
        for vid in due + catch_up:
            w = self.work[vid]
            w.in_flight = True
            w.held_since = None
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

    def _hold(self, wanting: list[str], pausing: list[str], others_granted: bool, now: float) -> tuple[set[str], int]:
        """The catch-up passes that wait for an estimation slot (held): those that want an
        estimation and got no slot (``wanting``), and, during the share's pause, the others too
        (``pausing``: a pass may find drift and estimate, so it waits until it could). Returns
        them and how many estimations were put off: each wanting one is put off once when it
        starts waiting and once more when another vessel got a slot. One that has waited
        ``max_hold_s`` goes on without (its estimation put off as a live pass's is)."""
        held: set[str] = set()
        deferred = 0
        for vid, w in self.work.items():
            if vid not in wanting and vid not in pausing:
                w.held_since = None
                continue
            if w.held_since is not None and now - w.held_since >= self.max_hold_s:
                continue  # (dispatched now, without a slot: counted there if it wanted one)
            if vid in wanting and (w.held_since is None or others_granted):
                w.deferred += 1
                deferred += 1
            if w.held_since is None:
                w.held_since = now
            held.add(vid)
        return held, deferred

    # --- passes that started and ended ------------------------------------------------------
    def started(self, vessel_id: str, until_t: float | None) -> None:
        """The vessel's pass in flight is a backlog's catch-up whose window ends at the sample at
        ``until_t`` (:meth:`catch_up_until`), or None: live, up to the newest sample."""
        w = self.work.get(vessel_id)
        if w is not None:
            w.until_t = until_t

    def release(self, vessel_id: str) -> None:
        """The vessel's pass ended without a revision (too little data, nothing new). A catch-up
        pass's window counts as seen (the next one goes on after it, not over the same data
        again); live, the vessel waits for more data."""
        w = self.work.get(vessel_id)
        if w:
            w.in_flight = w.estimating = False
            if w.until_t is not None:
                w.processed_t = max(w.processed_t if w.processed_t is not None else w.until_t, w.until_t)
            w.until_t = None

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
        w.until_t = None
        if processed_t is not None and (w.processed_t is None or processed_t > w.processed_t):
            w.processed_t = processed_t  # (never back: a pass ends after what its previous saw)
        w.passes += 1
        w.last_error = None
        w.prediction_error = prediction_error
        w.last_pass_s = elapsed_s
        return now - w.dispatched_at

    def fault(self, vessel_id: str, error: str) -> None:
        """The vessel's pass failed with ``error``: counted, and the vessel tried again after the
        next interval of data (not in a tight loop). A backlog's catch-up skips the window that
        failed only, and its next pass waits ``min_pass_gap_s`` (until a pass succeeds again)."""
        w = self.work.get(vessel_id)
        if w is not None:
            w.in_flight = w.estimating = False
            w.faults += 1
            w.last_error = error[:500]
            w.processed_t = w.until_t if w.until_t is not None else w.last_t
            w.until_t = None
