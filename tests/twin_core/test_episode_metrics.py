import math

import numpy as np
import pytest

from twin_core.episode_metrics import aggregate, episode_metrics


def _episode(cte, goal=True, infeasible=0):
    return episode_metrics(
        cte_m=cte,
        heading_err_rad=[math.radians(v) for v in (1.0, -3.0, 2.0, 0.0)],
        surge_err_mps=[0.1, -0.1, 0.3, -0.3],
        dt_s=1.0,
        goal_reached=goal,
        waypoints_reached=2,
        waypoints_passed=0,
        infeasible_solves=infeasible,
        solve_ms=[1.0, 2.0, 3.0, 10.0],
        min_target_distance_m=math.inf,
        min_static_distance_m=25.0,
        collisions=0,
        groundings=0,
        termination="goal" if goal else "t_max",
        total_reward=10.0 if goal else -5.0,
    )


def test_episode_metrics_by_hand():
    m = _episode([1.0, -3.0, 2.0, 0.0])
    assert m["cte_avg_m"] == pytest.approx(1.5)  # mean |e|
    assert m["cte_mean_m"] == pytest.approx(0.0)  # mean e
    assert m["cte_std_m"] == pytest.approx(math.sqrt((1 + 9 + 4 + 0) / 4))
    assert m["cte_max_m"] == pytest.approx(3.0)
    assert m["heading_err_avg_deg"] == pytest.approx(1.5)
    assert m["surge_err_avg_mps"] == pytest.approx(0.2)
    assert m["surge_err_max_mps"] == pytest.approx(0.3)
    assert m["steps"] == 4 and m["duration_s"] == 4.0
    assert m["nmpc_solve_ms_median"] == pytest.approx(2.5)
    assert m["min_distance_m"] == 25.0


def test_aggregate_goal_rate_and_totals():
    agg = aggregate([_episode([1.0, 1.0, 1.0, 1.0]), _episode([3.0, 3.0, -3.0, 3.0], goal=False, infeasible=4)])
    assert agg["episodes"] == 2
    assert agg["goals_reached_pct"] == 50.0
    assert agg["cte_avg_m"] == pytest.approx(2.0)
    assert agg["cte_max_over_episodes_m"] == 3.0
    assert agg["infeasible_solves_total"] == 4
    assert agg["reward_avg"] == pytest.approx(2.5) and agg["reward_std"] == pytest.approx(7.5)


def _track(course_deg, speed_mps, x0=0.0):
    """Own ship from (x0, 0) steering the given course (deg from north, per second) at the given speed."""
    course = np.radians(np.asarray(course_deg, float))
    speed = np.broadcast_to(np.asarray(speed_mps, float), course.shape)
    own = np.zeros((course.size, 6))
    own[0, 0] = x0
    for k in range(1, course.size):
        own[k, 0] = own[k - 1, 0] + speed[k - 1] * np.cos(course[k - 1])
        own[k, 1] = own[k - 1, 1] + speed[k - 1] * np.sin(course[k - 1])
    own[:, 2] = course
    own[:, 3] = speed
    return own


T = np.arange(0.0, 160.0, 1.0)
# the target comes from the east heading west at 4 m/s and crosses our track (y = 0) at x = 400, t = 80 s
TARGET = np.stack([np.full(T.size, 400.0), 320.0 - 4.0 * T], axis=1)


def test_give_way_passing_astern_with_a_starboard_turn_is_compliant():
    from twin_core.episode_metrics import give_way_compliance

    # north at 5 m/s, 40 deg to starboard from t = 30 s to 70 s, then back towards the route
    course = np.where(T < 30, 0.0, np.where(T < 70, 40.0, -30.0))
    own = _track(course, 5.0)
    r = give_way_compliance(own, TARGET, (0.0, -4.0), 0.0)
    assert r["crossed_target_track"] and r["passed_astern"] and r["starboard_action"] and r["colreg_compliant"]
    assert not r["port_turn_first"] and r["max_starboard_deviation_deg"] == pytest.approx(40.0)
    dist = np.hypot(own[:, 0] - TARGET[:, 0], own[:, 1] - TARGET[:, 1])
    assert r["cpa_m"] == pytest.approx(dist.min()) and r["cpa_time_s"] == float(np.argmin(dist))


def test_give_way_by_slowing_down_is_compliant_and_crab_is_no_course_change():
    from twin_core.episode_metrics import give_way_compliance

    # straight north, slowing from 5 to 2.5 m/s so the target crosses first; the heading is
    # crabbed 10 deg to port (into a current), the course over ground stays north
    speed = np.where((T > 20) & (T < 110), 2.5, 5.0)
    own = _track(np.zeros(T.size), speed)
    own[:, 2] = np.radians(-10.0)
    r = give_way_compliance(own, TARGET, (0.0, -4.0), 0.0)
    assert r["speed_action"] and not r["starboard_action"] and not r["port_turn_first"]
    assert r["min_speed_ratio"] == pytest.approx(0.5) and r["passed_astern"] and r["colreg_compliant"]


def test_give_way_crossing_ahead_or_turning_to_port_is_not_compliant():
    from twin_core.episode_metrics import give_way_compliance

    ahead = _track(np.zeros(T.size), 5.0, x0=100.0)  # at x = 400 at t = 60 s, the target still 80 m east
    r = give_way_compliance(ahead, TARGET, (0.0, -4.0), 0.0)
    assert r["crossed_target_track"] and not r["passed_astern"] and not r["colreg_compliant"]
    port = _track(np.where(T < 30, 0.0, -40.0), 5.0, x0=-100.0)  # a port turn (behind the target, still wrong)
    r = give_way_compliance(port, TARGET, (0.0, -4.0), 0.0)
    assert r["port_turn_first"] and not r["starboard_action"] and not r["colreg_compliant"]
