"""clients.synthetic_track: the load generator's telemetry, checked against its own definition
(surge 5 m/s, a 60 s weave of 0.03 rad/s, the Telemetron inputs that hold it) by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pymap3d
import pytest

from clients.synthetic_track import Track

W_RAD_S = 2.0 * math.pi / 60.0  # the weave's angular frequency


def test_first_samples_of_seed_0_by_hand():
    s = Track(seed=0, rate_hz=10.0).next_samples(151)
    # seed 0: phase 0, psi0 = -pi, at (0, 0); a = w t: r = 0.03 sin a, psi = psi0 + 0.03 / w (1 - cos a)
    assert s[0] == {
        "t": 0.0,
        "x": 0.0,
        "y": 0.0,
        "psi": -3.141593,
        "u": 5.0,
        "v": 0.0,
        "r": 0.0,
        "tau_u": 3625.0,
        "tau_r": 61.899,
    }
    # tau_u = (50 + 135 * 5) 5 = 3625 N; tau_r = m33 r_dot = 19703 * 0.03 w = 61.899 N m
    quarter = s[150]  # t = 15 s: a = pi / 2, r at its peak, r_dot = 0
    assert quarter["t"] == 15.0 and quarter["r"] == 0.03 and quarter["v"] == -0.02
    assert quarter["psi"] == pytest.approx(-math.pi + 0.03 / W_RAD_S, abs=1e-6)
    assert quarter["tau_r"] == pytest.approx((1281.0 + 3224.0 * 0.03**2) * 0.03, abs=1e-3)  # 38.517 N m


def test_t_strictly_increasing_across_bodies_at_the_rate():
    track = Track(seed=3, rate_hz=20.0, t0=1000.0)
    first = track.next_samples(7)
    assert track.t == pytest.approx(1000.35)
    second = json.loads(track.next_body(5))["samples"]
    ts = [s["t"] for s in first + second]
    assert ts == pytest.approx([1000.0 + k * 0.05 for k in range(12)], abs=1e-9)
    assert set(first[0]) == {"t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"}


def test_motion_is_consistent_with_its_velocities():
    s = Track(seed=5, rate_hz=10.0).next_samples(1200)
    t, x, y, psi, r = (np.array([q[k] for q in s]) for k in ("t", "x", "y", "psi", "r"))
    dt = np.diff(t)
    # positions follow surge 5 m/s along the heading (forward Euler; positions to the millimetre)
    assert np.allclose(np.diff(x) / dt, 5.0 * np.cos(psi[:-1]), atol=0.02)
    assert np.allclose(np.diff(y) / dt, 5.0 * np.sin(psi[:-1]), atol=0.02)
    # the heading's rate is r (central value of the step; headings to 1e-6 rad)
    dpsi = np.angle(np.exp(1j * np.diff(psi)))
    assert np.allclose(dpsi / dt, 0.5 * (r[:-1] + r[1:]), atol=5e-5)
    assert np.max(np.abs(r)) == pytest.approx(0.03, abs=1e-5)
    # one period (60 s = 600 samples) later: the same heading and inputs, moved on by one period's displacement
    for k in ("psi", "v", "r", "tau_u", "tau_r"):
        assert [q[k] for q in s[:600]] == [q[k] for q in s[600:]]
    dx, dy = x[600] - x[0], y[600] - y[0]
    assert np.allclose(x[600:] - x[:600], dx, atol=2e-3) and np.allclose(y[600:] - y[:600], dy, atol=2e-3)


def test_seeds_start_apart():
    a, b = Track(seed=0).next_samples(1)[0], Track(seed=2).next_samples(1)[0]
    assert (a["x"], a["y"]) == (0.0, 0.0) and (b["x"], b["y"]) == (200.0, -100.0)
    assert a["psi"] != b["psi"]


def test_origin_gives_lat_lon_of_the_same_track():
    origin = (63.44, 10.4)
    ned = Track(seed=1).next_samples(300)
    geo = Track(seed=1, origin=origin).next_samples(300)
    assert set(geo[0]) == {"t", "lat", "lon", "psi", "u", "v", "r", "tau_u", "tau_r"}
    n, e, _d = pymap3d.geodetic2ned(
        np.array([g["lat"] for g in geo]), np.array([g["lon"] for g in geo]), 0.0, *origin, 0.0
    )
    assert np.allclose(n, [s["x"] for s in ned], atol=2e-3) and np.allclose(e, [s["y"] for s in ned], atol=2e-3)
    assert [g["psi"] for g in geo] == [s["psi"] for s in ned] and [g["t"] for g in geo] == [s["t"] for s in ned]


@pytest.mark.parametrize("rate_hz", [0.0, -1.0, 100.5])
def test_rate_out_of_range_refused(rate_hz):
    with pytest.raises(ValueError, match=r"rate_hz must be in \(0, 100\]"):
        Track(rate_hz=rate_hz)
