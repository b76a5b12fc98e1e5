"""The default Rerun layout of the fleet recording (rerun-sdk 0.41 blueprints): what a user sees on
opening the viewer or ``fleet.rrd``, before arranging anything. :mod:`service.views.rerun` logs the
entities and sends this blueprint again whenever the fleet it describes changes.

Layout (maps left, plots right; the time panel follows the newest data on ``vessel_time``)::

    +--------------------------------+--------------------------------------------+
    | chart (lat/lon, a MapView):    | cross-track error [m]     one line per     |
    |   only once a vessel has an    +--------------------------------------------+
    |   origin                       | 30 s prediction error [m]  vessel          |
    +--------------------------------+--------------------------------------------+
    | NED map [m], east right,       | [vessel-1] [vessel-2] ...  a tab per vessel|
    |   north up                     |   parameter estimate / first value         |
    |                                |   disturbance estimate [N, N m]            |
    +--------------------------------+   30 s prediction error [m] (all three)    |
    | events (new model, drift)      |   current [m/s] (N, E) | true wind [m/s]   |
    +--------------------------------+--------------------------------------------+

Both maps draw each vessel's route (amber), recent path and marker (the vessel's colour) and the
predicted horizon (green); the NED map also draws, at each vessel, the twin's current (cyan) and
true wind (grey) as arrows pointing where the water and the air go (scales in
:mod:`service.views.rerun`).

The two fleet plots carry one quantity per vessel (a line each, in the vessel's colour, the same
as its path and marker on the maps): with 2-10 vessels that is 2-10 lines, which read well and
show at a glance which vessel is off its route or whose twin predicts badly. The per-vessel
quantities are too many to share a plot (14 parameters, 3 disturbance axes, 3 prediction errors,
2 current components and the wind: up to 230 lines for 10 vessels), so they get a tab per vessel.

The chart needs map tiles from the internet; offline it draws the geo entities on a blank
background, so the NED map stays in the layout as well: the dashboard is never empty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: the colours of the vessels, in the order they appear (path, marker and plot lines); none is
#: close to the route's amber or the predicted horizon's green
VESSEL_COLORS: tuple[tuple[int, int, int], ...] = (
    (30, 90, 220),
    (215, 40, 60),
    (150, 60, 200),
    (20, 150, 190),
    (120, 80, 40),
    (220, 60, 170),
    (70, 70, 70),
    (0, 110, 100),
    (110, 140, 255),
    (170, 20, 110),
)
ROUTE_COLOR = (230, 180, 40)
PREDICTION_COLOR = (40, 200, 90)
TARGET_COLOR = (220, 40, 40)  # AIS targets
CURRENT_COLOR = (0, 200, 255)  # the twin's current, an arrow at the vessel
WIND_COLOR = (160, 160, 160)  # the true wind, an arrow at the vessel

#: the panel size the chart's zoom is chosen for (points; the left column of a 1600 x 1000 window)
CHART_PANEL = (900.0, 330.0)


def vessel_color(index: int) -> tuple[int, int, int]:
    """The RGB colour of the ``index``-th vessel of the recording (the palette repeats)."""
    return VESSEL_COLORS[index % len(VESSEL_COLORS)]


def chart_zoom(
    lat_range: tuple[float, float], lon_range: tuple[float, float], panel: tuple[float, float] = CHART_PANEL
) -> float:
    """The web-Mercator zoom level at which the lat/lon box fits the panel (with a margin)."""
    lon_span = max(lon_range[1] - lon_range[0], 1e-6)

    def merc(lat: float) -> float:
        lat = max(min(lat, 85.0), -85.0)
        return math.log(math.tan(math.pi / 4 + math.radians(lat) / 2))

    y_span = max(merc(lat_range[1]) - merc(lat_range[0]), 1e-8)
    zx = math.log2(360.0 * panel[0] / (256.0 * lon_span))
    zy = math.log2(2.0 * math.pi * panel[1] / (256.0 * y_span))
    return float(max(min(zx, zy, 19.0) - 0.5, 1.0))


def fleet_blueprint(
    vessels: Sequence[str],
    geo: bool = False,
    map_bounds: tuple[float, float, float, float] | None = None,
    geo_box: tuple[float, float, float, float] | None = None,
):
    """The default blueprint for a fleet of ``vessels`` (ids, in the order of their colours).

    ``geo``: some vessel has an origin (the ``geo/`` entities exist: a chart above the NED map).
    ``map_bounds``: (x_min, x_max, y_min, y_max) of the NED map in view coordinates (east, -north);
    ``geo_box``: (lat_min, lat_max, lon_min, lon_max) for the chart's zoom. Without them the viewer
    fits the data itself."""
    import rerun.blueprint as rrb
    from rerun.blueprint.components import TextLogColumn

    vessels = list(vessels)
    ned_map = rrb.Spatial2DView(
        origin="map",
        name="NED map [m] (east right, north up)",
        visual_bounds=(
            rrb.VisualBounds2D(x_range=map_bounds[0:2], y_range=map_bounds[2:4]) if map_bounds is not None else None
        ),
    )
    events = rrb.TextLogView(
        origin="events",
        name="events",
        columns=rrb.TextLogColumns(
            text_log_columns=[
                TextLogColumn("LogLevel"),
                TextLogColumn("Body"),
                TextLogColumn("EntityPath", visible=False),
            ]
        ),
    )
    if geo:
        zoom = chart_zoom(geo_box[0:2], geo_box[2:4]) if geo_box is not None else None
        chart = rrb.MapView(origin="geo", name="chart (lat/lon)", zoom=zoom)
        left = rrb.Vertical(chart, ned_map, events, row_shares=[5, 5, 2])
    else:
        left = rrb.Vertical(ned_map, events, row_shares=[10, 2])

    cte = rrb.TimeSeriesView(origin="cte", name="cross-track error [m]", axis_x=_whole_timeline())
    if vessels:
        prediction = rrb.TimeSeriesView(
            origin="prediction_error",
            name="30 s prediction error, twin model [m]",
            contents=[f"+ /prediction_error/{v}/model_m" for v in vessels],
            axis_x=_whole_timeline(),
        )
        tabs = rrb.Tabs(
            *[
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin=f"params/{v}", name=f"{v}: parameter estimate / first value", axis_x=_whole_timeline()
                    ),
                    rrb.TimeSeriesView(
                        origin=f"disturbance/{v}", name=f"{v}: disturbance estimate [N, N m]", axis_x=_whole_timeline()
                    ),
                    rrb.TimeSeriesView(
                        origin=f"prediction_error/{v}", name=f"{v}: 30 s prediction error [m]", axis_x=_whole_timeline()
                    ),
                    _environment_row(v),
                    name=v,
                )
                for v in vessels
            ],
            active_tab=0,
        )
        right = rrb.Vertical(cte, prediction, tabs, row_shares=[2, 2, 5])
    else:
        prediction = rrb.TimeSeriesView(
            origin="prediction_error", name="30 s prediction error [m]", axis_x=_whole_timeline()
        )
        right = rrb.Vertical(cte, prediction)
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline="vessel_time", play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def _environment_row(v: str):
    """The vessel's environment, side by side: the current (toward north, east) and the true wind's speed."""
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.TimeSeriesView(
            origin=f"environment/{v}/current",
            name=f"{v}: current [m/s]",
            axis_x=_whole_timeline(),
        ),
        rrb.TimeSeriesView(origin=f"environment/{v}/wind", name=f"{v}: true wind [m/s]", axis_x=_whole_timeline()),
    )


def _whole_timeline():
    """The time axis of a plot: all of the timeline (not a window that scrolls with the cursor)."""
    import rerun.blueprint as rrb

    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeAxis(view_range=whole)
