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

import numpy as np

from twin_core.arrays import Vector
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

    def reset(self, nu: Vector | None = None, estimate: Vector | None = None) -> None:
        nu0 = np.zeros(3) if nu is None else np.asarray(nu, dtype=float)
        d0 = np.zeros(3) if estimate is None else np.asarray(estimate, dtype=float)
        self._nu = nu0
        self._zeta = d0 - self._k * (self._m @ nu0)
        self._initialised = nu is not None

    @property
    def estimate(self) -> np.ndarray:
        """d_hat = zeta + K M nu (body frame, [N, N, N m])."""
        d = self._zeta + self._k * (self._m @ self._nu)
        return np.asarray(np.clip(d, -self._limit, self._limit))

    def set_model(self, params: VesselParams) -> None:
        """Switch to a new model estimate, keeping d_hat continuous."""
        d = self.estimate
        self.params = params
        self._p = [float(v) for v in params.to_vector()]
        self._m = mass_matrix(params)
        self._zeta = d - self._k * (self._m @ self._nu)

    def run(self, nu: np.ndarray, tau: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
        """The estimates (n, 3) at the measurements ``nu`` (n, 3), ``tau[i]`` held from measurement i
        to i + 1, ``dt_s`` (n - 1) between them: the same as :meth:`update` for i = 1 .. n - 1 after
        :meth:`reset` at ``nu[0]`` (done here, keeping the current estimate), vectorised. zeta_dot
        is linear in zeta, so each RK4 sub-step is the affine map zeta -> A zeta + B: A from K h
        alone, B from the forces at the sub-step's points, which do not depend on zeta. Only the
        recursion over the samples remains a loop, on three numbers."""
        nu = np.asarray(nu, dtype=float).reshape(-1, 3)
        tau = np.asarray(tau, dtype=float).reshape(-1, 2)[: max(nu.shape[0] - 1, 0)]
        dt = np.asarray(dt_s, dtype=float).reshape(-1)[: max(nu.shape[0] - 1, 0)]
        self.reset(nu[0], self.estimate)
        n = nu.shape[0]
        out = np.empty((n, 3))
        out[0] = self.estimate
        if n == 1:
            return out
        if not np.all(dt > 0.0):
            raise ValueError(f"dt_s must be positive, got {dt[~(dt > 0.0)][:3]}")
        k = self._k
        p = self._p
        m11, m22, m23, m32, m33 = p[0], p[1], p[2], p[3], p[4]
        nu0, dnu = nu[:-1], nu[1:] - nu[:-1]
        subs = self.config.substeps

        def g(frac: float) -> np.ndarray:  # (n-1, 3): zeta_dot + K zeta at a point of the intervals
            u, v, r = (nu0[:, j] + frac * dnu[:, j] for j in range(3))
            f_u, f_v, f_r = body_force_terms((u, v, r), tau[:, 0], tau[:, 1], _ZERO3, p)
            return np.stack(
                [
                    -k[0] * (k[0] * m11 * u + f_u),
                    -k[1] * (k[1] * (m22 * v + m23 * r) + f_v),
                    -k[2] * (k[2] * (m32 * v + m33 * r) + f_r),
                ],
                axis=1,
            )

        points = [g(j / (2 * subs)) for j in range(2 * subs + 1)]
        h = (dt / subs)[:, None]
        lam = -k[None, :]
        x = lam * h
        a_step = 1.0 + x + x * x / 2.0 + x**3 / 6.0 + x**4 / 24.0
        a_all = np.ones_like(x)
        b_all = np.zeros_like(x)
        for i in range(subs):
            g0, gh, g1 = points[2 * i], points[2 * i + 1], points[2 * i + 2]
            ka = g0
            kb = lam * (0.5 * h * ka) + gh
            kc = lam * (0.5 * h * kb) + gh
            kd = lam * (h * kc) + g1
            b_step = (h / 6.0) * (ka + 2.0 * kb + 2.0 * kc + kd)
            a_all, b_all = a_step * a_all, a_step * b_all + b_step
        z = [float(v) for v in self._zeta]
        zs = np.empty((n, 3))
        zs[0] = z
        a_l, b_l = a_all.tolist(), b_all.tolist()
        for i in range(n - 1):
            a, b = a_l[i], b_l[i]
            z = [a[0] * z[0] + b[0], a[1] * z[1] + b[1], a[2] * z[2] + b[2]]
            zs[i + 1] = z
        d = zs + k[None, :] * (nu @ self._m.T)
        if not np.all(np.isfinite(d)):  # the sample-by-sample path resets on a non-finite estimate
            self.reset(nu[0], out[0])
            for i in range(1, n):
                out[i] = self.update(nu[i], tau[i - 1], float(dt[i - 1]))
            return out
        self._zeta = np.array(z)
        self._nu = nu[-1].copy()
        return np.asarray(np.clip(d, -self._limit, self._limit))

    def update(self, nu: Vector, tau: Vector, dt_s: float) -> np.ndarray:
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
            b = zeta_dot(tuple(zi + 0.5 * h * ai for zi, ai in zip(z, a, strict=True)), fh)
            c = zeta_dot(tuple(zi + 0.5 * h * bi for zi, bi in zip(z, b, strict=True)), fh)
            d = zeta_dot(tuple(zi + h * ci for zi, ci in zip(z, c, strict=True)), f1)
            z = tuple(
                zi + (h / 6.0) * (ai + 2.0 * bi + 2.0 * ci + di)
                for zi, ai, bi, ci, di in zip(z, a, b, c, d, strict=True)
            )
        self._zeta = np.array(z)
        self._nu = nu_new
        if not np.all(np.isfinite(self.estimate)):
            self.reset(nu_new)
        return self.estimate
