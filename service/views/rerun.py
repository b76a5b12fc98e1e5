"""Live views in Rerun: the whole fleet in one recording (application ``asv-twin``, recording id
``fleet``), fed from a thread of its own through a bounded queue, so that a slow or vanished viewer
never blocks the service.

Entities, per vessel ``<vid>``:

* ``map/<vid>/route``, ``waypoints``, ``path``, ``vessel`` (+ ``vessel/heading``), ``prediction``:
  the NED plane drawn east right, north up (twin_core.recording.ned_to_view); ``targets``: the AIS
  targets the pass's prediction kept clear of; ``vessel/current`` and ``vessel/wind``: the
  revision's environment as arrows from the vessel, pointing where the water and the air go
  (current: CURRENT_ARROW_M_PER_MPS m of map per m/s, 0.2 m/s = 40 m; true wind:
  WIND_ARROW_M_PER_MPS, 5 m/s = 50 m; the heading's arrow is 25 m; no wind arrow while no wind is
  known). A vessel with an
  origin is placed by a transform on ``map/<vid>`` in the frame of the first origin the sink saw
  (the fleet's frame); a vessel without one stays in its own frame.
* ``geo/<vid>/route``, ``path``, ``vessel``, ``prediction``, ``targets``: the same in lat/lon, while the vessel
  has an origin.
* time series: ``cte/<vid>`` (the cross-track error of every trail point from the vessel's route,
  m), ``prediction_error/<vid>/<key>`` (m), ``params/<vid>/<name>`` (estimate / first value),
  ``disturbance/<vid>/<axis>`` (N, N m), ``environment/<vid>/current/north_mps`` and
  ``east_mps`` (m/s, where it flows TO), ``environment/<vid>/wind/speed_mps`` (m/s, the true
  wind, while one is known), and ``events/<vid>`` (a new model, drift).

All on the timeline ``vessel_time`` (each vessel's own clock, s); everything but the cross-track
error also carries Rerun's ``log_time`` (the service's wall clock), the timeline to pick in the
viewer when vessels' clocks differ. The default layout is :func:`service.views.rerun_layout.fleet_blueprint`,
sent again when a vessel appears, the first origin arrives or a route moves the map's bounds.

Sinks (``ASV_TWIN_RERUN``): ``save`` writes ``<data_dir>/rerun/fleet.rrd`` (a previous one is kept
as ``rerun/previous/fleet-<time>.rrd``); ``serve`` starts a gRPC server (``rerun --connect
rerun+http://HOST:PORT/proxy``, or a web viewer pointed at it); a URL connects to a viewer there.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, assert_never, get_args

import numpy as np

from service.views.prometheus import Metrics
from service.views.rerun_layout import (
    CURRENT_COLOR,
    PREDICTION_COLOR,
    ROUTE_COLOR,
    TARGET_COLOR,
    WIND_COLOR,
    fleet_blueprint,
    vessel_color,
)
from twin_core.geodesy import Origin, geodetic_to_ned, latlon_list, reexpress
from twin_core.guidance import Route, cross_track, nearest_leg
from twin_core.recording import ned_to_view
from twin_core.vessel import PARAM_NAMES

log = logging.getLogger("asv_twin.rerun")
TIMELINE = "vessel_time"
APPLICATION_ID = "asv-twin"
RECORDING_ID = "fleet"
#: the path is logged in pages of PATH_PAGE revisions' trails, each page to one of PATH_SLOTS
#: entities ``path/<slot>`` in turn: the maps show the last PATH_PAGE * PATH_SLOTS revisions' path
#: (at 10 s per revision: 20 minutes) up to the time cursor, each point stored about PATH_PAGE / 2
#: times, and a vessel has PATH_SLOTS path entities however long it sails
PATH_PAGE = 10
PATH_SLOTS = 12
#: ``save`` mode: how many previous runs' recordings are kept in ``rerun/previous/``
KEEP_PREVIOUS = 5
PREDICTION_KEYS = {"model_m": "twin model", "with_disturbance_m": "+ disturbance", "reference_m": "drift reference"}
DISTURBANCE_AXES = {"x_n": "X [N]", "y_n": "Y [N]", "n_nm": "N [N m]"}
#: the environment's series (under ``environment/<vid>/``) and their names in the plots
ENVIRONMENT_SERIES = {
    "current/north_mps": "toward north (over ground)",
    "current/east_mps": "toward east (over ground)",
    "wind/speed_mps": "true wind speed",
}
#: the arrows at the vessel on the NED map: metres of map per m/s of current and of true wind
CURRENT_ARROW_M_PER_MPS = 200.0
WIND_ARROW_M_PER_MPS = 10.0
#: what :meth:`RerunSink.submit` takes: a vessel's route, or one of its revisions
RerunKind = Literal["route", "revision"]
RERUN_KINDS: tuple[RerunKind, ...] = get_args(RerunKind)


def rerun_kind(kind: str) -> RerunKind:
    """``kind`` as a :data:`RerunKind`; ValueError, naming the kinds, for another."""
    for known in RERUN_KINDS:
        if kind == known:
            return known
    raise ValueError(f"unknown Rerun message kind {kind!r}: one of {', '.join(RERUN_KINDS)}")


def _ui(points: float) -> float:
    return -abs(points)  # Rerun: a negative radius is in UI points, so lines stay visible at any zoom


@dataclass(frozen=True)
class _Message:
    """One update of a vessel, queued for the sink thread (:meth:`RerunSink.submit`)."""

    vessel_id: str
    kind: RerunKind
    payload: dict[str, Any]


@dataclass
class _Vessel:
    vessel_id: str
    index: int
    route: Route | None = None
    origin: Origin | None = None
    revisions: int = 0  # logged so far (the path's page)
    page: list = field(default_factory=list)  # the current page's path points (x, y), NED about ``origin``
    last_t: float = 0.0
    anchor: tuple[float, float] | None = None  # a first position (NED), for the bounds of a route-less vessel
    first_params: np.ndarray | None = None
    last_event: tuple[Any, ...] | None = None
    geo_logged: bool = False
    targets_logged: bool = False  # AIS targets on the map now

    @property
    def color(self) -> list[int]:
        return list(vessel_color(self.index))


def cross_track_errors(route: Route, points_ne: np.ndarray) -> np.ndarray:
    """Signed cross-track error (m, positive to starboard) of each point from its nearest leg."""
    out = np.empty(len(points_ne))
    for k, p in enumerate(points_ne):
        a, b = route.leg(nearest_leg(route, p))
        out[k] = cross_track(p, a, b)[1]
    return out


class RerunSink:
    """The fleet's Rerun recording (module docstring), fed through a bounded queue by
    :meth:`submit` and written by a thread of its own; ``mode`` as ``ASV_TWIN_RERUN``."""

    def __init__(
        self, mode: str, data_dir: Path, metrics: Metrics, grpc_port: int = 9876, queue_size: int = 1000
    ) -> None:
        self.mode = mode
        self.dir = Path(data_dir) / "rerun"
        self.metrics = metrics
        self.grpc_port = grpc_port
        self.server_url: str | None = None
        self._rec: Any = None
        self._vessels: dict[str, _Vessel] = {}
        self._fleet_origin: Origin | None = None
        self._blueprint_key: Any = None
        self._queue: queue.Queue[_Message | None] = queue.Queue(maxsize=queue_size)  # None: stop
        self._thread: threading.Thread | None = None
        if mode != "off":
            self._thread = threading.Thread(target=self._run, name="rerun-sink", daemon=True)
            self._thread.start()

    @property
    def enabled(self) -> bool:
        """Is anything recorded (a mode other than ``off``)?"""
        return self.mode != "off"

    @property
    def path(self) -> Path:
        """The recording's file in ``save`` mode."""
        return self.dir / f"{RECORDING_ID}.rrd"

    def submit(self, vessel_id: str, kind: RerunKind, payload: dict[str, Any]) -> None:
        """Queue an update of the vessel: ``kind`` ``route`` (payload: ``Route.to_dict()`` and the
        vessel's ``origin``) or ``revision`` (the stored revision body, its number, the pass's
        prediction, trail, origin and targets). Dropped and counted if the queue is full;
        ValueError for another kind (whatever the mode)."""
        message = _Message(vessel_id, rerun_kind(kind), payload)
        if not self.enabled:
            return
        try:
            self._queue.put_nowait(message)
        except queue.Full:
            self.metrics.inc("asv_twin_rerun_dropped_total")

    def close(self) -> None:
        """Log what is queued, then flush and close the recording (at most 5 s for a viewer)."""
        if self._thread is None:
            return
        try:
            self._queue.put(None, timeout=2.0)  # stop
        except queue.Full:
            pass
        self._thread.join(timeout=10.0)
        if self._rec is not None:
            try:  # at most 5 s: a viewer that went away must not hold up shutdown
                self._rec.flush(timeout_sec=5.0)
                self._rec.disconnect()
            except Exception:
                log.exception("closing the Rerun recording")
            self._rec = None

    # --- the sink thread -----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._open()
        except Exception:
            log.exception("the Rerun sink %r could not start; Rerun logging is off", self.mode)
        while True:
            message = self._queue.get()
            if message is None:  # close()
                return
            if self._rec is None:
                continue
            try:
                self._handle(message.vessel_id, message.kind, message.payload)
            except Exception:
                log.exception("Rerun logging for vessel %s failed", message.vessel_id)

    def _open(self) -> None:
        import rerun as rr

        rec = rr.RecordingStream(APPLICATION_ID, recording_id=RECORDING_ID)
        bp = fleet_blueprint([])
        if self.mode == "save":
            self.dir.mkdir(parents=True, exist_ok=True)
            if self.path.exists():  # a previous run's recording is kept, out of the way
                stamp = time.strftime("%Y%m%dT%H%M%S", time.localtime(self.path.stat().st_mtime))
                previous = self.dir / "previous"
                previous.mkdir(exist_ok=True)
                self.path.replace(previous / f"{RECORDING_ID}-{stamp}.rrd")
                for old in sorted(previous.glob(f"{RECORDING_ID}-*.rrd"))[:-KEEP_PREVIOUS]:
                    old.unlink()
            rec.save(str(self.path), default_blueprint=bp)
        elif self.mode == "serve":
            self.server_url = rec.serve_grpc(grpc_port=self.grpc_port, default_blueprint=bp)
            log.info("Rerun gRPC server at %s (rerun --connect %s)", self.server_url, self.server_url)
        else:
            rec.connect_grpc(self.mode, default_blueprint=bp)
        rec.send_recording_name("asv-twin fleet")
        self._rec = rec

    def _handle(self, vessel_id: str, kind: RerunKind, payload: dict[str, Any]) -> None:
        kind = rerun_kind(kind)  # (before anything is logged)
        v = self._vessels.get(vessel_id)
        new = v is None
        if v is None:
            v = self._vessels[vessel_id] = _Vessel(vessel_id, len(self._vessels))
            self._log_styles(v)
        before = (v.origin, v.route, v.anchor)
        self._set_origin(v, Origin.from_dict(payload.get("origin")))
        self._log(v, kind, payload)
        if new or (v.origin, v.route, v.anchor) != before:  # what the layout depends on
            self._send_blueprint_if_changed()

    # --- origins ---------------------------------------------------------------------------------
    def _set_origin(self, v: _Vessel, origin: Origin | None) -> None:
        """A vessel's origin changed (or came, or went): move its frame on the map. Its path so far
        is in the old frame, so the NED map's is cleared (the chart's lat/lon stay right)."""
        if origin == v.origin:
            return
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        rec.set_time(TIMELINE, duration=v.last_t)
        if v.revisions:
            rec.log(f"map/{vid}/path", rr.Clear(recursive=True))
        if v.page and v.origin is not None and origin is not None:
            p = np.array(v.page)
            v.page = np.stack(reexpress(p[:, 0], p[:, 1], v.origin, origin), axis=1).tolist()
        else:
            v.page = []
        if origin is None and v.geo_logged:
            rec.log(f"geo/{vid}/route", rr.GeoLineStrings(lat_lon=[]), static=True)
            rec.log(f"geo/{vid}", rr.Clear(recursive=True))
            v.geo_logged = False
        v.origin = origin
        v.anchor = None
        if origin is not None and self._fleet_origin is None:
            self._fleet_origin = origin
        east, north_up = self._offset(v)
        rec.log(f"map/{vid}", rr.Transform3D(translation=[east, north_up, 0.0]), static=True)

    def _offset(self, v: _Vessel) -> np.ndarray:
        """Where the vessel's NED origin lies in the map's view coordinates: in the fleet's frame
        (the first origin seen; the NED frames' small rotation against each other is neglected),
        or at 0 for a vessel without an origin."""
        if v.origin is None or self._fleet_origin is None:
            return np.zeros(2)
        n, e = geodetic_to_ned(v.origin.lat_deg, v.origin.lon_deg, self._fleet_origin)
        return np.array([float(e), -float(n)])

    # --- the default layout ----------------------------------------------------------------------
    def _send_blueprint_if_changed(self) -> None:
        vessels = tuple(self._vessels)
        geo = any(v.origin is not None for v in self._vessels.values())
        view_pts, geo_pts = [], []
        for v in self._vessels.values():
            ne = (
                np.array(v.route.waypoints)
                if v.route is not None
                else (np.array([v.anchor]) if v.anchor is not None else np.zeros((0, 2)))
            )
            if len(ne):
                view_pts.append(ned_to_view(ne) + self._offset(v))
                if v.origin is not None:
                    geo_pts.append(np.array(latlon_list(ne, v.origin)))
        map_bounds = geo_box = None
        if view_pts:
            p = np.concatenate(view_pts)
            map_bounds = _box(p[:, 0], p[:, 1], margin=0.1, min_span=200.0)
        if geo and geo_pts:
            g = np.concatenate(geo_pts)
            geo_box = _box(g[:, 0], g[:, 1], margin=0.05, min_span=1e-3)
        key = (
            vessels,
            geo,
            None if map_bounds is None else tuple(round(b) for b in map_bounds),
            None if geo_box is None else tuple(round(b, 5) for b in geo_box),
        )
        if key == self._blueprint_key:
            return
        self._blueprint_key = key
        self._rec.send_blueprint(
            fleet_blueprint(vessels, geo, map_bounds, geo_box), make_active=True, make_default=True
        )

    # --- logging -----------------------------------------------------------------------------------
    def _log(self, v: _Vessel, kind: RerunKind, payload: dict[str, Any]) -> None:
        """A message of ``kind`` for vessel ``v``: its route or a revision."""
        match kind:
            case "route":
                self._log_route(v, payload)
            case "revision":
                self._log_revision(v, payload)
            case _:
                assert_never(kind)

    def _log_styles(self, v: _Vessel) -> None:
        """A new vessel's series: names and its colour (static, once)."""
        import rerun as rr

        rec, vid, color = self._rec, v.vessel_id, v.color
        rec.log(f"cte/{vid}", rr.SeriesLines(colors=[color], names=[vid], widths=[2.0]), static=True)
        shades = {
            "model_m": color,
            "with_disturbance_m": [(c + 255) // 2 for c in color],
            "reference_m": [150, 150, 150],
        }
        for key, label in PREDICTION_KEYS.items():
            style = rr.SeriesLines(
                colors=[shades[key]], names=[f"{vid} {label}"], widths=[2.0 if key == "model_m" else 1.5]
            )
            rec.log(f"prediction_error/{vid}/{key}", style, static=True)
        for axis, label in DISTURBANCE_AXES.items():
            rec.log(f"disturbance/{vid}/{axis}", rr.SeriesLines(names=[label]), static=True)
        for key, label in ENVIRONMENT_SERIES.items():
            rec.log(f"environment/{vid}/{key}", rr.SeriesLines(names=[label]), static=True)

    def _log_targets(self, v: _Vessel, targets: list[dict[str, Any]]) -> None:
        """The AIS targets the pass's prediction kept clear of (TargetShip dicts at the revision's
        t), red, named; none: the markers are emptied."""
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        if not targets and not v.targets_logged:
            return
        ne = np.array([t["position"] for t in targets], float).reshape(-1, 2)
        names = [str(t.get("name", "")) for t in targets]
        rec.log(
            f"map/{vid}/targets",
            rr.Points2D(ned_to_view(ne), radii=[_ui(4.0)], colors=[TARGET_COLOR], labels=names, show_labels=True),
        )
        if v.origin is not None:
            rec.log(
                f"geo/{vid}/targets",
                rr.GeoPoints(
                    lat_lon=latlon_list(ne, v.origin) if len(ne) else np.zeros((0, 2)),
                    colors=[TARGET_COLOR],
                    radii=[_ui(4.0)],
                ),
            )
        v.targets_logged = bool(targets)

    def _log_route(self, v: _Vessel, payload: dict[str, Any]) -> None:
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        v.route = Route.from_dict(payload)
        wps = np.array(v.route.waypoints)
        view = ned_to_view(wps)
        rec.log(f"map/{vid}/route", rr.LineStrips2D([view], colors=[ROUTE_COLOR], radii=[_ui(1.5)]), static=True)
        rec.log(f"map/{vid}/waypoints", rr.Points2D(view, radii=[_ui(3.5)], colors=[ROUTE_COLOR]), static=True)
        if v.origin is not None:
            rec.log(
                f"geo/{vid}/route",
                rr.GeoLineStrings(lat_lon=[latlon_list(wps, v.origin)], colors=[ROUTE_COLOR], radii=[_ui(1.5)]),
                static=True,
            )
            v.geo_logged = True

    def _log_revision(self, v: _Vessel, payload: dict[str, Any]) -> None:
        rec = self._rec
        body = payload["revision"]
        t = float(body.get("t_s") or 0.0)
        rec.set_time(TIMELINE, duration=t)
        v.last_t = t
        path = self._log_trail(v, np.asarray(payload.get("trail") or [], float).reshape(-1, 3))
        pred = payload.get("prediction")
        states = np.asarray(pred["states"], float).reshape(-1, 6) if pred is not None else np.zeros((0, 6))
        position = self._log_vessel(v, states, path)
        self._log_targets(v, payload.get("targets") or [])
        self._log_series(v, body)
        self._log_environment(v, body.get("environment"), position)
        self._log_event(v, body, payload.get("revision_number"))

    def _log_trail(self, v: _Vessel, trail: np.ndarray) -> np.ndarray:
        """The cross-track error of the trail ([t, x, y] rows) and the path's current page; the
        page's points (NED), the newest last."""
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        trail = trail[np.isfinite(trail).all(axis=1)]
        if len(trail) and v.route is not None:
            rec.send_columns(
                f"cte/{vid}",
                indexes=[rr.TimeColumn(TIMELINE, duration=trail[:, 0])],
                columns=rr.Scalars.columns(scalars=cross_track_errors(v.route, trail[:, 1:3])),
            )
        slot = (v.revisions // PATH_PAGE) % PATH_SLOTS
        if v.revisions % PATH_PAGE == 0:  # a new page starts where the last one ended
            v.page = v.page[-1:]
        v.revisions += 1
        v.page.extend(trail[:, 1:3].tolist())
        if v.anchor is None and v.page:
            v.anchor = tuple(v.page[0])
        path = np.array(v.page).reshape(-1, 2)
        if len(trail):
            rec.log(f"map/{vid}/path/{slot}", rr.LineStrips2D([ned_to_view(path)], colors=[v.color], radii=[_ui(2.0)]))
            if v.origin is not None:
                rec.log(
                    f"geo/{vid}/path/{slot}",
                    rr.GeoLineStrings(lat_lon=[latlon_list(path, v.origin)], colors=[v.color], radii=[_ui(2.0)]),
                )
        return path

    def _log_vessel(self, v: _Vessel, states: np.ndarray, path: np.ndarray) -> np.ndarray | None:
        """The vessel's marker and heading (at the prediction's first state, else the path's
        end) and the predicted trajectory ``states`` (N+1, 6), on both maps; where the marker is
        (NED), or None."""
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        position = states[0, :2] if len(states) else (path[-1] if len(path) else None)
        if position is not None:
            pos = ned_to_view([position])
            rec.log(
                f"map/{vid}/vessel",
                rr.Points2D(pos, radii=[_ui(5.0)], colors=[v.color], labels=[vid], show_labels=True),
            )
        if len(states):
            psi = states[0, 2]
            bow = [[25.0 * math.sin(psi), -25.0 * math.cos(psi)]]  # 25 m along the heading, in the view frame
            rec.log(
                f"map/{vid}/vessel/heading", rr.Arrows2D(origins=pos, vectors=bow, colors=[v.color], radii=[_ui(1.5)])
            )
            rec.log(
                f"map/{vid}/prediction",
                rr.LineStrips2D(
                    [ned_to_view(states[:, :2])], colors=[PREDICTION_COLOR], radii=[_ui(2.5)], draw_order=40.0
                ),
            )  # over the marker
        if v.origin is not None:
            if position is not None:
                rec.log(
                    f"geo/{vid}/vessel",
                    rr.GeoPoints(lat_lon=latlon_list([position], v.origin), colors=[v.color], radii=[_ui(5.0)]),
                )
            if len(states):
                rec.log(
                    f"geo/{vid}/prediction",
                    rr.GeoLineStrings(
                        lat_lon=[latlon_list(states[:, :2], v.origin)], colors=[PREDICTION_COLOR], radii=[_ui(2.5)]
                    ),
                )
            v.geo_logged = True
        return position

    def _log_environment(self, v: _Vessel, env: dict[str, Any] | None, position: np.ndarray | None) -> None:
        """The revision's environment (``Environment.to_dict()``): the current (north, east) and
        the true wind's speed as time series, and both as arrows from the vessel's marker on the
        NED map, where the water and the air go (module docstring); none for a revision without
        one."""
        import rerun as rr

        if not env:
            return
        rec, vid = self._rec, v.vessel_id
        current = env.get("current") or {}
        north, east = float(current.get("north_mps", 0.0)), float(current.get("east_mps", 0.0))
        wind = env.get("wind")
        rec.log(f"environment/{vid}/current/north_mps", rr.Scalars(north))
        rec.log(f"environment/{vid}/current/east_mps", rr.Scalars(east))
        air = None  # the air's velocity over ground (toward), m/s NED
        if wind is not None:
            speed, source = float(wind["speed_mps"]), float(wind["from_rad"])
            rec.log(f"environment/{vid}/wind/speed_mps", rr.Scalars(speed))
            air = [-speed * math.cos(source), -speed * math.sin(source)]
        if position is None:
            return
        for name, velocity, scale, color in (
            ("current", [north, east], CURRENT_ARROW_M_PER_MPS, CURRENT_COLOR),
            ("wind", air, WIND_ARROW_M_PER_MPS, WIND_COLOR),
        ):
            if velocity is None or math.hypot(*velocity) == 0.0:  # no arrow (an empty one: the last one goes)
                vectors, origins = np.zeros((0, 2)), np.zeros((0, 2))
            else:
                vectors, origins = ned_to_view([[scale * velocity[0], scale * velocity[1]]]), ned_to_view([position])
            rec.log(
                f"map/{vid}/vessel/{name}",
                rr.Arrows2D(origins=origins, vectors=vectors, colors=[color], radii=[_ui(1.5)], draw_order=25.0),
            )  # over the path, under the marker

    def _log_series(self, v: _Vessel, body: dict[str, Any]) -> None:
        """The revision's parameters (relative to the first logged), prediction errors (m) and
        disturbance estimate (N, N m) as time series."""
        import rerun as rr

        rec, vid = self._rec, v.vessel_id
        params = np.array([body["params"][n] for n in PARAM_NAMES], float)
        if v.first_params is None:
            v.first_params = params
        for name, value, ref in zip(PARAM_NAMES, params, v.first_params, strict=True):
            if ref != 0.0:
                rec.log(f"params/{vid}/{name}", rr.Scalars(float(value / ref)))
        err = body.get("prediction_error") or {}
        for key in PREDICTION_KEYS:
            if err.get(key) is not None:
                rec.log(f"prediction_error/{vid}/{key}", rr.Scalars(float(err[key])))
        for axis, value in zip(DISTURBANCE_AXES, body.get("disturbance_estimate") or [], strict=False):
            rec.log(f"disturbance/{vid}/{axis}", rr.Scalars(float(value)))

    def _log_event(self, v: _Vessel, body: dict[str, Any], number: int | None) -> None:
        """A text event when the model's source or the drift flag changes."""
        import rerun as rr

        vid = v.vessel_id
        event = (body.get("estimator"), bool(body.get("drift_detected")))
        if event != v.last_event:
            if v.last_event is None:
                text = f"{vid}: revision {number}, model from {event[0]}"
            elif event[1] != v.last_event[1]:
                text = f"{vid}: revision {number}: " + ("DRIFT detected" if event[1] else "drift cleared")
            else:
                text = f"{vid}: revision {number}: new model from {event[0]}"
            self._rec.log(f"events/{vid}", rr.TextLog(text, level="WARN" if event[1] else "INFO"))
            v.last_event = event


def _box(a: np.ndarray, b: np.ndarray, margin: float, min_span: float) -> tuple[float, float, float, float]:
    """(a_min, a_max, b_min, b_max) with a relative margin, each span at least ``min_span``."""
    out: list[float] = []
    for c in (a, b):
        lo, hi = float(np.min(c)), float(np.max(c))
        pad = max((hi - lo) * margin, (min_span - (hi - lo)) / 2.0, 0.0)
        out += [lo - pad, hi + pad]
    return out[0], out[1], out[2], out[3]
