import math

import pytest

from twin_core.guidance import LOSConfig, LOSGuidance, Route, cross_track


def test_cross_track_sign_convention():
    # northbound leg: a point to the east (starboard side) has a positive cross-track error
    s, e = cross_track((50.0, 10.0), (0.0, 0.0), (100.0, 0.0))
    assert (s, e) == pytest.approx((50.0, 10.0))
    s, e = cross_track((50.0, -4.0), (0.0, 0.0), (100.0, 0.0))
    assert e == pytest.approx(-4.0)


def test_los_steers_back_to_the_path():
    route = Route(((0.0, 0.0), (1000.0, 0.0)), (5.0,))
    g = LOSGuidance(route, LOSConfig(lookahead_m=40.0, crab_compensation=False))
    on = g.update([100.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    assert on.psi_des_rad == pytest.approx(0.0) and on.u_des_mps == 5.0
    right = g.update([100.0, 40.0, 0.0, 5.0, 0.0, 0.0])
    assert right.cte_m == pytest.approx(40.0)
    assert right.psi_des_rad == pytest.approx(-math.pi / 4)  # atan(40/40) back toward the path


def test_waypoint_reached_passed_and_goal():
    route = Route(((0.0, 0.0), (100.0, 0.0), (100.0, 100.0)), (4.0, 3.0))
    g = LOSGuidance(route, LOSConfig(acceptance_radius_m=10.0))
    out = g.update([95.0, 2.0, 0.0, 4.0, 0.0, 0.0])
    assert [(e.kind, e.waypoint_index) for e in out.events] == [("reached", 1)]
    assert out.leg_index == 1 and out.u_des_mps == 3.0 and not out.finished
    # beyond the last waypoint, 30 m off it: passed, not reached, and the episode is finished
    out = g.update([130.0, 105.0, 1.57, 3.0, 0.0, 0.0])
    assert [(e.kind, e.waypoint_index) for e in out.events] == [("passed", 2)]
    assert out.finished and not out.goal_reached
    assert out.events[0].cte_m == pytest.approx(-30.0)  # the leg points east; north of it is port

    g.reset()
    g.update([95.0, 0.0, 0.0, 4.0, 0.0, 0.0])
    out = g.update([100.0, 95.0, 1.57, 3.0, 0.0, 0.0])
    assert out.goal_reached and out.finished
    assert g.waypoints_reached == 2 and g.waypoints_passed == 0


def test_crab_compensation_points_the_course_along_the_path():
    route = Route(((0.0, 0.0), (1000.0, 0.0)), (5.0,))
    g = LOSGuidance(route, LOSConfig(crab_compensation=True, crab_time_constant_s=1e-6))
    # drifting to starboard with v = 0.5 m/s at u = 5 m/s: point the bow 5.7 deg to port
    out = g.update([100.0, 0.0, 0.0, 5.0, 0.5, 0.0])
    assert out.psi_des_rad == pytest.approx(-math.atan2(0.5, 5.0), rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"waypoints": ((0.0, 0.0),), "speeds": ()}, "at least 2 waypoints"),
        ({"waypoints": ((0.0, 0.0), (10.0, 0.0)), "speeds": (1.0, 2.0)}, "one speed per leg"),
        ({"waypoints": ((0.0, 0.0), (0.0, 0.5)), "speeds": (1.0,)}, "shorter than 1 m"),
        ({"waypoints": ((0.0, 0.0), (10.0, 0.0)), "speeds": (0.0,)}, "must be positive"),
        ({"waypoints": ((0.0, 0.0), (float("inf"), 0.0)), "speeds": (1.0,)}, "finite"),
    ],
)
def test_route_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Route(**kwargs)
