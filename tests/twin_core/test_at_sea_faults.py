"""The faults the at-sea review found, each on a synthetic case where it shows: correlated
residuals counted as independent (the noise scale), wave-frequency motion in the fit and in the
fidelity replays (the wave filter), inputs integrated raw beside low-passed velocities, an
outlier, and the uncertainty the twin states with a hull. Numbers against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin_core.identification.at_sea import SeaEstimator
from twin_core.identification.fidelity import sea_replay_errors
from twin_core.identification.sea_problem import correlated_scale, damping_force_std
from twin_core.identification.wave_filter import WAVE_CUTOFF_HZ, lowpass, wave_filtered
from twin_core.telemetry import TelemetryWindow
from twin_core.twin.state import Uncertainty
from twin_core.vessel import VesselParams, step_many


def _ar1(n: int, rho: float, sigma_e: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, sigma_e, n)
    x = np.zeros(n)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def test_correlated_residuals_count_as_fewer():
    # AR(1) with rho = 0.8: marginal std sigma_e / sqrt(1 - rho^2), integrated autocorrelation
    # tau = (1 + rho) / (1 - rho) = 9: the scale that makes them count as independent is 3x the std
    rho, sigma_e = 0.8, 1.0
    x = _ar1(20000, rho, sigma_e, seed=1)
    marginal = sigma_e / math.sqrt(1.0 - rho**2)
    scale = correlated_scale(x[:, None])[0]
    assert scale == pytest.approx(marginal * math.sqrt((1 + rho) / (1 - rho)), rel=0.1)
    # white noise: tau ~ 1, the scale is the std
    white = np.random.default_rng(2).normal(0.0, 2.0, (20000, 1))
    assert correlated_scale(white)[0] == pytest.approx(2.0, rel=0.05)
    # a few spikes of 100 sigma do not inflate it (a robust std, the spikes uncorrelated)
    spiky = white.copy()
    spiky[::4000] += 200.0
    assert correlated_scale(spiky)[0] == pytest.approx(2.0, rel=0.1)


def test_the_wave_filter_removes_wave_frequency_motion_and_keeps_the_manoeuvre():
    rate = 5.0
    t = np.arange(0.0, 400.0, 1.0 / rate)
    slow, wave = np.sin(2 * np.pi * 0.02 * t), 0.5 * np.sin(2 * np.pi * 0.3 * t)
    out = lowpass((slow + wave)[:, None], rate, WAVE_CUTOFF_HZ)[:, 0]
    inner = (t > 60) & (t < 340)  # away from the edges

    # a 2nd-order Butterworth forward and backward: gain 1 / (1 + (f / fc)^4)
    cols = [np.sin(2 * np.pi * f * t) for f in (0.02, 0.3)] + [np.cos(2 * np.pi * f * t) for f in (0.02, 0.3)]
    coef = np.linalg.lstsq(np.stack(cols, axis=1)[inner], out[inner], rcond=None)[0]
    slow_gain, wave_gain = math.hypot(coef[0], coef[2]), math.hypot(coef[1], coef[3])
    assert slow_gain == pytest.approx(1.0 / (1.0 + (0.02 / 0.1) ** 4), abs=0.01)
    assert wave_gain == pytest.approx(0.5 / (1.0 + (0.3 / 0.1) ** 4), abs=0.002)  # 0.006 of 0.5


def _window(params: VesselParams, seconds: float, wave_moment: float, seed: int) -> TelemetryWindow:
    """The hull sailed by vessel.step_many at 10 Hz under slow inputs, with a 0.3 Hz yaw moment
    and sway force (first-order waves) that no model holds, sampled at 5 Hz, no sensor noise."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    n = int(seconds / dt)
    x = np.array([[0.0, 0.0, 0.0, 4.0, 0.0, 0.0]])
    t, states, inputs = [], [], []
    phase = rng.uniform(0, 2 * np.pi)
    for i in range(n):
        ti = i * dt
        tau = np.array(
            [[6000.0 + 2000.0 * math.sin(2 * math.pi * ti / 60.0), 600.0 * math.sin(2 * math.pi * ti / 40.0)]]
        )
        wave = math.sin(2 * math.pi * 0.3 * ti + phase)
        d = np.array([[0.0, 0.3 * wave_moment * wave, wave_moment * wave]])
        if i % 2 == 0:
            t.append(ti)
            states.append(x[0].copy())
            inputs.append(tau[0])
        x = step_many(params, x, tau, np.array([dt]), d=d)
    return TelemetryWindow(np.array(t), np.array(states), np.array(inputs))


def test_fidelity_at_sea_ranks_hulls_through_wave_motion():
    truth = VesselParams.telemetron()
    window = _window(truth, 300.0, wave_moment=800.0, seed=3)
    # the filter takes the waves' oscillation (0.3 Hz) out of the sway velocity and the yaw rate
    t = window.t_s
    slow = [f(2 * np.pi * k * t / 120.0) for k in range(1, 7) for f in (np.sin, np.cos)]  # the manoeuvre's
    basis = np.stack([np.sin(2 * np.pi * 0.3 * t), np.cos(2 * np.pi * 0.3 * t), np.ones_like(t), t, *slow], axis=1)
    inner = slice(100, -100)
    for col in (4, 5):
        raw = np.linalg.lstsq(basis[inner], window.states[inner, col], rcond=None)[0][:2]
        kept = np.linalg.lstsq(basis[inner], wave_filtered(window).states[inner, col], rcond=None)[0][:2]
        assert np.hypot(*kept) < 0.05 * np.hypot(*raw), (col, kept, raw)
    off = VesselParams.from_vector(truth.to_vector() * np.r_[np.ones(5), np.full(9, 1.3)])
    mine = sea_replay_errors(truth, window)
    other = sea_replay_errors(off, window)
    assert mine.shape == other.shape and mine.size >= 25  # every 10 s, the last one 30 s before the end
    # replayed from wave-filtered states with the filtered inputs, the true hull stays near the
    # filtered track (what the waves moved is not held against it); the 30% hull does not
    assert np.mean(mine) < 0.25 * np.mean(other), (np.mean(mine), np.mean(other))
    assert np.mean(mine < other) > 0.9


def test_the_inputs_are_integrated_low_passed_like_the_velocities():
    window = _window(VesselParams.telemetron(), 200.0, wave_moment=0.0, seed=4)
    # fast kicks on the inputs (held between samples), as a closed loop answering waves makes them
    rng = np.random.default_rng(5)
    kicked = TelemetryWindow(
        window.t_s, window.states, window.inputs + rng.normal(0, [500.0, 300.0], window.inputs.shape)
    )
    est = SeaEstimator()
    t_from, t_to = est.span(kicked)
    data = est._data(est.new_data(kicked), t_from, t_to)
    w = est.new_data(kicked)
    filtered = lowpass(w.inputs, w.rate_hz, est.filter_cutoff_hz)
    by_hand = np.array([np.trapezoid(filtered[i], w.t_s[i], axis=0) for i in data.idx])
    np.testing.assert_allclose(data.int_tau, by_hand, rtol=1e-9)
    raw = np.array([np.sum(np.diff(w.t_s[i])[:, None] * w.inputs[i[:-1]], axis=0) for i in data.idx])
    assert np.max(np.abs(data.int_tau - raw)) > 100.0  # the raw integral differs by the kicks


def test_the_stated_uncertainty_carries_the_damping_force_std():
    cov = np.zeros((14, 14))
    cov[6, 6] = 100.0**2  # d_l_v
    nu_r = np.array([[4.0, 0.5, 0.1], [4.0, -0.5, -0.1]])
    std = damping_force_std(cov, nu_r)
    # only the sway axis: the force's std is |v| x 100 N s/m = 50 N at both samples
    np.testing.assert_allclose(std, [0.0, 50.0, 0.0])
    u = Uncertainty({}, {}, (), damping_force_rel_std={"surge": 0.01, "sway": 0.2, "yaw": 1.5})
    again = Uncertainty.from_dict(u.to_dict())
    assert again == u and again.damping_force_rel_std == {"surge": 0.01, "sway": 0.2, "yaw": 1.5}
    assert Uncertainty.from_dict({"std": {}, "identified": {}}).damping_force_rel_std is None
