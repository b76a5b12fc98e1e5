"""Rerun recordings (rerun-sdk 0.41): map entities in the NED plane and scalar time series.

Map convention: Rerun's 2D views draw +x to the right and +y downward, so a NED point
(north x, east y) is logged as ``[east, -north]``: east to the right, north up.
Time: timeline ``time`` as a duration in seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.colav import CircleObstacle, PolygonObstacle
from twin_core.scenarios import Scenario
from twin_core.simulation import Episode

TIMELINE = "time"


def ned_to_view(points_ne: np.ndarray | Sequence[Vector]) -> np.ndarray:
    """NED (north, east) points to Rerun 2D view coordinates (east right, north up)."""
    p = np.asarray(points_ne, dtype=float).reshape(-1, 2)
    return np.stack([p[:, 1], -p[:, 0]], axis=1)


def default_blueprint(map_origin: str = "map", series_origin: str = "series") -> Any:
    """Map on the left, the time series stacked on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin=map_origin, name="map (east right, north up)"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"{series_origin}/cte", name="cross-track error [m]"),
                rrb.TimeSeriesView(origin=f"{series_origin}/heading", name="heading [deg]"),
                rrb.TimeSeriesView(origin=f"{series_origin}/surge", name="surge [m/s]"),
                rrb.TimeSeriesView(origin=f"{series_origin}/disturbance", name="disturbance estimate vs true"),
                rrb.TimeSeriesView(origin=f"{series_origin}/solver", name="NMPC solve [ms]"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def log_static_scene(rec: Any, scenario: Scenario, map_origin: str = "map") -> None:
    """Route, waypoints and static obstacles, logged once as static data."""
    import rerun as rr

    wps = ned_to_view(scenario.route.waypoints)
    rr.log(
        f"{map_origin}/route", rr.LineStrips2D([wps], colors=[[230, 180, 40]], radii=[1.0]), static=True, recording=rec
    )
    rr.log(
        f"{map_origin}/waypoints",
        rr.Points2D(wps, radii=[4.0], colors=[[230, 180, 40]], labels=[f"WP{i}" for i in range(len(wps))]),
        static=True,
        recording=rec,
    )
    for i, obstacle in enumerate(scenario.statics):
        if isinstance(obstacle, PolygonObstacle):
            v = ned_to_view([*obstacle.vertices_ne, obstacle.vertices_ne[0]])
            rr.log(
                f"{map_origin}/obstacles/{i}",
                rr.LineStrips2D([v], colors=[[160, 120, 60]], radii=[1.5]),
                static=True,
                recording=rec,
            )
        elif isinstance(obstacle, CircleObstacle):
            rr.log(
                f"{map_origin}/obstacles/{i}",
                rr.Points2D(ned_to_view([obstacle.center_ne]), radii=[obstacle.radius_m], colors=[[160, 120, 60, 160]]),
                static=True,
                recording=rec,
            )


def write_episode_rrd(episode: Episode, path: str | Path, application_id: str = "asv-twin") -> Path:
    """A Rerun recording of one episode: map (route, obstacles, path, vessel, horizon, targets) + series."""
    import rerun as rr

    out = Path(path)
    sc = episode.scenario
    rec = rr.RecordingStream(application_id, recording_id=f"{sc.name}-{sc.seed}")
    rec.save(str(out), default_blueprint=default_blueprint())
    log_static_scene(rec, sc)
    rr.log(
        "map/path",
        rr.LineStrips2D([ned_to_view(episode.states[:, :2])], colors=[[20, 20, 20]], radii=[0.6]),
        static=True,
        recording=rec,
    )

    n = len(episode.t_s)
    for k in range(n + 1):
        t = (
            float(episode.t_s[k])
            if k < n
            else float(episode.t_s[-1] + (episode.t_s[1] - episode.t_s[0] if n > 1 else 1.0))
        )
        rec.set_time(TIMELINE, duration=t)
        s = episode.states[k]
        pos = ned_to_view([s[:2]])
        heading = np.array([[np.sin(s[2]), -np.cos(s[2])]]) * 12.0  # 12 m arrow along the bow, view frame
        rr.log("map/vessel", rr.Points2D(pos, radii=[3.0], colors=[[30, 90, 220]]), recording=rec)
        rr.log("map/vessel/heading", rr.Arrows2D(origins=pos, vectors=heading, colors=[[30, 90, 220]]), recording=rec)
        if episode.predictions is not None and k < n:
            rr.log(
                "map/prediction",
                rr.LineStrips2D([ned_to_view(episode.predictions[k][:, :2])], colors=[[40, 200, 90]], radii=[0.8]),
                recording=rec,
            )
        if episode.target_positions.size:
            rr.log(
                "map/targets",
                rr.Points2D(ned_to_view(episode.target_positions[k]), radii=[5.0], colors=[[220, 40, 40]]),
                recording=rec,
            )

    times = rr.TimeColumn(TIMELINE, duration=episode.t_s)
    psi, psi_des = episode.headings_unwrapped_rad()
    series = {
        "series/cte/cte_m": episode.cte_m,
        "series/heading/psi_deg": np.degrees(psi),
        "series/heading/psi_des_deg": np.degrees(psi_des),
        "series/surge/u_mps": episode.states[:-1, 3],
        "series/surge/u_des_mps": episode.u_des_mps,
        "series/disturbance/d_hat_x_n": episode.d_hat[:, 0],
        "series/disturbance/d_true_x_n": episode.d_true[:, 0],
        "series/disturbance/d_hat_y_n": episode.d_hat[:, 1],
        "series/disturbance/d_true_y_n": episode.d_true[:, 1],
        "series/disturbance/d_hat_n_nm": episode.d_hat[:, 2],
        "series/disturbance/d_true_n_nm": episode.d_true[:, 2],
        "series/solver/solve_ms": episode.solve_ms,
    }
    for entity, values in series.items():
        rr.send_columns(
            entity, indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)), recording=rec
        )
    rec.flush()
    rec.disconnect()
    return out
