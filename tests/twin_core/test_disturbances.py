import math

import numpy as np
import pytest

from twin_core.disturbances import (
    CurrentConfig,
    Disturbance,
    DisturbanceConfig,
    GaussMarkov,
    WindConfig,
    wind_force_body,
)
from twin_core.vessel import VesselParams, step


def test_presets_and_off():
    off = Disturbance(DisturbanceConfig.preset("off"), seed=1)
    assert off.tau_d(10.0, [0, 0, 0, 3, 0, 0]) == (0.0, 0.0, 0.0)
    assert off.current_ned(10.0) == (0.0, 0.0)
    assert DisturbanceConfig.preset("heavy").wind.speed_mps > DisturbanceConfig.preset("light").wind.speed_mps > 0
    with pytest.raises(ValueError, match="off, light, heavy"):
        DisturbanceConfig.preset("storm")


def test_same_seed_same_disturbance_whatever_the_query_pattern():
    cfg = DisturbanceConfig.preset("heavy")
    a, b, c = Disturbance(cfg, 7), Disturbance(cfg, 7), Disturbance(cfg, 8)
    x = [0.0, 0.0, 0.4, 4.0, 0.1, 0.0]
    # b is queried at extra intermediate times first: the values at the grid times must not change
    for t in np.arange(0.0, 50.0, 0.25):
        b.tau_d(float(t), x)
    ta = [a.tau_d(float(t), x) for t in range(50)]
    tb = [b.tau_d(float(t), x) for t in range(50)]
    tc = [c.tau_d(float(t), x) for t in range(50)]
    assert ta == tb
    assert ta != tc


def test_gauss_markov_statistics():
    gm = GaussMarkov(mean=5.0, sigma=0.5, time_constant_s=20.0, rng=np.random.default_rng(0))
    values = np.array([gm.value(float(t)) for t in range(0, 40000)])
    assert values.mean() == pytest.approx(5.0, abs=0.05)
    assert values.std() == pytest.approx(0.5, rel=0.1)
    # lag-20 s autocorrelation of a first-order process is exp(-1)
    v = values - values.mean()
    rho = float(np.dot(v[:-20], v[20:]) / np.dot(v, v))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.05)


def test_wind_force_directions():
    cfg = WindConfig(speed_mps=10.0)
    at_rest_north = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # wind FROM the north on a vessel heading north: head wind pushes it back
    x, y, n = wind_force_body(cfg, 10.0, 0.0, at_rest_north)
    q = 0.5 * 1.225 * 100.0
    assert x == pytest.approx(-cfg.c_x * q * cfg.frontal_area_m2)
    assert abs(y) < 1e-9 and abs(n) < 1e-6
    # wind from the east (starboard beam): pushed to port (negative Y)
    x, y, n = wind_force_body(cfg, 10.0, math.pi / 2, at_rest_north)
    assert y == pytest.approx(-cfg.c_y * q * cfg.lateral_area_m2) and abs(x) < 1e-6
    # wind from the starboard bow: the bow is pushed to port (negative N)
    _, _, n = wind_force_body(cfg, 10.0, math.pi / 4, at_rest_north)
    assert n < 0.0
    # running north at 10 m/s in calm air: its air drag is the hull's calm-water resistance, the
    # wind's share is nil; into a 10 m/s head wind it is (20^2 - 10^2) / 10^2 = 3 times that drag
    x_run = wind_force_body(cfg, 0.0, 0.0, [0, 0, 0, 10.0, 0, 0])
    assert x_run == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    x_head, _, _ = wind_force_body(cfg, 10.0, 0.0, [0, 0, 0, 10.0, 0, 0])
    assert x_head == pytest.approx(-3.0 * cfg.c_x * q * cfg.frontal_area_m2)


def test_current_enters_through_relative_velocity():
    """With no thrust, a vessel in a current ends up drifting with it (damping acts on nu - nu_c)."""
    cfg = DisturbanceConfig(
        current=CurrentConfig(speed_mps=0.8, direction_to_rad=math.pi / 2, direction_sigma_rad=0.0), name="current"
    )
    dist = Disturbance(cfg, 0)
    params = VesselParams.telemetron()
    x = np.zeros(6)
    t = 0.0
    for _ in range(600):
        x = step(params, x, [0.0, 0.0], 1.0, d=dist.tau_d, nu_current=dist.current_body, substeps=2, t0=t)
        t += 1.0
    # over-ground velocity in NED equals the current (0.8 m/s toward the east)
    vel_ned = [math.cos(x[2]) * x[3] - math.sin(x[2]) * x[4], math.sin(x[2]) * x[3] + math.cos(x[2]) * x[4]]
    assert vel_ned[0] == pytest.approx(0.0, abs=0.01)
    assert vel_ned[1] == pytest.approx(0.8, abs=0.01)
    # an observer on a current-free model sees the force that would drive the hull sideways at
    # 0.8 m/s through still water: D(v) v = (200 + 2000 * 0.8) * 0.8 = 1440 N of sway
    np.testing.assert_allclose(dist.equivalent_force_body(t, x, params), [0.0, 1440.0, 0.0], atol=15.0)


def test_light_disturbance_magnitudes_are_moderate():
    dist = Disturbance(DisturbanceConfig.preset("light"), 3)
    forces = np.array([dist.tau_d(float(t), [0, 0, 0.0, 4.0, 0, 0]) for t in range(600)])
    assert np.abs(forces[:, 0]).max() < 2000.0  # a fraction of the 13.1 kN thrust
    assert np.abs(forces[:, 2]).max() < 1500.0  # below the 2.58 kN m yaw authority
    assert np.std(forces[:, 1]) > 1.0  # and not constant: waves and gusts vary
