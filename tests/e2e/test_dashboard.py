"""The fleet dashboard: one Rerun recording for the fleet (service.views.rerun), its default layout
(service.views.rerun_layout), and, in a real headless Chromium, the web viewer drawing our data from a
running service (the browser, the viewer and the check are clients.dashboard_browser's, which
benchmarks/dashboard.py also makes the README's screenshot with).

The browser test needs Chromium (``apt-get install -y chromium``; or ``ASV_TWIN_CHROMIUM``). Without
it the test is skipped, unless ``CI`` or ``ASV_TWIN_REQUIRE_BROWSER`` is set (1/true): then it fails.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
import pytest

from clients.dashboard_browser import (
    HeadlessChromium,
    Palette,
    WebViewer,
    check_dashboard,
    chromium_binary,
    demo_fleet,
    screenshot_when_rendered,
    serve_env,
)
from service.views.prometheus import Metrics
from service.views.rerun import CURRENT_ARROW_M_PER_MPS, WIND_ARROW_M_PER_MPS, RerunSink, cross_track_errors
from service.views.rerun_layout import PREDICTION_COLOR, ROUTE_COLOR, fleet_blueprint, vessel_color
from tests.support import wait_until
from twin_core.guidance import LOSGuidance, Route
from twin_core.vessel import PARAM_NAMES


# --- the layout -----------------------------------------------------------------------------------
def _views(node: Any) -> list[tuple[str, str, str]]:
    """(class, origin, name) of every view under a blueprint container, depth first."""
    if hasattr(node, "root_container"):
        node = node.root_container
    if hasattr(node, "contents") and hasattr(node, "kind"):  # a container
        return [v for child in node.contents for v in _views(child)]
    return [(type(node).__name__, "/" + str(node.origin).strip("/"), str(node.name))]


def test_the_layout_has_a_chart_only_with_origins_and_a_tab_per_vessel():
    offline = _views(fleet_blueprint(["a", "b"], geo=False))
    assert [v for v in offline if v[0] == "MapView"] == []
    assert ("Spatial2DView", "/map", "NED map [m] (east right, north up)") in offline
    with_geo = _views(
        fleet_blueprint(["a", "b"], geo=True, map_bounds=(0, 500, -400, 0), geo_box=(63.4, 63.41, 10.3, 10.32))
    )
    kinds = [v[0] for v in with_geo]
    assert kinds.count("MapView") == 1 and kinds.count("Spatial2DView") == 1  # the NED map stays (offline)
    origins = {v[1] for v in with_geo}
    assert {"/geo", "/map", "/cte", "/prediction_error", "/events"} <= origins
    for vid in ("a", "b"):
        assert {f"/params/{vid}", f"/disturbance/{vid}", f"/prediction_error/{vid}"} <= origins
        assert {f"/environment/{vid}/current", f"/environment/{vid}/wind"} <= origins
    assert len(_views(fleet_blueprint([]))) >= 3  # a layout before any vessel, too


def test_cross_track_error_is_guidance_s_from_the_nearest_leg():
    route = Route(((0.0, 0.0), (100.0, 0.0), (100.0, 100.0)), (5.0, 5.0))
    # north along leg 0, 7 m east of it (starboard: +); then 4 m west of leg 1 (which heads east:
    # north of it is port: -)
    pts = np.array([[10.0, 7.0], [60.0, 7.0], [104.0, 50.0], [96.0, 80.0]])
    cte = cross_track_errors(route, pts)
    np.testing.assert_allclose(cte, [7.0, 7.0, -4.0, 4.0], atol=1e-9)
    # the same as the LOS guidance's on the leg it is on
    g = LOSGuidance(route)
    assert math.isclose(g.update([60.0, 7.0, 0.0, 5.0, 0.0, 0.0]).cte_m, cte[1])


# --- the sink, against a recording that records the calls ----------------------------------------------
class _Recording:
    def __init__(self) -> None:
        self.logged: list[tuple[str, str, bool]] = []
        self.values: dict[str, Any] = {}
        self.columns: dict[str, tuple[np.ndarray, Any]] = {}
        self.blueprints = 0

    def set_time(self, *args: Any, **kw: Any) -> None:
        pass

    def log(self, path: str, archetype: Any, static: bool = False) -> None:
        self.logged.append((path, type(archetype).__name__, static))
        self.values[path] = archetype

    def send_columns(self, path: str, indexes: Any, columns: Any) -> None:
        self.columns[path] = (indexes, columns)
        self.logged.append((path, "columns", False))

    def send_blueprint(self, bp: Any, **kw: Any) -> None:
        self.blueprints += 1


def _revision(t: float, trail: np.ndarray, origin: dict | None, n: int) -> dict[str, Any]:
    body = {
        "t_s": t,
        "params": {p: 1.0 + 0.01 * n for p in PARAM_NAMES},
        "estimator": "nominal",
        "prediction_error": {"model_m": 1.0, "with_disturbance_m": 0.8, "reference_m": None},
        "disturbance_estimate": [10.0, 0.0, 1.0],
        "drift_detected": n >= 3,
        # a current of 0.2 m/s toward east; a 10 m/s true wind from north, then (n = 3) none known
        "environment": {
            "current": {"north_mps": 0.0, "east_mps": 0.2, "std_mps": 0.05},
            "wind": {"speed_mps": 10.0, "from_rad": 0.0} if n < 3 else None,
            "wind_coefficients": {},
            "bias_force": [0.0, 0.0, 0.0],
        },
    }
    x, y = trail[-1, 1], trail[-1, 2]
    states = [[x + 5.0 * k, y, 0.0, 5.0, 0.0, 0.0] for k in range(11)]
    return {
        "revision": body,
        "revision_number": n,
        "trail": trail.tolist(),
        "origin": origin,
        "prediction": {"t": list(range(11)), "states": states},
    }


def test_the_sink_logs_the_whole_fleet_into_one_recording(tmp_path):
    sink = RerunSink("off", tmp_path, Metrics())
    sink._rec = rec = _Recording()
    origin = {"lat": 63.44, "lon": 10.38}
    route = {"waypoints": [[0.0, 0.0], [500.0, 0.0]], "speeds": [5.0]}
    sink._handle("a", "route", {**route, "origin": origin})
    sink._handle("b", "route", route)  # no "origin" key (before the contract): no origin
    assert rec.blueprints == 2  # a vessel came, and another
    assert sink._blueprint_key[:2] == (("a", "b"), True)
    for n in range(1, 4):
        t = 10.0 * n
        trail = np.array([[t - 10 + k, 5.0 * (t - 10 + k), 3.0] for k in range(10)])
        ships = [{"name": "257000001", "position": [200.0, 40.0], "velocity": [0.0, -2.0], "length_m": 20.0}]
        sink._handle("a", "revision", {**_revision(t, trail, origin, n), "targets": ships if n < 3 else []})
        sink._handle("b", "revision", _revision(t, trail, None, n))
    assert rec.blueprints == 2  # nothing about the layout changed
    paths = {p for p, _kind, _static in rec.logged}
    for vid in ("a", "b"):
        assert {
            f"map/{vid}/route",
            f"map/{vid}/path/0",
            f"map/{vid}/vessel",
            f"map/{vid}/prediction",
            f"cte/{vid}",
            f"params/{vid}/d_l_u",
            f"prediction_error/{vid}/model_m",
            f"disturbance/{vid}/x_n",
            f"events/{vid}",
        } <= paths, vid
    assert {"geo/a/route", "geo/a/path/0", "geo/a/vessel", "geo/a/prediction"} <= paths
    assert not any(p.startswith("geo/b") for p in paths)
    # AIS targets on both maps while there are any, then emptied; "b" never had one
    assert [k for p, k, _ in rec.logged if p == "map/a/targets"] == ["Points2D"] * 3
    assert [k for p, k, _ in rec.logged if p == "geo/a/targets"] == ["GeoPoints"] * 3
    assert "map/b/targets" not in paths
    assert "prediction_error/a/reference_m" not in {p for p, k, _ in rec.logged if k == "Scalars"}  # None: not logged
    _the_environment_is_drawn_at_the_vessel(rec)
    # the cross-track error of every trail point: 3 m east of a route that heads north
    _idx, cols = rec.columns["cte/a"]
    (column,) = list(cols)
    values = np.array(column.as_arrow_array().to_pylist(), float).ravel()
    assert len(values) == 10 and np.allclose(values, 3.0)  # (the last trail)
    # events: the first revision, then drift
    assert sum(1 for p, k, _ in rec.logged if p == "events/a") == 2

    # a second origin for "a", 1 km north: its frame moves on the map, its old NED path is cleared
    sink._handle("a", "route", {**route, "origin": {"lat": 63.44 + 1000.0 / 111_400.0, "lon": 10.38}})
    transform = rec.values["map/a"]
    tx, ty, _tz = transform.translation.as_arrow_array().to_pylist()[0]
    assert abs(tx) < 1.0 and -1005.0 < ty < -995.0  # north is up: view y = -north
    assert ("map/a/path", "Clear", False) in rec.logged
    assert rec.blueprints == 3  # the map's bounds moved


def _the_environment_is_drawn_at_the_vessel(rec: _Recording) -> None:
    """The current and the true wind as series on each revision (the wind while known) and as arrows
    from the vessel's marker, pointing where the water and the air go, at their scales."""
    scalars = [p for p, k, _ in rec.logged if k == "Scalars"]
    assert (
        scalars.count("environment/a/current/east_mps") == 3 and scalars.count("environment/b/current/north_mps") == 3
    )
    assert scalars.count("environment/a/wind/speed_mps") == 2  # the third revision knows no wind
    assert [k for p, k, _ in rec.logged if p == "map/a/vessel/wind"] == ["Arrows2D"] * 3
    marker = rec.values["map/a/vessel"].positions.as_arrow_array().to_pylist()[0]
    current = rec.values["map/a/vessel/current"]
    assert current.origins.as_arrow_array().to_pylist() == [marker]
    assert current.vectors.as_arrow_array().to_pylist() == [[0.2 * CURRENT_ARROW_M_PER_MPS, 0.0]]  # east: right
    assert len(rec.values["map/a/vessel/wind"].vectors.as_arrow_array()) == 0  # no wind known now: no arrow


def test_a_wind_arrow_points_downwind(tmp_path):
    sink = RerunSink("off", tmp_path, Metrics())
    sink._rec = rec = _Recording()
    revision = _revision(10.0, np.array([[k, 5.0 * k, 3.0] for k in range(10)]), None, 1)
    sink._handle("a", "revision", revision)
    wind = rec.values["map/a/vessel/wind"].vectors.as_arrow_array().to_pylist()
    assert np.allclose(wind, [[0.0, 10.0 * WIND_ARROW_M_PER_MPS]])  # from north: toward south, down in the view


def test_an_unknown_kind_fails_clearly_before_anything_is_logged(tmp_path):
    sink = RerunSink("off", tmp_path, Metrics())
    sink._rec = rec = _Recording()
    for call in (sink.submit, sink._handle):
        with pytest.raises(ValueError, match="unknown Rerun message kind 'styles': one of route, revision"):
            call("a", "styles", {})
    assert not sink._vessels and not rec.logged


def test_save_mode_writes_one_fleet_file_and_keeps_the_previous(tmp_path):
    for _ in range(2):
        sink = RerunSink("save", tmp_path, Metrics())
        sink.submit("a", "route", {"waypoints": [[0.0, 0.0], [500.0, 0.0]], "speeds": [5.0], "origin": None})
        sink.close()
    rerun_dir = tmp_path / "rerun"
    assert [p.name for p in rerun_dir.glob("*.rrd")] == ["fleet.rrd"]
    assert len(list((rerun_dir / "previous").glob("fleet-*.rrd"))) == 1


# --- in a browser -------------------------------------------------------------------------------------
def _chromium_or_skip() -> str:
    binary = chromium_binary()
    if binary is not None:
        return binary
    required = [k for k in ("CI", "ASV_TWIN_REQUIRE_BROWSER") if os.environ.get(k, "").lower() in ("1", "true", "yes")]
    message = (
        "no Chromium for the dashboard's browser test: apt-get install -y chromium "
        "(or set ASV_TWIN_CHROMIUM to a Chromium/Chrome binary)"
    )
    if required:
        pytest.fail(f"{message}; it is required here ({', '.join(required)} is set)")
    pytest.skip(message)


@pytest.mark.slow
def test_the_web_viewer_draws_the_fleet_from_a_running_service(tmp_path, service_factory):
    """A service with ASV_TWIN_RERUN=serve and two vessels (one with an origin) sailing through it;
    Rerun's web viewer on loopback, in headless Chromium: the screenshot shows the routes' amber on
    the map and each vessel's colour on the map and in the plots. The same viewer pointed at a
    server with nothing in it does not pass the check (it is our data that shows, not the viewer's UI)."""
    from clients.fleet import sail_fleet
    from clients.local_service import free_port
    from clients.service_client import ServiceClient

    binary = _chromium_or_skip()
    grpc_port = free_port()
    vessels = demo_fleet(2, with_origin=1)
    colors = Palette(ROUTE_COLOR, PREDICTION_COLOR, [vessel_color(i) for i in range(len(vessels))])
    started = time.monotonic()
    svc = service_factory(env=serve_env(grpc_port))
    fleet = sail_fleet(svc.url, svc.admin_token, vessels, 40.0, speedup=0.0, follow_twin=False)
    assert [fv.error for fv in fleet] == [None, None]
    with ServiceClient(svc.url, svc.admin_token) as admin:
        wait_until(
            lambda: min(admin.get_twin(v)["t_s"] or 0.0 for v, _ in vessels) >= 39.0,
            60,
            "revisions of the whole run",
            step_s=0.5,
        )
        assert all(admin.get_twin(v)["revision"] >= 3 for v, _ in vessels)
    sailed = time.monotonic()
    with HeadlessChromium(binary) as chromium:
        with WebViewer(f"rerun+http://127.0.0.1:{free_port()}/proxy") as empty:  # a server nobody serves
            empty_png, empty_check, _ = screenshot_when_rendered(
                chromium, empty.url, colors, timeout_s=60, accept=lambda c: c.distinct_colors >= 200
            )
            time.sleep(3.0)
            empty_check = check_dashboard(chromium.screenshot(), colors)
        (tmp_path / "empty.png").write_bytes(empty_png)
        assert not empty_check.ok() and empty_check.route_px_map == 0, empty_check

        with WebViewer(f"rerun+http://127.0.0.1:{grpc_port}/proxy") as viewer:
            try:
                png, check, seen = screenshot_when_rendered(chromium, viewer.url, colors, timeout_s=120)
            except TimeoutError as exc:
                (tmp_path / "dashboard.png").write_bytes(exc.png)  # type: ignore[attr-defined]
                raise AssertionError(f"{exc} (screenshot: {tmp_path / 'dashboard.png'})") from exc
    (tmp_path / "dashboard.png").write_bytes(png)
    print(f"sailed in {sailed - started:.1f} s; the viewer showed the fleet after {seen:.1f} s: {check}")
    assert check.ok(), check
