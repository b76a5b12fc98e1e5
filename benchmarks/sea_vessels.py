"""Vessels the twin does not know: an independent simulator for the at-sea matrix.

Nothing here comes from the twin's own models (``twin_core.disturbances``, ``twin_core.environment``,
``twin_core.vessel``, the NMPC): the physics, the wind and wave forces, the current, the autopilot
and the sensors are written here, so that the twin is judged on a world it was not built from.

Per vessel (a seed) the truth is drawn and never handed to the twin:

* the hull: its mass x U(0.90, 1.15) of Telemetron's (the same body in surge and sway) and its
  inertia x U(0.90, 1.15), with added mass on top (3-8% in surge, 8-15% in sway, 5-15% in yaw: the
  difference is a Munk moment the clean hull lacks); the added mass's Coriolis acts on the
  velocity through the water, the rigid body's on the velocity over ground (Fossen's
  relative-velocity model); every damping coefficient x U(1.0, 1.5);
* the wind: frontal and lateral areas and the coefficients c_x, c_y, c_n each x U(0.7, 1.3) of the
  twin's defaults, with shapes that are not the twin's (a surge force that falls off abeam, a sway
  force that grows off the beam, a centre of pressure off the middle); gusts;
* the current: speed and direction drawn per sea state, slowly turning and varying;
* the waves: a JONSWAP sea (25 components, spread +-15 deg) whose first-order forces act strip by
  strip along the hull (an encounter-frequency surge, sway and yaw), and a mean drift with its own
  amplitudes, shapes and a direction up to 20 deg off the waves';
* the sensors: GNSS/INS noise of a drawn scale, a two-axis speed log (scale error, noise, spikes),
  an anemometer (scale error, noise), position jumps.

The manoeuvres are sailed closed loop by an autopilot of its own (a heading loop over a yaw-rate loop, PI on
speed, on the noisy measurements): a waypoint route, a +-20 deg zigzag at four speeds, speed steps
on one course, and turning circles at two speeds. All vessels of one manoeuvre are simulated at
once (arrays over vessels, RK4 at 10 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RHO_AIR = 1.225
RHO_WATER = 1025.0
GRAVITY = 9.81
LENGTH_M, BEAM_M, DRAFT_M = 8.45, 2.71, 0.5
TAU_U_MAX, TAU_U_MIN, TAU_R_MAX = 13100.0, -6550.0, 2580.0

#: Telemetron's masses and damping (shared/reference/telemetron.md), in the twin's parameter order
BASE_MASS = np.array([3980.0, 3980.0, 19703.0])  # m11, m22, m33
BASE_DAMPING = np.array([50.0, 200.0, 1281.0, 135.0, 2000.0, 0.0, 0.0, 0.0, 3224.0])  # d_l, d_q, d_c

MANOEUVRES = ("route", "zigzag", "speed_steps", "turning")
SEAS = ("calm", "light", "heavy")

#: per sea state: wind speed (m/s), current speed (m/s), significant wave height (m), peak period (s)
SEA_RANGES = {
    "calm": {"wind": (0.0, 2.0), "current": (0.0, 0.12), "hs": (0.0, 0.0), "tp": (3.0, 3.0)},
    "light": {"wind": (4.0, 7.0), "current": (0.1, 0.35), "hs": (0.2, 0.4), "tp": (3.0, 4.0)},
    "heavy": {"wind": (8.0, 11.0), "current": (0.3, 0.6), "hs": (0.5, 0.9), "tp": (4.0, 5.5)},
}


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass
class Truth:
    """The drawn vessels of one batch (arrays over vessels, first axis)."""

    sea: list[str]
    seed: list[int]
    mass_rb: np.ndarray  # (N, 3) rigid-body m11, m22, m33
    mass_a: np.ndarray  # (N, 3) added mass
    damping: np.ndarray  # (N, 9) d_l, d_q, d_c per axis as the twin orders them
    wind_area: np.ndarray  # (N, 2) frontal, lateral (m2)
    wind_coef: np.ndarray  # (N, 3) c_x, c_y, c_n
    wind_cp: np.ndarray  # (N,) centre-of-pressure offset (fraction of L)
    wind_speed: np.ndarray  # (N,) mean (m/s)
    wind_from: np.ndarray  # (N,) mean direction FROM (rad)
    gust: np.ndarray  # (N, 4, 3) amplitude (fraction), omega (rad/s), phase
    current_speed: np.ndarray  # (N,)
    current_to: np.ndarray  # (N,)
    current_var: np.ndarray  # (N, 3) speed fraction, direction amplitude (rad), omega
    waves: dict[str, np.ndarray]  # amp, omega, k, dir, phase (N, C)
    fo_gain: np.ndarray  # (N,) first-order gain
    drift_coef: np.ndarray  # (N, 3)
    drift_from: np.ndarray  # (N,)
    hs: np.ndarray  # (N,)
    noise_scale: np.ndarray  # (N,)
    log_scale: np.ndarray  # (N,)
    anemometer_scale: np.ndarray  # (N,)

    @property
    def n(self) -> int:
        return len(self.seed)

    @property
    def mass(self) -> np.ndarray:
        return self.mass_rb + self.mass_a

    def twin_params_vector(self, i: int) -> np.ndarray:
        """Vessel ``i``'s hull in the twin's 14 parameters (its total masses, m23 = m32 = 0, the
        damping): what the benchmark scores the twin against, never what it gives the twin."""
        m = self.mass[i]
        return np.concatenate([[m[0], m[1], 0.0, 0.0, m[2]], self.damping[i]])


def draw(seas: list[str], seeds: list[int]) -> Truth:
    """One vessel per (sea, seed): its hull, environment and sensors from the seed alone."""
    rows: dict[str, list] = {}
    for sea, seed in zip(seas, seeds, strict=True):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EA, SEAS.index(sea)]))
        hull_rng = np.random.default_rng(np.random.SeedSequence([seed, 0x4011]))  # the hull: the seed's alone
        r = SEA_RANGES[sea]
        # one body: the same rigid-body mass in surge and sway; added mass more in sway than in surge
        scale = hull_rng.uniform(0.90, 1.15, 2)
        mass = BASE_MASS * scale[[0, 0, 1]]
        added = np.array([hull_rng.uniform(0.03, 0.08), hull_rng.uniform(0.08, 0.15), hull_rng.uniform(0.05, 0.15)])
        damping = BASE_DAMPING * hull_rng.uniform(1.0, 1.5, 9)
        hs = rng.uniform(*r["hs"])
        tp = rng.uniform(*r["tp"])
        wind_from = rng.uniform(-math.pi, math.pi)
        comps = 25
        wp = 2.0 * math.pi / tp
        omega = np.linspace(0.5 * wp, 3.0 * wp, comps) + rng.uniform(-0.5, 0.5, comps) * 2.5 * wp / comps
        d_omega = 2.5 * wp / comps
        sigma = np.where(omega <= wp, 0.07, 0.09)
        gamma = 3.3 ** np.exp(-((omega - wp) ** 2) / (2.0 * sigma**2 * wp**2))
        spectrum = (5.0 / 16.0) * hs**2 * wp**4 / omega**5 * np.exp(-1.25 * (wp / omega) ** 4) * gamma
        spectrum *= (hs**2 / 16.0) / max(float(np.sum(spectrum * d_omega)), 1e-12) if hs > 0 else 0.0
        wave_from = wind_from + rng.uniform(-math.radians(30), math.radians(30))
        values = {
            "mass_rb": mass,
            "mass_a": mass * added,
            "damping": damping,
            "wind_area": np.array([4.0, 12.0]) * rng.uniform(0.7, 1.3, 2),
            "wind_coef": np.array([0.7, 0.8, 0.1]) * rng.uniform(0.7, 1.3, 3),
            "wind_cp": rng.uniform(-0.04, 0.04),
            "wind_speed": rng.uniform(*r["wind"]),
            "wind_from": wind_from,
            "gust": np.stack(
                [
                    rng.uniform(0.02, 0.08, 4),
                    rng.uniform(2 * math.pi / 120, 2 * math.pi / 15, 4),
                    rng.uniform(0, 6.3, 4),
                ],
                axis=1,
            ),
            "current_speed": rng.uniform(*r["current"]),
            "current_to": rng.uniform(-math.pi, math.pi),
            "current_var": np.array(
                [rng.uniform(0.0, 0.15), rng.uniform(0.0, math.radians(10)), 2 * math.pi / rng.uniform(300, 1200)]
            ),
            "amp": np.sqrt(2.0 * spectrum * d_omega),
            "omega": omega,
            "k": omega**2 / GRAVITY,
            "dir": wave_from + rng.normal(0.0, math.radians(15), comps),
            "phase": rng.uniform(0, 2 * math.pi, comps),
            "fo_gain": rng.uniform(0.08, 0.15),
            "drift_coef": np.array([0.05, 0.10, 0.005]) * rng.uniform(0.6, 1.4, 3),
            "drift_from": wave_from + rng.uniform(-math.radians(20), math.radians(20)),
            "hs": hs,
            "noise_scale": rng.uniform(0.7, 1.5),
            "log_scale": rng.uniform(0.98, 1.02),
            "anemometer_scale": rng.uniform(0.95, 1.05),
        }
        for key, value in values.items():
            rows.setdefault(key, []).append(value)
    arr = {k: np.asarray(v, float) for k, v in rows.items()}
    waves = {k: arr.pop(k) for k in ("amp", "omega", "k", "dir", "phase")}
    return Truth(sea=list(seas), seed=list(seeds), waves=waves, **arr)


# --- the environment -------------------------------------------------------------------------------


def true_wind(truth: Truth, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and direction FROM (rad) per vessel at time ``t``."""
    g = truth.gust
    gust = np.sum(g[..., 0] * np.sin(g[..., 1] * t + g[..., 2]), axis=1)
    direction = truth.wind_from + math.radians(6.0) * np.sin(2 * math.pi * t / 400.0 + 3.0 * g[:, 0, 2])
    return truth.wind_speed * (1.0 + gust), direction


def current_ne(truth: Truth, t: float) -> np.ndarray:
    """(N, 2) the current over ground (north, east) m/s."""
    frac, amp, omega = truth.current_var.T
    speed = truth.current_speed * (1.0 + frac * np.sin(omega * t))
    to = truth.current_to + amp * np.sin(0.7 * omega * t + 1.0)
    return np.stack([speed * np.cos(to), speed * np.sin(to)], axis=1)


def _wind_shapes(truth: Truth, a_u: np.ndarray, a_v: np.ndarray) -> np.ndarray:
    """(N, 3) the air force of the air velocity (a_u, a_v) relative to the hull (body axes)."""
    speed2 = a_u * a_u + a_v * a_v
    speed = np.sqrt(speed2) + 1e-12
    cos_g, sin_g = -a_u / speed, -a_v / speed  # the angle the air comes from, off the bow
    q = 0.5 * RHO_AIR * speed2
    af, al = truth.wind_area[:, 0], truth.wind_area[:, 1]
    cx, cy, cn = truth.wind_coef.T
    x = -cx * cos_g * (1.0 - 0.3 * sin_g**2) * q * af
    y = -cy * sin_g * (1.0 + 0.15 * cos_g**2) * q * al
    n = -(cn * 2.0 * sin_g * cos_g + truth.wind_cp * sin_g) * q * al * LENGTH_M
    return np.stack([x, y, n], axis=1)


def wind_force(truth: Truth, t: float, psi: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) the wind's force: the air force of the relative wind less that of still air at the
    hull's own motion (which its calm-water damping holds)."""
    speed, wfrom = true_wind(truth, t)
    wn, we = -speed * np.cos(wfrom), -speed * np.sin(wfrom)  # the air's velocity over ground (NED)
    c, s = np.cos(psi), np.sin(psi)
    a_u = c * wn + s * we - u
    a_v = -s * wn + c * we - v
    return _wind_shapes(truth, a_u, a_v) - _wind_shapes(truth, -u, -v)


def wave_force(truth: Truth, t: float, x: np.ndarray, y: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(N, 3) first-order forces (strip by strip along the hull, each component at the vessel's
    position) plus the mean drift."""
    w = truth.waves
    travel = w["dir"] + np.pi  # (N, C) the direction each component travels
    beta = wrap(travel - psi[:, None])  # its encounter angle off the bow
    strips = (np.arange(8) + 0.5) / 8.0 * LENGTH_M - 0.5 * LENGTH_M  # (S,)
    along = x[:, None] * np.cos(travel) + y[:, None] * np.sin(travel)  # (N, C)
    phase = (w["omega"] * t - w["k"] * along + w["phase"])[..., None] - w["k"][..., None] * strips * np.cos(beta)[
        ..., None
    ]
    pressure = truth.fo_gain[:, None, None] * RHO_WATER * GRAVITY * w["amp"][..., None] * np.cos(phase)  # (N, C, S)
    dx = LENGTH_M / 8.0
    kb = np.minimum(w["k"] * BEAM_M, 1.2)[..., None]
    fy_strip = pressure * DRAFT_M * dx * kb * np.sin(beta)[..., None]
    fx_strip = pressure * BEAM_M * DRAFT_M * np.minimum(w["k"] * dx, 1.0)[..., None] * np.cos(beta)[..., None]
    fo = np.stack([fx_strip.sum(axis=(1, 2)), fy_strip.sum(axis=(1, 2)), (fy_strip * strips).sum(axis=(1, 2))], axis=1)
    scale = 0.5 * RHO_WATER * GRAVITY * LENGTH_M * (0.5 * truth.hs) ** 2
    g = wrap(truth.drift_from - psi)
    cdx, cdy, cdn = truth.drift_coef.T
    drift = np.stack(
        [
            -cdx * np.cos(g) * (0.6 + 0.4 * np.abs(np.cos(g))) * scale,
            -cdy * np.sin(g) * (0.6 + 0.4 * np.abs(np.sin(g))) * scale,
            -cdn * (np.sin(2 * g) + 0.3 * np.sin(g)) * scale * LENGTH_M,
        ],
        axis=1,
    )
    return fo + drift


def derivative(truth: Truth, t: float, s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(N, 6) d/dt of [x, y, psi, u, v, r]: rigid body on the velocity over ground, added mass,
    damping and (added-mass) Coriolis on the velocity through the water."""
    psi, u, v, r = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    cur = current_ne(truth, t)
    c, sn = np.cos(psi), np.sin(psi)
    uc, vc = c * cur[:, 0] + sn * cur[:, 1], -sn * cur[:, 0] + c * cur[:, 1]
    ur, vr = u - uc, v - vc
    mrb, ma = truth.mass_rb, truth.mass_a
    d = truth.damping
    damp = np.stack(
        [
            (d[:, 0] + d[:, 3] * np.abs(ur) + d[:, 6] * ur * ur) * ur,
            (d[:, 1] + d[:, 4] * np.abs(vr) + d[:, 7] * vr * vr) * vr,
            (d[:, 2] + d[:, 5] * np.abs(r) + d[:, 8] * r * r) * r,
        ],
        axis=1,
    )
    coriolis = np.stack(
        [
            -mrb[:, 1] * v * r - ma[:, 1] * vr * r,
            mrb[:, 0] * u * r + ma[:, 0] * ur * r,
            (mrb[:, 1] - mrb[:, 0]) * u * v + (ma[:, 1] - ma[:, 0]) * ur * vr,
        ],
        axis=1,
    )
    force = np.zeros_like(damp)
    force[:, 0], force[:, 2] = tau[:, 0], tau[:, 1]
    force += wind_force(truth, t, psi, u, v) + wave_force(truth, t, s[:, 0], s[:, 1], psi) - coriolis - damp
    # the added mass accelerates with the water's relative motion: d(nu_r)/dt = nu_dot - d(nu_c)/dt,
    # where the body current turns with the hull (r x nu_c); the current over ground varies slowly
    m = truth.mass
    acc = force.copy()
    acc[:, 0] += ma[:, 0] * (r * vc)
    acc[:, 1] += ma[:, 1] * (-r * uc)
    acc /= m
    return np.stack([u * c - v * sn, u * sn + v * c, r, acc[:, 0], acc[:, 1], acc[:, 2]], axis=1)


# --- manoeuvres and the autopilot -----------------------------------------------------------------


@dataclass
class Voyage:
    """What was sailed: per vessel the samples (t, true state, input) at ``rate_hz``, and the true
    current and velocity through the water per sample."""

    t: np.ndarray  # (n,)
    states: np.ndarray  # (N, n, 6)
    inputs: np.ndarray  # (N, n, 2)
    current: np.ndarray  # (N, n, 2)
    nu_r: np.ndarray  # (N, n, 2)
    apparent: np.ndarray  # (N, n, 2) speed, angle FROM off the bow


class Autopilot:
    """A heading loop over a yaw-rate loop and PI on speed through the water (on the noisy measurements), the
    references from the manoeuvre; sized for a ~20 t m2 hull, the twin's limits."""

    def __init__(self, n: int, kind: str, rng: np.random.Generator) -> None:
        self.kind = kind
        self.n = n
        self.e_int = np.zeros(n)
        self.u_int = np.zeros(n)
        self.base = rng.uniform(-math.pi, math.pi, n)
        self.zig_sign = np.ones(n)
        self.turn_phase = rng.uniform(0.0, 1.0, n)
        if kind == "route":
            radius = rng.uniform(150.0, 350.0, (n, 5))
            angles = np.sort(rng.uniform(0, 2 * math.pi, (n, 5)), axis=1)
            self.wps = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=2)
            self.leg_speeds = rng.uniform(2.5, 6.5, (n, 5))
            self.leg = np.zeros(n, int)

    def start(self) -> np.ndarray:
        x = np.zeros((self.n, 6))
        if self.kind == "route":
            x[:, :2] = self.wps[:, 0]
            d = self.wps[:, 1] - self.wps[:, 0]
            x[:, 2] = np.arctan2(d[:, 1], d[:, 0])
            x[:, 3] = self.leg_speeds[:, 0]
        else:
            x[:, 2] = self.base
            x[:, 3] = 3.0
        return x

    def references(self, t: float, meas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Heading and speed references, and a fixed rudder where the manoeuvre sets one."""
        n = self.n
        rudder = None
        if self.kind == "route":
            a = self.wps[np.arange(n), self.leg % 5]
            b = self.wps[np.arange(n), (self.leg + 1) % 5]
            d = b - a
            length = np.linalg.norm(d, axis=1)
            along = ((meas[:, :2] - a) * d).sum(1) / length
            done = along >= length - 20.0
            self.leg = np.where(done, self.leg + 1, self.leg)
            a = self.wps[np.arange(n), self.leg % 5]
            b = self.wps[np.arange(n), (self.leg + 1) % 5]
            d = b - a
            chi = np.arctan2(d[:, 1], d[:, 0])
            length = np.linalg.norm(d, axis=1)
            cross = -(meas[:, 0] - a[:, 0]) * np.sin(chi) + (meas[:, 1] - a[:, 1]) * np.cos(chi)
            return wrap(chi - np.arctan(cross / 40.0)), self.leg_speeds[np.arange(n), self.leg % 5], None
        if self.kind == "zigzag":
            speed = np.array([2.5, 4.0, 5.5, 7.0])[min(int(t // 180.0), 3)] * np.ones(n)
            dev = wrap(meas[:, 2] - self.base)
            self.zig_sign = np.where(
                dev > math.radians(20), -1.0, np.where(dev < -math.radians(20), 1.0, self.zig_sign)
            )
            return self.base, speed, self.zig_sign * 0.2 * TAU_R_MAX
        if self.kind == "speed_steps":
            steps = np.array([2.0, 5.0, 3.0, 7.0, 4.0, 6.0, 2.5, 5.5, 3.5])
            return self.base, steps[min(int(t // 80.0), len(steps) - 1)] * np.ones(n), None
        # turning circles: 80 s at a fixed rudder, 40 s holding the heading reached, the other way
        cycle = (t / 240.0 + self.turn_phase) % 1.0
        speed = np.where(t < 360.0, 3.5, 6.0) * np.ones(n)
        rudder = np.where(cycle < 1 / 3, 0.15, np.where((cycle >= 0.5) & (cycle < 5 / 6), -0.15, np.nan)) * TAU_R_MAX
        self.base = np.where(np.isnan(rudder), self.base, meas[:, 2])
        return self.base, speed, rudder

    def control(self, t: float, meas: np.ndarray, u_water: np.ndarray, dt: float) -> np.ndarray:
        psi_ref, u_ref, rudder = self.references(t, meas)
        e = wrap(meas[:, 2] - psi_ref)
        self.e_int = np.clip(self.e_int + e * dt, -3.0, 3.0)
        # the heading loop asks for a yaw rate (at most 0.2 rad/s, as the twin's NMPC limits it
        # near 15 deg/s); the rate loop makes it with the rudder's moment
        r_ref = np.clip(-0.35 * e - 0.03 * self.e_int, -0.2, 0.2)
        tau_r = np.clip(1281.0 * r_ref + 8000.0 * (r_ref - meas[:, 5]), -TAU_R_MAX, TAU_R_MAX)
        if rudder is not None:
            tau_r = np.where(np.isnan(rudder), tau_r, rudder)
            self.e_int = np.where(np.isnan(rudder), self.e_int, 0.0)
        eu = u_ref - u_water
        self.u_int = np.clip(self.u_int + eu * dt, -5.0, 5.0)
        ff = 50.0 * u_ref + 135.0 * u_ref * np.abs(u_ref)
        tau_u = np.clip(ff + 2500.0 * eu + 300.0 * self.u_int, TAU_U_MIN, TAU_U_MAX)
        return np.stack([tau_u, tau_r], axis=1)


def sail(truth: Truth, manoeuvre: str, duration_s: float, rate_hz: float = 5.0, seed: int = 0) -> Voyage:
    """Every vessel of ``truth`` sails ``manoeuvre`` for ``duration_s`` (RK4 at 10 Hz, the autopilot
    at 5 Hz on noisy measurements, samples at ``rate_hz``)."""
    n = truth.n
    rng = np.random.default_rng(np.random.SeedSequence([seed, MANOEUVRES.index(manoeuvre), 0xA07]))
    pilot = Autopilot(n, manoeuvre, rng)
    s = pilot.start()
    dt = 0.1
    per_sample = int(round(1.0 / (rate_hz * dt)))
    control_every = 2
    steps = int(round(duration_s / dt))
    out: dict[str, list] = {k: [] for k in ("t", "states", "inputs", "current", "nu_r", "apparent")}
    tau = np.zeros((n, 2))
    noise = np.array([0.3, 0.3, math.radians(0.2), 0.02, 0.02, math.radians(0.1)])
    for k in range(steps + 1):
        t = k * dt
        if k % control_every == 0:
            meas = s + rng.normal(size=s.shape) * noise * truth.noise_scale[:, None]
            cur = current_ne(truth, t)
            c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
            u_water = s[:, 3] - (c * cur[:, 0] + sn * cur[:, 1]) + rng.normal(0, 0.03, n)
            tau = pilot.control(t, meas, u_water, control_every * dt)
        if k % per_sample == 0:
            cur = current_ne(truth, t)
            c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
            uc, vc = c * cur[:, 0] + sn * cur[:, 1], -sn * cur[:, 0] + c * cur[:, 1]
            speed, wfrom = true_wind(truth, t)
            wn, we = -speed * np.cos(wfrom), -speed * np.sin(wfrom)
            a_u = c * wn + sn * we - s[:, 3]
            a_v = -sn * wn + c * we - s[:, 4]
            out["t"].append(t)
            out["states"].append(s.copy())
            out["inputs"].append(tau.copy())
            out["current"].append(cur)
            out["nu_r"].append(np.stack([s[:, 3] - uc, s[:, 4] - vc], axis=1))
            out["apparent"].append(np.stack([np.hypot(a_u, a_v), np.arctan2(-a_v, -a_u)], axis=1))
        if k == steps:
            break
        k1 = derivative(truth, t, s, tau)
        k2 = derivative(truth, t + dt / 2, s + dt / 2 * k1, tau)
        k3 = derivative(truth, t + dt / 2, s + dt / 2 * k2, tau)
        k4 = derivative(truth, t + dt, s + dt * k3, tau)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s[:, 2] = wrap(s[:, 2])
    return Voyage(
        t=np.asarray(out["t"]),
        **{k: np.swapaxes(np.asarray(out[k]), 0, 1) for k in ("states", "inputs", "current", "nu_r", "apparent")},
    )


SENSORS = ("log+anemometer", "log", "none")


def telemetry(truth: Truth, voyage: Voyage, i: int, sensors: str) -> np.ndarray:
    """Vessel ``i``'s samples as its gateway streams them: (n, 13) in the twin's column order
    (t, x, y, psi, u, v, r, tau_u, tau_r, u_w, v_w, wind speed, wind angle), with the sensors'
    noise, scale errors, spikes and position jumps; the sensors it lacks NaN."""
    rng = np.random.default_rng(np.random.SeedSequence([truth.seed[i], SENSORS.index(sensors), 0x7E1]))
    n = voyage.t.size
    st = voyage.states[i].copy()
    noise = np.array([0.3, 0.3, math.radians(0.2), 0.02, 0.02, math.radians(0.1)]) * truth.noise_scale[i]
    st += rng.normal(size=st.shape) * noise
    jumps = rng.random(n) < 1.0 / (300.0 * 5.0)  # a GNSS jump every ~300 s
    st[jumps, :2] += rng.normal(0.0, 6.0, (int(jumps.sum()), 2))
    st[:, 2] = wrap(st[:, 2])
    out = np.full((n, 13), np.nan)
    out[:, 0] = voyage.t
    out[:, 1:7] = st
    out[:, 7:9] = voyage.inputs[i]
    if sensors in ("log+anemometer", "log"):
        log = voyage.nu_r[i] * truth.log_scale[i] + rng.normal(0.0, 0.03, (n, 2))
        spikes = rng.random(n) < 1.0 / (200.0 * 5.0)
        log[spikes, 0] += rng.choice([-1.5, 1.5], int(spikes.sum()))
        out[:, 9:11] = log
    if sensors == "log+anemometer":
        app = voyage.apparent[i]
        out[:, 11] = np.maximum(app[:, 0] * truth.anemometer_scale[i] + rng.normal(0.0, 0.3, n), 0.0)
        out[:, 12] = wrap(app[:, 1] + rng.normal(0.0, math.radians(3.0), n))
    return out
