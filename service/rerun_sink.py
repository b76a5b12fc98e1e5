"""Live views in Rerun: one recording per vessel (recording id = vessel id), fed from a thread of
its own through a bounded queue, so that a slow or vanished viewer never blocks the service.

Per vessel: the map (route, path, pose, predicted horizon; NED drawn east right, north up) and time
series of the parameter estimates relative to their first values, the prediction error and the
disturbance estimate, on the timeline ``vessel_time`` (s).

Sinks (``ASV_TWIN_RERUN``): ``save`` writes ``<data_dir>/rerun/<vessel_id>.rrd``; ``serve`` starts
one gRPC server (``rerun --connect rerun+http://HOST:PORT/proxy``) that every vessel's recording
streams to; a URL connects each recording to a running viewer there.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from service.metrics import Metrics
from twin_core.recording import ned_to_view
from twin_core.vessel import PARAM_NAMES

log = logging.getLogger("asv_twin.rerun")
TIMELINE = "vessel_time"


def vessel_blueprint():
    """Map on the left; parameters, prediction error and disturbance on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="map", name="map (east right, north up)"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="params", name="parameter estimate / first value"),
                rrb.TimeSeriesView(origin="prediction_error", name="30 s prediction error [m]"),
                rrb.TimeSeriesView(origin="disturbance", name="disturbance estimate [N, N m]"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunSink:
    def __init__(self, mode: str, data_dir: Path, metrics: Metrics, grpc_port: int = 9876, queue_size: int = 1000) -> None:
        self.mode = mode
        self.dir = Path(data_dir) / "rerun"
        self.metrics = metrics
        self.grpc_port = grpc_port
        self.server_url: str | None = None
        self._recordings: dict[str, Any] = {}
        self._first_params: dict[str, np.ndarray] = {}
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._thread: threading.Thread | None = None
        if mode != "off":
            self._thread = threading.Thread(target=self._run, name="rerun-sink", daemon=True)
            self._thread.start()

    @property
    def enabled(self) -> bool:
        return self.mode != "off"

    def submit(self, vessel_id: str, kind: str, payload: dict[str, Any]) -> None:
        if not self.enabled:
            return
        try:
            self._queue.put_nowait((vessel_id, kind, payload))
        except queue.Full:
            self.metrics.inc("asv_twin_rerun_dropped_total")

    def close(self) -> None:
        if self._thread is None:
            return
        try:
            self._queue.put((None, "stop", {}), timeout=2.0)
        except queue.Full:
            pass
        self._thread.join(timeout=10.0)
        # at most 5 s for all recordings together: a viewer that went away must not hold up shutdown
        deadline = time.monotonic() + 5.0
        for rec in self._recordings.values():
            try:
                rec.flush(timeout_sec=max(deadline - time.monotonic(), 0.01))
                rec.disconnect()
            except Exception:  # noqa: BLE001 - a viewer that went away is not our failure
                log.exception("closing a Rerun recording")
        self._recordings.clear()

    # --- the sink thread -----------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            vessel_id, kind, payload = self._queue.get()
            if kind == "stop":
                return
            try:
                rec = self._recording(vessel_id)
                getattr(self, f"_log_{kind}")(rec, vessel_id, payload)
            except Exception:  # noqa: BLE001
                log.exception("Rerun logging for vessel %s failed", vessel_id)

    def _recording(self, vessel_id: str):
        rec = self._recordings.get(vessel_id)
        if rec is not None:
            return rec
        import rerun as rr

        rec = rr.RecordingStream("asv-twin", recording_id=vessel_id)
        bp = vessel_blueprint()
        if self.mode == "save":
            self.dir.mkdir(parents=True, exist_ok=True)
            rec.save(str(self.dir / f"{vessel_id}.rrd"), default_blueprint=bp)
        elif self.mode == "serve":
            if self.server_url is None:
                self.server_url = rec.serve_grpc(grpc_port=self.grpc_port, default_blueprint=bp)
                log.info("Rerun gRPC server at %s (rerun --connect %s)", self.server_url, self.server_url)
            else:
                rec.connect_grpc(self.server_url, default_blueprint=bp)
        else:
            rec.connect_grpc(self.mode, default_blueprint=bp)
        self._recordings[vessel_id] = rec
        return rec

    def _log_route(self, rec, vessel_id: str, payload: dict[str, Any]) -> None:
        import rerun as rr

        wps = ned_to_view(payload["waypoints"])
        rec.log("map/route", rr.LineStrips2D([wps], colors=[[230, 180, 40]], radii=[1.0]), static=True)
        rec.log("map/waypoints", rr.Points2D(wps, radii=[4.0], colors=[[230, 180, 40]]), static=True)

    def _log_revision(self, rec, vessel_id: str, payload: dict[str, Any]) -> None:
        import rerun as rr

        body = payload["revision"]
        t = body.get("t_s") or 0.0
        rec.set_time(TIMELINE, duration=float(t))
        trail = np.asarray(payload.get("trail") or [], float).reshape(-1, 3)
        if trail.size:
            rec.log("map/path", rr.LineStrips2D([ned_to_view(trail[:, 1:3])], colors=[[20, 20, 20]], radii=[0.6]))
        pred = payload.get("prediction")
        if pred is not None:
            states = np.asarray(pred["states"], float)
            pos = ned_to_view([states[0, :2]])
            heading = np.array([[np.sin(states[0, 2]), -np.cos(states[0, 2])]]) * 12.0
            rec.log("map/vessel", rr.Points2D(pos, radii=[3.0], colors=[[30, 90, 220]]))
            rec.log("map/vessel/heading", rr.Arrows2D(origins=pos, vectors=heading, colors=[[30, 90, 220]]))
            rec.log("map/prediction", rr.LineStrips2D([ned_to_view(states[:, :2])], colors=[[40, 200, 90]], radii=[0.8]))
        params = np.array([body["params"][n] for n in PARAM_NAMES], float)
        first = self._first_params.setdefault(vessel_id, params)
        for name, value, ref in zip(PARAM_NAMES, params, first):
            if ref != 0.0:
                rec.log(f"params/{name}", rr.Scalars(float(value / ref)))
        err = body.get("prediction_error") or {}
        for key in ("model_m", "with_disturbance_m", "reference_m"):
            if err.get(key) is not None:
                rec.log(f"prediction_error/{key}", rr.Scalars(float(err[key])))
        for axis, value in zip(("x_n", "y_n", "n_nm"), body.get("disturbance_estimate") or []):
            rec.log(f"disturbance/{axis}", rr.Scalars(float(value)))
        rec.log("events", rr.TextLog(f"revision {payload.get('revision_number')}: estimator {body.get('estimator')}"
                                      + (" DRIFT" if body.get("drift_detected") else "")))
