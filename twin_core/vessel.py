"""3-DOF surface vessel model: parameters, dynamics (eq. 1-8, 20-25) and RK4 stepping.

State ``x = [x_n, y_e, psi, u, v, r]`` (NED metres, heading rad clockwise from north,
body-frame surge/sway m/s and yaw rate rad/s). Input ``tau = [tau_u (N), tau_r (N m)]``;
the 3-DOF force vector is ``[tau_u, 0, tau_r]`` (the vessel is under-actuated).
Disturbance ``d = [X, Y, N]`` is a body-frame force/moment (N, N, N m).

The dynamics are written once, on scalars, in :func:`state_derivative_terms`; the same
code is evaluated with floats and :mod:`math` (simulation) and with CasADi symbols
(the NMPC), so the controller always predicts with exactly the model the simulator uses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from twin_core.arrays import AnyVector, Vector

#: Flat parameter order and names, as used by the API, files and logs (DESIGN.md).
PARAM_NAMES: tuple[str, ...] = (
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
N_PARAMS = len(PARAM_NAMES)
STATE_NAMES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
INPUT_NAMES: tuple[str, ...] = ("tau_u", "tau_r")


@overload
def wrap_angle(angle_rad: float) -> float: ...
@overload
def wrap_angle(angle_rad: npt.NDArray[Any]) -> npt.NDArray[Any]: ...
def wrap_angle(angle_rad: float | npt.NDArray[Any]) -> float | npt.NDArray[Any]:
    """Wrap an angle (rad, or an array of them) to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class VesselLimits:
    """Actuator and state limits (SI). Defaults are Telemetron's (reference/telemetron.md)."""

    tau_u_min_n: float = -6550.0
    tau_u_max_n: float = 13100.0
    tau_r_max_nm: float = 2580.0
    u_min_mps: float = -2.0
    u_max_mps: float = 10.0
    v_max_mps: float = 4.0
    r_max_radps: float = math.radians(15.0)

    def __post_init__(self) -> None:
        if not self.tau_u_min_n < 0.0 < self.tau_u_max_n:
            raise ValueError("limits: need tau_u_min_n < 0 < tau_u_max_n")
        for name in ("tau_r_max_nm", "v_max_mps", "r_max_radps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"limits: {name} must be positive, got {getattr(self, name)}")
        if not self.u_min_mps < self.u_max_mps:
            raise ValueError("limits: need u_min_mps < u_max_mps")

    @property
    def tau_lower(self) -> np.ndarray:
        return np.array([self.tau_u_min_n, -self.tau_r_max_nm])

    @property
    def tau_upper(self) -> np.ndarray:
        return np.array([self.tau_u_max_n, self.tau_r_max_nm])

    @property
    def tau_scale(self) -> np.ndarray:
        """Magnitudes used to normalise inputs (largest admissible |tau| per channel)."""
        return np.array([max(self.tau_u_max_n, -self.tau_u_min_n), self.tau_r_max_nm])

    def saturate(self, tau: Vector) -> np.ndarray:
        return np.asarray(np.clip(np.asarray(tau, dtype=float), self.tau_lower, self.tau_upper))


@dataclass(frozen=True)
class VesselParams:
    """Mass matrix M (eq. 25) and diagonal damping D_l, D_q, D_c (eq. 20-23), plus limits.

    Units: masses kg, m33 kg m^2 (m23/m32 kg m); damping per axis u, v, r in the units that
    make ``D(nu) nu`` a force (N) or moment (N m).
    """

    m11: float
    m22: float
    m23: float
    m32: float
    m33: float
    d_l: tuple[float, float, float]
    d_q: tuple[float, float, float]
    d_c: tuple[float, float, float]
    limits: VesselLimits = field(default_factory=VesselLimits)

    def __post_init__(self) -> None:
        for name in ("d_l", "d_q", "d_c"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3:
                raise ValueError(f"{name} must have 3 entries (u, v, r), got {len(value)}")
            object.__setattr__(self, name, value)
        for name in ("m11", "m22", "m23", "m32", "m33"):
            object.__setattr__(self, name, float(getattr(self, name)))
        values = self.to_vector()
        for name, value in zip(PARAM_NAMES, values, strict=True):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        for name in ("m11", "m22", "m33"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive (a mass or inertia), got {getattr(self, name)}")
        for name, value in zip(PARAM_NAMES[5:], values[5:], strict=True):
            if value < 0.0:
                raise ValueError(f"{name} must be non-negative (damping), got {value}")
        if self.m22 * self.m33 - self.m23 * self.m32 <= 0.0:
            raise ValueError("mass matrix must be positive definite: m22*m33 - m23*m32 must be > 0")

    @classmethod
    def telemetron(cls) -> VesselParams:
        """Ground-truth Telemetron model (reference/telemetron.md)."""
        return cls(
            m11=3980.0,
            m22=3980.0,
            m23=0.0,
            m32=0.0,
            m33=19703.0,
            d_l=(50.0, 200.0, 1281.0),
            d_q=(135.0, 2000.0, 0.0),
            d_c=(0.0, 0.0, 3224.0),
        )

    def to_vector(self) -> np.ndarray:
        """Parameters as a flat vector in :data:`PARAM_NAMES` order."""
        return np.array(
            [self.m11, self.m22, self.m23, self.m32, self.m33, *self.d_l, *self.d_q, *self.d_c],
            dtype=float,
        )

    @classmethod
    def from_vector(cls, vector: Vector, limits: VesselLimits | None = None) -> VesselParams:
        values = [float(v) for v in vector]
        if len(values) != N_PARAMS:
            raise ValueError(
                f"parameter vector must have {N_PARAMS} entries ({', '.join(PARAM_NAMES)}), got {len(values)}"
            )
        return cls(
            m11=values[0],
            m22=values[1],
            m23=values[2],
            m32=values[3],
            m33=values[4],
            d_l=(values[5], values[6], values[7]),
            d_q=(values[8], values[9], values[10]),
            d_c=(values[11], values[12], values[13]),
            limits=limits or VesselLimits(),
        )

    def to_dict(self) -> dict[str, float]:
        return dict(zip(PARAM_NAMES, self.to_vector().tolist(), strict=True))

    @classmethod
    def from_dict(cls, values: dict[str, float], limits: VesselLimits | None = None) -> VesselParams:
        unknown = set(values) - set(PARAM_NAMES)
        if unknown:
            raise ValueError(f"unknown parameter name(s): {', '.join(sorted(unknown))}")
        missing = [n for n in PARAM_NAMES if n not in values]
        if missing:
            raise ValueError(f"missing parameter(s): {', '.join(missing)}")
        return cls.from_vector([values[n] for n in PARAM_NAMES], limits=limits)

    def to_grouped(self) -> dict[str, Any]:
        """The API form: masses by name, each damping group as [u, v, r]."""
        return group_params(self.to_dict())

    @classmethod
    def from_grouped(cls, data: dict[str, Any], limits: VesselLimits | None = None) -> VesselParams:
        flat = {k: float(data[k]) for k in PARAM_NAMES[:5]}
        for group in ("d_l", "d_q", "d_c"):
            values = list(data[group])
            if len(values) != 3:
                raise ValueError(f"{group} must have 3 entries [u, v, r], got {len(values)}")
            flat.update({f"{group}_{axis}": float(v) for axis, v in zip("uvr", values, strict=True)})
        return cls.from_dict(flat, limits=limits)


def group_params(flat: dict[str, float]) -> dict[str, Any]:
    """PARAM_NAMES dict -> the API form (masses by name, each damping group as [u, v, r]), values
    as they are (no validation: a stored record is shown even if it is not a valid model)."""
    out: dict[str, Any] = {k: flat[k] for k in PARAM_NAMES[:5]}
    for group in ("d_l", "d_q", "d_c"):
        out[group] = [flat[f"{group}_{axis}"] for axis in "uvr"]
    return out


# ---------------------------------------------------------------------------------------------
# Dynamics, written once on scalars (floats or CasADi symbols)
# ---------------------------------------------------------------------------------------------


def body_force_terms(
    nu: AnyVector,
    tau_u: Any,
    tau_r: Any,
    d: AnyVector,
    p: AnyVector,
    nu_current: AnyVector = (0.0, 0.0),
) -> tuple[Any, Any, Any]:
    """``tau + d - C(nu) nu - D(nu_r) nu_r`` (= M nu_dot) on scalars; ``p`` in :data:`PARAM_NAMES` order.

    ``nu_current`` = body-frame current velocity (u_c, v_c); damping acts on the relative
    velocity nu_r = nu - nu_c (the current is irrotational, so r_c = 0). Coriolis C(nu) from eq. (24).
    """
    u, v, r = nu
    m11, m22, m23 = p[0], p[1], p[2]
    dlu, dlv, dlr, dqu, dqv, dqr, dcu, dcv, dcr = p[5:14]
    u_r = u - nu_current[0]
    v_r = v - nu_current[1]
    # D(nu_r) nu_r, eq. (20)-(23), diagonal
    damp_u = (dlu + dqu * abs(u_r) + dcu * u_r * u_r) * u_r
    damp_v = (dlv + dqv * abs(v_r) + dcv * v_r * v_r) * v_r
    damp_r = (dlr + dqr * abs(r) + dcr * r * r) * r
    # C(nu) nu, eq. (24)
    c13 = -(m22 * v + m23 * r)
    cor_u = c13 * r
    cor_v = m11 * u * r
    cor_r = -c13 * u - m11 * u * v
    return tau_u + d[0] - cor_u - damp_u, d[1] - cor_v - damp_v, tau_r + d[2] - cor_r - damp_r


def state_derivative_terms(
    state: AnyVector,
    tau_u: Any,
    tau_r: Any,
    d: AnyVector,
    p: AnyVector,
    sin: Callable[[Any], Any],
    cos: Callable[[Any], Any],
    nu_current: AnyVector = (0.0, 0.0),
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """x_dot of eq. (5) on scalars: kinematics eq. (1)-(2) with the over-ground velocity nu, and
    ``nu_dot = M^-1 (tau + d - C(nu) nu - D(nu_r) nu_r)`` (:func:`body_force_terms`)."""
    _x, _y, psi, u, v, r = state
    m11, m22, m23, m32, m33 = p[0], p[1], p[2], p[3], p[4]
    c_psi = cos(psi)
    s_psi = sin(psi)
    x_dot = c_psi * u - s_psi * v
    y_dot = s_psi * u + c_psi * v
    f_u, f_v, f_r = body_force_terms((u, v, r), tau_u, tau_r, d, p, nu_current)
    # M^-1 in closed form (block diagonal: m11 and the 2x2 sway-yaw block)
    det = m22 * m33 - m23 * m32
    u_dot = f_u / m11
    v_dot = (m33 * f_v - m23 * f_r) / det
    r_dot = (-m32 * f_v + m22 * f_r) / det
    return x_dot, y_dot, r, u_dot, v_dot, r_dot


def state_derivative(
    params: VesselParams | Vector,
    x: Vector,
    tau: Vector,
    d: Vector | None = None,
    nu_current: Vector = (0.0, 0.0),
) -> np.ndarray:
    """x_dot (numpy) for a state, an input [tau_u, tau_r] (not saturated here) and a disturbance."""
    p = params.to_vector() if isinstance(params, VesselParams) else params
    dd = (0.0, 0.0, 0.0) if d is None else d
    return np.array(
        state_derivative_terms(
            [float(s) for s in x],
            float(tau[0]),
            float(tau[1]),
            [float(v) for v in dd],
            [float(v) for v in p],
            math.sin,
            math.cos,
            [float(v) for v in nu_current],
        )
    )


def casadi_state_derivative(x: Any, tau: Any, d: Any, p: Any) -> Any:
    """x_dot as a CasADi column (SX or MX) for symbols x (6), tau (2), d (3), p (14)."""
    import casadi as ca

    terms = state_derivative_terms(
        [x[i] for i in range(6)],
        tau[0],
        tau[1],
        [d[i] for i in range(3)],
        [p[i] for i in range(N_PARAMS)],
        ca.sin,
        ca.cos,
    )
    return ca.vertcat(*terms)


def step(
    params: VesselParams,
    x: Vector,
    tau: Vector,
    dt: float,
    d: Vector | Callable[[float, Vector], Vector] | None = None,
    *,
    substeps: int = 1,
    t0: float = 0.0,
    nu_current: Vector | Callable[[float, Vector], Vector] = (0.0, 0.0),
) -> np.ndarray:
    """Advance the state by ``dt`` seconds with RK4 (``substeps`` equal sub-steps).

    ``tau`` is saturated to ``params.limits``. ``d`` (body-frame [X, Y, N]) and ``nu_current``
    (body-frame [u_c, v_c]) are constants or callables ``f(t, x)`` evaluated at every RK4 stage,
    so that a time-varying disturbance is integrated properly. Returns the next state with the
    heading wrapped to [-pi, pi).
    """
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    if not dt > 0.0:
        raise ValueError(f"dt must be positive, got {dt}")
    tau_u, tau_r = (float(v) for v in params.limits.saturate(tau))
    p = [float(v) for v in params.to_vector()]
    state = [float(s) for s in x]
    if len(state) != 6:
        raise ValueError(f"state must have 6 entries {STATE_NAMES}, got {len(state)}")
    d_fn = d if callable(d) else None
    d_const = (0.0, 0.0, 0.0) if d is None or callable(d) else [float(v) for v in d]
    c_fn = nu_current if callable(nu_current) else None
    c_const = (0.0, 0.0) if callable(nu_current) else [float(v) for v in nu_current]
    h = dt / substeps

    def f(t: float, s: list[float]) -> tuple[float, ...]:
        dd = d_fn(t, s) if d_fn is not None else d_const
        cc = c_fn(t, s) if c_fn is not None else c_const
        return state_derivative_terms(s, tau_u, tau_r, dd, p, math.sin, math.cos, cc)

    t = t0
    for _ in range(substeps):
        k1 = f(t, state)
        s2 = [a + 0.5 * h * b for a, b in zip(state, k1, strict=True)]
        k2 = f(t + 0.5 * h, s2)
        s3 = [a + 0.5 * h * b for a, b in zip(state, k2, strict=True)]
        k3 = f(t + 0.5 * h, s3)
        s4 = [a + h * b for a, b in zip(state, k3, strict=True)]
        k4 = f(t + h, s4)
        state = [
            a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(state, k1, k2, k3, k4, strict=True)
        ]
        t += h
    state[2] = wrap_angle(state[2])
    return np.array(state)


def step_many(
    params: VesselParams,
    states: np.ndarray,
    tau: np.ndarray,
    dt: np.ndarray,
    d: np.ndarray | None = None,
    substeps: int = 1,
    environment: Callable[[list[np.ndarray]], tuple[AnyVector, AnyVector]] | None = None,
) -> np.ndarray:
    """:func:`step` for k states at once (the same equations on arrays): ``states`` (k, 6),
    ``tau`` (k, 2) (saturated here), ``dt`` (k,) positive, ``d`` (k, 3) body-frame disturbances
    held over the step or None. ``environment(s)``, given the state columns at an RK4 stage,
    returns the body force (3 arrays, added to ``d``) and the body-frame current (2 arrays) there
    (:class:`twin_core.environment.EnvironmentBatch`). Returns (k, 6) with the heading wrapped to
    [-pi, pi)."""
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    tau = np.clip(np.asarray(tau, float).reshape(-1, 2), params.limits.tau_lower, params.limits.tau_upper)
    x = [c for c in np.asarray(states, float).reshape(-1, 6).T]
    dd = [np.zeros(len(x[0]))] * 3 if d is None else [c for c in np.asarray(d, float).reshape(-1, 3).T]
    p = [float(v) for v in params.to_vector()]
    h = np.asarray(dt, float) / substeps
    zero = (0.0, 0.0)

    def f(s: list[np.ndarray]) -> tuple[np.ndarray, ...]:
        if environment is None:
            return state_derivative_terms(s, tau[:, 0], tau[:, 1], dd, p, np.sin, np.cos, zero)
        force, nu_c = environment(s)
        d_all = [a + b for a, b in zip(dd, force, strict=True)]
        return state_derivative_terms(s, tau[:, 0], tau[:, 1], d_all, p, np.sin, np.cos, nu_c)

    for _ in range(substeps):
        k1 = f(x)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)])
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)])
        k4 = f([a + h * b for a, b in zip(x, k3, strict=True)])
        x = [
            a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
        ]
    out = np.stack(x, axis=1)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def coriolis_matrix(params: VesselParams, nu: Vector) -> np.ndarray:
    """C(nu) of eq. (24)."""
    u, v, r = (float(s) for s in nu)
    c13 = -(params.m22 * v + params.m23 * r)
    c23 = params.m11 * u
    return np.array([[0.0, 0.0, c13], [0.0, 0.0, c23], [-c13, -c23, 0.0]])


def damping_matrix(params: VesselParams, nu: Vector) -> np.ndarray:
    """D(nu) of eq. (20)-(23) (diagonal)."""
    nu_a = np.asarray(nu, dtype=float)
    return np.diag(np.asarray(params.d_l) + np.asarray(params.d_q) * np.abs(nu_a) + np.asarray(params.d_c) * nu_a**2)


def mass_matrix(params: VesselParams) -> np.ndarray:
    """M of eq. (25)."""
    return np.array([[params.m11, 0.0, 0.0], [0.0, params.m22, params.m23], [0.0, params.m32, params.m33]])
