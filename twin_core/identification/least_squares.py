"""Least squares on eq. (4): the model parameters from telemetry, with a prior.

Eq. (4), ``M nu_dot + C(nu) nu + D(nu) nu = tau + b``, is linear in the 14 parameters. Integrated
over short intervals of the telemetry (``M (nu(t1) - nu(t0)) + int (C nu + D nu) dt = int tau dt
+ b (t1 - t0)``, trapezoidal on the samples, tau held between samples) it needs no differentiated
velocities, which is what makes 1-10 Hz data usable. A constant body-frame force ``b`` per axis
absorbs a steady disturbance. A Gaussian prior around the stale model (relative standard deviation
``prior_rel_std``) keeps the parameters that the data do not excite (nearly collinear damping terms
at constant speed, unexcited yaw terms) where they were, and the posterior standard deviation says
which ones the data identified. An output-error refinement then fits the free parameters to the
measured states of short replays, and the fit that predicts the window best is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin_core.identification.estimate import Estimate
from twin_core.identification.fidelity import open_loop_error, smooth_states
from twin_core.identification.wave_filter import lowpass
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import N_PARAMS, PARAM_NAMES, VesselParams, wrap_angle


def regressors(nu: np.ndarray, nu_r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample, the coefficients of the 14 parameters in C(nu) nu + D(nu_r) nu_r, one row per
    axis (``nu_r``, the velocity relative to the water, defaults to ``nu``: no current).

    surge: -m22 v r - m23 r^2 + (d_l_u + d_q_u |u_r| + d_c_u u_r^2) u_r
    sway:   m11 u r + (d_l_v + d_q_v |v_r| + d_c_v v_r^2) v_r
    yaw:    m22 u v + m23 u r - m11 u v + (d_l_r + d_q_r |r| + d_c_r r^2) r
    """
    u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
    u_r, v_r = (u, v) if nu_r is None else (nu_r[:, 0], nu_r[:, 1])
    n = nu.shape[0]
    zu, zv, zr = (np.zeros((n, N_PARAMS)) for _ in range(3))
    zu[:, 1] = -v * r
    zu[:, 2] = -r * r
    zu[:, 5], zu[:, 8], zu[:, 11] = u_r, np.abs(u_r) * u_r, u_r**3
    zv[:, 0] = u * r
    zv[:, 6], zv[:, 9], zv[:, 12] = v_r, np.abs(v_r) * v_r, v_r**3
    zr[:, 1] = u * v
    zr[:, 2] = u * r
    zr[:, 0] = -u * v
    zr[:, 7], zr[:, 10], zr[:, 13] = r, np.abs(r) * r, r**3
    return zu, zv, zr


@dataclass(frozen=True)
class _Segments:
    """Output-error replays: the smoothed state at each start (S, 6), the step lengths (S, h),
    the inputs held over them (S, h, 2), the measured states after each step (S, h, 6), and the
    measurement noise scale per state (6)."""

    x0: np.ndarray
    dts: np.ndarray
    taus: np.ndarray
    target: np.ndarray
    sigma: np.ndarray

    @property
    def h(self) -> int:
        """Steps per replay."""
        return int(self.dts.shape[1])


def _body_rates(s: np.ndarray, tau: np.ndarray, p: np.ndarray, b: np.ndarray) -> np.ndarray:
    """d/dt of the states ``s`` (S, 6) under eq. (1)-(4) with the parameters ``p`` (14), the
    inputs ``tau`` (S, 2) and a constant body-frame force ``b`` (3)."""
    m11, m22, m23, m32, m33 = p[0], p[1], p[2], p[3], p[4]
    det = m22 * m33 - m23 * m32
    psi, u, v, r = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    c13 = -(m22 * v + m23 * r)
    fu = tau[:, 0] + b[0] - c13 * r - (p[5] + p[8] * np.abs(u) + p[11] * u * u) * u
    fv = b[1] - m11 * u * r - (p[6] + p[9] * np.abs(v) + p[12] * v * v) * v
    fr = tau[:, 1] + b[2] - (-c13 * u - m11 * u * v) - (p[7] + p[10] * np.abs(r) + p[13] * r * r) * r
    c, sn = np.cos(psi), np.sin(psi)
    return np.stack(
        [u * c - v * sn, u * sn + v * c, r, fu / m11, (m33 * fv - m23 * fr) / det, (m22 * fr - m32 * fv) / det], axis=1
    )


def _simulate_segments(theta: np.ndarray, seg: _Segments) -> np.ndarray:
    """Every replay at once by RK4 with ``theta`` (14 parameters, 3 biases): the states after
    each step (S, h, 6)."""
    p, b = theta[:N_PARAMS], theta[N_PARAMS:]
    x = seg.x0.copy()
    out = np.empty((len(x), seg.h, 6))
    for k in range(seg.h):
        dt = seg.dts[:, k : k + 1]
        tau = seg.taus[:, k]
        k1 = _body_rates(x, tau, p, b)
        k2 = _body_rates(x + 0.5 * dt * k1, tau, p, b)
        k3 = _body_rates(x + 0.5 * dt * k2, tau, p, b)
        k4 = _body_rates(x + dt * k3, tau, p, b)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[:, k] = x
    return out


def _posterior_covariance(
    jac: np.ndarray, fun: np.ndarray, free: np.ndarray, std0: np.ndarray, samples_per_segment: int
) -> np.ndarray:
    """The covariance of the output-error fit (the prior's units): of the ``free`` parameters from
    the Jacobian at the optimum (its last rows are the prior's), the others 0. Residuals of
    neighbouring samples in a segment are correlated: the variance is scaled by the samples per
    segment for an honest (not over-confident) covariance."""
    n_free = int(free.sum())
    n_res = jac.shape[0] - n_free
    s2 = max(float(np.sum(fun[:n_res] ** 2) / max(n_res - n_free, 1)), 1e-12) * samples_per_segment
    jd = jac[:n_res] / np.sqrt(s2)
    cov_z = np.zeros((len(std0), len(std0)))
    cov_z[np.ix_(free, free)] = np.linalg.inv(jd.T @ jd + np.eye(n_free))
    return cov_z * np.outer(std0, std0)


def admissible(p: np.ndarray, prior: VesselParams) -> VesselParams:
    """The model of the 14 parameters ``p`` made admissible: damping >= 0, the masses m11, m22, m33
    at least a tenth of the prior's, m23 = m32 = 0 where the sway-yaw mass block would not be
    positive definite; the prior's limits."""
    p = np.array(p, float)
    p[5:] = np.maximum(p[5:], 0.0)
    for i in (0, 1, 4):
        p[i] = max(p[i], 0.1 * prior.to_vector()[i])
    if p[1] * p[4] - p[2] * p[3] <= 0.0:
        p[2] = p[3] = 0.0
    return VesselParams.from_vector(p, limits=prior.limits)


#: prior standard deviation of the parameters whose stale value is 0 (kg m, or damping units)
ZERO_PRIOR_STD = np.array([0, 0, 200.0, 200.0, 0, 0, 0, 0, 0, 0, 500.0, 50.0, 500.0, 0])


@dataclass
class LeastSquaresEstimator:
    """Bayesian linear least squares on the integrated eq. (4); see the module docstring."""

    prior: VesselParams = field(default_factory=VesselParams.telemetron)
    prior_rel_std: float = 0.5
    interval_s: float = 2.0
    #: zero-phase low-pass (2nd-order Butterworth, forward and backward) of the measured velocities
    #: before they enter the regressors; 0 = none. Noise in the velocity increments biases the
    #: masses toward zero (errors in variables); the dynamics are far slower than 0.5 Hz.
    filter_cutoff_hz: float = 0.5
    estimate_bias: bool = True
    #: output-error refinement: simulate the vessel over segments of this length from the smoothed
    #: measured state and fit the parameters to the measured states (0 = equation error only).
    #: Measurement noise then sits in the residual only, not in the regressors, so it biases
    #: nothing; the equation-error fit is the starting point.
    refine_horizon_s: float = 5.0
    refine_stride_s: float = 1.0
    refine_max_evals: int = 400
    smoothing_window_s: float = 1.0
    #: choose among the equation-error fit, the output-error fit and the prior by their open-loop
    #: position error over this horizon on the window (0 = always the last fit)
    selection_horizon_s: float = 30.0
    #: a parameter counts as identified when its posterior std is below this fraction of the prior's
    identified_ratio: float = 0.2
    #: excitation (spread, 5th to 95th percentile, of the low-passed signal over the window) below
    #: which a group of parameters is held at the prior: the fit would only explain noise with
    #: them (errors in variables pull the masses to zero at constant speed, say)
    min_surge_spread_mps: float = 0.5  # below: m11 held; of the surge damping only d_q_u moves
    min_sway_spread_mps: float = 0.1  # below: m22, m23, m32 and the sway damping held
    min_yaw_spread_radps: float = 0.02  # below: m33, m23, m32 and the yaw damping held

    def _prior_std(self) -> np.ndarray:
        p = self.prior.to_vector()
        return np.asarray(np.where(p == 0.0, np.maximum(ZERO_PRIOR_STD, 1e-6), np.abs(p) * self.prior_rel_std))

    def design(self, window: TelemetryWindow) -> tuple[np.ndarray, np.ndarray]:
        """Rows (3 per interval: surge, sway, yaw) of A theta = y, with theta = [14 params, 3 biases]."""
        t, nu, tau = window.t_s, window.states[:, 3:], window.inputs
        nu, tau = self.filtered(window)
        h = max(int(round(self.interval_s * window.rate_hz)), 1)
        zu, zv, zr = regressors(nu)
        dt = np.diff(t)
        rows_a: list[np.ndarray] = []
        rows_y: list[np.ndarray] = []
        starts = np.arange(0, t.size - h, h)
        for i0 in starts:
            i1 = i0 + h
            w = dt[i0:i1]
            T = float(t[i1] - t[i0])
            a_u, a_v, a_r = (0.5 * ((z[i0:i1] + z[i0 + 1 : i1 + 1]) * w[:, None]).sum(axis=0) for z in (zu, zv, zr))
            du, dv, dr = nu[i1] - nu[i0]
            a_u[0] += du
            a_v[1] += dv
            a_v[2] += dr
            a_r[3] += dv
            a_r[4] += dr
            int_tau = (tau[i0:i1] * w[:, None]).sum(axis=0)
            bias = np.zeros((3, 3))
            if self.estimate_bias:
                bias = -T * np.eye(3)
            rows_a += [np.concatenate([a_u, bias[0]]), np.concatenate([a_v, bias[1]]), np.concatenate([a_r, bias[2]])]
            rows_y += [np.array([int_tau[0]]), np.array([0.0]), np.array([int_tau[1]])]
        if not rows_a:
            raise ValueError(f"window too short for one {self.interval_s} s interval")
        return np.array(rows_a), np.concatenate(rows_y)

    def filtered(self, window: TelemetryWindow) -> tuple[np.ndarray, np.ndarray]:
        """Velocities and inputs through the same zero-phase low-pass (the equation stays balanced)."""
        nu, tau = window.states[:, 3:], window.inputs
        return lowpass(nu, window.rate_hz, self.filter_cutoff_hz), lowpass(tau, window.rate_hz, self.filter_cutoff_hz)

    @staticmethod
    def _segment_starts(window: TelemetryWindow, stride: int, h: int) -> np.ndarray:
        """Segment starts midway between input changes (the NMPC holds tau for 1 s): there the
        smoothed start velocity has no kink of a tau jump inside its fitting window."""
        n = window.t_s.size
        changes = np.nonzero(np.any(np.diff(window.inputs, axis=0) != 0.0, axis=1))[0] + 1
        bounds = np.concatenate([[0], changes, [n - 1]])
        mids = ((bounds[:-1] + bounds[1:]) // 2).astype(int)
        if len(mids) < 2:
            mids = np.arange(0, n, stride)
        mids = mids[mids < n - h]
        # at most one start per stride
        keep, last = [], -stride
        for m in mids:
            if m - last >= stride:
                keep.append(m)
                last = m
        return np.array(keep, dtype=int)

    def excited(self, window: TelemetryWindow) -> np.ndarray:
        """(14,) bool: which parameters the window's motion can determine (see the thresholds)."""
        nu, _tau = self.filtered(window)
        spread = np.percentile(nu, 95, axis=0) - np.percentile(nu, 5, axis=0)
        free = np.ones(N_PARAMS, bool)
        name = {n: i for i, n in enumerate(PARAM_NAMES)}
        if spread[0] < self.min_surge_spread_mps:
            for n in ("m11", "d_l_u", "d_c_u"):
                free[name[n]] = False
            if np.median(np.abs(nu[:, 0])) < 0.5:
                free[name["d_q_u"]] = False
        if spread[1] < self.min_sway_spread_mps:
            for n in ("m22", "m23", "m32", "d_l_v", "d_q_v", "d_c_v"):
                free[name[n]] = False
        if spread[2] < self.min_yaw_spread_radps:
            for n in ("m33", "m23", "m32", "d_l_r", "d_q_r", "d_c_r"):
                free[name[n]] = False
        return free

    def update(self, window: TelemetryWindow) -> Estimate:
        excited = self.excited(window)
        theta, cov = self._equation_error(window, excited)
        # what the data excite, judged on the linear (equation-error) posterior: the output-error
        # refinement moves only those parameters and leaves the others where the Bayesian fit put
        # them (at the prior, up to their correlation with the excited ones). Freed, an unexcited
        # parameter only fits noise: at constant speed the masses then collapse to their bound.
        ee_std = np.sqrt(np.diag(cov))[:N_PARAMS]
        identified = excited & (ee_std < self.identified_ratio * self._prior_std())
        candidates = [(self._admissible(theta), cov)]
        if (
            self.refine_horizon_s > 0.0
            and window.t_s[-1] - window.t_s[0] > self.refine_horizon_s
            and np.any(identified)
        ):
            theta, cov = self._output_error(window, theta, free=identified)
            candidates.append((self._admissible(theta), cov))
        params, cov = candidates[-1]
        # the selection horizon, or half the window when that is shorter (a short window is where a
        # fit goes astray most easily)
        horizon = min(self.selection_horizon_s, 0.5 * float(window.t_s[-1] - window.t_s[0]))
        if self.selection_horizon_s > 0.0 and horizon >= 5.0:
            # keep what predicts the window best over the twin's horizon; the prior competes too, so
            # a fit that went astray on poorly exciting data is never worse than the stale model
            prior_cov = np.diag(np.concatenate([self._prior_std(), np.zeros(3)]) ** 2)
            candidates.append((self.prior, prior_cov))
            scores = [
                float(np.mean(open_loop_error(c, window, horizon, stride_s=min(10.0, horizon)))) for c, _ in candidates
            ]
            params, cov = candidates[int(np.argmin(scores))]
        std = np.where(identified, np.sqrt(np.diag(cov))[:N_PARAMS], ee_std)
        return Estimate(params, std, identified)

    def _admissible(self, theta: np.ndarray) -> VesselParams:
        return admissible(theta[:N_PARAMS], self.prior)

    def _prior(self) -> tuple[np.ndarray, np.ndarray]:
        theta0 = np.concatenate([self.prior.to_vector(), np.zeros(3)])
        std0 = np.concatenate([self._prior_std(), np.full(3, 2000.0 if self.estimate_bias else 1e-6)])
        return theta0, std0

    def _segments(self, window: TelemetryWindow) -> _Segments:
        """The output-error replays of ``window`` (``refine_horizon_s`` each, one per stride)."""
        t = window.t_s
        rate = window.rate_hz
        meas = window.states
        smooth = smooth_states(window, self.smoothing_window_s)
        h = max(int(round(self.refine_horizon_s * rate)), 1)
        stride = max(int(round(self.refine_stride_s * rate)), 1)
        starts = self._segment_starts(window, stride, h)
        idx = starts[:, None] + np.arange(h + 1)[None, :]  # (S, h+1)
        # noise scale per state: the spread of the measurement about its smoothed version; the
        # position and heading residuals carry the integrated velocity errors a twin cares about
        spread = meas - smooth
        spread[:, 2] = wrap_angle(spread[:, 2])
        sigma = np.maximum(np.std(spread, axis=0), np.array([0.05, 0.05, 1e-4, 1e-3, 1e-3, 1e-4]))
        return _Segments(
            x0=smooth[starts],
            dts=np.diff(t)[idx[:, :-1]],
            taus=window.inputs[idx[:, :-1]],
            target=meas[idx[:, 1:]],
            sigma=sigma,
        )

    def _output_error(
        self, window: TelemetryWindow, theta_start: np.ndarray, free: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Output-error fit from ``theta_start``; only the parameters where ``free`` (14 bools) is
        set move (the biases always do). Covariance: of the free ones from the fit, the others 0."""
        from scipy.optimize import least_squares

        seg = self._segments(window)
        theta0, std0 = self._prior()
        free_all = np.concatenate(
            [np.ones(N_PARAMS, bool) if free is None else np.asarray(free, bool), np.ones(len(theta0) - N_PARAMS, bool)]
        )
        # in units of the prior's std: damping >= 0, the masses m11, m22, m33 >= a tenth of the prior's
        lower = np.full_like(theta0, -np.inf)
        lower[:N_PARAMS] = np.where(np.arange(N_PARAMS) >= 5, -theta0[:N_PARAMS] / std0[:N_PARAMS], -np.inf)
        lower[[0, 1, 4]] = (0.1 * theta0[[0, 1, 4]] - theta0[[0, 1, 4]]) / std0[[0, 1, 4]]
        z_fixed = np.maximum((theta_start - theta0) / std0, lower + 1e-9)

        def full(zf: np.ndarray) -> np.ndarray:
            z: np.ndarray = z_fixed.copy()
            z[free_all] = zf
            return z

        def residuals(zf: np.ndarray) -> np.ndarray:
            theta = theta0 + full(zf) * std0
            with np.errstate(all="ignore"):
                err = _simulate_segments(theta, seg) - seg.target
                err[..., 2] = wrap_angle(err[..., 2])
            r = (err / seg.sigma).reshape(-1)
            # an absurd trial step (the vessel blows up in the simulation): a large, finite residual
            r = np.clip(np.nan_to_num(r, nan=1e3, posinf=1e3, neginf=-1e3), -1e3, 1e3)
            return np.concatenate([r, zf])

        lower = lower[free_all]
        sol = least_squares(
            residuals,
            z_fixed[free_all],
            bounds=(lower, np.full_like(lower, np.inf)),
            x_scale=1.0,
            max_nfev=self.refine_max_evals,
            method="trf",
        )
        theta = theta0 + full(sol.x) * std0
        return theta, _posterior_covariance(sol.jac, sol.fun, free_all, std0, seg.h)

    def _equation_error(
        self, window: TelemetryWindow, excited: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        A, y = self.design(window)
        theta0, std0 = self._prior()
        if excited is not None:  # held at the prior (a prior of negligible width)
            std0 = std0.copy()
            std0[:N_PARAMS] = np.where(excited, std0[:N_PARAMS], 1e-6 * std0[:N_PARAMS] + 1e-12)
        # noise scale per axis from a first fit, then the weighted fit with the prior
        sigma = np.ones(3)
        for _ in range(2):
            wrow = 1.0 / np.tile(sigma, A.shape[0] // 3)
            Aw = A * wrow[:, None]
            yw = y * wrow
            H = Aw.T @ Aw + np.diag(1.0 / std0**2)
            g = Aw.T @ yw + theta0 / std0**2
            theta = np.linalg.solve(H, g)
            res = (A @ theta - y).reshape(-1, 3)
            sigma = np.maximum(np.sqrt(np.mean(res**2, axis=0)), 1e-6 * (1.0 + np.abs(y).reshape(-1, 3).mean(axis=0)))
        return theta, np.linalg.inv(H)
