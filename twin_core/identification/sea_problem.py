"""One window's nonlinear least squares at sea (:class:`SeaProblem`) and the data it reads
(:class:`SeaData`): the integrated, low-passed eq. (4), the speed log, the environment's random
walks and the arrival cost, whitened, with their Jacobian. :class:`~twin_core.identification.at_sea.SeaEstimator`
builds and chains them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from twin_core.environment import Environment, EnvironmentTrack, WindCoefficients, current_body
from twin_core.identification.least_squares import admissible, regressors
from twin_core.identification.sea_estimate import (
    N_POSTERIOR,
    POSTERIOR_BIAS,
    POSTERIOR_CURRENT,
    POSTERIOR_DRIFT,
    POSTERIOR_WIND,
    SeaEstimate,
    SeaPosterior,
)
from twin_core.identification.wave_filter import lowpass, lowpass_integrals
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import N_PARAMS, VesselParams


class SeaSettings(Protocol):
    """What a window's problem reads of its estimator
    (:class:`~twin_core.identification.at_sea.SeaEstimator`): the priors, random walks and limits."""

    prior: VesselParams
    coefficients: WindCoefficients
    block_s: float
    current_walk_mps: float
    bias_walk: tuple[float, float, float]
    log_std_mps: float
    min_wind_mps: float
    identified_ratio: float
    max_evaluations: int

    def hull_prior_std(self) -> np.ndarray: ...


#: speed-log residuals beyond this many sigmas count linearly, not quadratically (Huber's loss), and as outliers
ROBUST_SCALE = 3.0


@dataclass(frozen=True)
class SeaValues:
    """A window's unknowns at one point of its problem (:meth:`SeaProblem.values`): the hull (14),
    the wind coefficients (3), the current over ground per block (B, 2; NED), the bias per block
    (B, 3) and the wave drift's heading harmonics (6)."""

    hull: np.ndarray
    wind: np.ndarray
    current: np.ndarray
    bias: np.ndarray
    drift: np.ndarray


@dataclass(frozen=True)
class SeaData:
    """One window as the residuals need it: ``idx`` (k, h+1) the samples of each interval and
    ``w`` (k, h+1) their trapezoid weights (s); per interval the increments of the low-passed
    velocities (k, 3), the integral of the low-passed tau (k, 2) and the measured body-frame
    current (k, 2; NaN: none); per sample the measured velocities (n, 3) and headings, the
    low-passed wind regressors (n, 3) or None, the block. ``lowpass`` filters columns (n, ...)
    along time as every term of the equation is filtered."""

    idx: np.ndarray
    w: np.ndarray
    dnu: np.ndarray
    int_tau: np.ndarray
    log_current: np.ndarray | None
    nu: np.ndarray
    psi: np.ndarray
    wind_reg: np.ndarray | None
    #: the measured true wind (n, 2) (:func:`~twin_core.environment.measured_true_wind`; None: no anemometer)
    winds: np.ndarray | None
    #: (k, 3, 2) per interval the integral of the low-passed wave drift regressors (per axis, two harmonics)
    drift_int: np.ndarray
    block: np.ndarray
    n_blocks: int
    #: the vessel times of the first interval's start and the last one's end (what the fit covers)
    t_from_s: float
    t_to_s: float
    rate_hz: float
    cutoff_hz: float

    def lowpass(self, columns: np.ndarray) -> np.ndarray:
        """``columns`` (n, ...) through the equation's low-pass, along time."""
        shape = columns.shape
        return lowpass(columns.reshape(shape[0], -1), self.rate_hz, self.cutoff_hz).reshape(shape)

    def integrate(self, per_sample: np.ndarray) -> np.ndarray:
        """(k, ...) the trapezoid integral over each interval of ``per_sample`` (n, ...)."""
        return np.asarray(np.einsum("kj,kj...->k...", self.w, per_sample[self.idx]))

    @cached_property
    def lowpass_integral(self) -> np.ndarray:
        """(k, n) :meth:`integrate` after :meth:`lowpass` as one matrix (exactly: both are linear)."""
        return lowpass_integrals(self.w, self.idx, self.nu.shape[0], self.rate_hz, self.cutoff_hz)

    def integrate_lowpassed(self, per_sample: np.ndarray) -> np.ndarray:
        """(k, ...) ``integrate(lowpass(per_sample))`` for ``per_sample`` (n, ...)."""
        n = per_sample.shape[0]
        flat = self.lowpass_integral @ per_sample.reshape(n, -1)
        return np.asarray(flat.reshape(flat.shape[0], *per_sample.shape[1:]))

    @cached_property
    def block_ranges(self) -> list[tuple[int, int]]:
        """Per block, the samples it holds: [first, end) (the blocks follow the time, in order)."""
        edges = np.searchsorted(self.block, np.arange(self.n_blocks + 1))
        return [(int(edges[b]), int(edges[b + 1])) for b in range(self.n_blocks)]

    @property
    def onehot(self) -> np.ndarray:
        """(n, B): 1 where a sample lies in a block."""
        return np.asarray(self.block[:, None] == np.arange(self.n_blocks), float)

    @property
    def occupancy(self) -> np.ndarray:
        """(k, B) the integral over each interval of the low-passed block indicators (a bias's regressor)."""
        return self.integrate_lowpassed(self.onehot)


def relative_velocities(data: SeaData, current_blocks: np.ndarray) -> np.ndarray:
    """(n, 3) the window's velocities through the water (u_r, v_r, r) with the blocks' currents."""
    cur = current_blocks[data.block]
    uc, vc = current_body((cur[:, 0], cur[:, 1]), data.psi, np.sin, np.cos)
    return np.stack([data.nu[:, 0] - uc, data.nu[:, 1] - vc, data.nu[:, 2]], axis=1)


def damping_force_std(cov: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
    """(3,) per axis the rms over the velocities ``nu_r`` (n, 3) of the std of the damping force
    (N, N, N m) that the hull covariance ``cov`` (14 x 14) gives."""
    out = np.zeros(3)
    for axis, rows in enumerate(damping_rows(nu_r)):
        cols = np.array([5 + axis, 8 + axis, 11 + axis])
        out[axis] = math.sqrt(max(float(np.mean(np.einsum("np,pq,nq->n", rows, cov[np.ix_(cols, cols)], rows))), 0.0))
    return out


def damping_force_rms(params: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
    """(3,) per axis the rms of the damping force of the 14 ``params`` over the velocities (n, 3)."""
    return np.array(
        [
            math.sqrt(float(np.mean((rows @ params[[5 + a, 8 + a, 11 + a]]) ** 2)))
            for a, rows in enumerate(damping_rows(nu_r))
        ]
    )


def damping_rows(nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per axis (surge, sway, yaw) the damping force's regressors (n, 3) in that axis's linear,
    quadratic and cubic coefficients at the velocities ``nu`` (n, 3)."""
    return tuple(np.stack([x, np.abs(x) * x, x**3], axis=1) for x in (nu[:, 0], nu[:, 1], nu[:, 2]))  # type: ignore[return-value]


def correlated_scale(residuals: np.ndarray, max_lag: int | None = None) -> np.ndarray:
    """Per column of ``residuals`` (k, c), in time order, the noise scale that makes k correlated
    residuals count as the information of k / tau independent ones: a robust std (1.4826 x the
    median absolute deviation: an outlier does not inflate it) times sqrt(tau), tau = 1 + 2 sum
    rho_l the integrated autocorrelation (summed while positive, up to ``max_lag``, k / 4 by
    default). Low-passed data in coloured wave noise have tau of several intervals: treating them
    as independent states a posterior several times too narrow."""
    res = np.asarray(residuals, float)
    res = res[np.all(np.isfinite(res), axis=1)]
    k = len(res)
    if k < 4:
        return np.sqrt(np.mean(res**2, axis=0)) if k else np.ones(residuals.shape[1])
    centred = res - np.median(res, axis=0)
    robust = 1.4826 * np.median(np.abs(centred), axis=0)
    lags = max_lag if max_lag is not None else max(k // 4, 1)
    x = res - res.mean(axis=0)
    var = np.maximum(np.mean(x * x, axis=0), 1e-300)
    tau = np.ones(res.shape[1])
    alive = np.ones(res.shape[1], bool)
    for lag in range(1, min(lags, k - 1) + 1):
        rho = np.mean(x[lag:] * x[:-lag], axis=0) * k / (k - lag) / var
        alive &= rho > 0.0
        tau += np.where(alive, 2.0 * rho, 0.0)
        if not alive.any():
            break
    return np.asarray(np.maximum(robust, 1e-12) * np.sqrt(tau))


class SeaProblem:
    """The nonlinear least squares of one window (the unknowns in units of their prior scale)."""

    def __init__(self, est: SeaSettings, data: SeaData, free: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
        self.est, self.data, self.free = est, data, free
        self.mean, self.cov = mean, cov
        self.with_wind = data.wind_reg is not None and median_wind(data.winds) >= est.min_wind_mps
        # the wave drift's surge and sway harmonics only with a log: without one, a current over
        # ground and a force that turns with the heading push the hull alike at one speed (they trade
        # off: docs/design-notes.md); the yaw pair always
        self.drift_free = np.ones(6, bool) if data.log_current is not None else np.arange(6) >= 4
        b = data.n_blocks
        # unknowns: free hull parameters, (wind coefficients), current per block, bias per block,
        # the free wave drift harmonics
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))  # (a rounding-negative variance: 0)
        parts = [std[:N_PARAMS][free]]
        if self.with_wind:
            parts.append(std[POSTERIOR_WIND])
        parts += [
            np.tile(np.maximum(std[POSTERIOR_CURRENT], 1e-3), b),
            np.tile(np.maximum(std[POSTERIOR_BIAS], 1.0), b),
            np.maximum(std[POSTERIOR_DRIFT][self.drift_free], 1.0),
        ]
        self.scale = np.maximum(np.concatenate(parts), 1e-12)  # (an unknown with a zero prior std stays put)
        start = [mean[:N_PARAMS][free]]
        if self.with_wind:
            start.append(mean[POSTERIOR_WIND])
        start += [
            np.tile(mean[POSTERIOR_CURRENT], b),
            np.tile(mean[POSTERIOR_BIAS], b),
            mean[POSTERIOR_DRIFT][self.drift_free],
        ]
        self.x0 = np.concatenate(start)
        self.size = self.x0.size
        self.occupancy = data.occupancy
        #: the speed log's noise per interval mean (m/s, u and v): the stated std over the samples
        #: until a first fit's residuals say more (:func:`correlated_scale`)
        self.log_sigma_floor = est.log_std_mps / math.sqrt(data.idx.shape[1])
        self.log_sigma = np.full(2, self.log_sigma_floor)
        #: the robust loss as iteratively reweighted least squares on the speed log's rows (the
        #: arrival cost and the random walks stay quadratic): Huber's weights per interval and axis
        #: (the equation's stay 1, :meth:`reweight`)
        self.weights_eq = np.ones((data.idx.shape[0], 3))
        self.weights_log = np.ones((data.idx.shape[0], 2))
        self._last: tuple[bytes, tuple[np.ndarray, np.ndarray]] | None = None
        self.chol = np.linalg.cholesky(cov + np.diag(1e-12 * (1.0 + np.diag(cov))))
        walk_c = est.current_walk_mps * math.sqrt(est.block_s)
        self.walk = np.concatenate([np.full(2, walk_c), np.asarray(est.bias_walk) * math.sqrt(est.block_s)])

    def values(self, z: np.ndarray) -> SeaValues:
        """The unknowns at ``z``: hull (14), wind (3), current (B, 2), bias (B, 3), wave drift (6)."""
        x = self.x0 + z * self.scale
        hull = self.mean[:N_PARAMS].copy()
        nf = int(self.free.sum())
        hull[self.free] = x[:nf]
        k = nf
        wind = self.mean[POSTERIOR_WIND].copy()
        if self.with_wind:
            wind = x[k : k + 3]
            k += 3
        b = self.data.n_blocks
        current = x[k : k + 2 * b].reshape(b, 2)
        bias = x[k + 2 * b : k + 5 * b].reshape(b, 3)
        drift = self.mean[POSTERIOR_DRIFT].copy()
        drift[self.drift_free] = x[k + 5 * b :]
        return SeaValues(hull=hull, wind=wind, current=current, bias=bias, drift=drift)

    def _equation(self, v: SeaValues) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The integrated, low-passed eq. (4) per interval and axis (k, 3) (N s, N m s), its
        regressors in the 14 hull parameters (k, 3, 14) and its derivative in each block's current
        (k, 3, B, 2). Every term is computed on the measured samples and then low-passed (the
        equation is linear in the parameters, so the filtered equation holds exactly, whatever
        the nonlinear damping does with the waves' fast motion)."""
        d = self.data
        p = v.hull
        nu, psi = d.nu, d.psi  # (n, 3), (n,)
        cur = v.current[d.block]  # (n, 2)
        uc, vc = current_body((cur[:, 0], cur[:, 1]), psi, np.sin, np.cos)
        u, vv = nu[:, 0], nu[:, 1]
        ur, vr = u - uc, vv - vc
        # Coriolis on the velocity over ground, damping on the velocity through the water
        reg = d.integrate_lowpassed(np.stack(regressors(nu, np.stack([ur, vr], axis=1)), axis=1))  # (k, 3, 14)
        dnu = d.dnu
        reg[:, 0, 0] += dnu[:, 0]
        reg[:, 1, 1] += dnu[:, 1]
        reg[:, 1, 2] += dnu[:, 2]
        reg[:, 2, 3] += dnu[:, 1]
        reg[:, 2, 4] += dnu[:, 2]
        force = reg @ p - self.occupancy @ v.bias
        force = force - np.einsum("kac,ac->ka", d.drift_int, v.drift.reshape(3, 2))
        if d.wind_reg is not None:
            force = force - d.integrate(d.wind_reg) * v.wind
        force[:, 0] -= d.int_tau[:, 0]
        force[:, 2] -= d.int_tau[:, 1]
        # d(D(nu_r) nu_r)/d(current): -D'(u_r) du_c/dc (surge), -D'(v_r) dv_c/dc (sway)
        slope_u = p[5] + 2.0 * p[8] * np.abs(ur) + 3.0 * p[11] * ur * ur
        slope_v = p[6] + 2.0 * p[9] * np.abs(vr) + 3.0 * p[12] * vr * vr
        c, sn = np.cos(psi), np.sin(psi)
        dfc = np.zeros((psi.size, 3, 2))
        dfc[:, 0, 0], dfc[:, 0, 1] = -slope_u * c, -slope_u * sn
        dfc[:, 1, 0], dfc[:, 1, 1] = slope_v * sn, -slope_v * c
        # per block: the integral of the low-passed derivative, nonzero in that block's samples only
        operator, flat = d.lowpass_integral, dfc.reshape(psi.size, 6)
        d_current = np.zeros((operator.shape[0], 3, d.n_blocks, 2))
        for b, (first, end) in enumerate(d.block_ranges):
            d_current[:, :, b, :] = (operator[:, first:end] @ flat[first:end]).reshape(-1, 3, 2)
        return force, reg, d_current

    def _log_model(self, v: SeaValues) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The body-frame current (k, 2) the blocks' currents give over each interval (what the
        log measures), and its derivatives in them (k, B, 2) for u and v."""
        d = self.data
        c, sn = np.cos(d.psi[d.idx]), np.sin(d.psi[d.idx])
        share = d.onehot[d.idx] / d.idx.shape[1]  # (k, h+1, B)
        du = np.stack([np.einsum("kj,kjb->kb", c, share), np.einsum("kj,kjb->kb", sn, share)], axis=-1)
        dv = np.stack([np.einsum("kj,kjb->kb", -sn, share), np.einsum("kj,kjb->kb", c, share)], axis=-1)
        cur = v.current
        return np.stack([np.einsum("kbc,bc->k", du, cur), np.einsum("kbc,bc->k", dv, cur)], axis=1), du, dv

    def log_residuals(self, v: SeaValues) -> np.ndarray | None:
        """(k, 2) model minus log per interval (m/s; NaN where the log has no transverse axis);
        None without a log."""
        if self.data.log_current is None:
            return None
        return np.asarray(self._log_model(v)[0] - self.data.log_current)

    def equation_residuals(self, v: SeaValues) -> np.ndarray:
        """(k * 3,) the integrated eq. (4) per interval and axis (N s, N m s)."""
        return self._equation(v)[0].reshape(-1)

    def _evaluate(self, z: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All residuals, whitened (equation error, speed log, random walks, arrival cost), and
        their Jacobian in ``z``."""
        v = self.values(z)
        d = self.data
        b = d.n_blocks
        nf = int(self.free.sum())
        k_wind = nf
        k_cur = nf + (3 if self.with_wind else 0)
        k_bias = k_cur + 2 * b
        force, reg, d_current = self._equation(v)
        k = force.shape[0]
        w_eq = np.sqrt(self.weights_eq)  # (k, 3) the robust loss's weights (IRLS)
        rows_r: list[np.ndarray] = [(force / sigma * w_eq).reshape(-1)]
        jac_eq = np.zeros((k, 3, self.size))
        jac_eq[..., :nf] = reg[..., self.free]
        if self.with_wind and d.wind_reg is not None:
            integ = np.einsum("kj,kjc->kc", d.w, d.wind_reg[d.idx])
            for a in range(3):
                jac_eq[:, a, k_wind + a] = -integ[:, a]
        jac_eq[..., k_cur:k_bias] = d_current.reshape(k, 3, 2 * b)
        occupancy = self.occupancy
        k_drift = k_bias + 3 * b
        drift_cols = k_drift + np.cumsum(self.drift_free) - 1  # the unknown of each free harmonic
        for a in range(3):
            jac_eq[:, a, k_bias + a : k_bias + 3 * b : 3] = -occupancy
            for c in range(2):
                if self.drift_free[2 * a + c]:
                    jac_eq[:, a, drift_cols[2 * a + c]] = -d.drift_int[:, a, c]
        rows_j: list[np.ndarray] = [(jac_eq / sigma[None, :, None] * w_eq[..., None]).reshape(3 * k, self.size)]
        if d.log_current is not None:
            model, du, dv = self._log_model(v)
            scale = self.log_sigma[None, :]
            jl = np.zeros((k, 2, self.size))
            jl[:, 0, k_cur:k_bias] = du.reshape(k, 2 * b)
            jl[:, 1, k_cur:k_bias] = dv.reshape(k, 2 * b)
            ok = np.isfinite(d.log_current)
            w_log = np.sqrt(self.weights_log)
            rows_r.append(((model - d.log_current) / scale * w_log)[ok])
            rows_j.append((jl / scale[..., None] * w_log[..., None])[ok])
        env = np.concatenate([v.current, v.bias], axis=1)
        rows_r.append((np.diff(env, axis=0) / self.walk).reshape(-1))
        jw = np.zeros((b - 1, 5, self.size))
        for comp in range(5):
            col = k_cur + comp if comp < 2 else k_bias + comp - 2
            stride = 2 if comp < 2 else 3
            for blk in range(b - 1):
                jw[blk, comp, col + stride * (blk + 1)] = 1.0 / self.walk[comp]
                jw[blk, comp, col + stride * blk] = -1.0 / self.walk[comp]
        rows_j.append(jw.reshape(-1, self.size))
        x = np.concatenate([v.hull, v.wind, v.current[0], v.bias[0], v.drift])
        rows_r.append(np.linalg.solve(self.chol, x - self.mean))
        dx = np.zeros((N_POSTERIOR, self.size))
        dx[np.flatnonzero(self.free), np.arange(nf)] = 1.0
        if self.with_wind:
            dx[POSTERIOR_WIND, k_wind : k_wind + 3] = np.eye(3)
        dx[POSTERIOR_CURRENT, k_cur : k_cur + 2] = np.eye(2)
        dx[POSTERIOR_BIAS, k_bias : k_bias + 3] = np.eye(3)
        dx[np.arange(N_PARAMS + 8, N_POSTERIOR)[self.drift_free], drift_cols[self.drift_free]] = 1.0
        rows_j.append(np.linalg.solve(self.chol, dx))
        return np.concatenate(rows_r), np.concatenate(rows_j) * self.scale[None, :]

    def _evaluated(self, z: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_evaluate`, once per point: the solver asks for the residuals and then the
        Jacobian at the same ``z`` (and weights)."""
        key = b"".join(
            np.ascontiguousarray(a).tobytes() for a in (z, sigma, self.log_sigma, self.weights_log, self.weights_eq)
        )
        if self._last is None or self._last[0] != key:
            self._last = (key, self._evaluate(z, sigma))
        return self._last[1]

    def residuals(self, z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """All residuals, whitened: equation error, speed log, random walks, arrival cost."""
        return self._evaluated(z, sigma)[0]

    def jacobian(self, z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """The Jacobian of :meth:`residuals` in ``z``."""
        return self._evaluated(z, sigma)[1]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Damping >= 0, the masses m11, m22, m33 >= a tenth of the prior's; coefficients >= 0."""
        lower = np.full(self.size, -np.inf)
        names = np.arange(N_PARAMS)[self.free]
        floor = np.where(names >= 5, 0.0, -np.inf)
        for i, n in enumerate(names):
            if n in (0, 1, 4):
                floor[i] = 0.1 * self.est.prior.to_vector()[n]
        nf = names.size
        lower[:nf] = (floor - self.x0[:nf]) / self.scale[:nf]
        if self.with_wind:
            lower[nf : nf + 3] = (0.0 - self.x0[nf : nf + 3]) / self.scale[nf : nf + 3]
        lower = np.minimum(lower, -1e-9)
        return lower, np.full(self.size, np.inf)

    def solve(self, z0: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The optimum from ``z0`` and the whitened (and robustly weighted) Jacobian there."""
        from scipy.optimize import least_squares

        lower, upper = self.bounds()
        sol = least_squares(
            self.residuals,
            np.maximum(z0, lower + 1e-9),
            jac=self.jacobian,
            bounds=(lower, upper),
            args=(sigma,),
            method="trf",
            max_nfev=self.est.max_evaluations,
        )
        return sol.x, sol.jac

    def reweight(self, z: np.ndarray, sigma: np.ndarray) -> None:
        """Huber's weights at ``z`` (``ROBUST_SCALE`` sigmas) for the log rows. (The equation
        rows stay quadratic: after a genuine change of the hull its residuals are large for a
        while, and down-weighting them holds the damping at the old hull's: docs/design-notes.md.)"""
        v = self.values(z)
        log = self.log_residuals(v)
        if log is not None:
            r = np.abs(np.nan_to_num(log) / self.log_sigma)
            self.weights_log = np.minimum(1.0, ROBUST_SCALE / np.maximum(r, 1e-12))

    def outliers(self, z: np.ndarray) -> int:
        """How many speed-log residuals at ``z`` lie beyond ``ROBUST_SCALE`` sigmas (down-weighted)."""
        log = self.log_residuals(self.values(z))
        if log is None:
            return 0
        return int(np.sum(np.abs(np.nan_to_num(log) / self.log_sigma) > ROBUST_SCALE))

    def estimate(self, z: np.ndarray, jac: np.ndarray, window: TelemetryWindow) -> SeaEstimate:
        """The hull, the environment at the window's end and the posterior."""
        v = self.values(z)
        cov_z = np.linalg.pinv(jac.T @ jac)
        cov_x = cov_z * np.outer(self.scale, self.scale)
        nf = int(self.free.sum())
        b = self.data.n_blocks
        # the posterior of [hull, wind, last current, last bias, wave drift]: fixed entries keep the arrival's
        keep = list(range(nf))
        k = nf
        if self.with_wind:
            keep += list(range(k, k + 3))
            k += 3
        keep += [k + 2 * (b - 1), k + 2 * (b - 1) + 1]
        keep += [k + 2 * b + 3 * (b - 1) + j for j in range(3)]
        keep += [k + 5 * b + j for j in range(int(self.drift_free.sum()))]
        where = [int(i) for i in np.flatnonzero(self.free)]
        if self.with_wind:
            where += [N_PARAMS, N_PARAMS + 1, N_PARAMS + 2]
        where += list(range(N_PARAMS + 3, N_PARAMS + 8))
        where += [int(i) for i in np.arange(N_PARAMS + 8, N_POSTERIOR)[self.drift_free]]
        cov = np.diag(np.diag(self.cov)).copy()
        cov[np.ix_(where, where)] = cov_x[np.ix_(keep, keep)]
        mean = np.concatenate([v.hull, v.wind, v.current[-1], v.bias[-1], v.drift])
        cov = 0.5 * (cov + cov.T)  # (symmetric to the last digit: stored as its upper triangle)
        posterior = SeaPosterior(mean, cov, self.data.t_to_s)
        hull = admissible(v.hull, self.est.prior)
        std = np.sqrt(np.maximum(np.diag(cov)[:N_PARAMS], 0.0))
        identified = self.free & (std < self.est.identified_ratio * self.est.hull_prior_std())
        nu_r = relative_velocities(self.data, v.current)
        force_rel_std = damping_force_std(cov[:N_PARAMS, :N_PARAMS], nu_r) / np.maximum(
            damping_force_rms(hull.to_vector(), nu_r), 1e-9
        )
        wind = latest_wind(self.data.winds, window.t_s)
        environment = Environment(
            current_ne_mps=(float(v.current[-1, 0]), float(v.current[-1, 1])),
            current_std_mps=float(np.sqrt(max(float(np.mean(np.diag(cov)[POSTERIOR_CURRENT])), 0.0))),
            wind_coefficients=self.est.coefficients.with_vector(np.maximum(v.wind, 0.0)),
            bias_force=(float(v.bias[-1, 0]), float(v.bias[-1, 1]), float(v.bias[-1, 2])),
            wind_speed_mps=wind[0],
            wind_from_rad=wind[1],
            wave_drift=tuple(float(h) for h in v.drift),
        )
        track = EnvironmentTrack(self.data.t_from_s, self.est.block_s, v.current.copy(), v.bias.copy())
        return SeaEstimate(
            hull,
            std,
            identified,
            environment=environment,
            posterior=posterior,
            track=track,
            outliers=self.outliers(z),
            force_rel_std=force_rel_std,
        )


def median_wind(winds: np.ndarray | None) -> float:
    """The median of measured true winds (n, 2) (m/s; 0: none measured)."""
    if winds is None or not np.any(np.isfinite(winds[:, 0])):
        return 0.0
    return float(np.nanmedian(winds[:, 0]))


def latest_wind(
    winds: np.ndarray | None, t_s: np.ndarray, span_s: float = 5.0
) -> tuple[float, float] | tuple[None, None]:
    """The true wind (speed m/s, FROM rad) of the last ``span_s`` of measured winds (n, 2): the
    mean wind velocity ((None, None): none measured)."""
    if winds is None:
        return None, None
    recent = (t_s >= t_s[-1] - span_s) & np.isfinite(winds[:, 0])
    if not np.any(recent):
        return None, None
    w = winds[recent]
    north, east = np.mean(w[:, 0] * np.cos(w[:, 1])), np.mean(w[:, 0] * np.sin(w[:, 1]))
    return float(math.hypot(north, east)), float(math.atan2(east, north))
