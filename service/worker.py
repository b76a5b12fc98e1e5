"""The online worker: per vessel, off the event loop, in worker processes.

A scheduler thread decides which vessels are due (once per ``update_interval_s`` of vessel time,
at a phase of its own, or when new data has stopped coming), reads each one's telemetry window
from the store and hands it to a process pool (:func:`service.compute.twin_pass`); the costly
estimations are budgeted (slots, a share of the time, longest-waiting first). A finished pass
becomes the next stored revision, a stream message and a Rerun update. At most one pass per
vessel is in flight, and each pass takes the newest window, so a vessel whose data come faster
than its passes run is coalesced, never queued without bound. A failing pass is logged, counted
and shown in the vessel's status; the other vessels go on.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import queue
import threading
import time
import zlib
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from service import compute
from service.directory import VesselDirectory
from service.ingest import TelemetryWriter
from service.metrics import Metrics
from service.positions import latlon_of_states, origin_of, position_out
from service.repository import Repository
from service.rerun_sink import RerunSink
from service.settings import Settings
from service.stream import StreamHub
from service.targets import active_ships
from twin_core.geodesy import Origin
from twin_core.twin import estimation_due

log = logging.getLogger("asv_twin.worker")

#: buckets of asv_twin_worker_delay_seconds (s)
DELAY_BUCKETS_S = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0)


@dataclass
class VesselWork:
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
    dispatched_at: float = 0.0  # when the pass in flight fell due (monotonic)
    estimating: bool = False  # the pass in flight holds an estimation slot
    deferred: int = 0  # due estimations put off in a row

    def status(self) -> dict[str, Any]:
        lag = None
        if self.last_t is not None:
            lag = max(self.last_t - (self.processed_t if self.processed_t is not None else self.last_t), 0.0)
        return {
            "in_flight": self.in_flight,
            "passes": self.passes,
            "faults": self.faults,
            "last_error": self.last_error,
            "lag_s": lag,
            "last_pass_s": self.last_pass_s,
            "prediction_error": self.prediction_error,
            "estimations_deferred": self.deferred,
        }


class TwinWorker:
    def __init__(
        self,
        settings: Settings,
        repo: Repository,
        metrics: Metrics,
        hub: StreamHub | None,
        rerun: RerunSink,
        directory: VesselDirectory | None = None,
        writer: TelemetryWriter | None = None,
    ) -> None:
        self.settings = settings
        self.repo = repo
        self.directory = directory
        self.writer = writer  # the store's writer thread (revisions are written in its turn)
        self.metrics = metrics
        self.hub = hub
        self.rerun = rerun
        self._work: dict[str, VesselWork] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._ctx = multiprocessing.get_context("spawn")
        # the passes are numpy-heavy loops: one BLAS/OpenMP thread each, or they take every core
        # from the API (spawned processes inherit the environment; it must be set before they start)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        #: passes in flight that may estimate (one in three processes, at least one): the other
        #: processes are left for the light passes
        self.estimation_slots = max(settings.workers // 3, 1)
        # ... and together they use at most ``estimation_share`` of the worker time: after an
        # estimation of e s the next may start (1 / share - 1) e later (no wait when share is 1)
        self._next_estimation_at = 0.0
        self._pool = self._new_pool(settings.workers)
        self._prediction_pool = self._new_pool(1)
        self._thread = threading.Thread(target=self._loop, name="twin-scheduler", daemon=True)
        # finished passes are published (stored, streamed, logged) on a thread of their own: a
        # done-callback runs on the process pool's manager thread, which meanwhile feeds no work
        # to the processes (publishing there held a hundred vessels' passes up by seconds)
        self._finished: queue.Queue = queue.Queue()
        self._publisher = threading.Thread(target=self._publish_loop, name="twin-publisher", daemon=True)

    def _new_pool(self, n: int) -> ProcessPoolExecutor:
        s = self.settings
        return ProcessPoolExecutor(
            max_workers=n,
            mp_context=self._ctx,
            initializer=compute.init_process,
            initargs=(
                str(s.weights_policy) if s.weights_policy else None,
                str(s.model_policy) if s.model_policy else None,
                s.worker_nice,
            ),
        )

    # --- life cycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Resume every stored vessel, warm the processes up, start scheduling."""
        for v in self.repo.list_vessels():
            _count, last_t = self.repo.telemetry_stats(v["vessel_id"])
            rev = self.repo.latest_revision(v["vessel_id"])
            w = self._work.setdefault(v["vessel_id"], VesselWork())
            w.last_t = last_t
            w.processed_t = rev["t_s"] if rev else None
            w.last_data_wall = 0.0  # whatever is unprocessed is due at once
        for pool in (self._pool, self._prediction_pool):
            pool.submit(compute.warm_up)
        self.metrics.set("asv_twin_vessels", len(self._work))
        self._thread.start()
        self._publisher.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._finished.put(None)
        if self._publisher.is_alive():
            self._publisher.join(timeout=5.0)
        for pool in (self._pool, self._prediction_pool):
            processes = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            # a pass in progress is abandoned: its revision was never stored, the next start redoes it
            for proc in processes:
                proc.terminate()
            for proc in processes:
                proc.join(timeout=5.0)

    # --- events from the API -----------------------------------------------------------------
    def add_vessel(self, vessel_id: str) -> None:
        with self._lock:
            self._work[vessel_id] = VesselWork()
            self.metrics.set("asv_twin_vessels", len(self._work))

    def remove_vessel(self, vessel_id: str) -> None:
        with self._lock:
            self._work.pop(vessel_id, None)
            self.metrics.set("asv_twin_vessels", len(self._work))
        self.metrics.remove("asv_twin_worker_lag_seconds", vessel=vessel_id)

    def notify(self, vessel_id: str, last_t: float | None) -> None:
        """New telemetry stored up to ``last_t``."""
        with self._lock:
            w = self._work.setdefault(vessel_id, VesselWork())
            if last_t is not None and (w.last_t is None or last_t > w.last_t):
                w.last_t = last_t
            w.last_data_wall = time.monotonic()
            self._update_lag(vessel_id, w)
        self._wake.set()

    def status(self, vessel_id: str) -> dict[str, Any] | None:
        with self._lock:
            w = self._work.get(vessel_id)
            return w.status() if w else None

    def predict(self, job: dict[str, Any]) -> Future:
        """An on-demand prediction in the prediction process (never behind the estimators)."""
        return self._submit(self._prediction_pool, compute.prediction, job, prediction_pool=True)

    # --- scheduling ----------------------------------------------------------------------------
    def _update_lag(self, vessel_id: str, w: VesselWork) -> None:
        lag = w.status()["lag_s"]
        if lag is not None:
            self.metrics.set("asv_twin_worker_lag_seconds", lag, vessel=vessel_id)

    def _phase_s(self, vessel_id: str) -> float:
        """Where in the update interval this vessel's passes fall (spread by its id, so that a
        fleet that started, or resumed after a restart, together does not come due together)."""
        return (zlib.crc32(vessel_id.encode()) % 1000) / 1000.0 * self.settings.update_interval_s

    def _due(self, vessel_id: str, w: VesselWork, now: float) -> bool:
        if w.in_flight or w.last_t is None:
            return False
        if now - w.last_pass_wall < self.settings.min_pass_gap_s:
            return False
        if w.processed_t is None:
            return True
        if w.last_t <= w.processed_t:
            return False
        # the vessel's clock crossed its next pass time (one per update interval, at its own
        # phase), or the stream paused (process what there is)
        interval, phase = self.settings.update_interval_s, self._phase_s(vessel_id)
        crossed = math.floor((w.last_t + phase) / interval) > math.floor((w.processed_t + phase) / interval)
        return crossed or now - w.last_data_wall > 2.0

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(timeout=0.5)
            self._wake.clear()
            now = time.monotonic()
            with self._lock:
                due = [vid for vid, w in self._work.items() if self._due(vid, w, now)]
                # estimations are the costly part of a pass (about 1 s against 50 ms): at most
                # ``estimation_slots`` passes in flight may estimate, and together they take at
                # most ``estimation_share`` of the time; the vessels whose estimation was put off
                # longest go first. A due pass without a slot tracks only; its vessel keeps its
                # place, and gets an estimation-only pass as soon as a slot is free (also when no
                # new data came meanwhile)
                free = self.estimation_slots - sum(w.estimating for w in self._work.values())
                if now < self._next_estimation_at:
                    free = 0
                waiting = [vid for vid, w in self._work.items() if w.deferred and not w.in_flight and vid not in due]
                wants = sorted(
                    [vid for vid in due if self._estimation_due(vid)] + waiting,
                    key=lambda vid: -self._work[vid].deferred,
                )
                granted = set(wants[: max(free, 0)])
                # slots left over go to the other due passes: they may estimate if they find drift
                granted |= set([vid for vid in due if vid not in wants][: max(free - len(granted), 0)])
                catch_up = [vid for vid in waiting if vid in granted]
                for vid in due + catch_up:
                    w = self._work[vid]
                    w.in_flight = True
                    w.last_pass_wall = w.dispatched_at = now
                    w.estimating = vid in granted
                    if w.estimating:
                        w.deferred = 0
                    elif vid in wants:
                        w.deferred += 1
                        self.metrics.inc("asv_twin_worker_estimations_deferred_total")
                self.metrics.set("asv_twin_worker_queue", sum(w.in_flight for w in self._work.values()))
            # (only a pass with a slot estimates: one without that finds drift flags it, and the
            # vessel's next pass asks for a slot)
            for vid in sorted(due + catch_up, key=lambda v: not self._work[v].estimating):
                try:
                    self._start_pass(vid, allow_estimation=self._work[vid].estimating, force_estimation=vid in catch_up)
                except Exception as exc:  # noqa: BLE001 - one vessel's fault stays with it
                    self._fault(vid, exc)

    def _estimation_due(self, vessel_id: str) -> bool:
        """Would this vessel's next pass estimate (interval passed, drift, or never estimated)?"""
        rev = self.directory.twin(vessel_id) if self.directory else self.repo.latest_revision(vessel_id)
        w = self._work[vessel_id]
        if rev is None or w.last_t is None:
            return False
        body = rev["body"]
        return bool(body.get("drift_detected")) or estimation_due(
            body.get("last_estimation_t_s"), w.last_t, self.settings.estimation_interval_s
        )

    def _start_pass(self, vessel_id: str, allow_estimation: bool = True, force_estimation: bool = False) -> None:
        vessel = self.directory.vessel(vessel_id) if self.directory else self.repo.get_vessel(vessel_id)
        rev = self.directory.twin(vessel_id) if self.directory else self.repo.latest_revision(vessel_id)
        if vessel is None or rev is None:
            self.remove_vessel(vessel_id)
            return
        last_t = self._work[vessel_id].last_t or 0.0
        samples = self.repo.telemetry_window(vessel_id, since=last_t - self.settings.window_s - 1.0)
        if len(samples) < 2:
            with self._lock:
                w = self._work.get(vessel_id)
                if w:
                    w.in_flight = w.estimating = False
            return
        s = self.settings
        reports = self.directory.targets(vessel_id) if self.directory else self.repo.list_targets(vessel_id)
        job = {
            "vessel_id": vessel_id,
            "previous": rev["body"],
            "samples": samples,
            "route": vessel["route"],
            "registered": vessel["params"],
            "config": {
                "window_s": s.window_s,
                "estimation_interval_s": s.estimation_interval_s,
                "validation_s": s.validation_s,
            },
            "allow_estimation": allow_estimation,
            "force_estimation": force_estimation,
            "origin": vessel.get("origin"),
            "targets": active_ships(reports, float(samples[-1, 0]), s.target_ttl_s),
        }
        fut = self._submit(self._pool, compute.twin_pass, job)
        fut.add_done_callback(lambda f, vid=vessel_id: self._finished.put((vid, f)))

    def _submit(self, pool: ProcessPoolExecutor, fn, job: dict[str, Any], prediction_pool: bool = False) -> Future:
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

    def _publish_loop(self) -> None:
        while True:
            item = self._finished.get()
            if item is None:
                return
            self._finish(*item)

    def _finish(self, vessel_id: str, fut: Future) -> None:
        try:
            result = fut.result()
            if result["revision"] is None:
                with self._lock:
                    w = self._work.get(vessel_id)
                    if w:
                        w.in_flight = w.estimating = False
                return
            body = result["revision"]
            bad = non_finite(body)
            if bad:
                raise FloatingPointError(
                    f"the pass gave non-finite values ({', '.join(bad[:5])}); the twin keeps its last revision"
                )
            if result.get("prediction_error"):
                self.metrics.inc("asv_twin_prediction_faults_total", vessel=vessel_id)
            for name in (body.get("candidates") or {}).get("errors") or {}:
                self.metrics.inc("asv_twin_estimator_errors_total", estimator=name)
            if self.writer is not None:
                stored = self.writer.call(lambda: self.repo.add_revision(vessel_id, body, body.get("t_s"))).result(
                    timeout=60
                )
            else:
                stored = self.repo.add_revision(vessel_id, body, body.get("t_s"))
            self.metrics.inc("asv_twin_worker_passes_total")
            self.metrics.inc("asv_twin_worker_pass_seconds_sum", result["elapsed_s"])
            self.metrics.inc("asv_twin_nmpc_solves_total", result.get("solves", 0))
            self.metrics.inc("asv_twin_nmpc_solve_failures_total", result.get("solver_failures", 0))
            with self._lock:
                w = self._work.get(vessel_id)
                if w is not None:
                    now = time.monotonic()
                    self.metrics.observe(
                        "asv_twin_worker_delay_seconds",
                        now - w.dispatched_at,
                        DELAY_BUCKETS_S,
                        kind="estimate" if result.get("estimated") else "track",
                    )
                    if result.get("estimated"):
                        share = self.settings.estimation_share
                        self._next_estimation_at = max(
                            self._next_estimation_at, now + result["elapsed_s"] * (1.0 / share - 1.0)
                        )
                    w.in_flight = w.estimating = False
                    w.processed_t = body.get("t_s")
                    w.passes += 1
                    w.last_error = None
                    w.prediction_error = result.get("prediction_error")
                    w.last_pass_s = result["elapsed_s"]
                    self._update_lag(vessel_id, w)
            if stored is None:
                return
            revision, updated_at = stored
            if self.directory is not None:
                self.directory.set_twin(
                    vessel_id, {"revision": revision, "updated_at": updated_at, "t_s": body.get("t_s"), "body": body}
                )
            self.metrics.inc("asv_twin_revisions_total")
            vessel = (self.directory.vessel(vessel_id) if self.directory else None) or {}
            origin = origin_of(vessel)
            prediction = result.get("prediction")
            if self.hub is not None:
                self.hub.publish_threadsafe(
                    vessel_id,
                    {"type": "twin", "revision": revision, "updated_at": updated_at, **twin_message(body, origin)},
                )
                if prediction is not None:
                    self.hub.publish_threadsafe(
                        vessel_id,
                        {
                            "type": "prediction",
                            "revision": revision,
                            **prediction,
                            "geodetic": latlon_of_states(prediction["states"], origin),
                        },
                    )
            self.rerun.submit(
                vessel_id,
                "revision",
                {
                    "revision": body,
                    "revision_number": revision,
                    "prediction": prediction,
                    "trail": result.get("trail"),
                    "origin": vessel.get("origin"),
                    "targets": result.get("targets"),
                },
            )
        except Exception as exc:  # noqa: BLE001
            self._fault(vessel_id, exc)
        finally:
            self._wake.set()

    def _fault(self, vessel_id: str, exc: BaseException) -> None:
        log.error("online twin pass for vessel %s failed: %s", vessel_id, exc, exc_info=exc)
        self.metrics.inc("asv_twin_worker_faults_total", vessel=vessel_id)
        with self._lock:
            w = self._work.get(vessel_id)
            if w is not None:
                w.in_flight = w.estimating = False
                w.faults += 1
                w.last_error = f"{type(exc).__name__}: {exc}"[:500]
                # try again after the next interval of data, not in a tight loop
                w.processed_t = w.last_t


def non_finite(value: Any, path: str = "") -> list[str]:
    """Paths of the NaN and infinite numbers in a JSON-like value (none may be stored or served)."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [path or "value"]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in non_finite(v, f"{path}.{k}" if path else str(k))]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in non_finite(v, f"{path}[{i}]")]
    return []


def twin_message(body: dict[str, Any], origin: Origin | None = None) -> dict[str, Any]:
    """The API view of a stored revision body (the parts a client reads); its position in the
    frame of the vessel's ``origin`` now, with lat/lon when there is one."""
    from twin_core.vessel import group_params

    return {
        "t_s": body.get("t_s"),
        "position": position_out(body.get("position"), origin),
        "last_estimation_t_s": body.get("last_estimation_t_s"),
        "params": group_params(body["params"]),
        "estimator": body.get("estimator", "nominal"),
        "uncertainty": body.get("uncertainty"),
        "disturbance_estimate": body.get("disturbance_estimate", [0.0, 0.0, 0.0]),
        "prediction_error": body.get("prediction_error") or {},
        "drift_detected": bool(body.get("drift_detected", False)),
        #: estimators that failed in the latest estimation (name -> error); the others competed
        "estimator_errors": (body.get("candidates") or {}).get("errors") or {},
    }
