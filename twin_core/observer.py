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

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from twin_core.vessel import VesselParams, mass_matrix, state_derivative_terms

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

    def _model_force(self, nu: np.ndarray, tau: Sequence[float]) -> np.ndarray:
        """tau - C(nu) nu - D(nu) nu, i.e. M nu_dot of the undisturbed model."""
        terms = state_derivative_terms((0.0, 0.0, 0.0, nu[0], nu[1], nu[2]), tau[0], tau[1], _ZERO3, self._p, math.sin, math.cos)
        return self._m @ np.array(terms[3:])

    def update(self, nu: Sequence[float], tau: Sequence[float], dt_s: float) -> np.ndarray:
        """Advance to a new measurement ``nu`` taken ``dt_s`` after the last, with ``tau`` held since."""
        nu_new = np.asarray(nu, dtype=float)
        if not self._initialised:
            self.reset(nu_new, self.estimate)
            return self.estimate
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        k = self._k
        nu_old = self._nu
        n = self.config.substeps
        h = dt_s / n

        def zeta_dot(z: np.ndarray, frac: float) -> np.ndarray:
            nu_t = nu_old + frac * (nu_new - nu_old)
            return -k * z - k * (k * (self._m @ nu_t) + self._model_force(nu_t, tau))

        z = self._zeta
        for i in range(n):
            f0 = i / n
            fh = (i + 0.5) / n
            f1 = (i + 1) / n
            k1 = zeta_dot(z, f0)
            k2 = zeta_dot(z + 0.5 * h * k1, fh)
            k3 = zeta_dot(z + 0.5 * h * k2, fh)
            k4 = zeta_dot(z + h * k3, f1)
            z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self._zeta = z
        self._nu = nu_new
        if not np.all(np.isfinite(self.estimate)):
            self.reset(nu_new)
        return self.estimate

