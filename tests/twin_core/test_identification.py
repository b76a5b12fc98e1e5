"""twin_core.identification: least squares on eq. (4), the telemetry window, twin fidelity."""

from __future__ import annotations

import numpy as np
import pytest

from twin_core.identification import LeastSquaresEstimator, open_loop_error, relative_errors, replay
from twin_core.rl.env import EnvConfig, draw_scenario
from twin_core.rl.policy import DRLEstimator
from twin_core.simulation import ClosedLoop, SimulationConfig
from twin_core.telemetry import TelemetryNoise, TelemetryWindow
from twin_core.vessel import VesselParams


@pytest.fixture(scope="module")
def fouled_episode():
    """A 594-step drift episode (seed 10003) driven by the baseline NMPC with the stale model."""
    scenario = draw_scenario(EnvConfig(identification="drift"), 10_003)
    ep = ClosedLoop(scenario, VesselParams.telemetron(), None, SimulationConfig(record_predictions=False)).run()
    window = replay(scenario.true_params, ep.states[0], ep.inputs, rate_hz=10.0)
    return scenario, ep, window


def test_replay_retraces_the_closed_loop(fouled_episode):
    _, ep, window = fouled_episode
    assert window.rate_hz == pytest.approx(10.0)
    # every 10th sample is a closed-loop state (the loop integrates with 4 sub-steps, the replay with 10)
    assert np.max(np.abs(window.states[::10][: len(ep.states), :2] - ep.states[:, :2])) < 0.05


@pytest.mark.slow
def test_least_squares_recovers_the_excited_parameters_noise_free(fouled_episode):
    scenario, _, window = fouled_episode
    truth = scenario.true_params.to_vector()
    est = LeastSquaresEstimator(prior=VesselParams.telemetron()).update(window)
    rel = relative_errors(est.params.to_vector(), truth)
    # masses, yaw inertia and the sway damping are excited by every turn: within 1%
    for i, name in ((0, "m11"), (1, "m22"), (4, "m33"), (6, "d_l_v"), (9, "d_q_v")):
        assert rel[i] < 0.01, (name, rel[i])
    assert est.identified[[0, 1, 4]].all()
    # the fitted model predicts 30 s ahead far better than the stale one
    stale = open_loop_error(VesselParams.telemetron(), window).mean()
    assert open_loop_error(est.params, window).mean() < 0.2 * stale
    assert open_loop_error(scenario.true_params, window, smooth_start=False).max() < 0.05


def test_least_squares_with_noise_still_beats_the_stale_model(fouled_episode):
    scenario, _, window = fouled_episode
    noisy = TelemetryNoise().apply(window, seed=1)
    assert not np.allclose(noisy.states, window.states)
    est = LeastSquaresEstimator(prior=VesselParams.telemetron()).update(noisy)
    rel = relative_errors(est.params.to_vector(), scenario.true_params.to_vector())
    assert rel[0] < 0.05 and rel[4] < 0.05
    assert open_loop_error(est.params, noisy).mean() < 0.5 * open_loop_error(VesselParams.telemetron(), noisy).mean()
    assert np.all(est.std > 0.0)


def test_unexcited_parameters_stay_at_the_prior():
    # straight at constant thrust: no turn, so nothing about yaw or sway
    t = np.arange(0.0, 60.0, 0.1)
    truth = VesselParams.from_vector(VesselParams.telemetron().to_vector() * 1.3)
    states = [np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])]
    from twin_core.vessel import step

    for _ in t[1:]:
        states.append(step(truth, states[-1], (8000.0, 0.0), 0.1))
    window = TelemetryWindow(t, np.array(states), np.tile([8000.0, 0.0], (len(t), 1)))
    est = LeastSquaresEstimator(prior=VesselParams.telemetron()).update(window)
    assert est.params.d_l[2] == pytest.approx(1281.0, rel=1e-3) and est.params.d_c[2] == pytest.approx(3224.0, rel=1e-3)
    assert not est.identified[7] and not est.identified[13]


def test_window_validation():
    with pytest.raises(ValueError, match="at least 2"):
        TelemetryWindow([0.0], np.zeros((1, 6)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="increase"):
        TelemetryWindow([0.0, 0.0], np.zeros((2, 6)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        TelemetryWindow([0.0, 1.0], np.full((2, 6), np.nan), np.zeros((2, 2)))


def test_relative_errors_skip_zero_truths():
    rel = relative_errors(np.array([110.0, 5.0]), np.array([100.0, 0.0]))
    assert rel[0] == pytest.approx(0.1) and np.isnan(rel[1])


def test_drl_estimator_needs_a_model_policy():
    with pytest.raises(ValueError, match="does not set the model"):
        DRLEstimator(policy=object(), env_config=EnvConfig(mode="weights"))


def test_open_loop_error_replays_all_windows_at_once_like_one_at_a_time(fouled_episode):
    """The batched replays give what replaying each start with the scalar step gives, with and
    without a held disturbance, on a window with uneven sample spacing."""
    import math

    from twin_core.identification import smooth_states
    from twin_core.vessel import step

    _scenario, _, full = fouled_episode
    keep = np.ones(full.t_s.size, bool)
    keep[7::13] = False  # uneven spacing
    w = TelemetryWindow(full.t_s[keep][:2500], full.states[keep][:2500], full.inputs[keep][:2500])
    rng = np.random.default_rng(0)
    dist = rng.normal(0.0, [300.0, 200.0, 500.0], size=(w.t_s.size, 3))
    params = VesselParams.telemetron()
    start_states = smooth_states(w)
    for d in (None, dist):
        got = open_loop_error(params, w, 30.0, 10.0, disturbance=d)
        want, start = [], 0
        while True:
            end = int(np.searchsorted(w.t_s, w.t_s[start] + 30.0 - 1e-9))
            if end >= w.t_s.size:
                break
            x = start_states[start].copy()
            for i in range(start, end):
                x = step(params, x, w.inputs[i], float(w.t_s[i + 1] - w.t_s[i]), d=None if d is None else d[start])
            want.append(math.hypot(x[0] - w.states[end, 0], x[1] - w.states[end, 1]))
            start = max(int(np.searchsorted(w.t_s, w.t_s[start] + 10.0 - 1e-9)), start + 1)
        assert len(got) == len(want) > 10
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
