"""The online worker: per vessel, off the event loop, in worker processes.

A scheduler thread asks :class:`service.compute.scheduler.Scheduler` which vessels are due (once per
``update_interval_s`` of vessel time, at a phase of its own, or when new data has stopped coming),
where each one's window ends and which may estimate (slots, a share of the time, longest-waiting
first), reads each one's telemetry window from the store and hands it to a process pool as a
:class:`service.compute.jobs.PassJob` (:func:`service.compute.passes.twin_pass`). A finished pass becomes the
next stored revision, a stream message and a Rerun update. At most one pass per vessel is in
flight. The worker runs the vessels whose lease this replica holds (:mod:`service.store.leases`: the
keeper hands them over with :meth:`TwinWorker.take` and takes them back with
:meth:`TwinWorker.drop`), and stores a revision only while it still holds it. Live, each pass
takes the newest window (a vessel whose data come a little faster than its passes run is
coalesced); a backlog (more than an interval past the next pass time) is
caught up one interval of vessel time per pass, in vessel-time order, never back. A failing pass
is logged, counted and shown in the vessel's status; the other vessels go on.
"""

from __future__ import annotations

import functools
import logging
import math
import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

import numpy as np

from service.compute import faults, passes
from service.compute.jobs import PassJob, PassResult, PredictionJob, SimulateJob
from service.compute.obstacles import active_ships
from service.compute.readiness import Readiness
from service.compute.scheduler import Dispatch, Scheduler, VesselWork, WorkerStatus
from service.settings import Settings
from service.store.directory import VesselDirectory
from service.store.leases import LeaseLost
from service.store.records import INVALID_REVISION, RevisionRecord
from service.store.repositories import Store
from service.store.writer import TelemetryWriter
from service.views.fanout import StreamHub
from service.views.prometheus import Metrics
from service.views.rerun import RerunSink
from service.views.twin import prediction_stream_message, twin_stream_message
from twin_core.guidance import Route
from twin_core.twin import Prediction, TwinConfig, TwinRevision, estimation_due
from twin_core.vessel import VesselParams
from twin_core.whatif import WhatIf

log = logging.getLogger("asv_twin.worker")

#: buckets of asv_twin_worker_delay_seconds (s)
DELAY_BUCKETS_S = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0)

J = TypeVar("J")
R = TypeVar("R")


class TwinWorker:
    """The online twin of every vessel: the scheduler's decisions (:class:`service.compute.scheduler.
    Scheduler`, under this object's lock) carried out on a pool of worker processes, and their
    results published (stored as revisions, streamed, logged to Rerun).

    ``processes=False`` runs the passes and predictions on one thread of this process instead
    (no policies loaded, no process started): the in-process tests' service."""

    def __init__(
        self,
        settings: Settings,
        store: Store,
        metrics: Metrics,
        hub: StreamHub | None,
        rerun: RerunSink,
        directory: VesselDirectory,
        writer: TelemetryWriter,
        processes: bool = True,
    ) -> None:
        self.settings = settings
        self.store = store
        self.directory = directory
        self.writer = writer  # the store's writer thread (revisions are written in its turn)
        self.metrics = metrics
        self.hub = hub
        self.rerun = rerun
        self.processes = processes
        self.scheduler = Scheduler(
            settings.update_interval_s, settings.min_pass_gap_s, settings.workers, settings.estimation_share
        )
        self.twin_config = TwinConfig(
            window_s=settings.window_s,
            estimation_interval_s=settings.estimation_interval_s,
            validation_s=settings.validation_s,
        )
        #: whether the worker processes have their solvers (``/readyz``)
        self.readiness = Readiness()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._ctx = multiprocessing.get_context("spawn")
        self._cpus_per_actor: float | None = None
        self._pool: Executor
        self._prediction_pool: Executor
        #: where the passes run, as /metrics labels them: local (processes or a thread here) or ray
        self.executor = settings.executor if processes else "local"
        injected = faults.parse(settings.faults)  # (a ValueError naming an item that is no fault)
        if processes:
            # the passes are numpy-heavy loops: one BLAS/OpenMP thread each, or they take every core
            # from the API (spawned processes inherit the environment; it must be set before they start)
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ.setdefault(var, "1")
            # (the prediction actor first: on a Ray cluster short of CPUs it is made first)
            self._prediction_pool = self._new_pool(1)
            self._pool = self._new_pool(settings.workers)
        else:  # one thread for both: the NMPC solver of compute is one object per process
            self._pool = self._prediction_pool = ThreadPoolExecutor(1, thread_name_prefix="twin-compute")
            faults.configure(injected)  # (the passes run in this process)
        self._thread = threading.Thread(target=self._loop, name="twin-scheduler", daemon=True)
        # finished passes are published (stored, streamed, logged) on a thread of their own: a
        # done-callback runs on the process pool's manager thread, which meanwhile feeds no work
        # to the processes (docs/design-notes.md, service.compute.worker)
        self._finished: queue.Queue[tuple[str, Future[PassResult]] | None] = queue.Queue()
        self._publisher = threading.Thread(target=self._publish_loop, name="twin-publisher", daemon=True)

    def _new_pool(self, n: int) -> Executor:
        """``n`` warm compute processes: a process pool here, or actors on the Ray cluster."""
        s = self.settings
        setup = passes.ProcessSetup.of(s)
        if self.executor == "ray":
            from service.compute.ray_executor import RayExecutor, cpus_per_actor
            from twin_core.ray_cluster import connect

            connect(s.ray_address)
            if self._cpus_per_actor is None:  # (sized once, for the passes' actors and the prediction one)
                self._cpus_per_actor = cpus_per_actor(s.ray_cpus_per_actor, s.workers + 1)
            return RayExecutor(n, setup, on_retry=self._count_retry, cpus_per_actor=self._cpus_per_actor)
        return ProcessPoolExecutor(
            max_workers=n, mp_context=self._ctx, initializer=passes.init_process, initargs=(setup,)
        )

    def count_solves(self, solves: int, failures: int, retries: int) -> None:
        """A prediction's NMPC solves, in a pass or on demand, counted in /metrics (those that
        failed after their retry, and those retried)."""
        self.metrics.inc("asv_twin_nmpc_solves_total", solves)
        self.metrics.inc("asv_twin_nmpc_solve_failures_total", failures)
        self.metrics.inc("asv_twin_nmpc_solve_retries_total", retries)

    def _count_retry(self) -> None:
        """A call run again after its Ray actor died (counted in /metrics)."""
        self.metrics.inc("asv_twin_worker_pass_retries_total", executor=self.executor)

    # --- life cycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Warm the processes up (:attr:`readiness`; on a thread of this process: before this
        returns), start scheduling (the vessels come with their leases: :meth:`take`)."""
        # ready with the prediction process (it serves the requests); the passes' warm up beside it
        # (not awaited: on a Ray cluster short of CPUs an actor may wait for one for long)
        passes_pool = self._pool if self._pool is not self._prediction_pool else None
        # (the prediction process needs no policies: its warm-up is the solvers alone)
        self.readiness.start(
            self._prediction_pool,
            passes.warm_up_requests if passes_pool is not None else passes.warm_up,
            passes_pool,
            self.settings.workers,
            wait=not self.processes,
            passes_warm_up=passes.warm_up,
        )
        self.metrics.set("asv_twin_vessels", len(self.scheduler.work))
        self._thread.start()
        self._publisher.start()

    def close(self) -> None:
        """Stop scheduling and publishing; end the worker processes (a pass in progress is
        abandoned: its revision was never stored, the next start redoes it)."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._finished.put(None)
        if self._publisher.is_alive():
            self._publisher.join(timeout=5.0)
        for pool in {id(p): p for p in (self._pool, self._prediction_pool)}.values():
            processes = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=not self.processes, cancel_futures=True)
            for proc in processes:
                proc.terminate()
            for proc in processes:
                proc.join(timeout=5.0)

    # --- the vessels this replica runs ---------------------------------------------------------
    def take(self, vessel_id: str) -> None:
        """This replica now runs the vessel (its lease): resumed from the store (its newest
        sample and the newest one its latest revision has seen; whatever that has not seen is
        due at once)."""
        last_t = self.store.telemetry.last_t(vessel_id)
        rev = self.store.revisions.latest(vessel_id)
        with self._lock:
            self.scheduler.resume(vessel_id, last_t, rev.t_s if rev else None)
            self.metrics.set("asv_twin_vessels", len(self.scheduler.work))
        self._wake.set()

    def drop(self, vessel_id: str, force: bool = False) -> bool:
        """This replica no longer runs the vessel: False (nothing done) while a pass of it is in
        flight, unless ``force`` (its lease is already lost: that pass cannot be stored)."""
        with self._lock:
            w = self.scheduler.work.get(vessel_id)
            if w is not None and w.in_flight and not force:
                return False
            self.scheduler.remove(vessel_id)
            self.metrics.set("asv_twin_vessels", len(self.scheduler.work))
        self.metrics.remove("asv_twin_worker_lag_seconds", vessel=vessel_id)
        return True

    def statuses(self) -> dict[str, dict[str, Any]]:
        """The status of every vessel this replica runs (``WorkerStatus.to_dict()`` and the
        replica's ``compute``: :meth:`compute_status`)."""
        compute_status = self.compute_status()
        with self._lock:
            return {vid: {**w.status().to_dict(), "compute": compute_status} for vid, w in self.scheduler.work.items()}

    def compute_status(self) -> dict[str, Any]:
        """Where this replica's passes run: ``executor`` (local or ray), and per pool (``passes``,
        ``predictions``) the processes or actors ``up`` and ``pending`` (a Ray actor waits for
        CPUs, or is being restarted; a pass goes only to one that is up), with
        ``cpus_per_actor`` on Ray; also set as the gauge ``asv_twin_worker_actors``."""
        pools: dict[str, Any] = {}
        for name, pool, size in (
            ("passes", self._pool, self.settings.workers if self.processes else 1),
            ("predictions", self._prediction_pool, 1),
        ):
            counts = getattr(pool, "counts", None)
            up, pending = counts() if callable(counts) else (size, 0)
            pools[name] = {"up": up, "pending": pending}
            self.metrics.set("asv_twin_worker_actors", up, pool=name, state="up", executor=self.executor)
            self.metrics.set("asv_twin_worker_actors", pending, pool=name, state="pending", executor=self.executor)
        out: dict[str, Any] = {"executor": self.executor, **pools}
        if self.executor == "ray":
            out["cpus_per_actor"] = self._cpus_per_actor
        return out

    def runs(self, vessel_id: str) -> bool:
        """Does this replica run the vessel's passes now?"""
        with self._lock:
            return vessel_id in self.scheduler.work

    # --- events from the API -----------------------------------------------------------------

    def remove_vessel(self, vessel_id: str) -> None:
        """A deleted vessel (a pass of it in flight is dropped when it finishes)."""
        with self._lock:
            self.scheduler.remove(vessel_id)
            self.metrics.set("asv_twin_vessels", len(self.scheduler.work))
        self.metrics.remove("asv_twin_worker_lag_seconds", vessel=vessel_id)

    def notify(self, vessel_id: str, last_t: float | None) -> None:
        """New telemetry stored up to ``last_t`` (nothing for a vessel another replica runs)."""
        with self._lock:
            if vessel_id not in self.scheduler.work:
                return
            w = self.scheduler.notify(vessel_id, last_t, time.monotonic())
            self._update_lag(vessel_id, w)
        self._wake.set()

    def status(self, vessel_id: str) -> WorkerStatus | None:
        """The vessel's worker status, or None for a vessel the worker does not know."""
        with self._lock:
            return self.scheduler.status(vessel_id)

    def predict(self, job: PredictionJob) -> Future[Prediction]:
        """An on-demand prediction in the prediction process (never behind the estimators)."""
        return self._submit(passes.prediction, job, prediction_pool=True)

    def simulate(self, job: SimulateJob) -> Future[WhatIf]:
        """A what-if replay in the prediction process (off the API's process: its CPU time never
        takes the event loop's, and the process runs at the workers' lower priority)."""
        return self._submit(passes.simulate, job, prediction_pool=True)

    # --- scheduling ----------------------------------------------------------------------------
    def _update_lag(self, vessel_id: str, w: VesselWork) -> None:
        lag = w.lag_s
        if lag is not None:
            self.metrics.set("asv_twin_worker_lag_seconds", lag, vessel=vessel_id)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(timeout=0.5)
            self._wake.clear()
            now = time.monotonic()
            with self._lock:
                plan = self.scheduler.plan(now, self._estimation_due)
                self.metrics.set("asv_twin_worker_queue", plan.in_flight)
            if plan.deferred:
                self.metrics.inc("asv_twin_worker_estimations_deferred_total", plan.deferred)
            for dispatch in plan.dispatches:
                try:
                    self._start_pass(dispatch)
                except Exception as exc:  # noqa: BLE001 - one vessel's fault stays with it
                    self._fault(dispatch.vessel_id, exc)

    def _estimation_due(self, vessel_id: str, last_t: float) -> bool:
        """Would this vessel's next pass estimate (interval passed, drift, or never estimated)?
        (Not for a stored revision that is no valid twin: its pass fails, and is counted; nor for a
        vessel whose latest pass found nothing to know its hull from.)"""
        rev = self.directory.twin(vessel_id)
        try:
            twin = rev.twin if rev is not None else None
        except INVALID_REVISION:
            return False
        if twin is None:
            return False
        if twin.knowledge is not None and not twin.knowledge.known.get("hull", True):
            return False  # its latest samples say nothing of the hull (no inputs, or no measured heading)
        return twin.drift_detected or estimation_due(
            twin.last_estimation_t_s, last_t, self.settings.estimation_interval_s
        )

    def _start_pass(self, dispatch: Dispatch) -> None:
        vessel_id = dispatch.vessel_id
        vessel = self.directory.vessel(vessel_id)
        rev = self.directory.twin(vessel_id)
        if vessel is None or rev is None:
            self.remove_vessel(vessel_id)
            return
        samples = self._window(vessel_id)
        if len(samples) < 2:
            with self._lock:
                self.scheduler.release(vessel_id)
            return
        job = PassJob(
            vessel_id=vessel_id,
            previous=rev.twin,
            samples=samples,
            route=Route.from_dict(vessel.route) if vessel.route else None,
            registered=VesselParams.from_dict(vessel.params) if vessel.params else None,
            config=self.twin_config,
            allow_estimation=dispatch.allow_estimation,
            force_estimation=dispatch.force_estimation,
            origin=vessel.origin,
            targets=tuple(
                active_ships(self.directory.targets(vessel_id), float(samples[-1, 0]), self.settings.target_ttl_s)
            ),
        )
        fut = self._submit(passes.twin_pass, job)
        fut.add_done_callback(functools.partial(self._enqueue_finished, vessel_id))

    def _window(self, vessel_id: str) -> np.ndarray:
        """The pass's telemetry window: rows of SAMPLE_COLUMNS, oldest first, the last
        ``window_s`` and a second before its end, which is the newest sample (live) or, in a
        backlog's catch-up, the first sample at or after the scheduler's pass time. The scheduler
        is told which (a catch-up pass without a revision still moves on)."""
        with self._lock:
            w = self.scheduler.work.get(vessel_id)
            last_t = (w.last_t if w is not None else None) or 0.0
            first_needed = w is not None and w.processed_t is None
        first_t = None
        if first_needed:  # no revision has seen data yet: the backlog starts at the first sample
            first = self.store.telemetry.page(vessel_id, None, None, 1)
            first_t = first[0].t if first else None
        with self._lock:
            pass_t = self.scheduler.catch_up_until(vessel_id, first_t) if vessel_id in self.scheduler.work else None
        end_t = None
        if pass_t is not None:  # (t > the float before pass_t: t >= pass_t)
            end = self.store.telemetry.page(vessel_id, math.nextafter(pass_t, -math.inf), None, 1)
            end_t = end[0].t if end else None
        with self._lock:
            self.scheduler.started(vessel_id, end_t)
        if end_t is None:
            return self.store.telemetry.window(vessel_id, since=last_t - self.settings.window_s - 1.0)
        return self.store.telemetry.window(vessel_id, since=end_t - self.settings.window_s - 1.0, until=end_t)

    def _enqueue_finished(self, vessel_id: str, fut: Future[PassResult]) -> None:
        self._finished.put((vessel_id, fut))

    def _submit(self, fn: Callable[[J], R], job: J, prediction_pool: bool = False) -> Future[R]:
        pool = self._prediction_pool if prediction_pool else self._pool
        try:
            return pool.submit(fn, job)
        except BrokenProcessPool:
            log.error("worker process pool broke; starting a new one")
            new = self._new_pool(1 if prediction_pool else self.settings.workers)
            if prediction_pool:
                self._prediction_pool = new
            else:
                self._pool = new
            return new.submit(fn, job)

    # --- publishing ----------------------------------------------------------------------------
    def _publish_loop(self) -> None:
        while True:
            item = self._finished.get()
            if item is None:
                return
            self._finish(*item)

    def _finish(self, vessel_id: str, fut: Future[PassResult]) -> None:
        try:
            result = fut.result()
            if result.revision is None:
                with self._lock:
                    self.scheduler.release(vessel_id)
                return
            body = result.body()
            bad = non_finite(body)
            if bad:
                raise FloatingPointError(
                    f"the pass gave non-finite values ({', '.join(bad[:5])}); the twin keeps its last revision"
                )
            stored = self._store(vessel_id, result.revision, result, body)
            if stored is not None:
                self._announce(vessel_id, stored, result, body)
        except Exception as exc:  # noqa: BLE001
            self._fault(vessel_id, exc)
        finally:
            self._wake.set()

    def _store(
        self, vessel_id: str, twin: TwinRevision, result: PassResult, body: dict[str, Any]
    ) -> RevisionRecord | None:
        """Store the pass's revision ``twin`` (``body``: its JSON document) and count it; the
        stored record, or None if the vessel is gone."""
        if result.prediction_error:
            self.metrics.inc("asv_twin_prediction_faults_total", vessel=vessel_id)
        for name in twin.candidates.errors:
            self.metrics.inc("asv_twin_estimator_errors_total", estimator=name)
        prediction = None if result.prediction is None else result.prediction.to_dict()
        try:
            stored = self.writer.call(
                lambda: self.store.revisions.add(vessel_id, body, twin.t_s, prediction, fenced=True)
            ).result(timeout=60)
        except LeaseLost as exc:  # another replica runs the vessel now: this pass is not its
            log.warning("pass of vessel %s not stored: %s", vessel_id, exc)
            self.metrics.inc("asv_twin_lease_lost_total")
            self.drop(vessel_id, force=True)
            return None
        self.metrics.inc("asv_twin_worker_passes_total", executor=self.executor)
        self.metrics.inc("asv_twin_worker_pass_seconds_sum", result.elapsed_s, executor=self.executor)
        self.count_solves(result.solves, result.solver_failures, result.solver_retries)
        record = None if stored is None else RevisionRecord.of(vessel_id, stored[0], stored[1], body, twin)
        with self._lock:
            # the revision first, then the scheduler: the vessel's next pass (due once this pass
            # is no longer in flight) starts from it, and whoever sees it sees the status after it
            if record is not None:
                self.directory.set_twin(vessel_id, record)
            now = time.monotonic()
            delay = self.scheduler.finished(
                vessel_id, now, twin.t_s, result.elapsed_s, result.estimated, result.prediction_error
            )
            if delay is not None:
                kind = "estimate" if result.estimated else "track"
                self.metrics.observe("asv_twin_worker_delay_seconds", delay, DELAY_BUCKETS_S, kind=kind)
                self._update_lag(vessel_id, self.scheduler.work[vessel_id])
        if record is not None:
            self.metrics.inc("asv_twin_revisions_total")
        return record

    def _announce(self, vessel_id: str, record: RevisionRecord, result: PassResult, body: dict[str, Any]) -> None:
        """A stored revision and its prediction to the stream's clients and to Rerun."""
        vessel = self.directory.vessel(vessel_id)
        origin = vessel.origin if vessel is not None else None
        if self.hub is not None:
            self.hub.publish_threadsafe(vessel_id, twin_stream_message(record, origin))
            if result.prediction is not None:
                self.hub.publish_threadsafe(
                    vessel_id, prediction_stream_message(record.revision, result.prediction, origin)
                )
        self.rerun.submit(
            vessel_id,
            "revision",
            {
                "revision": body,
                "revision_number": record.revision,
                "prediction": None if result.prediction is None else result.prediction.to_dict(),
                "trail": result.trail,
                "origin": None if origin is None else origin.to_dict(),
                "targets": [t.to_dict() for t in result.targets],
            },
        )

    def _fault(self, vessel_id: str, exc: BaseException) -> None:
        log.error("online twin pass for vessel %s failed: %s", vessel_id, exc, exc_info=exc)
        self.metrics.inc("asv_twin_worker_faults_total", vessel=vessel_id)
        with self._lock:
            self.scheduler.fault(vessel_id, f"{type(exc).__name__}: {exc}")


def non_finite(value: Any, path: str = "") -> list[str]:
    """Paths of the NaN and infinite numbers in a JSON-like value (none may be stored or served)."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [path or "value"]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in non_finite(v, f"{path}.{k}" if path else str(k))]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in non_finite(v, f"{path}[{i}]")]
    return []
