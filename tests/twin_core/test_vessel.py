import itertools
import math

import casadi as ca
import numpy as np
import pytest

from twin_core.vessel import (
    PARAM_NAMES,
    VesselLimits,
    VesselParams,
    casadi_state_derivative,
    coriolis_matrix,
    damping_matrix,
    mass_matrix,
    state_derivative,
    step,
)


def test_telemetron_ground_truth_and_vector_order(telemetron):
    assert PARAM_NAMES == (
        "m11",
        "m22",
        "m23",
        "m32",
        "m33",
        "d_l_u",
        "d_l_v",
        "d_l_r",
        "d_q_u",
        "d_q_v",
        "d_q_r",
        "d_c_u",
        "d_c_v",
        "d_c_r",
    )
    v = telemetron.to_vector()
    assert v.tolist() == [3980.0, 3980.0, 0.0, 0.0, 19703.0, 50.0, 200.0, 1281.0, 135.0, 2000.0, 0.0, 0.0, 0.0, 3224.0]
    assert VesselParams.from_vector(v) == telemetron
    assert VesselParams.from_dict(telemetron.to_dict()) == telemetron
    assert telemetron.limits.tau_u_max_n == 13100.0 and telemetron.limits.tau_r_max_nm == 2580.0


@pytest.mark.parametrize(
    "change, message",
    [
        ({"m11": -1.0}, "m11 must be positive"),
        ({"m33": 0.0}, "m33 must be positive"),
        ({"d_l": (50.0, -1.0, 1281.0)}, "d_l_v must be non-negative"),
        ({"d_c": (0.0, 0.0, float("nan"))}, "d_c_r must be finite"),
        ({"d_q": (1.0, 2.0)}, "d_q must have 3 entries"),
    ],
)
def test_validation_names_the_field(telemetron, change, message):
    fields = dict(
        m11=telemetron.m11,
        m22=telemetron.m22,
        m23=0.0,
        m32=0.0,
        m33=telemetron.m33,
        d_l=telemetron.d_l,
        d_q=telemetron.d_q,
        d_c=telemetron.d_c,
    )
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        VesselParams(**fields)


def test_from_vector_wrong_length():
    with pytest.raises(ValueError, match="14 entries"):
        VesselParams.from_vector([1.0] * 13)


def test_derivative_matches_hand_computation(telemetron):
    x = [10.0, 5.0, 0.3, 2.0, 0.5, 0.1]
    tau = [1000.0, 200.0]
    d = [50.0, -30.0, 10.0]
    xd = state_derivative(telemetron, x, tau, d)
    # by hand: damping (50+135*2)*2 = 640, (200+2000*0.5)*0.5 = 600, (1281+3224*0.01)*0.1 = 131.324
    # Coriolis C(nu) nu = [-(3980*0.5)*0.1, 3980*2*0.1, 1990*2 - 3980*2*0.5] = [-199, 796, 0]
    expected = [
        math.cos(0.3) * 2.0 - math.sin(0.3) * 0.5,
        math.sin(0.3) * 2.0 + math.cos(0.3) * 0.5,
        0.1,
        (1000.0 + 50.0 + 199.0 - 640.0) / 3980.0,
        (-30.0 - 796.0 - 600.0) / 3980.0,
        (200.0 + 10.0 - 0.0 - 131.324) / 19703.0,
    ]
    np.testing.assert_allclose(xd, expected, rtol=1e-12, atol=1e-12)


def test_derivative_with_off_diagonal_mass_by_hand():
    p = VesselParams(
        m11=3980.0,
        m22=3980.0,
        m23=100.0,
        m32=100.0,
        m33=19703.0,
        d_l=(50.0, 200.0, 1281.0),
        d_q=(135.0, 2000.0, 0.0),
        d_c=(0.0, 0.0, 3224.0),
    )
    xd = state_derivative(p, [0.0, 0.0, 0.3, 2.0, 0.5, 0.1], [1000.0, 200.0], [50.0, -30.0, 10.0])
    det = 3980.0 * 19703.0 - 100.0 * 100.0
    f_u = 1000.0 + 50.0 + 200.0 - 640.0  # Coriolis row 1: -(3980*0.5 + 100*0.1)*0.1 = -200
    f_v = -30.0 - 796.0 - 600.0
    f_r = 200.0 + 10.0 - 20.0 - 131.324  # Coriolis row 3: (1990 + 10)*2 - 3980 = 20
    np.testing.assert_allclose(
        xd[3:], [f_u / 3980.0, (19703.0 * f_v - 100.0 * f_r) / det, (-100.0 * f_v + 3980.0 * f_r) / det], rtol=1e-12
    )
    # M nu_dot = tau + d - C nu - D nu, with the matrix forms of eq. (24) and (20)-(25)
    nu = np.array([2.0, 0.5, 0.1])
    lhs = mass_matrix(p) @ xd[3:]
    rhs = (
        np.array([1000.0, 0.0, 200.0])
        + np.array([50.0, -30.0, 10.0])
        - coriolis_matrix(p, nu) @ nu
        - damping_matrix(p, nu) @ nu
    )
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10)


def test_casadi_and_numpy_dynamics_are_the_same_code(telemetron):
    x, tau, d, p = ca.SX.sym("x", 6), ca.SX.sym("t", 2), ca.SX.sym("d", 3), ca.SX.sym("p", 14)
    f = ca.Function("f", [x, tau, d, p], [casadi_state_derivative(x, tau, d, p)])
    rng = np.random.default_rng(3)
    for _ in range(5):
        xs = rng.normal(size=6) * [50, 50, 2, 3, 1, 0.2]
        ts = rng.normal(size=2) * [5000, 1000]
        ds = rng.normal(size=3) * 300
        np.testing.assert_allclose(
            np.array(f(xs, ts, ds, telemetron.to_vector())).ravel(),
            state_derivative(telemetron, xs, ts, ds),
            rtol=1e-12,
            atol=1e-12,
        )


def test_rk4_error_shrinks_as_dt_to_the_fourth(telemetron):
    x0 = [0.0, 0.0, 0.0, 6.0, -0.5, 0.15]  # no sign change of u, v or r: |.| stays smooth
    tau = [8000.0, 2000.0]
    horizon = 8.0
    reference = step(telemetron, x0, tau, horizon, substeps=4096)
    errors = []
    for n in (16, 32, 64):  # h = 0.5 .. 0.125 s: the asymptotic range (sway is stiff at larger h)
        errors.append(np.linalg.norm(step(telemetron, x0, tau, horizon, substeps=n) - reference))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for r in ratios:
        assert 12.0 < r < 20.0, (errors, ratios)  # 2^4 = 16


def test_free_deceleration_is_physical(telemetron):
    x = np.array([0.0, 0.0, 0.0, 8.0, 0.0, 0.0])
    speeds = []
    for _ in range(120):
        x = step(telemetron, x, [0.0, 0.0], 1.0, substeps=4)
        speeds.append(x[3])
    assert all(b < a for a, b in itertools.pairwise(speeds)), "speed must decay monotonically without thrust"
    assert 0.0 < speeds[-1] < 0.5
    assert abs(x[1]) < 1e-9 and abs(x[4]) < 1e-12 and abs(x[5]) < 1e-12  # straight line, no sway or yaw
    # the distance run equals the integral of the speed (kinematics)
    assert x[0] == pytest.approx(sum(speeds) + 4.0 - speeds[-1] / 2, rel=0.05)


def test_steady_turn_at_constant_input(telemetron):
    tau = [6000.0, 1000.0]
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    for _ in range(300):
        x = step(telemetron, x, tau, 1.0, substeps=4)
    # steady yaw: tau_r = (1281 + 3224 r^2) r (no Coriolis in yaw when m11 = m22, m23 = 0)
    r = x[5]
    assert 1281.0 * r + 3224.0 * r**3 == pytest.approx(1000.0, rel=1e-3)
    # steady turn: the next 60 s stay on a circle of radius V / r
    centre = None
    pts = []
    for _ in range(60):
        x = step(telemetron, x, tau, 1.0, substeps=4)
        pts.append(x[:2].copy())
    pts = np.array(pts)
    speed = math.hypot(x[3], x[4])
    radius = speed / r
    # centre from the body frame: to starboard of the velocity vector for r > 0
    course = x[2] + math.atan2(x[4], x[3])
    centre = x[:2] + radius * np.array([-math.sin(course), math.cos(course)])
    dists = np.linalg.norm(pts - centre, axis=1)
    assert np.ptp(dists) < 0.02 * radius


def test_input_saturation_and_top_speed(telemetron):
    x = np.zeros(6)
    for _ in range(400):
        x = step(telemetron, x, [1e6, 0.0], 1.0, substeps=2)
    # full thrust 13100 N balances 50 u + 135 u^2 at u = 9.67 m/s
    assert x[3] == pytest.approx((-50.0 + math.sqrt(50.0**2 + 4 * 135.0 * 13100.0)) / (2 * 135.0), rel=1e-3)
    np.testing.assert_allclose(VesselLimits().saturate([-1e5, 1e5]), [-6550.0, 2580.0])


def test_step_rejects_bad_arguments(telemetron):
    with pytest.raises(ValueError, match="substeps"):
        step(telemetron, np.zeros(6), [0, 0], 1.0, substeps=0)
    with pytest.raises(ValueError, match="dt"):
        step(telemetron, np.zeros(6), [0, 0], 0.0)
    with pytest.raises(ValueError, match="6 entries"):
        step(telemetron, np.zeros(5), [0, 0], 1.0)
