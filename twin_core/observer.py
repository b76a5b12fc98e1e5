"""Nonlinear disturbance observer (Chen 2000; as used by the paper's refs. 21/22).

For ``M nu_dot = tau + d - C(nu) nu - D(nu) nu`` the estimate is ``d_hat = zeta + K M nu`` with

    zeta_dot = -K zeta - K (K M nu + tau - C(nu) nu - D(nu) nu),

so that ``d_hat_dot = K (d - d_hat)``: every body-frame component converges to a constant
disturbance as a first-order lag with time constant 1/K_i (s). Anything the model misses
(current, wind, waves, a wrong M or D) ends up in d_hat, which is what makes it useful as
d_k of eq. (10e).

The vessel is measured at discrete instants (the control step, or a telemetry sample).
Between two measurements zeta is integrated with RK4 sub-steps on the linear interpolation of
nu and the input that was held over the interval.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from twin_core.vessel import VesselParams, body_force_terms, mass_matrix

_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ObserverConfig:
    gain_per_s: tuple[float, float, float] = (0.25, 0.25, 0.25)
    substeps: int = 4
    max_abs_estimate: tuple[float, float, float] = (2.0e4, 2.0e4, 2.0e4)

    def __post_init__(self) -> None:
        if any(not k > 0.0 for k in self.gain_per_s):
            raise ValueError(f"observer gains must be positive (1/s), got {self.gain_per_s}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")


class DisturbanceObserver:
    def __init__(self, params: VesselParams, config: ObserverConfig | None = None) -> None:
        self.config = config or ObserverConfig()
        self._k = np.array(self.config.gain_per_s, dtype=float)
        self._limit = np.array(self.config.max_abs_estimate, dtype=float)
        self.params = params
        self._p = [float(v) for v in params.to_vector()]
        self._m = mass_matrix(params)
        self.reset()

    def reset(self, nu: Sequence[float] | None = None, estimate: Sequence[float] | None = None) -> None:
        nu0 = np.zeros(3) if nu is None else np.asarray(nu, dtype=float)
        d0 = np.zeros(3) if estimate is None else np.asarray(estimate, dtype=float)
        self._nu = nu0
        self._zeta = d0 - self._k * (self._m @ nu0)
        self._initialised = nu is not None

    @property
    def estimate(self) -> np.ndarray:
        """d_hat = zeta + K M nu (body frame, [N, N, N m])."""
        d = self._zeta + self._k * (self._m @ self._nu)
        return np.clip(d, -self._limit, self._limit)

    def set_model(self, params: VesselParams) -> None:
        """Switch to a new model estimate, keeping d_hat continuous."""
        d = self.estimate
        self.params = params
        self._p = [float(v) for v in params.to_vector()]
        self._m = mass_matrix(params)
        self._zeta = d - self._k * (self._m @ self._nu)

    def update(self, nu: Sequence[float], tau: Sequence[float], dt_s: float) -> np.ndarray:
        """Advance to a new measurement ``nu`` taken ``dt_s`` after the last, with ``tau`` held since."""
        nu_new = np.asarray(nu, dtype=float)
        if not self._initialised:
            self.reset(nu_new, self.estimate)
            return self.estimate
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        # scalar arithmetic: this runs at every control step and every telemetry sample
        k0, k1, k2 = (float(v) for v in self._k)
        p = self._p
        m11, m22, m23, m32, m33 = p[0], p[1], p[2], p[3], p[4]
        tau_u, tau_r = float(tau[0]), float(tau[1])
        u0, v0, r0 = (float(v) for v in self._nu)
        du, dv, dr = float(nu_new[0]) - u0, float(nu_new[1]) - v0, float(nu_new[2]) - r0

        def zeta_dot(z: tuple[float, ...], frac: float) -> tuple[float, float, float]:
            # -K zeta - K (K M nu + tau - C(nu) nu - D(nu) nu) on nu interpolated between the samples
            u, v, r = u0 + frac * du, v0 + frac * dv, r0 + frac * dr
            f_u, f_v, f_r = body_force_terms((u, v, r), tau_u, tau_r, _ZERO3, p)
            return (
                -k0 * z[0] - k0 * (k0 * m11 * u + f_u),
                -k1 * z[1] - k1 * (k1 * (m22 * v + m23 * r) + f_v),
                -k2 * z[2] - k2 * (k2 * (m32 * v + m33 * r) + f_r),
            )

        n = self.config.substeps
        h = dt_s / n
        z = tuple(float(v) for v in self._zeta)
        for i in range(n):
            f0, fh, f1 = i / n, (i + 0.5) / n, (i + 1) / n
            a = zeta_dot(z, f0)
            b = zeta_dot(tuple(zi + 0.5 * h * ai for zi, ai in zip(z, a)), fh)
            c = zeta_dot(tuple(zi + 0.5 * h * bi for zi, bi in zip(z, b)), fh)
            d = zeta_dot(tuple(zi + h * ci for zi, ci in zip(z, c)), f1)
            z = tuple(zi + (h / 6.0) * (ai + 2.0 * bi + 2.0 * ci + di) for zi, ai, bi, ci, di in zip(z, a, b, c, d))
        self._zeta = np.array(z)
        self._nu = nu_new
        if not np.all(np.isfinite(self.estimate)):
            self.reset(nu_new)
        return self.estimate
