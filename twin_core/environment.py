"""The environment a vessel sails in, as the twin models it: current, wind and a bias force.

One module, used by the simulator's truth (:mod:`twin_core.disturbances`), the estimator
(:mod:`twin_core.identification.at_sea`), the NMPC, the twin's prediction and the what-if replay
(:mod:`twin_core.whatif`).

Conventions:

- **Current**: a slowly varying velocity over ground in NED, ``(north_mps, east_mps)``, where it
  flows TO. It is not a force: the hull's damping acts on the velocity relative to the water,
  ``nu_r = nu - R(psi)^T v_c`` (:func:`twin_core.vessel.body_force_terms`).
- **True wind**: speed (m/s) and the direction it comes FROM (rad clockwise from north).
- **Apparent wind**: the air's velocity relative to the moving hull, as an anemometer measures it:
  speed (m/s) and the angle it comes FROM off the bow (rad, positive to starboard, [-pi, pi)).
  True wind velocity = apparent wind velocity + the vessel's velocity over ground.
- **Wind force** from the apparent wind with the coefficient shapes of Isherwood / Blendermann
  (Fossen 2021, ch. 10.1), ``X = -c_x cos(g) q A_F``, ``Y = -c_y sin(g) q A_L``,
  ``N = -c_n sin(2 g) q A_L L`` with ``q = rho_air V^2 / 2``. In the air velocity seen in body axes,
  ``(a_u, a_v) = -V (cos g, sin g)``, these are polynomials (smooth, no atan2):
  ``X = c_x rho A_F a_u V / 2``, ``Y = c_y rho A_L a_v V / 2``, ``N = -c_n rho A_L L a_u a_v``,
  linear in the coefficients ``c_x, c_y, c_n`` (what the estimator fits). The **wind's share** is
  this force less that of still air at the vessel's own motion (:meth:`WindCoefficients.wind_force`):
  the drag of the hull's own motion through still air is part of its calm-water resistance, in
  the hull's damping already (speed trials correct for wind the same way, ITTC 7.5-04-01-01.1), so
  in calm air the wind force is nil.
- **Mean wave drift**: a sea from one direction ``theta`` pushes the hull with
  ``-(a_x cos g, a_y sin g, a_n sin 2g)``, ``g = theta - psi`` (the shapes of
  :func:`twin_core.disturbances.wave_drift_force_body`): a body force that turns with the heading.
  Expanded in the heading it is linear in six harmonics, whatever the direction,
  ``X = h0 cos psi + h1 sin psi``, ``Y = h2 cos psi + h3 sin psi``, ``N = h4 cos 2psi + h5 sin 2psi``
  (:func:`wave_drift_force`), which the estimator fits and every replay applies at its heading.
- **Bias**: a slowly varying body-frame force ``[X (N), Y (N), N (N m)]`` for what no model
  explains. First-order wave motion is noise to the twin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from twin_core.vessel import wrap_angle

RHO_AIR_KG_M3 = 1.225


def current_body(
    current_ne: Any, psi: Any, sin: Callable[[Any], Any] = math.sin, cos: Callable[[Any], Any] = math.cos
) -> tuple[Any, Any]:
    """The NED current ``(north, east)`` (m/s) in body axes ``(u_c, v_c)`` at heading ``psi``
    (scalars, numpy arrays or CasADi symbols with the matching sin and cos)."""
    c, s = cos(psi), sin(psi)
    return c * current_ne[0] + s * current_ne[1], -s * current_ne[0] + c * current_ne[1]


def air_velocity_body(
    wind_speed_mps: Any,
    wind_from_rad: Any,
    psi: Any,
    u: Any,
    v: Any,
    sin: Callable[[Any], Any] = math.sin,
    cos: Callable[[Any], Any] = math.cos,
) -> tuple[Any, Any]:
    """The air's velocity relative to the hull in body axes ``(a_u, a_v)`` (m/s) for a true wind
    (speed, FROM direction) and the vessel's heading and body velocities over ground."""
    # the air moves TOWARD from + pi over ground
    wn = -wind_speed_mps * cos(wind_from_rad)
    we = -wind_speed_mps * sin(wind_from_rad)
    c, s = cos(psi), sin(psi)
    return c * wn + s * we - u, -s * wn + c * we - v


def apparent_wind(wind_speed_mps: float, wind_from_rad: float, psi: float, u: float, v: float) -> tuple[float, float]:
    """The apparent wind (speed m/s, angle FROM off the bow rad in [-pi, pi)) of a true wind."""
    a_u, a_v = air_velocity_body(wind_speed_mps, wind_from_rad, psi, u, v)
    speed = math.hypot(a_u, a_v)
    return speed, (wrap_angle(math.atan2(-a_v, -a_u)) if speed > 0.0 else 0.0)


def true_wind(apparent_speed_mps: Any, apparent_angle_rad: Any, psi: Any, u: Any, v: Any) -> tuple[Any, Any]:
    """The true wind (speed m/s, FROM direction rad in [-pi, pi)) of an apparent wind measured on
    a vessel at heading ``psi`` with body velocities ``u``, ``v`` over ground (floats or arrays)."""
    # air relative to the hull in body axes, then plus the hull's own velocity, then to NED
    a_u = -apparent_speed_mps * np.cos(apparent_angle_rad) + u
    a_v = -apparent_speed_mps * np.sin(apparent_angle_rad) + v
    c, s = np.cos(psi), np.sin(psi)
    wn, we = c * a_u - s * a_v, s * a_u + c * a_v
    speed = np.hypot(wn, we)
    return speed, wrap_angle(np.arctan2(-we, -wn))


@dataclass(frozen=True)
class WindCoefficients:
    """The wind-force coefficients of one hull (dimensionless) and the areas they refer to.
    Defaults: Telemetron's areas (frontal 4 m2 = beam 2.71 m x ~1.5 m above water, lateral 12 m2 =
    length 8.45 m x ~1.5 m) and typical coefficients of a small craft."""

    c_x: float = 0.7
    c_y: float = 0.8
    c_n: float = 0.1
    frontal_area_m2: float = 4.0
    lateral_area_m2: float = 12.0
    length_m: float = 8.45

    def scales(self) -> tuple[float, float, float]:
        """Per axis, the force per unit coefficient per (air velocity product): X = c_x k_x a_u V,
        Y = c_y k_y a_v V, N = -c_n k_n a_u a_v."""
        return (
            0.5 * RHO_AIR_KG_M3 * self.frontal_area_m2,
            0.5 * RHO_AIR_KG_M3 * self.lateral_area_m2,
            RHO_AIR_KG_M3 * self.lateral_area_m2 * self.length_m,
        )

    def vector(self) -> np.ndarray:
        """(c_x, c_y, c_n)."""
        return np.array([self.c_x, self.c_y, self.c_n])

    def with_vector(self, values: Any) -> WindCoefficients:
        """The same areas with coefficients ``values`` (c_x, c_y, c_n)."""
        return replace(self, c_x=float(values[0]), c_y=float(values[1]), c_n=float(values[2]))

    def force_from_air(self, a_u: Any, a_v: Any, sqrt: Callable[[Any], Any] = math.sqrt) -> tuple[Any, Any, Any]:
        """Body force [X (N), Y (N), N (N m)] of the air velocity ``(a_u, a_v)`` relative to the
        hull in body axes (scalars, arrays with ``np.sqrt`` or CasADi symbols with ``ca.sqrt``)."""
        speed = sqrt(a_u * a_u + a_v * a_v)
        k_x, k_y, k_n = self.scales()
        return self.c_x * k_x * a_u * speed, self.c_y * k_y * a_v * speed, -self.c_n * k_n * a_u * a_v

    def wind_force(
        self, a_u: Any, a_v: Any, u: Any, v: Any, sqrt: Callable[[Any], Any] = math.sqrt
    ) -> tuple[Any, Any, Any]:
        """The wind's share [X (N), Y (N), N (N m)] of the air force: that of the air velocity
        ``(a_u, a_v)`` relative to the hull less that of still air at the body velocities over
        ground ``(u, v)`` (see the module's docstring; zero in calm air)."""
        air = self.force_from_air(a_u, a_v, sqrt)
        still = self.force_from_air(-u, -v, sqrt)
        return air[0] - still[0], air[1] - still[1], air[2] - still[2]

    def force_apparent(self, apparent_speed_mps: Any, apparent_angle_rad: Any) -> tuple[Any, Any, Any]:
        """Body force of a measured apparent wind (speed, angle FROM off the bow; floats or arrays)."""
        a_u = -apparent_speed_mps * np.cos(apparent_angle_rad)
        a_v = -apparent_speed_mps * np.sin(apparent_angle_rad)
        return self.force_from_air(a_u, a_v, np.sqrt)

    def regressors_apparent(
        self, apparent_speed_mps: np.ndarray, apparent_angle_rad: np.ndarray, u: np.ndarray, v: np.ndarray
    ) -> np.ndarray:
        """(n, 3): per sample, the X, Y, N wind force (:meth:`wind_force`) per unit of c_x, c_y,
        c_n (one coefficient per axis) of the measured apparent wind on a hull moving at ``u``,
        ``v`` over ground."""
        a_u = -apparent_speed_mps * np.cos(apparent_angle_rad)
        a_v = -apparent_speed_mps * np.sin(apparent_angle_rad)
        unit = replace(self, c_x=1.0, c_y=1.0, c_n=1.0)
        return np.stack(unit.wind_force(a_u, a_v, np.asarray(u), np.asarray(v), np.sqrt), axis=1)

    def to_dict(self) -> dict[str, float]:
        """JSON: the coefficients and the areas."""
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> WindCoefficients:
        """The inverse of :meth:`to_dict` (None: the defaults)."""
        return cls(**{k: float(v) for k, v in (data or {}).items() if k in cls.__dataclass_fields__})


#: the mean wave drift's harmonics (:func:`wave_drift_force`): none
NO_WAVE_DRIFT = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def wave_drift_regressors(
    psi: Any, sin: Callable[[Any], Any] = np.sin, cos: Callable[[Any], Any] = np.cos
) -> tuple[tuple[Any, Any], tuple[Any, Any], tuple[Any, Any]]:
    """Per axis (X, Y, N), the mean wave drift per unit of its two harmonics at heading ``psi``."""
    c, s = cos(psi), sin(psi)
    return (c, s), (c, s), (c * c - s * s, 2.0 * s * c)


def wave_drift_force(
    harmonics: Any, psi: Any, sin: Callable[[Any], Any] = np.sin, cos: Callable[[Any], Any] = np.cos
) -> tuple[Any, Any, Any]:
    """The mean wave drift [X (N), Y (N), N (N m)] at heading ``psi`` (scalars, arrays, CasADi
    symbols) of its six ``harmonics`` (see the module's docstring)."""
    (xc, xs), (yc, ys), (nc, ns) = wave_drift_regressors(psi, sin, cos)
    h = harmonics
    return h[0] * xc + h[1] * xs, h[2] * yc + h[3] * ys, h[4] * nc + h[5] * ns


@dataclass(frozen=True)
class Environment:
    """The environment as the twin holds it: the current over ground (NED, m/s) with its standard
    deviation per axis, the latest true wind (None: not measured), the hull's wind coefficients,
    a body-frame bias force (N, N, N m) and the mean wave drift's harmonics (N, N, N, N, N m, N m;
    :func:`wave_drift_force`)."""

    current_ne_mps: tuple[float, float] = (0.0, 0.0)
    current_std_mps: float = 0.0
    wind_speed_mps: float | None = None
    wind_from_rad: float | None = None
    wind_coefficients: WindCoefficients = field(default_factory=WindCoefficients)
    bias_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wave_drift: tuple[float, ...] = NO_WAVE_DRIFT

    @property
    def has_wind(self) -> bool:
        """A true wind is known."""
        return self.wind_speed_mps is not None and self.wind_from_rad is not None

    def to_dict(self) -> dict[str, Any]:
        """The JSON of GET twin's ``environment``."""
        wind = None
        if self.has_wind:
            wind = {"speed_mps": float(self.wind_speed_mps or 0.0), "from_rad": float(self.wind_from_rad or 0.0)}
        return {
            "current": {
                "north_mps": float(self.current_ne_mps[0]),
                "east_mps": float(self.current_ne_mps[1]),
                "std_mps": float(self.current_std_mps),
            },
            "wind": wind,
            "wind_coefficients": self.wind_coefficients.to_dict(),
            "bias_force": [float(v) for v in self.bias_force],
            "wave_drift": [float(v) for v in self.wave_drift],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Environment:
        """The inverse of :meth:`to_dict` (None: calm water, no wind known)."""
        if not data:
            return cls()
        cur = data.get("current") or {}
        wind = data.get("wind")
        return cls(
            current_ne_mps=(float(cur.get("north_mps", 0.0)), float(cur.get("east_mps", 0.0))),
            current_std_mps=float(cur.get("std_mps", 0.0)),
            wind_speed_mps=None if wind is None else float(wind["speed_mps"]),
            wind_from_rad=None if wind is None else float(wind["from_rad"]),
            wind_coefficients=WindCoefficients.from_dict(data.get("wind_coefficients")),
            bias_force=tuple(float(v) for v in data.get("bias_force", (0.0, 0.0, 0.0))),  # type: ignore[arg-type]
            wave_drift=tuple(float(v) for v in data.get("wave_drift") or NO_WAVE_DRIFT),
        )


@dataclass(frozen=True)
class EnvironmentTrack:
    """The current (B, 2) and bias (B, 3) the joint estimator fitted to each block of ``block_s``
    from ``t0_s``: what the environment was along the window, not only at its end."""

    t0_s: float
    block_s: float
    current_ne_mps: np.ndarray
    bias_force: np.ndarray

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The current (k, 2) and bias (k, 3) at times ``t_s`` (k,) (before the track: its first
        block, after it: its last)."""
        i = np.clip(
            np.floor((np.asarray(t_s, float) - self.t0_s) / self.block_s).astype(int), 0, len(self.bias_force) - 1
        )
        return self.current_ne_mps[i], self.bias_force[i]


@dataclass(frozen=True)
class EnvironmentBatch:
    """The environment of k replays at once, held over each (what :func:`twin_core.vessel.step_many`
    evaluates at every RK4 stage): the current over ground (k, 2) NED, the true wind (k, 2) speed
    and FROM direction (NaN rows: no wind force), the hull's wind coefficients, the bias (k, 3) and
    the mean wave drift's harmonics (6,), the same for all."""

    current_ne_mps: np.ndarray
    wind: np.ndarray
    coefficients: WindCoefficients
    bias_force: np.ndarray
    wave_drift: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @classmethod
    def of(cls, environment: Environment, k: int, wind: np.ndarray | None = None) -> EnvironmentBatch:
        """``environment`` for k replays; ``wind`` (k, 2) true winds in its place (else its own)."""
        if wind is None:
            held = (environment.wind_speed_mps, environment.wind_from_rad) if environment.has_wind else (np.nan, np.nan)
            wind = np.tile(np.array(held, float), (k, 1))
        return cls(
            np.tile(np.asarray(environment.current_ne_mps, float), (k, 1)),
            np.asarray(wind, float).reshape(k, 2),
            environment.wind_coefficients,
            np.tile(np.asarray(environment.bias_force, float), (k, 1)),
            np.asarray(environment.wave_drift, float),
        )

    def __call__(self, s: list[np.ndarray]) -> tuple[list[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The body force [X, Y, N] and the body-frame current (u_c, v_c) at the states ``s``
        (the six state columns)."""
        psi, u, v = s[2], s[3], s[4]
        nu_c = current_body((self.current_ne_mps[:, 0], self.current_ne_mps[:, 1]), psi, np.sin, np.cos)
        has_wind = np.isfinite(self.wind[:, 0])
        speed = np.where(has_wind, self.wind[:, 0], 0.0)
        a_u, a_v = air_velocity_body(speed, np.where(has_wind, self.wind[:, 1], 0.0), psi, u, v, np.sin, np.cos)
        x, y, n = self.coefficients.wind_force(a_u, a_v, u, v, np.sqrt)
        drift = wave_drift_force(self.wave_drift, psi)
        return [
            np.where(has_wind, x, 0.0) + self.bias_force[:, 0] + drift[0],
            np.where(has_wind, y, 0.0) + self.bias_force[:, 1] + drift[1],
            np.where(has_wind, n, 0.0) + self.bias_force[:, 2] + drift[2],
        ], nu_c

    def take(self, index: np.ndarray) -> EnvironmentBatch:
        """The rows at ``index``."""
        return EnvironmentBatch(
            self.current_ne_mps[index], self.wind[index], self.coefficients, self.bias_force[index], self.wave_drift
        )


def measured_true_wind(window: Any) -> np.ndarray | None:
    """(n, 2) true wind (speed m/s, FROM rad) at each sample of a telemetry window from its apparent
    wind and the measured motion (NaN rows where a sample has none); None: no anemometer at all."""
    speed, angle = window.sensor("wind_speed_mps"), window.sensor("wind_angle_rad")
    if not np.any(np.isfinite(speed)):
        return None
    st = window.states
    ws, wf = true_wind(speed, angle, st[:, 2], st[:, 3], st[:, 4])
    return np.stack([ws, wf], axis=1)


def held_true_wind(window: Any, span_s: float = 10.0) -> np.ndarray | None:
    """(n, 2) the true wind (speed m/s, FROM rad) a replay from each sample holds: the mean wind
    velocity of the measured true winds (:func:`measured_true_wind`) over the ``span_s`` up to it
    (one sample's is the anemometer's and the motion's noise: 2 degrees of apparent angle at 8 m/s
    are a 0.3 m/s cross wind, whose yaw moment turns a 30 s replay by degrees). NaN rows where no
    wind was measured in the span; None: no anemometer at all."""
    winds = measured_true_wind(window)
    if winds is None:
        return None
    ok = np.isfinite(winds[:, 0])
    speed, from_rad = np.where(ok, winds[:, 0], 0.0), np.where(ok, winds[:, 1], 0.0)
    sums = np.zeros((len(winds) + 1, 3))
    sums[1:] = np.cumsum(np.stack([speed * np.cos(from_rad), speed * np.sin(from_rad), ok], axis=1), axis=0)
    t = np.asarray(window.t_s, float)
    first = np.searchsorted(t, t - span_s - 1e-9)
    total = sums[1:] - sums[first]
    count = total[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        north, east = total[:, 0] / count, total[:, 1] / count
    held = np.stack([np.hypot(north, east), np.arctan2(east, north)], axis=1)
    held[count == 0] = np.nan
    return held


def measured_current(window: Any) -> np.ndarray | None:
    """(n, 2) current over ground (north, east) m/s at each sample from a speed log: the ground
    velocity minus the water velocity, rotated to NED (a single-axis log: v_w taken as v, i.e. no
    transverse current seen). None: no log."""
    u_w, v_w = window.sensor("u_w"), window.sensor("v_w")
    if not np.any(np.isfinite(u_w)):
        return None
    st = window.states
    du = st[:, 3] - u_w
    dv = np.where(np.isfinite(v_w), st[:, 4] - v_w, 0.0)
    c, s = np.cos(st[:, 2]), np.sin(st[:, 2])
    return np.stack([c * du - s * dv, s * du + c * dv], axis=1)
