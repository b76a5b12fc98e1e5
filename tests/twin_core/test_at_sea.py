"""twin_core.identification.at_sea: the joint estimator recovers a known hull, its wind coefficients
and the current from synthetic telemetry (with and without a speed log and an anemometer),
accumulates information over chained windows, holds what a window does not determine, and (meant
to) follow a hull that changes.

The truth: Telemetron with its damping x1.3, a constant current of 0.3 m/s toward 060, a constant
true wind of 6 m/s from 200 with coefficients (0.6, 0.9, 0.12) (the estimator's defaults are
0.7, 0.8, 0.1), no waves; piecewise-constant inputs that change every second (surge 3-9 kN, yaw
+-1.5 kN m, the heading turning through every direction), integrated with vessel.step at 10 Hz,
measured with TelemetryNoise and noisy sensors, decimated to 5 Hz as the twin does. The thresholds
are the values measured on these seeds with margin, each below what the stale hull, the default
coefficients or no current would score.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from twin_core.environment import (
    WindCoefficients,
    air_velocity_body,
    apparent_wind,
    current_body,
    measured_true_wind,
    wave_drift_force,
)
from twin_core.identification import damping_force_error
from twin_core.identification.at_sea import SeaEstimator
from twin_core.identification.least_squares import ZERO_PRIOR_STD
from twin_core.identification.sea_estimate import N_POSTERIOR, SeaPosterior
from twin_core.identification.sea_problem import latest_wind
from twin_core.rl.env import DriftConfig
from twin_core.telemetry import SENSOR_FIELDS, TelemetryNoise, TelemetryWindow, decimate
from twin_core.vessel import N_PARAMS, PARAM_NAMES, VesselParams, step, wrap_angle

STALE = VesselParams.telemetron()
TRUE_HULL = DriftConfig.apply(STALE, 1.0, 1.3)
CURRENT_NE = (0.3 * math.cos(math.radians(60.0)), 0.3 * math.sin(math.radians(60.0)))
WIND = (6.0, math.radians(200.0))
TRUE_COEF = WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12)
DT_S = 0.1

#: damping-force error per axis (surge, sway, yaw) a good fit stays under; the stale hull scores 0.23
#: (yaw: the wave filter at 0.1 Hz takes the fast part of the 1 s input kicks, measured 0.082-0.091)
FORCE_TOL = np.array([0.04, 0.05, 0.10])
#: relative error of c_x, c_y, c_n; the defaults (0.7, 0.8, 0.1) are 17%, 11%, 17% off. c_x is the
#: weakest: the head wind of the vessel's own motion is a force in u^2 like the quadratic surge damping,
#: only the true wind's share (turning with the heading) tells them apart; and a wind from one
#: direction pushes the surge axis as the mean wave drift's surge harmonic does (h0 cos psi + h1 sin
#: psi), told apart only by the own speed (measured with the drift estimated: 26-28% here)
COEF_TOL = np.array([0.35, 0.07, 0.10])
CURRENT_TOL_MPS = 0.03


@dataclass(frozen=True)
class Voyage:
    """The telemetry the twin sees (5 Hz) and, at its samples, the true velocity through the water."""

    window: TelemetryWindow
    nu_r: np.ndarray


def sail(
    duration_s: float,
    seed: int,
    *,
    hull_after: VesselParams | None = None,
    t_switch_s: float = math.inf,
    straight: bool = False,
    wind: tuple[float, float] | None = WIND,
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Voyage:
    """A seeded synthetic voyage of the true hull (``hull_after`` from ``t_switch_s`` on) in the
    constant current and wind (``wind`` None: calm air, no anemometer reading), with a constant
    body force ``bias`` on top; ``straight``: constant thrust, no rudder."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EA]))
    kicks = rng.normal(size=(int(duration_s) + 2, 2)) * [800.0, 300.0]
    n = int(round(duration_s / DT_S)) + 1
    t = DT_S * np.arange(n)
    states, inputs = np.zeros((n, 6)), np.zeros((n, 2))
    sensors = np.full((n, len(SENSOR_FIELDS)), np.nan)
    nu_r = np.zeros((n, 3))

    def force(_t: float, s) -> tuple[float, float, float]:
        x = y = m = 0.0
        if wind is not None:
            x, y, m = TRUE_COEF.wind_force(*air_velocity_body(wind[0], wind[1], s[2], s[3], s[4]), s[3], s[4])
        return x + bias[0], y + bias[1], m + bias[2]

    def current(_t: float, s) -> tuple[float, float]:
        return current_body(CURRENT_NE, s[2])

    x = np.array([0.0, 0.0, 0.0, 4.0, 0.0, 0.0])
    for i in range(n):
        k = int(t[i] + 1e-9)  # the inputs change every second
        if straight:
            tau = np.array([6000.0, 0.0])
        else:
            tau_u = 6000.0 + 2500.0 * math.sin(2 * math.pi * k / 53.0) + kicks[k, 0]
            tau_r = 700.0 * math.sin(2 * math.pi * k / 97.0) + 900.0 * math.sin(2 * math.pi * k / 17.0) + kicks[k, 1]
            tau = np.clip([tau_u, tau_r], [3000.0, -1500.0], [9000.0, 1500.0])
        states[i], inputs[i] = x, tau
        u_c, v_c = current(t[i], x)
        nu_r[i] = (x[3] - u_c, x[4] - v_c, x[5])
        sensors[i, :2] = nu_r[i, :2]
        if wind is not None:
            sensors[i, 2:] = apparent_wind(wind[0], wind[1], x[2], x[3], x[4])
        if i < n - 1:
            hull = hull_after if hull_after is not None and t[i] >= t_switch_s else TRUE_HULL
            x = step(hull, x, tau, DT_S, d=force, nu_current=current, t0=float(t[i]))
    sensors[:, :2] += rng.normal(size=(n, 2)) * 0.03
    sensors[:, 2] += rng.normal(size=n) * 0.2
    sensors[:, 3] = wrap_angle(sensors[:, 3] + rng.normal(size=n) * math.radians(2.0))
    window = TelemetryNoise().apply(TelemetryWindow(t, states, inputs, sensors=sensors), seed=seed)
    window = decimate(window, 5.0)
    return Voyage(window, nu_r[np.round(window.t_s / DT_S).astype(int)])


def without(window: TelemetryWindow, *fields: str) -> TelemetryWindow:
    """The window with the sensor ``fields`` missing (NaN)."""
    assert window.sensors is not None
    sensors = window.sensors.copy()
    for name in fields:
        sensors[:, SENSOR_FIELDS.index(name)] = np.nan
    return TelemetryWindow(window.t_s, window.states, window.inputs, sensors=sensors)


def shifted(window: TelemetryWindow, t0_s: float) -> TelemetryWindow:
    """The window with its times moved to start at ``t0_s``."""
    return TelemetryWindow(window.t_s - window.t_s[0] + t0_s, window.states, window.inputs, sensors=window.sensors)


def current_error(estimate) -> float:
    north, east = estimate.environment.current_ne_mps
    return math.hypot(north - CURRENT_NE[0], east - CURRENT_NE[1])


def environment_force_error(estimate, voyage: Voyage) -> float:
    """The estimated wind force plus wave drift at the window's states against the true wind force
    (rms over all axes in N and N m, relative to the truth's rms)."""
    s = voyage.window.states
    air = air_velocity_body(WIND[0], WIND[1], s[:, 2], s[:, 3], s[:, 4], np.sin, np.cos)
    truth = np.stack(TRUE_COEF.wind_force(*air, s[:, 3], s[:, 4], np.sqrt), axis=1)
    env = estimate.environment
    wind = np.stack(env.wind_coefficients.wind_force(*air, s[:, 3], s[:, 4], np.sqrt), axis=1)
    fitted = wind + np.stack(wave_drift_force(env.wave_drift, s[:, 2]), axis=1)
    return float(np.sqrt(np.mean((fitted - truth) ** 2)) / np.sqrt(np.mean(truth**2)))


def coefficient_error(estimate) -> np.ndarray:
    return np.abs(estimate.environment.wind_coefficients.vector() / TRUE_COEF.vector() - 1.0)


@pytest.fixture(scope="module")
def voyage() -> Voyage:
    return sail(600.0, seed=0)


@pytest.fixture(scope="module")
def batch(voyage):
    """One fit over the whole 600 s, from the stale hull."""
    return SeaEstimator(prior=STALE).update(voyage.window)


def test_the_synthetic_voyage_excites_every_axis_and_turns(voyage):
    w = voyage.window
    assert w.rate_hz == pytest.approx(5.0) and w.t_s.size == 3001 and w.has_log and w.has_anemometer
    spread = np.percentile(w.states[:, 3:], 95, axis=0) - np.percentile(w.states[:, 3:], 5, axis=0)
    assert spread[0] > 1.0 and spread[1] > 0.5 and spread[2] > 0.2
    assert np.ptp(np.unwrap(w.states[:, 2])) > 2 * math.pi  # the heading goes round: the current is observable
    # what the estimator must beat
    assert np.all(damping_force_error(STALE, TRUE_HULL, voyage.nu_r) > 0.2)
    defaults = np.abs(WindCoefficients().vector() / TRUE_COEF.vector() - 1.0)
    assert np.all(defaults[1:] > COEF_TOL[1:]) and np.linalg.norm(defaults) > 0.25


def test_with_log_and_anemometer_the_hull_current_and_coefficients_are_recovered(voyage, batch):
    # measured (seeds 0, 1, 2, 3): force errors <= 0.013, 0.018, 0.030; current 0.005-0.019 m/s;
    # c_x 14/7/4/1 %, c_y 1/0/2/2 %, c_n 3/2/4/3 % (seed 0 here)
    errors = damping_force_error(batch.params, TRUE_HULL, voyage.nu_r)
    assert np.all(errors < FORCE_TOL), errors
    assert current_error(batch) < CURRENT_TOL_MPS
    assert math.hypot(*CURRENT_NE) > 5 * CURRENT_TOL_MPS  # no current at all would fail
    assert np.all(coefficient_error(batch) < COEF_TOL), batch.environment.wind_coefficients
    # what the replays use is the wind force and the wave drift together: their sum at the states
    # sailed is the true wind's force (measured, seed 0: 3.5% rms, relative to the truth's rms)
    assert environment_force_error(batch, voyage) < 0.08
    # no bias in the truth: little in the estimate (measured, seeds 0-3: <= 45 N, 36 N, 46 N m)
    assert np.all(np.abs(batch.environment.bias_force) < [150.0, 150.0, 150.0])
    # the environment's wind is the latest measured one (the last 5 s), i.e. the true wind
    env = batch.environment
    assert (env.wind_speed_mps, env.wind_from_rad) == latest_wind(measured_true_wind(voyage.window), voyage.window.t_s)
    assert env.wind_speed_mps == pytest.approx(WIND[0], abs=0.15)
    assert abs(wrap_angle(env.wind_from_rad - WIND[1])) < math.radians(2.0)
    # the posterior: at the end of the last interval fitted, the low-pass's edge before the
    # window's end (the filter's end transient is fitted in the next window), the full layout
    post = batch.posterior
    est = SeaEstimator(prior=STALE)
    assert post is not None and est.edge_s == 15.0
    assert voyage.window.t_s[-1] - est.edge_s - est.interval_s <= post.t_s <= voyage.window.t_s[-1] - est.edge_s
    assert post.mean.shape == (N_POSTERIOR,) and post.cov.shape == (N_POSTERIOR, N_POSTERIOR)
    # (the posterior is the fit with every excited parameter free, the proposal's environment is fitted
    # again with the undetermined ones held: close, not equal)
    assert np.all(np.abs(post.mean[N_PARAMS : N_PARAMS + 3] / TRUE_COEF.vector() - 1.0) < COEF_TOL)
    north, east = post.mean[N_PARAMS + 3 : N_PARAMS + 5]
    assert math.hypot(north - CURRENT_NE[0], east - CURRENT_NE[1]) < CURRENT_TOL_MPS
    assert np.all(np.diag(post.cov) > 0.0)


def test_without_a_log_the_current_is_still_estimated(voyage):
    window = without(voyage.window, "u_w", "v_w")
    assert not window.has_log and window.has_anemometer
    est = SeaEstimator(prior=STALE).update(window)
    # measured (seeds 0-3): current 0.0003-0.018 m/s (0.005 here), force errors as with the log
    assert current_error(est) < 0.05
    errors = damping_force_error(est.params, TRUE_HULL, voyage.nu_r)
    assert np.all(errors < FORCE_TOL), errors


def test_without_an_anemometer_the_coefficients_stay_at_the_prior(voyage):
    window = without(voyage.window.slice(0, 1501), "wind_speed_mps", "wind_angle_rad")
    assert window.has_log and not window.has_anemometer
    prior = WindCoefficients(c_x=0.65, c_y=0.85, c_n=0.11)
    estimator = SeaEstimator(prior=STALE, coefficients=prior)
    est = estimator.update(window)
    env = est.environment
    assert env.wind_coefficients == prior
    assert not env.has_wind and env.wind_speed_mps is None
    mean, cov = estimator.arrival(0.0, 300.0)
    wind = slice(N_PARAMS, N_PARAMS + 3)
    np.testing.assert_array_equal(est.posterior.mean[wind], mean[wind])
    np.testing.assert_array_equal(est.posterior.cov[wind, wind], cov[wind, wind])
    # the current still comes from the log
    assert current_error(est) < CURRENT_TOL_MPS


def test_without_an_anemometer_the_bias_absorbs_a_constant_force():
    force = (-250.0, 150.0, 300.0)
    trip = sail(300.0, seed=0, wind=None, bias=force)
    assert not trip.window.has_anemometer and trip.window.has_log
    est = SeaEstimator(prior=STALE).update(trip.window)
    # measured (seeds 0-3): off by <= 37 N, 12 N, 60 N m; force errors <= 0.007, 0.021, 0.040
    assert np.all(np.abs(np.array(est.environment.bias_force) - force) < [60.0, 60.0, 120.0]), est.environment
    errors = damping_force_error(est.params, TRUE_HULL, trip.nu_r)
    assert np.all(errors < FORCE_TOL), errors
    assert current_error(est) < CURRENT_TOL_MPS


def _chain(window: TelemetryWindow, pieces: int, posterior: SeaPosterior | None = None):
    """Consecutive windows (each starting at the previous one's last sample), each continuing the
    previous posterior; the estimates in order."""
    edges = np.linspace(0, window.t_s.size - 1, pieces + 1).astype(int)
    out = []
    for a, b in itertools.pairwise(edges):
        # (with the low-pass's run-in before it, as a pass's window holds it)
        run_in = max(a - int(SeaEstimator().edge_s * window.rate_hz) - 1, 0)
        est = SeaEstimator(prior=STALE, posterior=posterior).update(window.slice(run_in, b + 1))
        assert est.posterior is not None and window.t_s[b] - 17.0 <= est.posterior.t_s <= window.t_s[b] - 15.0
        posterior = est.posterior
        out.append(est)
    return out, edges


def test_information_accumulates_over_chained_windows(voyage, batch):
    chain, edges = _chain(voyage.window, 4)
    last = chain[-1]
    # measured (seed 0): chained [0.004, 0.001, 0.006], the batch [0.006, 0.013, 0.030], the last 150 s
    # alone [0.010, 0.004, 0.027]; seeds 1-3 alone: yaw 0.23 (150 s do not determine the yaw damping: it
    # stays at the stale prior), chained <= 0.010
    chained = damping_force_error(last.params, TRUE_HULL, voyage.nu_r)
    batched = damping_force_error(batch.params, TRUE_HULL, voyage.nu_r)
    alone = SeaEstimator(prior=STALE).update(voyage.window.slice(edges[-2], edges[-1] + 1))
    alone_errors = damping_force_error(alone.params, TRUE_HULL, voyage.nu_r)
    # (measured, seed 0: chained [0.004, 0.017, 0.099], the batch [0.010, 0.015, 0.082]: the
    # chain's windows each lose the low-pass's end transient to the next)
    assert np.all(chained < batched + 0.02), (chained, batched)
    assert np.all(chained < FORCE_TOL)
    # (measured, seed 0: chained max 0.099, the last 150 s alone 0.066 in yaw: the wave filter
    # leaves these 1 s input kicks little yaw excitation; in surge and sway the chain is better)
    assert np.all(chained[:2] < alone_errors[:2] + 0.005), (chained, alone_errors)
    assert current_error(last) < CURRENT_TOL_MPS
    # (c_y measured 0.080 chained, 0.015 in the batch: each window's end transient goes to the next)
    assert np.all(coefficient_error(last) < np.add(COEF_TOL, [0.0, 0.02, 0.0]))
    # the posterior narrows as the windows add up
    stds = [np.sqrt(np.diag(e.posterior.cov))[:N_PARAMS] for e in chain]
    # (m33 and d_q_u: four 150 s windows tell about what their prior and the forgetting take away)
    determined = np.array([PARAM_NAMES.index(n) for n in ("m11", "d_q_v")])
    assert np.all(stds[-1][determined] < stds[0][determined])


def test_a_window_overlapping_the_posterior_uses_only_the_new_samples(voyage, batch):
    first = SeaEstimator(prior=STALE).update(voyage.window.slice(0, 751))
    # the new samples and, before them, the low-pass's run-in (edge_s)
    run_in = SeaEstimator(prior=STALE, posterior=first.posterior)
    start = int(np.searchsorted(voyage.window.t_s, first.posterior.t_s - run_in.edge_s - 1e-9))
    new_only = run_in.update(voyage.window.slice(start, 1501))
    overlapping = SeaEstimator(prior=STALE, posterior=first.posterior).update(voyage.window.slice(0, 1501))
    np.testing.assert_array_equal(overlapping.params.to_vector(), new_only.params.to_vector())
    np.testing.assert_array_equal(overlapping.posterior.mean, new_only.posterior.mean)
    assert overlapping.environment == new_only.environment


def test_posterior_json_round_trip(voyage, batch):
    post = batch.posterior
    again = SeaPosterior.from_dict(json.loads(json.dumps(post.to_dict())))
    assert again is not None and again.t_s == post.t_s
    np.testing.assert_array_equal(again.mean, post.mean)
    np.testing.assert_array_equal(again.cov, post.cov)
    assert SeaPosterior.from_dict(None) is None
    assert SeaPosterior.from_dict({"mean": [0.0] * 3, "cov": [[1.0]], "t_s": 0.0}) is None
    # continuing from the stored posterior is continuing from the posterior
    more = shifted(sail(120.0, seed=7).window, 600.2)
    a = SeaEstimator(prior=STALE, posterior=post).update(more)
    b = SeaEstimator(prior=STALE, posterior=again).update(more)
    np.testing.assert_array_equal(a.params.to_vector(), b.params.to_vector())
    assert a.environment == b.environment


def test_arrival_cost_by_hand(batch):
    est = SeaEstimator(prior=STALE)
    mean, cov = est.arrival(0.0, 100.0)
    p = STALE.to_vector()
    rel = np.full(N_PARAMS, 0.5)
    rel[[0, 1, 4]] = 0.2  # the masses: known better than the damping
    hull_std = np.where(p == 0.0, np.maximum(ZERO_PRIOR_STD, 1e-6), rel * np.abs(p))
    std = np.concatenate(
        [hull_std, 0.5 * np.array([0.7, 0.8, 0.1]), [0.5, 0.5], [300.0, 300.0, 1500.0], np.full(6, 500.0)]
    )
    np.testing.assert_allclose(mean, np.concatenate([p, [0.7, 0.8, 0.1], np.zeros(5 + 6)]))
    np.testing.assert_allclose(cov, np.diag(std**2))
    # from a posterior: its covariance grown by exp(dt / forgetting_s) to the window's end, plus the
    # current's and the bias' random walks over the gap before the window
    post = batch.posterior
    mean, cov = SeaEstimator(prior=STALE, posterior=post).arrival(post.t_s + 20.0, post.t_s + 80.0)
    walk = np.zeros(N_POSTERIOR)
    walk[N_PARAMS + 3 : N_PARAMS + 5] = 0.005**2 * 20.0
    walk[N_PARAMS + 5 : N_PARAMS + 8] = np.array([20.0, 20.0, 25.0]) ** 2 * 20.0
    np.testing.assert_array_equal(mean, post.mean)
    np.testing.assert_allclose(cov, post.cov * math.exp(80.0 / est.forgetting_s) + np.diag(walk), rtol=1e-12)


@pytest.fixture(scope="module")
def stepped():
    """A hull whose damping steps +30% at 300 s, sailed for 1200 s and estimated every 60 s, each
    window the last 300 s as the twin reads them, each continuing the previous posterior."""
    after = DriftConfig.apply(STALE, 1.0, 1.3 * 1.3)
    trip = sail(1200.0, seed=0, hull_after=after, t_switch_s=300.0)
    w = trip.window
    estimates = {}
    posterior = None
    for end in range(300, w.t_s.size, 300):
        est = SeaEstimator(prior=STALE, posterior=posterior).update(w.slice(max(end - 1500, 0), end + 1))
        posterior = est.posterior
        estimates[round(float(w.t_s[end]))] = est
    return trip, after, estimates


def _followed(stepped, t_s: int) -> tuple[np.ndarray, np.ndarray]:
    """The damping-force errors at ``t_s`` against the new and the old hull, on the motion since the step."""
    trip, after, estimates = stepped
    since = trip.nu_r[trip.window.t_s >= 300.0]
    est = estimates[t_s]
    return damping_force_error(est.params, after, since), damping_force_error(est.params, TRUE_HULL, since)


def test_forgetting_surge_follows_a_hull_that_steps(stepped):
    trip, after, estimates = stepped
    assert estimates[1200].posterior.t_s == 1185.0  # the low-pass's edge before the window's end
    # before the step: converged on the old hull
    before = trip.nu_r[trip.window.t_s <= 300.0]
    assert np.all(damping_force_error(estimates[300].params, TRUE_HULL, before) < FORCE_TOL)
    assert np.all(damping_force_error(TRUE_HULL, after, before) > 0.2)
    # 900 s after it (two forgetting time constants): nearer the new hull in surge
    # (measured: against the new hull 0.075, against the old 0.23)
    to_new, to_old = _followed(stepped, 1200)
    assert to_new[0] < to_old[0], (to_new, to_old)
    assert to_new[0] < 0.15, to_new


@pytest.mark.xfail(
    strict=True,
    reason="at_sea: 900 s after a +30% step the chained yaw damping is as near the old hull as the new "
    "(measured, seed 0: 0.137 against the new, 0.128 against the old): the 0.1 Hz wave filter leaves "
    "these 1 s input kicks little yaw excitation, so the arrival cost holds it",
)
def test_forgetting_yaw_follows_a_hull_that_steps(stepped):
    to_new, to_old = _followed(stepped, 1200)
    assert to_new[2] < to_old[2], (to_new, to_old)


@pytest.mark.xfail(
    strict=True,
    reason="at_sea: the chained estimate's sway damping moves away from a hull whose damping stepped +30% "
    "(measured, seed 0: 900 s after the step its sway damping-force error is 0.24 against the new hull and 0.01 "
    "against the old); a fresh fit of the 300 s after the step gets 0.013",
)
def test_forgetting_sway_follows_a_hull_that_steps(stepped):
    to_new, to_old = _followed(stepped, 1200)
    assert to_new[1] < to_old[1], (to_new, to_old)


def test_in_calm_air_the_wind_coefficients_stay_where_they_were():
    """An anemometer in calm air measures the own motion only: the wind's share of the air force
    is nil, and the coefficients (determined by nothing) keep the arrival cost's values."""
    calm_air = sail(300.0, seed=1, wind=(0.0, 0.0))
    assert calm_air.window.has_anemometer
    est = SeaEstimator(prior=STALE).update(calm_air.window)
    np.testing.assert_array_equal(est.environment.wind_coefficients.vector(), WindCoefficients().vector())
    np.testing.assert_array_equal(est.posterior.mean[N_PARAMS : N_PARAMS + 3], WindCoefficients().vector())
    # the hull is learned as with the anemometer withheld (measured, seeds 0-2: within 0.002)
    blind = SeaEstimator(prior=STALE).update(without(calm_air.window, "wind_speed_mps", "wind_angle_rad"))
    errors = damping_force_error(est.params, TRUE_HULL, calm_air.nu_r)
    np.testing.assert_allclose(errors, damping_force_error(blind.params, TRUE_HULL, calm_air.nu_r), atol=0.005)
    assert np.all(errors < FORCE_TOL), errors


def test_straight_ahead_holds_the_hull_and_carries_the_posterior_on(voyage, batch):
    trip = sail(900.0, seed=0, straight=True)
    window = trip.window.slice(3000)  # the last 300 s: settled at one speed and heading
    assert np.ptp(window.states[:, 2]) < 0.05
    est = SeaEstimator(prior=STALE).update(window)
    # at one speed and heading no hull parameter is determined (surge damping and a steady force,
    # the bias and the wave drift's at that heading, are the same thing): the hull is held
    expected = np.zeros(N_PARAMS, bool)
    np.testing.assert_array_equal(est.identified, expected)
    held = ~expected
    np.testing.assert_array_equal(est.params.to_vector()[held], STALE.to_vector()[held])
    # the posterior carries what the window excites on (the quadratic surge damping), not the rest
    unexcited = np.ones(N_PARAMS, bool)
    unexcited[PARAM_NAMES.index("d_q_u")] = False
    np.testing.assert_array_equal(est.posterior.mean[:N_PARAMS][unexcited], STALE.to_vector()[unexcited])
    assert est.posterior.t_s == window.t_s[-1] - SeaEstimator().edge_s
    # after a voyage that determined the hull, a straight stretch keeps what it learned
    post = batch.posterior
    on = SeaEstimator(prior=STALE, posterior=post).update(shifted(window, post.t_s + 0.2))
    # (with the posterior the steady force is known well enough that the quadratic surge damping is
    # determined again; the rest is held where the voyage put it)
    expected, held = ~unexcited, unexcited
    np.testing.assert_array_equal(on.identified, expected)
    # (the published hull clips the posterior's damping at 0: it may sit a hair below its bound)
    np.testing.assert_allclose(on.params.to_vector()[held], post.mean[:N_PARAMS][held], rtol=1e-12, atol=1e-6)
    assert on.posterior.t_s == pytest.approx(post.t_s + 0.2 + window.span_s - SeaEstimator().edge_s)
    errors = damping_force_error(on.params, TRUE_HULL, voyage.nu_r)
    assert np.all(errors < FORCE_TOL), errors


def test_a_spiking_log_is_down_weighted_and_counted(voyage):
    window = voyage.window.slice(0, 1501)
    clean = SeaEstimator(prior=STALE).update(window)
    sensors = window.sensors.copy()
    spikes = np.arange(100, 1400, 260)  # five samples with the log 1.5 m/s off
    sensors[spikes, SENSOR_FIELDS.index("u_w")] += 1.5
    spiky = SeaEstimator(prior=STALE).update(TelemetryWindow(window.t_s, window.states, window.inputs, sensors=sensors))
    assert clean.outliers == 0
    # each spike moves its interval's mean log reading by 1.5 / 11 = 0.14 m/s, many sigmas
    assert spiky.outliers >= 4, spiky.outliers
    # the estimate is the clean one's within a little (measured: current errors 0.047 clean, 0.044
    # with the spikes; Huber's loss caps each spike's pull, it does not remove it)
    assert current_error(spiky) < current_error(clean) + 0.02
    errors = damping_force_error(spiky.params, TRUE_HULL, voyage.nu_r)
    assert np.all(errors < damping_force_error(clean.params, TRUE_HULL, voyage.nu_r) + 0.02), errors
