"""Environmental disturbances: wind, waves and current as seeded, slowly varying processes.

Conventions (all documented here, used everywhere):

- **Wind** direction is where the wind comes FROM (meteorological), rad clockwise from north,
  speed in m/s at the vessel. The force follows the relative wind (the air velocity seen from the
  moving vessel), less the still-air drag of the own motion (in the hull's calm-water damping),
  with the coefficient shapes of Isherwood (1972) / Blendermann (1994) as
  condensed in Fossen (2021, ch. 10.1): ``X = -c_x cos(g) q A_F``, ``Y = -c_y sin(g) q A_L``,
  ``N = -c_n sin(2 g) q A_L L``, where ``g`` is the angle the relative wind comes from, measured
  from the bow (positive to starboard), and ``q = rho_air V_rw^2 / 2``. A head wind pushes back,
  a wind from starboard pushes to port and turns the bow to port.
- **Waves** come FROM a direction (like wind), sea state given by the significant wave height
  Hs (m) and peak period Tp (s). The mean (second-order) drift force is
  ``F = rho g L (Hs/2)^2 / 2 * C(g)`` along the direction of propagation; the first-order part is a
  sum of regular components drawn from a Pierson-Moskowitz spectrum (random, seeded phases) acting
  through box-barge Froude-Krylov gains.
- **Current** direction is where it flows TO (oceanographic), m/s over ground. It is not a force:
  it enters the vessel model through the relative velocity nu_r = nu - nu_c in the damping
  (:func:`twin_core.vessel.state_derivative_terms`).

Speeds and directions of wind and current, and the wave height, are first-order Gauss-Markov
processes: each evolves on a fixed 1 s grid with an exact discretisation and is interpolated
linearly in between, so the same seed gives the same episode bit for bit whatever times the
integrator queries.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.environment import WindCoefficients, air_velocity_body
from twin_core.vessel import mass_matrix, state_derivative_terms, wrap_angle

RHO_WATER_KG_M3 = 1025.0
G_MPS2 = 9.81


class GaussMarkov:
    """First-order Gauss-Markov process ``dx = -(x - mean)/T dt + sigma sqrt(2/T) dW``.

    Stationary standard deviation ``sigma``; sampled on a fixed grid and interpolated linearly.
    Values outside ``[lower, upper]`` are clipped (a speed never goes negative).
    """

    def __init__(
        self,
        mean: float,
        sigma: float,
        time_constant_s: float,
        rng: np.random.Generator,
        grid_s: float = 1.0,
        lower: float = -math.inf,
        upper: float = math.inf,
        x0: float | None = None,
    ) -> None:
        if not time_constant_s > 0.0:
            raise ValueError(f"time_constant_s must be positive, got {time_constant_s}")
        if sigma < 0.0:
            raise ValueError(f"sigma must be non-negative, got {sigma}")
        self.mean = float(mean)
        self.sigma = float(sigma)
        self.grid_s = float(grid_s)
        self.lower, self.upper = lower, upper
        self._phi = math.exp(-grid_s / time_constant_s)
        self._noise = sigma * math.sqrt(1.0 - self._phi**2)
        self._rng = rng
        start = self.mean + (sigma * float(rng.standard_normal()) if x0 is None else float(x0) - self.mean)
        self._values = [start]

    def _extend(self, index: int) -> None:
        while len(self._values) <= index:
            last = self._values[-1]
            self._values.append(
                self.mean + self._phi * (last - self.mean) + self._noise * float(self._rng.standard_normal())
            )

    def value(self, t_s: float) -> float:
        if t_s < 0.0:
            t_s = 0.0
        pos = t_s / self.grid_s
        i = int(pos)
        self._extend(i + 1)
        frac = pos - i
        v = self._values[i] * (1.0 - frac) + self._values[i + 1] * frac
        return min(max(v, self.lower), self.upper)


@dataclass(frozen=True)
class WindConfig:
    """Mean wind speed (m/s) and the direction it comes FROM (rad; None = drawn from the seed)."""

    speed_mps: float = 0.0
    speed_sigma_mps: float = 0.0
    speed_time_constant_s: float = 60.0
    direction_from_rad: float | None = None
    direction_sigma_rad: float = math.radians(8.0)
    direction_time_constant_s: float = 300.0
    frontal_area_m2: float = 4.0  # beam 2.71 m x ~1.5 m above water
    lateral_area_m2: float = 12.0  # length 8.45 m x ~1.5 m
    length_m: float = 8.45
    c_x: float = 0.7
    c_y: float = 0.8
    c_n: float = 0.1

    def coefficients(self) -> WindCoefficients:
        """The hull's wind coefficients and areas as the twin's environment model holds them."""
        return WindCoefficients(self.c_x, self.c_y, self.c_n, self.frontal_area_m2, self.lateral_area_m2, self.length_m)


@dataclass(frozen=True)
class CurrentConfig:
    """Mean current speed (m/s) and the direction it flows TO (rad; None = drawn from the seed)."""

    speed_mps: float = 0.0
    speed_sigma_mps: float = 0.0
    speed_time_constant_s: float = 600.0
    direction_to_rad: float | None = None
    direction_sigma_rad: float = math.radians(5.0)
    direction_time_constant_s: float = 900.0


@dataclass(frozen=True)
class WaveConfig:
    """Sea state: significant height Hs (m), peak period Tp (s), direction waves come FROM."""

    hs_m: float = 0.0
    hs_sigma_m: float = 0.0
    hs_time_constant_s: float = 900.0
    peak_period_s: float = 4.0
    direction_from_rad: float | None = None
    n_components: int = 12
    length_m: float = 8.45
    beam_m: float = 2.71
    draft_m: float = 0.5
    drift_c_x: float = 0.05
    drift_c_y: float = 0.10
    drift_c_n: float = 0.005
    first_order_gain: float = 0.15  # share of the box-barge Froude-Krylov force a planing hull feels


@dataclass(frozen=True)
class DisturbanceConfig:
    wind: WindConfig = field(default_factory=WindConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)
    waves: WaveConfig = field(default_factory=WaveConfig)
    name: str = "custom"

    @classmethod
    def preset(cls, name: str) -> DisturbanceConfig:
        """``off``: calm; ``light``: 5 m/s wind, 0.25 m/s current, Hs 0.3 m; ``heavy``: 9 m/s, 0.5 m/s, Hs 0.7 m."""
        if name == "off":
            return cls(name="off")
        if name == "light":
            return cls(
                wind=WindConfig(speed_mps=5.0, speed_sigma_mps=0.8),
                current=CurrentConfig(speed_mps=0.25, speed_sigma_mps=0.05),
                waves=WaveConfig(hs_m=0.3, hs_sigma_m=0.03, peak_period_s=3.5),
                name="light",
            )
        if name == "heavy":
            return cls(
                wind=WindConfig(speed_mps=9.0, speed_sigma_mps=1.5),
                current=CurrentConfig(speed_mps=0.5, speed_sigma_mps=0.08),
                waves=WaveConfig(hs_m=0.7, hs_sigma_m=0.06, peak_period_s=4.5),
                name="heavy",
            )
        raise ValueError(f"disturbance preset must be one of off, light, heavy; got {name!r}")

    @property
    def is_off(self) -> bool:
        return self.wind.speed_mps <= 0.0 and self.current.speed_mps <= 0.0 and self.waves.hs_m <= 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | str) -> DisturbanceConfig:
        if isinstance(data, str):
            return cls.preset(data)
        return cls(
            wind=WindConfig(**data.get("wind", {})),
            current=CurrentConfig(**data.get("current", {})),
            waves=WaveConfig(**data.get("waves", {})),
            name=str(data.get("name", "custom")),
        )


def relative_from_angle(direction_from_rad: float, psi_rad: float) -> float:
    """Angle (rad) a flow comes from, relative to the bow, positive to starboard."""
    return wrap_angle(direction_from_rad - psi_rad)


def wind_force_body(
    cfg: WindConfig, wind_speed_mps: float, wind_from_rad: float, state: Vector
) -> tuple[float, float, float]:
    """Body-frame wind force and moment [X (N), Y (N), N (N m)] from the relative wind
    beyond the still-air drag of the own motion, which the hull's calm-water damping holds
    (:meth:`twin_core.environment.WindCoefficients.wind_force`, the twin's own wind model)."""
    a_u, a_v = air_velocity_body(wind_speed_mps, wind_from_rad, state[2], state[3], state[4])
    x, y, n = cfg.coefficients().wind_force(a_u, a_v, state[3], state[4])
    return float(x), float(y), float(n)


def wave_drift_force_body(
    cfg: WaveConfig, hs_m: float, waves_from_rad: float, psi_rad: float
) -> tuple[float, float, float]:
    """Mean second-order wave drift force, along the direction the waves travel."""
    gamma = relative_from_angle(waves_from_rad, psi_rad)
    scale = 0.5 * RHO_WATER_KG_M3 * G_MPS2 * cfg.length_m * (0.5 * hs_m) ** 2
    return (
        -cfg.drift_c_x * math.cos(gamma) * scale,
        -cfg.drift_c_y * math.sin(gamma) * scale,
        -cfg.drift_c_n * math.sin(2.0 * gamma) * scale * cfg.length_m,
    )


class Disturbance:
    """Seeded wind, waves and current for one episode.

    ``tau_d(t, x)`` gives the body-frame wind + wave force [X, Y, N]; ``current_body(t, x)`` the
    body-frame current velocity (u_c, v_c) that the vessel model subtracts in its damping.
    """

    def __init__(self, config: DisturbanceConfig, seed: int) -> None:
        self.config = config
        self.seed = int(seed)
        root = np.random.SeedSequence(self.seed)
        rngs = [np.random.default_rng(s) for s in root.spawn(8)]
        directions = rngs[0].uniform(-math.pi, math.pi, size=3)
        w, c, wv = config.wind, config.current, config.waves
        self.wind_from_mean_rad = w.direction_from_rad if w.direction_from_rad is not None else float(directions[0])
        self.current_to_mean_rad = c.direction_to_rad if c.direction_to_rad is not None else float(directions[1])
        # waves mostly come from near the wind direction (a wind sea), +-30 deg
        wave_offset = float(rngs[0].uniform(-math.radians(30.0), math.radians(30.0)))
        self.waves_from_rad = (
            wv.direction_from_rad if wv.direction_from_rad is not None else self.wind_from_mean_rad + wave_offset
        )
        self._wind_speed = GaussMarkov(w.speed_mps, w.speed_sigma_mps, w.speed_time_constant_s, rngs[1], lower=0.0)
        self._wind_dir = GaussMarkov(
            self.wind_from_mean_rad, w.direction_sigma_rad, w.direction_time_constant_s, rngs[2]
        )
        self._current_speed = GaussMarkov(c.speed_mps, c.speed_sigma_mps, c.speed_time_constant_s, rngs[3], lower=0.0)
        self._current_dir = GaussMarkov(
            self.current_to_mean_rad, c.direction_sigma_rad, c.direction_time_constant_s, rngs[4]
        )
        self._hs = GaussMarkov(wv.hs_m, wv.hs_sigma_m, wv.hs_time_constant_s, rngs[5], lower=0.0)
        self._wave_components = self._draw_wave_components(rngs[6])
        self._wind_on = w.speed_mps > 0.0
        self._current_on = c.speed_mps > 0.0
        self._waves_on = wv.hs_m > 0.0

    def _draw_wave_components(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Regular components of a Pierson-Moskowitz sea: amplitude (m), omega (rad/s), k (1/m), phase (rad)."""
        cfg = self.config.waves
        if cfg.hs_m <= 0.0 or cfg.n_components <= 0:
            return {"amp": np.zeros(0), "omega": np.zeros(0), "k": np.zeros(0), "phase": np.zeros(0)}
        wp = 2.0 * math.pi / cfg.peak_period_s
        omegas = np.linspace(0.6 * wp, 3.0 * wp, cfg.n_components)
        d_omega = float(omegas[1] - omegas[0]) if cfg.n_components > 1 else wp
        omegas = omegas + rng.uniform(-0.5, 0.5, size=omegas.shape) * d_omega  # avoid periodicity
        hs = cfg.hs_m
        # Pierson-Moskowitz in terms of Hs and the peak frequency
        spectrum = (5.0 / 16.0) * hs**2 * wp**4 / omegas**5 * np.exp(-1.25 * (wp / omegas) ** 4)
        return {
            "amp": np.sqrt(2.0 * spectrum * d_omega),
            "omega": omegas,
            "k": omegas**2 / G_MPS2,  # deep-water dispersion
            "phase": rng.uniform(0.0, 2.0 * math.pi, size=omegas.shape),
        }

    # --- processes -----------------------------------------------------------------------------
    def wind(self, t_s: float) -> tuple[float, float]:
        """(speed m/s, direction FROM rad) at time t."""
        if not self._wind_on:
            return 0.0, self.wind_from_mean_rad
        return self._wind_speed.value(t_s), self._wind_dir.value(t_s)

    def current_ned(self, t_s: float) -> tuple[float, float]:
        """Current velocity over ground (north, east) m/s."""
        if not self._current_on:
            return 0.0, 0.0
        speed, to_dir = self._current_speed.value(t_s), self._current_dir.value(t_s)
        return speed * math.cos(to_dir), speed * math.sin(to_dir)

    def significant_wave_height_m(self, t_s: float) -> float:
        return self._hs.value(t_s) if self._waves_on else 0.0

    # --- what the vessel model consumes ------------------------------------------------------------
    def current_body(self, t_s: float, state: Vector) -> tuple[float, float]:
        vn, ve = self.current_ned(t_s)
        psi = state[2]
        c, s = math.cos(psi), math.sin(psi)
        return c * vn + s * ve, -s * vn + c * ve

    def wave_force_body(self, t_s: float, state: Vector) -> tuple[float, float, float]:
        if not self._waves_on:
            return 0.0, 0.0, 0.0
        cfg = self.config.waves
        psi = state[2]
        hs = self.significant_wave_height_m(t_s)
        x, y, n = wave_drift_force_body(cfg, hs, self.waves_from_rad, psi)
        gamma = relative_from_angle(self.waves_from_rad, psi)
        # first order: box-barge Froude-Krylov per component, scaled with the current sea state.
        # The phase is that of the wave at the vessel's position, omega t - k . p, so the encounter
        # frequency (faster in head seas) comes out of the motion itself, phase-continuously.
        comp = self._wave_components
        if comp["amp"].size == 0:
            return x, y, n
        scale = hs / cfg.hs_m
        travel = self.waves_from_rad + math.pi
        along = state[0] * math.cos(travel) + state[1] * math.sin(travel)
        phase = comp["omega"] * t_s - comp["k"] * along + comp["phase"]
        cg, sg = math.cos(gamma), math.sin(gamma)
        a = cfg.first_order_gain * scale * RHO_WATER_KG_M3 * G_MPS2 * comp["amp"]
        fx = a * 2.0 * np.sin(0.5 * cfg.length_m * abs(cg) * comp["k"]) * (cfg.beam_m * cfg.draft_m)
        fy = a * 2.0 * np.sin(0.5 * cfg.beam_m * abs(sg) * comp["k"]) * (cfg.length_m * cfg.draft_m)
        cos_phase = np.cos(phase)
        x -= cg * float(fx @ cos_phase)
        y -= sg * float(fy @ cos_phase)
        # yaw: the sway force's quadrature part acting at a lever of 0.1 L
        n -= sg * 0.1 * cfg.length_m * float(fy @ np.sin(phase))
        return x, y, n

    def tau_d(self, t_s: float, state: Vector) -> tuple[float, float, float]:
        """Body-frame wind + wave force/moment [X (N), Y (N), N (N m)] at time t and state x."""
        x = y = n = 0.0
        if self._wind_on:
            speed, from_dir = self.wind(t_s)
            wx, wy, wn = wind_force_body(self.config.wind, speed, from_dir, state)
            x, y, n = x + wx, y + wy, n + wn
        if self._waves_on:
            fx, fy, fn = self.wave_force_body(t_s, state)
            x, y, n = x + fx, y + fy, n + fn
        return x, y, n

    def equivalent_force_body(self, t_s: float, state: Vector, params: Any) -> np.ndarray:
        """The whole disturbance as a body force, current included: what a perfect observer sees.

        The current's share is the damping difference D(nu) nu - D(nu_r) nu_r of the given model.
        """
        tau = np.array(self.tau_d(t_s, state))
        if self._current_on:
            p = params.to_vector()
            nu_c = self.current_body(t_s, state)
            zero = (0.0, 0.0, 0.0)
            with_c = state_derivative_terms(state, 0.0, 0.0, zero, p, math.sin, math.cos, nu_c)
            without = state_derivative_terms(state, 0.0, 0.0, zero, p, math.sin, math.cos)
            tau = tau + mass_matrix(params) @ (np.array(with_c[3:]) - np.array(without[3:]))
        return tau
