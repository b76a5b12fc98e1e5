import math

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
