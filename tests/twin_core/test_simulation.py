"""Closed-loop behaviour of the baseline controller (real NMPC, real physics)."""

import numpy as np
import pytest

from twin_core.scenarios import crossing_give_way, heading_reversal, narrow_passage, random_scenario
from twin_core.simulation import ClosedLoop, simulate

BASELINE_SEEDS = range(8)


@pytest.mark.parametrize("seed", BASELINE_SEEDS)
def test_baseline_reaches_the_goal_without_disturbances(seed):
    ep = simulate(random_scenario(seed, "off"))
    m = ep.metrics
    assert m["termination"] == "goal", m
    assert m["waypoints_passed"] == 0
    assert m["infeasible_solves"] == 0
    assert m["cte_avg_m"] < 4.0
    assert m["surge_err_avg_mps"] < 0.1


def test_light_disturbances_are_compensated():
    ep = simulate(random_scenario(3, "light"))
    m = ep.metrics
    assert m["termination"] == "goal" and m["cte_avg_m"] < 4.0
    # the observer follows the slowly varying part of the body-frame disturbance the truth applies
    # (wind, wave drift, current; the first-order wave oscillation at ~3.5 s is beyond its 4 s lag):
    # compare 30 s moving averages; errors relative to the signal, plus 2 % of the actuator authority
    # (13.1 kN, 2.58 kN m) where a component is small (seen: 8-12 % of the signal, yaw up to 42 %
    # of a 64 N m mean)
    kernel = np.ones(30) / 30.0
    floor = [262.0, 262.0, 52.0]
    for i in range(3):
        est = np.convolve(ep.d_hat[:, i], kernel, "valid")[30:]
        true = np.convolve(ep.d_true[:, i], kernel, "valid")[30:]
        assert np.corrcoef(est, true)[0, 1] > 0.9
        assert np.abs(est - true).mean() < 0.25 * np.abs(true).mean() + floor[i]


def test_crossing_give_way_passes_astern_without_collision():
    sc = crossing_give_way(0, "off")
    ep = simulate(sc)
    m = ep.metrics
    assert m["termination"] == "goal" and m["collisions"] == 0
    own, tgt = ep.states[:, :2], ep.target_positions[:, 0, :]
    target_velocity = np.array(sc.targets[0].velocity_ne)
    # when we cross the target's track (x = 400 m) it is already past: we go behind it
    k = int(np.argmax(own[:, 0] >= sc.targets[0].position_ne[0]))
    assert own[k, 1] > tgt[k, 1] + 30.0
    # at the closest point of approach we are astern of it
    d = np.linalg.norm(own - tgt, axis=1)
    cpa = int(np.argmin(d))
    assert np.dot(own[cpa] - tgt[cpa], target_velocity) < 0.0
    assert d[cpa] > 30.0
    # and the manoeuvre is a turn to starboard (east), not to port
    assert own[:, 1].max() > 15.0 and own[:, 1].min() > -10.0


def test_narrow_passage_without_grounding():
    for dist in ("off", "light"):
        m = simulate(narrow_passage(0, dist)).metrics
        assert m["termination"] == "goal", (dist, m)
        assert m["groundings"] == 0 and m["min_static_distance_m"] > 10.0


def test_same_seed_same_episode_bit_for_bit():
    a = simulate(random_scenario(4, "heavy"))
    b = simulate(random_scenario(4, "heavy"))
    assert np.array_equal(a.states, b.states) and np.array_equal(a.inputs, b.inputs)
    a_m = {k: v for k, v in a.metrics.items() if not k.startswith("nmpc_solve_ms")}
    b_m = {k: v for k, v in b.metrics.items() if not k.startswith("nmpc_solve_ms")}
    assert a_m == b_m
    c = simulate(random_scenario(5, "heavy"))
    assert not np.array_equal(a.states[: len(c.states)], c.states[: len(a.states)])


def test_step_api_and_truth_differs_from_model(telemetron):
    """The NMPC may predict with a model other than the truth (the identification setting)."""
    sc = heading_reversal(0, "off")
    wrong = type(telemetron).from_vector(telemetron.to_vector() * 0.8)
    loop = ClosedLoop(sc, controller_params=wrong)
    assert loop.true_params == telemetron and loop.nmpc.params == wrong
    info = loop.step()
    assert info.t_s == 1.0 and info.solution.success and not info.done
    while not loop.done:
        info = loop.step()
    assert info.termination in ("goal", "goal_passed", "t_max")
    ep = loop.episode()
    assert ep.states.shape == (ep.metrics["steps"] + 1, 6)
    with pytest.raises(RuntimeError, match="episode is over"):
        loop.step()


def test_apf_weights_follow_the_heading_weight():
    from twin_core.nmpc import NMPCWeights
    from twin_core.simulation import apf_weight_scale

    assert apf_weight_scale(NMPCWeights.baseline()) == 1.0
    w = NMPCWeights(Q=(0, 0, 80.0, 1, 0, 40), R=(0.05, 0.5), W=(0, 0, 20.0, 0.5, 0, 10))
    assert apf_weight_scale(w) == pytest.approx(10.0)
