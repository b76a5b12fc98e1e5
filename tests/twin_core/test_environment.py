"""twin_core.environment: the wind force, apparent and true wind, the current in body axes, the
environment's JSON, the batch environment inside vessel.step_many, the sensors' wind and current,
the what-if replay, and the simulator's truth using the same wind model. Numbers are hand-computed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from twin_core.disturbances import (
    CurrentConfig,
    Disturbance,
    DisturbanceConfig,
    WindConfig,
    wind_force_body,
)
from twin_core.environment import (
    NO_WAVE_DRIFT,
    RHO_AIR_KG_M3,
    Environment,
    EnvironmentBatch,
    WindCoefficients,
    air_velocity_body,
    apparent_wind,
    current_body,
    held_true_wind,
    measured_current,
    measured_true_wind,
    true_wind,
    wave_drift_force,
)
from twin_core.telemetry import SENSOR_FIELDS, TelemetryWindow
from twin_core.vessel import VesselParams, body_force_terms, step, step_many, wrap_angle
from twin_core.whatif import simulate

HULL = VesselParams.telemetron()
COEF = WindCoefficients()  # c_x 0.7, c_y 0.8, c_n 0.1; A_F 4 m2, A_L 12 m2, L 8.45 m


def _angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(wrap_angle(a - b)) < tol


# --- the wind force ------------------------------------------------------------------------------


def test_beam_wind_from_starboard_on_a_vessel_at_rest():
    # heading north at rest, 5 m/s from the east: the air moves west, i.e. to port
    a_u, a_v = air_velocity_body(5.0, math.pi / 2, 0.0, 0.0, 0.0)
    assert a_u == pytest.approx(0.0, abs=1e-12) and a_v == pytest.approx(-5.0)
    speed, angle = apparent_wind(5.0, math.pi / 2, 0.0, 0.0, 0.0)
    assert speed == pytest.approx(5.0) and angle == pytest.approx(math.pi / 2)
    x, y, n = COEF.force_from_air(a_u, a_v)
    # Y = -c_y q A_L = -0.8 * 0.5 * 1.225 * 25 * 12 = -147 N: pushed to port
    assert y == pytest.approx(-147.0, rel=1e-12)
    assert x == pytest.approx(0.0, abs=1e-9) and n == pytest.approx(0.0, abs=1e-9)
    xa, ya, na = COEF.force_apparent(5.0, math.pi / 2)
    assert (xa, ya, na) == pytest.approx((0.0, -147.0, 0.0), abs=1e-9)


def test_head_wind():
    a_u, a_v = air_velocity_body(10.0, 0.0, 0.0, 0.0, 0.0)
    assert (a_u, a_v) == pytest.approx((-10.0, 0.0), abs=1e-12)
    q = 0.5 * 1.225 * 100.0
    x, y, n = COEF.force_from_air(a_u, a_v)
    # X = -c_x q A_F = -0.7 * 61.25 * 4 = -171.5 N
    assert x == pytest.approx(-0.7 * q * 4.0) == pytest.approx(-171.5)
    assert y == pytest.approx(0.0, abs=1e-9) and n == pytest.approx(0.0, abs=1e-9)


def test_wind_from_45_degrees_turns_the_bow_away():
    v = 8.0
    q = 0.5 * RHO_AIR_KG_M3 * v * v  # 39.2 Pa
    x, y, n = COEF.force_apparent(v, math.radians(45.0))
    assert n == pytest.approx(-0.1 * math.sin(math.radians(90.0)) * q * 12.0 * 8.45) == pytest.approx(-397.488)
    assert x == pytest.approx(-0.7 * math.cos(math.radians(45.0)) * q * 4.0)
    assert y == pytest.approx(-0.8 * math.sin(math.radians(45.0)) * q * 12.0)
    # from port the moment changes sign, from astern the surge force does
    assert COEF.force_apparent(v, math.radians(-45.0))[2] == pytest.approx(-n)
    assert COEF.force_apparent(v, math.radians(135.0))[0] == pytest.approx(-x)


def test_force_forms_agree_with_fossen_for_random_winds():
    rng = np.random.default_rng(3)
    coef = WindCoefficients(c_x=0.55, c_y=0.95, c_n=0.13, frontal_area_m2=3.0, lateral_area_m2=10.0, length_m=7.0)
    speed = rng.uniform(0.5, 15.0, 50)
    angle = rng.uniform(-math.pi, math.pi, 50)
    q = 0.5 * RHO_AIR_KG_M3 * speed**2
    fossen = np.stack(
        [
            -0.55 * np.cos(angle) * q * 3.0,
            -0.95 * np.sin(angle) * q * 10.0,
            -0.13 * np.sin(2.0 * angle) * q * 10.0 * 7.0,
        ],
        axis=1,
    )
    apparent = np.stack(coef.force_apparent(speed, angle), axis=1)
    np.testing.assert_allclose(apparent, fossen, rtol=1e-12, atol=1e-9)
    # the air velocity form (what the simulator and the replays use), sample by sample
    for i in range(10):
        a_u, a_v = -speed[i] * math.cos(angle[i]), -speed[i] * math.sin(angle[i])
        np.testing.assert_allclose(coef.force_from_air(a_u, a_v), fossen[i], rtol=1e-12, atol=1e-9)
    # the regressors: force per unit coefficient, one coefficient per axis; on a hull at rest the
    # wind's share is the whole air force
    zero = np.zeros(50)
    reg = coef.regressors_apparent(speed, angle, zero, zero)
    assert reg.shape == (50, 3)
    np.testing.assert_allclose(reg * coef.vector(), fossen, rtol=1e-12, atol=1e-9)
    # on a moving hull, the air force less the still air's at its motion
    u, v = np.linspace(0.0, 8.0, 50), np.linspace(-1.0, 1.0, 50)
    still = np.stack(coef.force_from_air(-u, -v, np.sqrt), axis=1)
    np.testing.assert_allclose(
        coef.regressors_apparent(speed, angle, u, v) * coef.vector(), fossen - still, rtol=1e-9, atol=1e-9
    )


def test_wind_force_is_nil_in_still_air_and_the_excess_over_it_in_wind():
    """The still-air drag of the own motion is in the hull's calm-water damping: the wind's share
    is what the wind adds to it."""
    u, v = 6.0, 0.4
    # still air: the air relative to the hull is minus the own motion
    assert COEF.wind_force(-u, -v, u, v) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # a 5 m/s head wind on a hull at 6 m/s: (11^2 - 6^2) q-units of frontal drag, by hand
    x, y, n = COEF.wind_force(-11.0, 0.0, 6.0, 0.0)
    assert x == pytest.approx(-COEF.c_x * 0.5 * 1.225 * COEF.frontal_area_m2 * (121.0 - 36.0))
    assert y == pytest.approx(0.0) and n == pytest.approx(0.0)
    # at rest it is the whole air force
    np.testing.assert_allclose(COEF.wind_force(-3.0, 2.0, 0.0, 0.0), COEF.force_from_air(-3.0, 2.0), rtol=1e-12)


def test_wind_force_is_linear_in_the_coefficients():
    speed, angle = 7.0, 0.6
    base = np.array(COEF.force_apparent(speed, angle))
    doubled = np.array(COEF.with_vector([0.7, 1.6, 0.1]).force_apparent(speed, angle))
    np.testing.assert_allclose(doubled, base * [1.0, 2.0, 1.0], rtol=1e-12)
    tripled = np.array(COEF.with_vector(3.0 * COEF.vector()).force_apparent(speed, angle))
    np.testing.assert_allclose(tripled, 3.0 * base, rtol=1e-12)
    zero = COEF.with_vector([0.0, 0.0, 0.0]).force_apparent(speed, angle)
    assert zero == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # with_vector keeps the areas
    assert COEF.with_vector([1, 2, 3]).lateral_area_m2 == COEF.lateral_area_m2


def test_scales_and_coefficient_json():
    k_x, k_y, k_n = COEF.scales()
    assert k_x == pytest.approx(0.5 * 1.225 * 4.0)
    assert k_y == pytest.approx(0.5 * 1.225 * 12.0)
    assert k_n == pytest.approx(1.225 * 12.0 * 8.45)
    coef = WindCoefficients(c_x=0.61, c_y=0.92, c_n=0.11, frontal_area_m2=3.5)
    data = coef.to_dict()
    assert set(data) == {"c_x", "c_y", "c_n", "frontal_area_m2", "lateral_area_m2", "length_m"}
    assert WindCoefficients.from_dict(json.loads(json.dumps(data))) == coef
    assert WindCoefficients.from_dict(None) == WindCoefficients()
    assert WindCoefficients.from_dict({"c_y": 1.1, "unknown": 5}) == WindCoefficients(c_y=1.1)


# --- apparent and true wind ----------------------------------------------------------------------


def test_apparent_wind_of_own_motion_is_a_head_wind():
    speed, angle = apparent_wind(0.0, 1.234, 0.0, 3.0, 0.0)
    assert speed == pytest.approx(3.0) and angle == pytest.approx(0.0, abs=1e-12)
    # heading east at 3 m/s: still from ahead
    speed, angle = apparent_wind(0.0, 0.0, math.pi / 2, 3.0, 0.0)
    assert speed == pytest.approx(3.0) and angle == pytest.approx(0.0, abs=1e-12)
    # no wind, no motion: nothing (angle 0 by convention)
    assert apparent_wind(0.0, 0.5, 0.3, 0.0, 0.0) == (0.0, 0.0)


def test_apparent_wind_angle_convention():
    # heading north at rest, wind from the east: from starboard, +pi/2
    assert apparent_wind(5.0, math.pi / 2, 0.0, 0.0, 0.0) == pytest.approx((5.0, math.pi / 2))
    # heading east at rest, wind from the north: from port, -pi/2
    assert apparent_wind(5.0, 0.0, math.pi / 2, 0.0, 0.0) == pytest.approx((5.0, -math.pi / 2))
    # heading north at 3 m/s, 4 m/s from the east: 5 m/s from atan2(4, 3) to starboard
    speed, angle = apparent_wind(4.0, math.pi / 2, 0.0, 3.0, 0.0)
    assert speed == pytest.approx(5.0) and angle == pytest.approx(math.atan2(4.0, 3.0))
    # heading north, sway to port at 2 m/s in calm air: the air comes from port
    assert apparent_wind(0.0, 0.0, 0.0, 0.0, -2.0) == pytest.approx((2.0, -math.pi / 2))
    # from astern: |angle| = pi, in [-pi, pi)
    speed, angle = apparent_wind(0.0, 0.0, 0.0, -3.0, 0.0)
    assert speed == pytest.approx(3.0) and abs(angle) == pytest.approx(math.pi) and -math.pi <= angle < math.pi


def test_true_wind_by_hand():
    # the 3-4-5 case back: 5 m/s from atan2(4, 3) on a vessel heading north at 3 m/s
    speed, from_rad = true_wind(5.0, math.atan2(4.0, 3.0), 0.0, 3.0, 0.0)
    assert speed == pytest.approx(4.0) and from_rad == pytest.approx(math.pi / 2)
    # at rest heading east, apparent from port = true from the north
    speed, from_rad = true_wind(5.0, -math.pi / 2, math.pi / 2, 0.0, 0.0)
    assert speed == pytest.approx(5.0) and _angle_close(float(from_rad), 0.0)


def test_true_apparent_round_trip_random():
    rng = np.random.default_rng(11)
    for _ in range(200):
        ws, wf = rng.uniform(0.5, 15.0), rng.uniform(-math.pi, math.pi)
        psi, u, v = rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 8.0), rng.uniform(-1.5, 1.5)
        a_speed, a_angle = apparent_wind(ws, wf, psi, u, v)
        assert -math.pi <= a_angle < math.pi
        t_speed, t_from = true_wind(a_speed, a_angle, psi, u, v)
        assert float(t_speed) == pytest.approx(ws, rel=1e-9)
        assert -math.pi <= float(t_from) < math.pi
        assert _angle_close(float(t_from), wf, 1e-9)
    # arrays too
    speed = rng.uniform(1.0, 10.0, 20)
    frm = rng.uniform(-math.pi, math.pi, 20)
    psi = rng.uniform(-math.pi, math.pi, 20)
    u, v = rng.uniform(0.0, 6.0, 20), rng.uniform(-1.0, 1.0, 20)
    app = np.array(
        [
            apparent_wind(float(a), float(b), float(c), float(d), float(e))
            for a, b, c, d, e in zip(speed, frm, psi, u, v, strict=True)
        ]
    )
    ts, tf = true_wind(app[:, 0], app[:, 1], psi, u, v)
    np.testing.assert_allclose(ts, speed, rtol=1e-9)
    np.testing.assert_allclose(wrap_angle(tf - frm), 0.0, atol=1e-9)


# --- the current in body axes --------------------------------------------------------------------


def test_current_body_rotations_by_hand():
    c = 0.4
    assert current_body((c, 0.0), 0.0) == pytest.approx((c, 0.0))  # heading north: from astern
    assert current_body((c, 0.0), math.pi / 2) == pytest.approx((0.0, -c))  # heading east: to port
    assert current_body((c, 0.0), math.pi) == pytest.approx((-c, 0.0))  # heading south: on the bow
    assert current_body((0.0, c), math.pi / 2) == pytest.approx((c, 0.0))  # east current, heading east
    assert current_body((0.0, c), 0.0) == pytest.approx((0.0, c))  # east current, heading north: to starboard
    # heading 30 deg, current (0.3 N, 0.2 E): u_c = 0.3 cos30 + 0.2 sin30, v_c = -0.3 sin30 + 0.2 cos30
    u_c, v_c = current_body((0.3, 0.2), math.radians(30.0))
    assert u_c == pytest.approx(0.3 * math.sqrt(3) / 2 + 0.1)
    assert v_c == pytest.approx(-0.15 + 0.2 * math.sqrt(3) / 2)
    # arrays with numpy's sin/cos, and the speed is kept
    psi = np.linspace(-3.0, 3.0, 7)
    uc, vc = current_body((0.3, 0.2), psi, np.sin, np.cos)
    np.testing.assert_allclose(np.hypot(uc, vc), math.hypot(0.3, 0.2))


# --- the environment's JSON ----------------------------------------------------------------------


def test_environment_json_round_trip_and_shape():
    env = Environment(
        current_ne_mps=(0.15, -0.26),
        current_std_mps=0.02,
        wind_speed_mps=6.0,
        wind_from_rad=-2.8,
        wind_coefficients=WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12),
        bias_force=(-10.0, 5.0, 20.0),
        wave_drift=(30.0, -40.0, 50.0, 60.0, -70.0, 80.0),
    )
    data = json.loads(json.dumps(env.to_dict()))
    assert data == {
        "current": {"north_mps": 0.15, "east_mps": -0.26, "std_mps": 0.02},
        "wind": {"speed_mps": 6.0, "from_rad": -2.8},
        "wind_coefficients": {
            "c_x": 0.6,
            "c_y": 0.9,
            "c_n": 0.12,
            "frontal_area_m2": 4.0,
            "lateral_area_m2": 12.0,
            "length_m": 8.45,
        },
        "bias_force": [-10.0, 5.0, 20.0],
        "wave_drift": [30.0, -40.0, 50.0, 60.0, -70.0, 80.0],
    }
    assert Environment.from_dict(data) == env
    # a body stored before the wave drift was estimated reads as none
    del data["wave_drift"]
    assert Environment.from_dict(data).wave_drift == NO_WAVE_DRIFT
    calm = Environment()
    assert not calm.has_wind
    assert calm.to_dict()["wind"] is None
    assert Environment.from_dict(json.loads(json.dumps(calm.to_dict()))) == calm
    assert Environment.from_dict(None) == calm and Environment.from_dict({}) == calm
    # a wind of 0 m/s is a known (calm) wind, not an unknown one
    still = Environment(wind_speed_mps=0.0, wind_from_rad=0.0)
    assert still.has_wind and still.to_dict()["wind"] == {"speed_mps": 0.0, "from_rad": 0.0}
    assert Environment.from_dict(still.to_dict()) == still


# --- the batch environment in vessel.step_many ---------------------------------------------------


def _states(k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(-50, 50, k),
            rng.uniform(-50, 50, k),
            rng.uniform(-math.pi, math.pi, k),
            rng.uniform(0.0, 6.0, k),
            rng.uniform(-0.5, 0.5, k),
            rng.uniform(-0.1, 0.1, k),
        ]
    )


def test_calm_environment_batch_equals_step_many_without_one():
    x = _states(5)
    tau = np.tile([5000.0, 800.0], (5, 1))
    dt = np.full(5, 0.5)
    env = EnvironmentBatch.of(Environment(), 5)
    assert np.all(np.isnan(env.wind))
    np.testing.assert_array_equal(
        step_many(HULL, x, tau, dt, substeps=2, environment=env), step_many(HULL, x, tau, dt, substeps=2)
    )


def test_hull_at_rest_in_a_current_feels_the_damping_of_minus_the_current():
    psi, cur = 0.3, (0.4, -0.2)
    x = np.array([[10.0, 20.0, psi, 0.0, 0.0, 0.0]])
    env = EnvironmentBatch.of(Environment(current_ne_mps=cur), 1)
    force, nu_c = env([x[:, i] for i in range(6)])
    u_c = math.cos(psi) * 0.4 + math.sin(psi) * (-0.2)
    v_c = -math.sin(psi) * 0.4 + math.cos(psi) * (-0.2)
    assert float(nu_c[0][0]) == pytest.approx(u_c) and float(nu_c[1][0]) == pytest.approx(v_c)
    assert [float(f[0]) for f in force] == [0.0, 0.0, 0.0]
    # the hull at rest over ground moves at -nu_c through the water: D(-nu_c)(-nu_c) opposes it,
    # i.e. the water drags the hull along with +D(nu_c) nu_c
    p = HULL.to_vector()
    f_u = (p[5] + p[8] * abs(u_c) + p[11] * u_c**2) * u_c
    f_v = (p[6] + p[9] * abs(v_c) + p[12] * v_c**2) * v_c
    terms = body_force_terms((0.0, 0.0, 0.0), 0.0, 0.0, (0.0, 0.0, 0.0), p, (u_c, v_c))
    assert terms == pytest.approx((f_u, f_v, 0.0))
    # the first RK4 derivative inside step_many: a tiny step is Euler on it
    h = 1e-4
    x1 = step_many(HULL, x, np.zeros((1, 2)), np.array([h]), environment=env)
    nu_dot = (x1[0, 3:] - x[0, 3:]) / h
    assert nu_dot[0] == pytest.approx(f_u / HULL.m11, rel=1e-3)
    assert nu_dot[1] == pytest.approx(f_v / HULL.m22, rel=1e-3)
    assert abs(nu_dot[2]) < 1e-9
    assert f_u > 0.0 and f_v < 0.0  # along the current's body components


def test_hull_drifting_with_the_current_stays_drifting():
    psi, cur = 1.1, (0.3, 0.25)
    u_c, v_c = current_body(cur, psi)
    x = np.array([[0.0, 0.0, psi, u_c, v_c, 0.0]])
    env = EnvironmentBatch.of(Environment(current_ne_mps=cur), 1)
    x1 = step_many(HULL, x, np.zeros((1, 2)), np.array([10.0]), substeps=40, environment=env)
    # no relative velocity, no damping; m11 = m22 and r = 0: no Coriolis either
    np.testing.assert_allclose(x1[0, 3:], [u_c, v_c, 0.0], atol=1e-12)
    np.testing.assert_allclose(x1[0, :3], [3.0, 2.5, psi], atol=1e-9)


def test_batch_wind_force_is_the_wind_share_at_the_state_plus_bias():
    x = _states(4, seed=2)
    winds = np.array([[6.0, 0.5], [9.0, -2.0], [np.nan, np.nan], [3.0, 3.0]])
    env = EnvironmentBatch(
        np.tile([0.2, -0.1], (4, 1)),
        winds,
        WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12),
        np.tile([10.0, -20.0, 30.0], (4, 1)),
    )
    force, nu_c = env([x[:, i] for i in range(6)])
    for i in range(4):
        expected = np.array([10.0, -20.0, 30.0])
        if np.isfinite(winds[i, 0]):
            a_u, a_v = air_velocity_body(winds[i, 0], winds[i, 1], x[i, 2], x[i, 3], x[i, 4])
            expected = expected + env.coefficients.wind_force(a_u, a_v, x[i, 3], x[i, 4])
        np.testing.assert_allclose([f[i] for f in force], expected, rtol=1e-12)
        np.testing.assert_allclose([nu_c[0][i], nu_c[1][i]], current_body((0.2, -0.1), x[i, 2]), rtol=1e-12)
    # take keeps rows
    sub = env.take(np.array([2, 0]))
    assert np.isnan(sub.wind[0, 0]) and sub.wind[1, 0] == 6.0 and sub.coefficients == env.coefficients


def test_step_many_in_an_environment_equals_vessel_step_with_the_same_callables():
    coef = WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12)
    wind, cur, bias = (8.0, 2.2), (0.3, -0.15), (-40.0, 25.0, 60.0)
    env = Environment(
        current_ne_mps=cur, wind_speed_mps=wind[0], wind_from_rad=wind[1], wind_coefficients=coef, bias_force=bias
    )

    def d(_t, s):
        x, y, n = coef.wind_force(*air_velocity_body(wind[0], wind[1], s[2], s[3], s[4]), s[3], s[4])
        return (x + bias[0], y + bias[1], n + bias[2])

    def c(_t, s):
        return current_body(cur, s[2])

    x0 = _states(3, seed=5)
    tau = np.array([[4000.0, 500.0], [9000.0, -1500.0], [0.0, 0.0]])
    batch = step_many(HULL, x0, tau, np.full(3, 1.0), substeps=4, environment=EnvironmentBatch.of(env, 3))
    for i in range(3):
        one = step(HULL, x0[i], tau[i], 1.0, d=d, nu_current=c, substeps=4)
        np.testing.assert_allclose(batch[i], one, rtol=1e-11, atol=1e-11)
    # and the environment matters: without it the states differ
    assert not np.allclose(batch, step_many(HULL, x0, tau, np.full(3, 1.0), substeps=4), atol=1e-4)


# --- the sensors' wind and current ---------------------------------------------------------------


def _window(states: np.ndarray, sensors: np.ndarray | None) -> TelemetryWindow:
    n = len(states)
    return TelemetryWindow(0.2 * np.arange(n), states, np.zeros((n, 2)), sensors=sensors)


def test_measured_current_is_ground_minus_water_velocity_in_ned():
    assert SENSOR_FIELDS == ("u_w", "v_w", "wind_speed_mps", "wind_angle_rad")
    states = np.array([[0.0, 0.0, math.pi / 2, 2.0, 0.5, 0.0], [0.0, 0.0, 0.0, 3.0, 0.0, 0.0]])
    sensors = np.array([[1.8, 0.6, np.nan, np.nan], [3.25, 0.1, np.nan, np.nan]])
    cur = measured_current(_window(states, sensors))
    assert cur is not None
    # heading east: body (0.2, -0.1) over the water -> north = -(-0.1) = 0.1, east = 0.2
    np.testing.assert_allclose(cur[0], [0.1, 0.2], atol=1e-12)
    # heading north: body (-0.25, -0.1) -> north -0.25, east -0.1
    np.testing.assert_allclose(cur[1], [-0.25, -0.1], atol=1e-12)
    # it is the inverse of current_body
    np.testing.assert_allclose(current_body(cur[0], math.pi / 2), [0.2, -0.1], atol=1e-12)


def test_measured_current_single_axis_log_and_no_log():
    states = np.array([[0.0, 0.0, math.pi / 2, 2.0, 0.5, 0.0]] * 2)
    single = np.array([[1.8, np.nan, np.nan, np.nan]] * 2)
    cur = measured_current(_window(states, single))
    assert cur is not None
    np.testing.assert_allclose(cur, [[0.0, 0.2]] * 2, atol=1e-12)  # v_w taken as v: no transverse current
    no_log = np.array([[np.nan, np.nan, 5.0, 0.3]] * 2)
    assert measured_current(_window(states, no_log)) is None
    assert measured_current(_window(states, None)) is None
    assert measured_true_wind(_window(states, None)) is None
    assert measured_true_wind(_window(states, single)) is None


def test_measured_true_wind_by_hand_with_nan_rows():
    # heading north at 3 m/s, apparent 5 m/s from atan2(4, 3): true 4 m/s from the east
    states = np.array([[0.0, 0.0, 0.0, 3.0, 0.0, 0.0]] * 3)
    sensors = np.array(
        [
            [np.nan, np.nan, 5.0, math.atan2(4.0, 3.0)],
            [np.nan, np.nan, np.nan, np.nan],
            [np.nan, np.nan, 3.0, 0.0],  # own motion only: calm air
        ]
    )
    wind = measured_true_wind(_window(states, sensors))
    assert wind is not None and wind.shape == (3, 2)
    np.testing.assert_allclose(wind[0], [4.0, math.pi / 2], atol=1e-12)
    assert np.all(np.isnan(wind[1]))
    assert wind[2, 0] == pytest.approx(0.0, abs=1e-12)


def test_wave_drift_harmonics_are_the_drift_of_a_sea_from_one_direction():
    """The truth's mean drift -(a_x cos g, a_y sin g, a_n sin 2g), g = theta - psi, is the
    harmonics' force with h = (-a_x cos theta, -a_x sin theta, -a_y sin theta, a_y cos theta,
    -a_n sin 2theta, a_n cos 2theta), at every heading."""
    from twin_core.disturbances import WaveConfig, wave_drift_force_body

    cfg, hs, theta = WaveConfig(), 0.7, 2.2
    scale = 0.5 * 1025.0 * 9.81 * cfg.length_m * (0.5 * hs) ** 2
    a_x, a_y, a_n = cfg.drift_c_x * scale, cfg.drift_c_y * scale, cfg.drift_c_n * scale * cfg.length_m
    h = (
        -a_x * math.cos(theta),
        -a_x * math.sin(theta),
        -a_y * math.sin(theta),
        a_y * math.cos(theta),
        -a_n * math.sin(2 * theta),
        a_n * math.cos(2 * theta),
    )
    for psi in np.linspace(-math.pi, math.pi, 13):
        np.testing.assert_allclose(
            wave_drift_force(h, psi), wave_drift_force_body(cfg, hs, theta, psi), rtol=1e-12, atol=1e-9
        )
    # a head sea on a hull heading north (theta = 0 = psi): pushed back, no sway, no yaw
    x, y, n = wave_drift_force((-100.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    assert (x, y, n) == (-100.0, 0.0, 0.0)
    # in a batch it acts at each replay's heading, on top of the bias
    states = [
        np.array([0.0, 0.0]),
        np.array([0.0, 0.0]),
        np.array([0.0, math.pi / 2]),
        np.zeros(2),
        np.zeros(2),
        np.zeros(2),
    ]
    batch = EnvironmentBatch(
        np.zeros((2, 2)), np.full((2, 2), np.nan), WindCoefficients(), np.tile([1.0, 2.0, 3.0], (2, 1)), np.array(h)
    )
    force, _ = batch(states)
    for i, psi in enumerate((0.0, math.pi / 2)):
        want = np.add(wave_drift_force(h, psi), [1.0, 2.0, 3.0])
        np.testing.assert_allclose([f[i] for f in force], want, rtol=1e-12)


def test_held_true_wind_is_the_mean_wind_velocity_of_the_span_up_to_each_sample():
    # at rest heading north, 1 Hz: the apparent wind is the true wind; from the north at 4 and 6
    # m/s in turn, then from the east at 5 m/s, one sample without a reading
    n = 25
    t = np.arange(n, dtype=float)
    states = np.zeros((n, 6))
    sensors = np.full((n, 4), np.nan)
    sensors[:20, 2] = np.where(np.arange(20) % 2 == 0, 4.0, 6.0)
    sensors[:20, 3] = 0.0
    sensors[20:, 2], sensors[20:, 3] = 5.0, math.pi / 2
    sensors[22] = np.nan
    w = TelemetryWindow(t, states, np.zeros((n, 2)), sensors=sensors)
    held = held_true_wind(w, span_s=10.0)
    assert held is not None and held.shape == (n, 2)
    np.testing.assert_allclose(held[0], [4.0, 0.0], atol=1e-12)  # one sample: itself
    # t 5..15: 11 samples, 6 of 6 m/s (odd t), 5 of 4
    np.testing.assert_allclose(held[15], [(6 * 6.0 + 5 * 4.0) / 11.0, 0.0], atol=1e-12)
    # t 14..24: the velocities add as vectors (north 6 samples of 4 or 6, east 4 of 5; one absent)
    north = (sensors[14:20, 2]).sum() / 10.0
    east = 4 * 5.0 / 10.0
    np.testing.assert_allclose(held[24], [math.hypot(north, east), math.atan2(east, north)], atol=1e-12)
    # no reading in the span: none held; no anemometer: None
    gap = sensors.copy()
    gap[:] = np.nan
    gap[0] = [np.nan, np.nan, 4.0, 0.0]
    held = held_true_wind(TelemetryWindow(t, states, np.zeros((n, 2)), sensors=gap), span_s=10.0)
    assert held is not None and np.all(np.isnan(held[11:])) and held[10, 0] == pytest.approx(4.0)
    assert held_true_wind(TelemetryWindow(t, states, np.zeros((n, 2)))) is None


# --- the what-if replay --------------------------------------------------------------------------


def test_simulate_from_rest_in_calm_water_stays_at_rest():
    out = simulate(HULL, Environment(), np.zeros(6), np.zeros((20, 2)), 0.5)
    np.testing.assert_array_equal(out.states, np.zeros((21, 6)))
    np.testing.assert_allclose(out.t_s, 0.5 * np.arange(21))
    with pytest.raises(ValueError, match="dt_s"):
        simulate(HULL, Environment(), np.zeros(6), np.zeros((2, 2)), 0.0)


def test_simulate_equals_step_many_by_hand():
    env = Environment(
        current_ne_mps=(0.2, 0.1),
        wind_speed_mps=7.0,
        wind_from_rad=-1.0,
        wind_coefficients=WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12),
        bias_force=(-30.0, 10.0, 40.0),
    )
    x0 = np.array([1.0, 2.0, 0.4, 4.0, 0.1, 0.02])
    inputs = np.column_stack([np.linspace(3000, 9000, 12), 1500.0 * np.sin(np.arange(12))])
    out = simulate(HULL, env, x0, inputs, 1.0)
    x = x0.reshape(1, 6)
    batch = EnvironmentBatch.of(env, 1)
    expected = [x0]
    for k in range(12):  # dt 1 s: 4 sub-steps of 0.25 s
        x = step_many(HULL, x, inputs[k : k + 1], np.array([1.0]), substeps=4, environment=batch)
        expected.append(x[0])
    np.testing.assert_array_equal(out.states, np.array(expected))
    assert out.environment == env
    # inputs are saturated to the hull's limits
    over = simulate(HULL, env, x0, inputs * 10.0, 1.0).states
    clipped = simulate(HULL, env, x0, HULL.limits.saturate(inputs * 10.0), 1.0).states
    np.testing.assert_array_equal(over, clipped)


def test_simulate_with_per_input_winds():
    env = Environment(wind_speed_mps=7.0, wind_from_rad=-1.0)
    x0 = np.array([0.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    inputs = np.tile([5000.0, 0.0], (6, 1))
    held = simulate(HULL, env, x0, inputs, 0.5)
    same = simulate(HULL, env, x0, inputs, 0.5, winds=np.tile([7.0, -1.0], (6, 1)))
    np.testing.assert_array_equal(held.states, same.states)
    winds = np.array([[7.0, -1.0], [12.0, 1.0], [np.nan, np.nan], [7.0, -1.0], [0.0, 0.0], [3.0, 3.0]])
    varied = simulate(HULL, env, x0, inputs, 0.5, winds=winds)
    np.testing.assert_array_equal(varied.states[1], held.states[1])  # the first input's wind is the same
    assert not np.allclose(varied.states[2], held.states[2])
    # step by step: a NaN row means no wind force for that input
    x = x0.reshape(1, 6)
    for k in range(6):
        batch = EnvironmentBatch.of(env, 1, winds[k : k + 1])
        x = step_many(HULL, x, inputs[k : k + 1], np.array([0.5]), substeps=2, environment=batch)
        np.testing.assert_array_equal(varied.states[k + 1], x[0])
    calm_step = step_many(HULL, varied.states[2:3], inputs[2:3], np.array([0.5]), substeps=2)
    np.testing.assert_array_equal(varied.states[3], calm_step[0])


# --- the simulator's truth uses the same wind model -----------------------------------------------


def test_truth_wind_force_equals_the_environment_force():
    cfg = WindConfig(c_x=0.6, c_y=0.9, c_n=0.12)
    rng = np.random.default_rng(7)
    for _ in range(20):
        state = [0.0, 0.0, rng.uniform(-3, 3), rng.uniform(0, 7), rng.uniform(-1, 1), rng.uniform(-0.2, 0.2)]
        ws, wf = rng.uniform(0, 15), rng.uniform(-3, 3)
        truth = wind_force_body(cfg, ws, wf, state)
        a_u, a_v = air_velocity_body(ws, wf, state[2], state[3], state[4])
        coef = cfg.coefficients()
        np.testing.assert_allclose(truth, coef.wind_force(a_u, a_v, state[3], state[4]), rtol=1e-12, atol=1e-12)
        speed, angle = apparent_wind(ws, wf, state[2], state[3], state[4])
        still = coef.force_from_air(-state[3], -state[4])
        np.testing.assert_allclose(truth, np.subtract(coef.force_apparent(speed, angle), still), rtol=1e-9, atol=1e-9)
    assert cfg.coefficients() == WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12)


def test_steady_disturbance_equals_the_environment_batch():
    wind_from, current_to = 2.0, math.radians(60.0)
    config = DisturbanceConfig(
        wind=WindConfig(speed_mps=6.0, speed_sigma_mps=0.0, direction_from_rad=wind_from, direction_sigma_rad=0.0),
        current=CurrentConfig(speed_mps=0.3, speed_sigma_mps=0.0, direction_to_rad=current_to, direction_sigma_rad=0.0),
    )
    dist = Disturbance(config, seed=4)
    env = Environment(
        current_ne_mps=(0.3 * math.cos(current_to), 0.3 * math.sin(current_to)),
        wind_speed_mps=6.0,
        wind_from_rad=wind_from,
        wind_coefficients=config.wind.coefficients(),
    )
    x = _states(6, seed=9)
    force, nu_c = EnvironmentBatch.of(env, 6)([x[:, i] for i in range(6)])
    for i in range(6):
        np.testing.assert_allclose(dist.tau_d(12.3, list(x[i])), [f[i] for f in force], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(
            dist.current_body(12.3, list(x[i])), [nu_c[0][i], nu_c[1][i]], rtol=1e-12, atol=1e-12
        )
