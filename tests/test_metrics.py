import math

import numpy as np
import pytest

from twin_core.metrics import aggregate, episode_metrics


def _episode(cte, goal=True, infeasible=0):
    return episode_metrics(
        cte_m=cte, heading_err_rad=[math.radians(v) for v in (1.0, -3.0, 2.0, 0.0)], surge_err_mps=[0.1, -0.1, 0.3, -0.3],
        dt_s=1.0, goal_reached=goal, waypoints_reached=2, waypoints_passed=0, infeasible_solves=infeasible,
        solve_ms=[1.0, 2.0, 3.0, 10.0], min_target_distance_m=math.inf, min_static_distance_m=25.0, collisions=0,
        groundings=0, termination="goal" if goal else "t_max", total_reward=10.0 if goal else -5.0,
    )


def test_episode_metrics_by_hand():
    m = _episode([1.0, -3.0, 2.0, 0.0])
    assert m["cte_avg_m"] == pytest.approx(1.5)       # mean |e|
    assert m["cte_mean_m"] == pytest.approx(0.0)      # mean e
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


def _crossing():
    """Own ship north along y = 0 at 5 m/s (160 s); the target comes from the east heading west at
    4 m/s and crosses our track at x = 400 at t = 80 s."""
    t = np.arange(0.0, 160.0, 1.0)
    own = np.zeros((t.size, 6))
    own[:, 0] = 5.0 * t
    return t, own


def test_give_way_passing_astern_with_a_starboard_turn_is_compliant():
    from twin_core.metrics import give_way_compliance

    t, own = _crossing()
    target = np.stack([np.full(t.size, 400.0), 320.0 - 4.0 * t], axis=1)
    # we turn to starboard (east) before the meeting and come back: pass behind the target
    own[:, 2] = np.where((t > 40) & (t < 120), np.radians(30.0), 0.0)
    own[:, 1] = np.cumsum(np.where((t > 40) & (t < 80), 1.5, np.where((t >= 80) & (t < 120), -1.5, 0.0)))
    own[:, 0] = 5.0 * t - 45.0  # slowed a little by the turn: the target crosses first
    r = give_way_compliance(own, target, (0.0, -4.0), 0.0)
    assert r["crossed_target_track"] and r["passed_astern"] and r["starboard_action"] and r["colreg_compliant"]
    dist = np.hypot(own[:, 0] - target[:, 0], own[:, 1] - target[:, 1])
    assert r["cpa_m"] == pytest.approx(dist.min()) and r["cpa_time_s"] == float(np.argmin(dist))


def test_give_way_crossing_ahead_or_turning_to_port_is_not_compliant():
    from twin_core.metrics import give_way_compliance

    t, own = _crossing()
    own[:, 0] = 5.0 * t + 60.0  # ahead of the target at the crossing
    target = np.stack([np.full(t.size, 400.0), 320.0 - 4.0 * t], axis=1)
    own[:, 2] = np.radians(10.0)
    r = give_way_compliance(own, target, (0.0, -4.0), 0.0)
    assert r["crossed_target_track"] and not r["passed_astern"] and not r["colreg_compliant"]
    own[:, 2] = np.radians(-10.0)  # a port turn
    assert not give_way_compliance(own, target, (0.0, -4.0), 0.0)["starboard_action"]
