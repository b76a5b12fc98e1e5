import math

import numpy as np

from twin_core.observer import DisturbanceObserver
from twin_core.vessel import VesselParams, step


def _run(params, d_of_t, tau_of_t, seconds, dt=1.0):
    obs = DisturbanceObserver(params)
    x = np.array([0.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    obs.reset(x[3:])
    history = []
    t = 0.0
    for _ in range(int(seconds / dt)):
        tau = tau_of_t(t)
        x = step(params, x, tau, dt, d=lambda tt, s: d_of_t(tt), substeps=8, t0=t)
        t += dt
        history.append((t, obs.update(x[3:], tau, dt).copy(), np.array(d_of_t(t))))
    return history


def test_constant_disturbance_within_5_percent_in_under_60_s(telemetron):
    d_true = np.array([400.0, -300.0, 150.0])
    hist = _run(telemetron, lambda t: d_true, lambda t: [3000.0, 300.0 * math.sin(0.05 * t)], 120.0)
    t_ok = next(t for t, est, d in hist if np.all(np.abs(est - d_true) <= 0.05 * np.abs(d_true)))
    assert t_ok < 60.0
    # and it stays there
    for t, est, _ in hist:
        if t >= 60.0:
            assert np.all(np.abs(est - d_true) <= 0.05 * np.abs(d_true)), (t, est)


def test_tracks_a_slowly_varying_disturbance(telemetron):
    def d_of_t(t):
        return np.array([300.0 * math.sin(2 * math.pi * t / 300.0), 200.0 * math.cos(2 * math.pi * t / 300.0), 100.0])

    hist = _run(telemetron, d_of_t, lambda t: [2500.0, 0.0], 600.0)
    errors = np.array([np.abs(est - d) for t, est, d in hist if t > 100.0])
    # a first-order lag of 4 s on a 300 s period: amplitude error ~ 2*pi*4/300 = 8% of 300 N
    assert errors[:, 0].max() < 30.0 and errors[:, 1].max() < 20.0 and errors[:, 2].max() < 5.0


def test_model_switch_keeps_the_estimate_continuous(telemetron):
    obs = DisturbanceObserver(telemetron)
    obs.reset([3.0, 0.1, 0.02], estimate=[100.0, 50.0, 10.0])
    before = obs.estimate.copy()
    fouled = VesselParams.from_vector(telemetron.to_vector() * np.r_[np.ones(5) * 1.1, np.ones(9) * 1.4])
    obs.set_model(fouled)
    np.testing.assert_allclose(obs.estimate, before, atol=1e-9)


def test_model_error_shows_up_in_the_estimate(telemetron):
    """A fouled hull (more damping) is seen by an observer on the clean model as a drag force."""
    fouled = VesselParams.from_vector(telemetron.to_vector() * np.r_[np.ones(5), 1.3 * np.ones(9)])
    obs = DisturbanceObserver(telemetron)
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    obs.reset(x[3:])
    for _ in range(200):
        x = step(fouled, x, [6000.0, 0.0], 1.0, substeps=4)
        est = obs.update(x[3:], [6000.0, 0.0], 1.0)
    u = x[3]
    extra_drag = 0.3 * (50.0 + 135.0 * u) * u
    assert est.shape == (3,) and est.dtype == np.float64
    assert abs(est[0] + extra_drag) < 0.02 * extra_drag  # a drag: against the motion, of the fouling's size
    # straight ahead (no sway, no yaw): the extra sway and yaw damping exert nothing
    assert abs(est[1]) < 1e-6 and abs(est[2]) < 1e-6


def test_run_over_a_window_equals_updating_sample_by_sample():
    """The vectorised pass over a window gives what update() gives at every sample (uneven
    sample spacing, changing inputs, a wrong model so that the estimate moves)."""
    rng = np.random.default_rng(3)
    n = 400
    dt = rng.uniform(0.05, 0.3, n - 1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    nu = np.stack([5.0 + 0.5 * np.sin(0.1 * t), 0.2 * np.sin(0.05 * t), 0.05 * np.cos(0.07 * t)], axis=1)
    tau = np.stack([3000.0 + 500.0 * np.sin(0.2 * t), 800.0 * np.cos(0.1 * t)], axis=1)
    model = VesselParams.telemetron()
    ref = DisturbanceObserver(model)
    ref.reset(nu[0])
    want = [ref.estimate]
    for i in range(1, n):
        want.append(ref.update(nu[i], tau[i - 1], float(dt[i - 1])))
    fast = DisturbanceObserver(model)
    fast.reset(nu[0])
    got = fast.run(nu, tau, dt)
    np.testing.assert_allclose(got, np.array(want), rtol=1e-9, atol=1e-6)
    assert np.max(np.abs(got[-1])) > 100.0  # it did estimate something
    # the observer carries on from where the run ended
    np.testing.assert_allclose(
        fast.update(nu[-1] * 1.01, tau[-1], 0.1), ref.update(nu[-1] * 1.01, tau[-1], 0.1), rtol=1e-9, atol=1e-6
    )
