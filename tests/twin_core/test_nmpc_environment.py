"""The NMPC and the twin's prediction in the twin's environment (current, true wind, bias)."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from twin_core import twin as tw
from twin_core.environment import Environment, EnvironmentBatch, WindCoefficients
from twin_core.experiments.nmpc_benchmark import bench_obstacles
from twin_core.nmpc.controller import environment_parameters
from twin_core.nmpc.dynamics import casadi_environment_derivative
from twin_core.twin.prediction import is_calm, model_disturbance
from twin_core.vessel import VesselParams, state_derivative_terms, step, step_many
from twin_core.whatif import simulate

#: the heading-reversal closed loop (benchmarking.heading_reversal_run, 0 and 5 obstacles) of the
#: NMPC as it was before it knew the environment (model + d only; commit a9ce7e6): states, taus
REFERENCE = Path(__file__).parent / "references" / "nmpc_heading_reversal_calm.npz"
STEADY_5 = 50.0 * 5.0 + 135.0 * 5.0**2  # Telemetron's surge damping at 5 m/s through the water


def _heading_reversal(mpc, with_obstacles):
    """The benchmark's loop (twin_core.experiments.nmpc_benchmark.heading_reversal_run), recording the states
    and the applied inputs."""
    truth = VesselParams.telemetron()
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    slots = bench_obstacles() if with_obstacles else []
    mpc.set_obstacles(slots)
    states, taus = [x.copy()], []
    for k in range(240):
        if with_obstacles:
            shift = [(s.velocity_ne[0] * k, s.velocity_ne[1] * k) for s in slots]
            mpc.set_obstacles(
                [
                    replace(s, a_ne=(s.a_ne[0] + dn, s.a_ne[1] + de), b_ne=(s.b_ne[0] + dn, s.b_ne[1] + de))
                    for s, (dn, de) in zip(slots, shift, strict=True)
                ]
            )
        sol = mpc.solve(x, math.pi if (k // 60) % 2 == 0 else 0.0, 5.0)
        assert sol.success
        taus.append(sol.tau)
        x = step(truth, x, sol.tau, 1.0, substeps=4)
        states.append(x.copy())
    return np.array(states), np.array(taus)


@pytest.mark.parametrize("obstacles", [0, 5])
def test_calm_environment_gives_the_previous_solutions(mpc, obstacles):
    """Zero current and no wind: the heading-reversal test as the NMPC sailed it before the
    environment was part of its model (a recorded reference), up to floating point."""
    ref = np.load(REFERENCE)
    mpc.set_environment(Environment())
    states, taus = _heading_reversal(mpc, obstacles > 0)
    assert np.abs(states - ref[f"states{obstacles}"]).max() < 1e-6
    assert np.abs(taus - ref[f"tau{obstacles}"]).max() < 1e-4  # N, of thousands


def test_the_ocp_model_is_the_replays_model():
    """The NMPC's x_dot (CasADi) equals the what-if's (step_many's EnvironmentBatch) at random
    states in a current and a wind, and with no wind known the air does nothing."""
    import casadi as ca

    rng = np.random.default_rng(4)
    params = VesselParams.telemetron()
    names = ("current", "wind", "wind_coefficients", "wave_drift")
    x, tau, d = ca.SX.sym("x", 6), ca.SX.sym("tau", 2), ca.SX.sym("d", 3)
    p, env = ca.SX.sym("p", 14), {n: ca.SX.sym(n, k) for n, k in zip(names, (2, 2, 6, 6), strict=True)}
    f = ca.Function("f", [x, tau, d, p, *env.values()], [casadi_environment_derivative(x, tau, d, p, env)])
    coefficients = WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.15, frontal_area_m2=5.0)
    for wind in ((7.0, 2.0), None):
        environment = Environment(
            current_ne_mps=(0.4, -0.3),
            wind_speed_mps=None if wind is None else wind[0],
            wind_from_rad=None if wind is None else wind[1],
            wind_coefficients=coefficients,
            bias_force=(120.0, -40.0, 300.0),
            wave_drift=(80.0, -30.0, 150.0, 60.0, -90.0, 40.0),
        )
        batch = EnvironmentBatch.of(environment, 1)
        par = environment_parameters(environment)
        for _ in range(5):
            s = rng.normal(size=6) * [10, 10, 2, 3, 0.5, 0.1]
            u = rng.normal(size=2) * [3000.0, 500.0]
            force, nu_c = batch([np.array([v]) for v in s])
            want = state_derivative_terms(
                list(s),
                u[0],
                u[1],
                [c.item() for c in force],
                params.to_vector(),
                np.sin,
                np.cos,
                [c.item() for c in nu_c],
            )
            # the bias is the caller's d in the NMPC
            got = f(s, u, environment.bias_force, params.to_vector(), *(par[n] for n in names))
            np.testing.assert_allclose(np.asarray(got).ravel(), np.ravel(want), rtol=1e-6, atol=1e-9)


def test_environment_parameters():
    """The wind's velocity over ground TO (no trigonometry in the OCP); no known wind: no force."""
    wind = environment_parameters(
        Environment(current_ne_mps=(0.2, -0.1), wind_speed_mps=8.0, wind_from_rad=math.pi / 2)
    )
    np.testing.assert_allclose(wind["current"], [0.2, -0.1])
    np.testing.assert_allclose(wind["wind"], [0.0, -8.0], atol=1e-12)  # from the east: the air goes west
    np.testing.assert_allclose(wind["wind_coefficients"], [0.7, 0.8, 0.1, 4.0, 12.0, 8.45])
    calm = environment_parameters(Environment())
    np.testing.assert_array_equal(calm["wind"], 0.0)
    np.testing.assert_array_equal(calm["wind_coefficients"][:3], 0.0)


def _cruise(mpc, environment, psi, u, v, u_des):
    mpc.reset()
    mpc.set_environment(environment)
    sol = mpc.solve([0.0, 0.0, psi, u, v, 0.0], psi, u_des)
    assert sol.success
    return sol


def test_a_current_moves_the_plan_by_the_current_times_the_horizon(mpc):
    """Settled in the water (over ground = through the water + the current), holding the same
    speed through the water: the hull's plan is the same and its positions move by the current
    times the time, c N dt = 0.5 m/s x 10 s = 5 m along the course at the end."""
    psi, c = 0.5, 0.5
    course = np.array([math.cos(psi), math.sin(psi)])
    calm = _cruise(mpc, Environment(), psi, 5.0, 0.0, 5.0)
    along = _cruise(mpc, Environment(current_ne_mps=tuple(c * course)), psi, 5.0 + c, 0.0, 5.0 + c)
    t = mpc.config.dt_s * np.arange(mpc.config.horizon + 1)
    np.testing.assert_allclose(along.states[:, :2] - calm.states[:, :2], np.outer(c * t, course), atol=1e-3)
    assert np.linalg.norm(along.states[-1, :2] - calm.states[-1, :2]) == pytest.approx(5.0, abs=1e-3)
    # the thrust of 5 m/s through the water, not of 5.5 m/s
    assert along.tau[0] == pytest.approx(calm.tau[0], rel=1e-4) and calm.tau[0] == pytest.approx(STEADY_5, rel=0.02)
    # across the course: the hull sways with the water at the same thrust and heading
    cross = np.array([-math.sin(psi), math.cos(psi)])
    side = _cruise(mpc, Environment(current_ne_mps=tuple(0.4 * cross)), psi, 5.0, 0.4, 5.0)
    np.testing.assert_allclose(side.states[:, :2] - calm.states[:, :2], np.outer(0.4 * t, cross), atol=1e-3)
    np.testing.assert_allclose(side.states[:, 2], psi, atol=1e-3)
    assert side.tau[0] == pytest.approx(calm.tau[0], rel=1e-4)


def test_a_head_wind_takes_more_thrust_to_hold_speed(mpc):
    """10 m/s from ahead at 5 m/s: the air meets the hull at 15 m/s; the wind's share is the drag
    beyond the still air's at 5 m/s (in the hull's calm-water resistance),
    X = -c_x rho/2 A_F (15^2 - 5^2) = -0.7 x 0.6125 x 4 x 200 = -343.0 N; the first tau_u rises by that."""
    drag = 0.7 * 0.5 * 1.225 * 4.0 * (15.0**2 - 5.0**2)
    calm = _cruise(mpc, Environment(), 0.0, 5.0, 0.0, 5.0)
    head = _cruise(mpc, Environment(wind_speed_mps=10.0, wind_from_rad=0.0), 0.0, 5.0, 0.0, 5.0)
    assert head.tau[0] - calm.tau[0] == pytest.approx(drag, rel=0.01)
    assert head.tau[0] == pytest.approx(STEADY_5 + drag, rel=0.02)
    # it holds speed (the last stage's input is free: its thrust only costs)
    np.testing.assert_allclose(head.states[:-1, 3], calm.states[:-1, 3], atol=2e-3)
    # a wind from astern pushes: less thrust (the air meets the hull at 5 m/s from astern, and
    # the still air's 5 m/s from ahead is gone)
    astern = _cruise(mpc, Environment(wind_speed_mps=10.0, wind_from_rad=math.pi), 0.0, 5.0, 0.0, 5.0)
    assert calm.tau[0] - astern.tau[0] == pytest.approx(0.7 * 0.5 * 1.225 * 4.0 * 2.0 * 5.0**2, rel=0.01)
    # at rest in a measured calm (the air still relative to the hull): a finite, converged solve
    still = _cruise(mpc, Environment(wind_speed_mps=0.0, wind_from_rad=0.0), 0.0, 0.0, 0.0, 0.0)
    assert np.all(np.isfinite(still.states)) and np.allclose(still.tau, 0.0, atol=1.0)


def _revision(environment, disturbance=(0.0, 0.0, 0.0)):
    rev = tw.TwinRevision.initial(VesselParams.telemetron())
    return replace(rev, environment=environment, disturbance_estimate=np.asarray(disturbance, float))


def test_the_prediction_rolls_out_the_what_if(mpc):
    """Beyond the NMPC's horizon the prediction steps the model in the revision's environment:
    the what-if replay of the applied inputs (twin_core.whatif.simulate), to floating point; the
    NMPC's d is the environment's bias (the observer's estimate would count the residual twice)."""
    environment = Environment(
        current_ne_mps=(0.3, -0.2), wind_speed_mps=8.0, wind_from_rad=2.5, bias_force=(-150.0, 60.0, 200.0)
    )
    rev = _revision(environment, disturbance=(-900.0, 0.0, 0.0))
    assert not is_calm(environment)
    np.testing.assert_array_equal(model_disturbance(rev), environment.bias_force)
    state = np.array([10.0, -5.0, 0.3, 4.5, 0.1, 0.0])
    pred = tw.predict(mpc, rev, state, 100.0, None, 14)
    assert pred.states.shape == (15, 6) and pred.solver_failures == 0
    assert mpc.environment is environment and np.array_equal(mpc.disturbance, environment.bias_force)
    replay = simulate(rev.params, environment, state, pred.inputs, mpc.config.dt_s)
    np.testing.assert_allclose(pred.states, replay.states, rtol=0.0, atol=1e-9)


def test_a_calm_prediction_uses_the_observers_estimate(mpc):
    """Nothing estimated of the environment: d = the observer's estimate, in the NMPC and in the
    rollout (the model stepped with d), as before."""
    d = np.array([-600.0, 50.0, 100.0])
    rev = _revision(Environment(), disturbance=d)
    assert is_calm(rev.environment)
    state = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    pred = tw.predict(mpc, rev, state, 0.0, None, 12)
    np.testing.assert_array_equal(mpc.disturbance, d)
    x = state.reshape(1, 6)
    for tau in pred.inputs:
        x = step_many(rev.params, x, tau.reshape(1, 2), np.array([1.0]), d.reshape(1, 3), substeps=4)
    np.testing.assert_allclose(pred.states[-1], x[0], atol=1e-9)
    # a bias alone makes the environment not calm
    assert not is_calm(Environment(bias_force=(0.0, 1.0, 0.0)))
    assert not is_calm(Environment(wind_speed_mps=0.0, wind_from_rad=0.0))
