"""The hull and its environment, estimated jointly: M/D on the relative velocity, the wind
coefficients, the current and a bias force, with an arrival cost that carries what earlier
windows taught.

The model (:mod:`twin_core.environment`): ``M nu_dot + C(nu) nu + D(nu_r) nu_r = tau + tau_wind +
b`` with ``nu_r = nu - R(psi)^T v_c``. Over a window of telemetry the unknowns are

* the 14 hull parameters (those the window does not excite are held where the arrival cost puts
  them, as in :class:`~twin_core.identification.least_squares.LeastSquaresEstimator`);
* the wind coefficients ``c_x, c_y, c_n`` (only with an anemometer, in a true wind of
  ``min_wind_mps`` or more: the wind force is then
  ``c * (a regressor of the measured apparent wind)``, per axis);
* the current over ground ``v_c`` (NED) and the body-frame bias ``b``, as random walks: one value
  per block of ``block_s``, with a penalty on the increments between neighbouring blocks.

The residuals are those of the integrated eq. (4) over short intervals (as in least squares: no
differentiated velocities; velocities, inputs and the wind regressors low-passed the same way), the
speed log's (with a log, the current is measured: ground minus water velocity, in body axes) and
the arrival cost's. It is a moving-horizon estimator on the equation error: a nonlinear least
squares (the current enters the damping), solved by trust-region Gauss-Newton from the previous
estimate.

**Information accumulates**: the arrival cost is the previous estimation's posterior (mean and
covariance of the hull, the wind coefficients and the latest current and bias), and a window
starts where the previous one ended, so over a voyage (or a backlog) every sample is used once and
the estimate is the batch estimate over all of them. **Forgetting**: before each window the
posterior covariance grows by ``exp(dt / forgetting_s)`` (and the environment's by its random walk
over ``dt``), so a genuine change (fouling, a step) is followed within a few windows.

Why an equation-error MHE and not an output-error one or an augmented EKF (measured on the drift
benchmark's vessel, 10 Hz, light and heavy presets): see the README's "The twin at sea".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core.environment import (
    Environment,
    EnvironmentTrack,
    WindCoefficients,
    current_body,
    measured_true_wind,
    wave_drift_regressors,
)
from twin_core.identification.estimate import Estimate
from twin_core.identification.least_squares import (
    ZERO_PRIOR_STD,
    LeastSquaresEstimator,
    admissible,
    lowpass,
    regressors,
)
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import N_PARAMS, VesselParams

#: the posterior's layout: 14 hull parameters, 3 wind coefficients, current (north, east), bias
#: (X, Y, N), the mean wave drift's 6 heading harmonics (:func:`~twin_core.environment.wave_drift_force`)
N_POSTERIOR = N_PARAMS + 3 + 2 + 3 + 6
_WIND = slice(N_PARAMS, N_PARAMS + 3)
_CURRENT = slice(N_PARAMS + 3, N_PARAMS + 5)
_BIAS = slice(N_PARAMS + 5, N_PARAMS + 8)
_DRIFT = slice(N_PARAMS + 8, N_POSTERIOR)


@dataclass(frozen=True)
class SeaPosterior:
    """What one estimation hands to the next (the arrival cost): the mean and covariance of
    [14 hull parameters, c_x, c_y, c_n, current north, east (m/s), bias X, Y (N), N (N m)] at the
    end of the window, vessel time ``t_s``."""

    mean: np.ndarray
    cov: np.ndarray
    t_s: float

    def to_dict(self) -> dict[str, Any]:
        """JSON: mean, the covariance's upper triangle row by row (``cov_upper``: it is symmetric,
        and every revision carries it), t_s."""
        return {
            "mean": self.mean.tolist(),
            "cov_upper": self.cov[np.triu_indices(N_POSTERIOR)].tolist(),
            "t_s": self.t_s,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> SeaPosterior | None:
        """The inverse of :meth:`to_dict` (None stays None, and so does one of another layout;
        a full ``cov`` is read too)."""
        if not data:
            return None
        mean = np.asarray(data["mean"], float)
        if "cov_upper" in data:
            upper = np.asarray(data["cov_upper"], float)
            if upper.shape != (N_POSTERIOR * (N_POSTERIOR + 1) // 2,):
                return None
            cov = np.zeros((N_POSTERIOR, N_POSTERIOR))
            cov[np.triu_indices(N_POSTERIOR)] = upper
            cov = cov + np.triu(cov, 1).T
        else:
            cov = np.asarray(data.get("cov", []), float)
        if mean.shape != (N_POSTERIOR,) or cov.shape != (N_POSTERIOR, N_POSTERIOR):
            return None
        return cls(mean, cov, float(data["t_s"]))


@dataclass
class SeaEstimate(Estimate):
    """The hull (an :class:`Estimate`), the environment at the window's end, the environment along
    the window (``track``) and the posterior."""

    environment: Environment = field(default_factory=Environment)
    posterior: SeaPosterior | None = None
    track: EnvironmentTrack | None = None


@dataclass(frozen=True)
class _Data:
    """One window as the residuals need it: ``idx`` (k, h+1) the samples of each interval and
    ``w`` (k, h+1) their trapezoid weights (s); per interval the velocity increments (k, 3), the
    integral of tau (k, 2) and the measured body-frame current (k, 2; NaN: none); per sample the
    low-passed velocities (n, 3), the headings, the wind regressors (n, 3) or None, the block."""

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
    #: (k, 3, 2) per interval the integral of the wave drift's regressors (per axis, two harmonics)
    drift_int: np.ndarray
    block: np.ndarray
    n_blocks: int
    duration_s: float

    @property
    def onehot(self) -> np.ndarray:
        """(k, h+1, B): 1 where an interval's sample lies in a block."""
        return np.asarray(self.block[self.idx][..., None] == np.arange(self.n_blocks), float)


@dataclass
class SeaEstimator:
    """See the module docstring. ``prior``/``prior_rel_std``: the hull's prior without a posterior;
    ``coefficients``: the wind coefficients' prior (and the areas)."""

    prior: VesselParams = field(default_factory=VesselParams.telemetron)
    prior_rel_std: float = 0.5
    posterior: SeaPosterior | None = None
    coefficients: WindCoefficients = field(default_factory=WindCoefficients)
    coefficient_rel_std: float = 0.5
    current_prior_std_mps: float = 0.5
    bias_prior_std: tuple[float, float, float] = (300.0, 300.0, 1500.0)
    #: the mean wave drift's harmonics (N, N, N, N, N m, N m): Telemetron in Hs 0.7 m feels ~500 N
    drift_prior_std: float = 500.0
    block_s: float = 30.0
    #: random walks: the std of the change per sqrt(s)
    current_walk_mps: float = 0.005
    bias_walk: tuple[float, float, float] = (20.0, 20.0, 25.0)
    forgetting_s: float = 900.0
    interval_s: float = 2.0
    filter_cutoff_hz: float = 0.5
    #: a window shorter than this after the posterior's end: the whole window is used instead
    min_new_s: float = 30.0
    #: the wind coefficients are fitted only in a window whose measured true wind is this strong
    #: (its median); in lighter air the wind's share of the air force (2 u V + V^2 in q-units) is
    #: within the sensors' noise, and the coefficients fitted to it went to their bound (c_y 0 in
    #: calm air): they stay where the arrival cost has them, and the force is applied with them
    min_wind_mps: float = 2.0
    log_std_mps: float = 0.05
    #: a parameter counts as determined when its posterior std is below this fraction of the prior's
    identified_ratio: float = 0.2
    #: per solve (the problem is nearly linear: Gauss-Newton needs a few; a cap bounds the worst case)
    max_evaluations: int = 30

    # --- the prior: the arrival cost, or the stated prior -------------------------------------
    def hull_prior_std(self) -> np.ndarray:
        """The stated prior's std of the 14 hull parameters (``prior_rel_std`` of each value)."""
        p = self.prior.to_vector()
        return np.asarray(np.where(p == 0.0, np.maximum(ZERO_PRIOR_STD, 1e-6), np.abs(p) * self.prior_rel_std))

    def arrival(self, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of [hull, wind, current, bias] for the window from ``t0_s`` to
        ``t1_s``: the posterior's covariance grown by the forgetting over the time since it (to the
        window's end: old data weigh less against each new window's), and the environment's by its
        random walk from the posterior to the window's start."""
        if self.posterior is not None:
            cov = self.posterior.cov * math.exp(max(t1_s - self.posterior.t_s, 0.0) / self.forgetting_s)
            gap = max(t0_s - self.posterior.t_s, 0.0)
            walk = np.zeros(N_POSTERIOR)
            walk[_CURRENT] = self.current_walk_mps**2 * gap
            walk[_BIAS] = np.asarray(self.bias_walk) ** 2 * gap
            return self.posterior.mean.copy(), cov + np.diag(walk)
        mean = np.concatenate([self.prior.to_vector(), self.coefficients.vector(), np.zeros(5 + 6)])
        std = np.concatenate(
            [
                self.hull_prior_std(),
                np.abs(self.coefficients.vector()) * self.coefficient_rel_std,
                np.full(2, self.current_prior_std_mps),
                np.asarray(self.bias_prior_std),
                np.full(6, self.drift_prior_std),
            ]
        )
        return mean, np.diag(std**2)

    def new_data(self, window: TelemetryWindow) -> TelemetryWindow:
        """The part of ``window`` after the posterior (the whole window without one, or when too
        little is new: then some data count twice, which the forgetting tolerates)."""
        if self.posterior is None:
            return window
        i = int(np.searchsorted(window.t_s, self.posterior.t_s + 1e-9))
        if window.t_s[-1] - window.t_s[min(i, window.t_s.size - 1)] < self.min_new_s:
            i = int(np.searchsorted(window.t_s, window.t_s[-1] - self.min_new_s - 1e-9))
        return window.slice(max(min(i, window.t_s.size - 2), 0))

    # --- the data --------------------------------------------------------------------------
    def _data(self, window: TelemetryWindow) -> _Data:
        t = window.t_s
        n = t.size
        h = max(int(round(self.interval_s * window.rate_hz)), 1)
        starts = np.arange(0, n - h, h)
        if starts.size == 0:
            raise ValueError(f"window too short for one {self.interval_s} s interval")
        raw = [window.states[:, 3:], window.inputs]
        if window.has_anemometer:
            speed, angle = window.sensor("wind_speed_mps"), window.sensor("wind_angle_rad")
            st = window.states
            raw.append(self.coefficients.regressors_apparent(speed, angle, st[:, 3], st[:, 4]))
        filtered = lowpass(np.concatenate(raw, axis=1), window.rate_hz, self.filter_cutoff_hz)
        nu = filtered[:, :3]
        idx = starts[:, None] + np.arange(h + 1)[None, :]
        seg_dt = np.diff(t)[idx[:, :-1]]
        w = np.zeros((starts.size, h + 1))
        w[:, :-1] += 0.5 * seg_dt
        w[:, 1:] += 0.5 * seg_dt
        log = None
        if window.has_log:  # the current the log measures, in body axes: over ground minus through the water
            body = window.states[:, 3:5] - np.stack([window.sensor("u_w"), window.sensor("v_w")], axis=1)
            if not np.all(np.isfinite(body[:, 1])):  # a single-axis log: no transverse current measured
                body[:, 1] = np.nan
            log = body[idx].mean(axis=1)
        block = np.floor((t - t[0]) / self.block_s).astype(int)
        return _Data(
            idx=idx,
            w=w,
            dnu=nu[idx[:, -1]] - nu[idx[:, 0]],
            int_tau=np.einsum("kj,kjc->kc", seg_dt, window.inputs[idx[:, :-1]]),  # tau held between samples
            log_current=log,
            nu=nu,
            psi=window.states[:, 2],
            wind_reg=filtered[:, 5:8] if window.has_anemometer else None,
            winds=measured_true_wind(window),
            drift_int=np.einsum("kj,ackj->kac", w, np.asarray(wave_drift_regressors(window.states[idx, 2]), float)),
            block=block,
            n_blocks=int(block[idx[:, -1]].max()) + 1,
            duration_s=float(t[idx[-1, -1]] - t[0]),
        )

    # --- the fit ---------------------------------------------------------------------------
    def update(self, window: TelemetryWindow) -> SeaEstimate:
        """The joint estimate from the new part of ``window`` (see :meth:`new_data`)."""
        window = self.new_data(window)
        data = self._data(window)
        arrival = self.arrival(float(window.t_s[0]), float(window.t_s[-1]))
        free = LeastSquaresEstimator(prior=self.prior).excited(window)
        problem = _Problem(self, data, free, *arrival)
        sigma = np.ones(3)
        z = np.zeros(problem.size)
        for _ in range(2):  # the equation error's noise scale per axis from a first fit, then the fit
            z, jac = problem.solve(z, sigma)
            res = problem.equation_residuals(problem.values(z)).reshape(-1, 3)
            sigma = np.maximum(np.sqrt(np.mean(res**2, axis=0)), 1e-6 * (1.0 + np.abs(data.int_tau).mean()))
        z, jac = problem.solve(z, sigma)
        result = problem.estimate(z, jac, window)
        # the posterior carries every excited parameter on; the proposal moves only those that it
        # determines (posterior std below ``identified_ratio`` of the stated prior's: at one speed,
        # extra damping and a steady force are the same thing), the others stay where the arrival
        # cost has them, and the environment is fitted again with them held
        determined = result.identified
        if np.array_equal(determined, free):
            return result
        held = _Problem(self, data, determined, *arrival)
        z, jac = held.solve(np.zeros(held.size), sigma)
        proposal = held.estimate(z, jac, window)
        return dataclasses.replace(proposal, std=result.std, identified=determined, posterior=result.posterior)


class _Problem:
    """The nonlinear least squares of one window (the unknowns in units of their prior scale)."""

    def __init__(self, est: SeaEstimator, data: _Data, free: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
        self.est, self.data, self.free = est, data, free
        self.mean, self.cov = mean, cov
        self.with_wind = data.wind_reg is not None and _median_wind(data.winds) >= est.min_wind_mps
        # the wave drift's surge and sway harmonics only with a log: without one, a current over
        # ground and a force that turns with the heading push the hull alike at one speed (a calm
        # 1 Hz voyage then showed a 0.13 m/s "current" beside 280 N of "drift"); the yaw pair always
        self.drift_free = np.ones(6, bool) if data.log_current is not None else np.arange(6) >= 4
        b = data.n_blocks
        # unknowns: free hull parameters, (wind coefficients), current per block, bias per block,
        # the free wave drift harmonics
        std = np.sqrt(np.diag(cov))
        parts = [std[:N_PARAMS][free]]
        if self.with_wind:
            parts.append(std[_WIND])
        parts += [
            np.tile(np.maximum(std[_CURRENT], 1e-3), b),
            np.tile(np.maximum(std[_BIAS], 1.0), b),
            np.maximum(std[_DRIFT][self.drift_free], 1.0),
        ]
        self.scale = np.concatenate(parts)
        start = [mean[:N_PARAMS][free]]
        if self.with_wind:
            start.append(mean[_WIND])
        start += [np.tile(mean[_CURRENT], b), np.tile(mean[_BIAS], b), mean[_DRIFT][self.drift_free]]
        self.x0 = np.concatenate(start)
        self.size = self.x0.size
        self.chol = np.linalg.cholesky(cov + np.diag(1e-12 * (1.0 + np.diag(cov))))
        walk_c = est.current_walk_mps * math.sqrt(est.block_s)
        self.walk = np.concatenate([np.full(2, walk_c), np.asarray(est.bias_walk) * math.sqrt(est.block_s)])

    def values(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """The unknowns by name: hull (14), wind (3), current (B, 2), bias (B, 3), wave drift (6)."""
        x = self.x0 + z * self.scale
        hull = self.mean[:N_PARAMS].copy()
        nf = int(self.free.sum())
        hull[self.free] = x[:nf]
        k = nf
        wind = self.mean[_WIND].copy()
        if self.with_wind:
            wind = x[k : k + 3]
            k += 3
        b = self.data.n_blocks
        current = x[k : k + 2 * b].reshape(b, 2)
        bias = x[k + 2 * b : k + 5 * b].reshape(b, 3)
        drift = self.mean[_DRIFT].copy()
        drift[self.drift_free] = x[k + 5 * b :]
        return {"hull": hull, "wind": wind, "current": current, "bias": bias, "drift": drift}

    def _equation(self, v: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The integrated eq. (4) per interval and axis (k, 3) (N s, N m s), its regressors in the
        14 hull parameters (k, 3, 14) and its derivative in each block's current (k, 3, B, 2)."""
        d = self.data
        p = v["hull"]
        idx = d.idx
        nu = d.nu[idx]  # (k, h+1, 3)
        psi = d.psi[idx]
        cur = v["current"][d.block[idx]]  # (k, h+1, 2)
        uc, vc = current_body((cur[..., 0], cur[..., 1]), psi, np.sin, np.cos)
        u, vv = nu[..., 0], nu[..., 1]
        ur, vr = u - uc, vv - vc
        # Coriolis on the velocity over ground, damping on the velocity through the water
        flat = regressors(nu.reshape(-1, 3), np.stack([ur, vr], axis=-1).reshape(-1, 2))
        z = np.stack(flat, axis=1).reshape(*u.shape, 3, N_PARAMS)
        reg = np.einsum("kj,kjap->kap", d.w, z)
        dnu = d.dnu
        reg[:, 0, 0] += dnu[:, 0]
        reg[:, 1, 1] += dnu[:, 1]
        reg[:, 1, 2] += dnu[:, 2]
        reg[:, 2, 3] += dnu[:, 1]
        reg[:, 2, 4] += dnu[:, 2]
        onehot = d.onehot  # (k, h+1, B)
        force = reg @ p - np.einsum("kj,kjb,bc->kc", d.w, onehot, v["bias"])
        force = force - np.einsum("kac,ac->ka", d.drift_int, v["drift"].reshape(3, 2))
        if d.wind_reg is not None:
            force = force - np.einsum("kj,kjc->kc", d.w, d.wind_reg[idx]) * v["wind"]
        force[:, 0] -= d.int_tau[:, 0]
        force[:, 2] -= d.int_tau[:, 1]
        # d(D(nu_r) nu_r)/d(current): -D'(u_r) du_c/dc (surge), -D'(v_r) dv_c/dc (sway)
        slope_u = p[5] + 2.0 * p[8] * np.abs(ur) + 3.0 * p[11] * ur * ur
        slope_v = p[6] + 2.0 * p[9] * np.abs(vr) + 3.0 * p[12] * vr * vr
        c, sn = np.cos(psi), np.sin(psi)
        dfc = np.zeros((*u.shape, 3, 2))
        dfc[..., 0, 0], dfc[..., 0, 1] = -slope_u * c, -slope_u * sn
        dfc[..., 1, 0], dfc[..., 1, 1] = slope_v * sn, -slope_v * c
        d_current = np.einsum("kj,kjb,kjac->kabc", d.w, onehot, dfc)
        return force, reg, d_current

    def equation_residuals(self, v: dict[str, np.ndarray]) -> np.ndarray:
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
        rows_r: list[np.ndarray] = [(force / sigma).reshape(-1)]
        jac_eq = np.zeros((k, 3, self.size))
        jac_eq[..., :nf] = reg[..., self.free]
        if self.with_wind and d.wind_reg is not None:
            integ = np.einsum("kj,kjc->kc", d.w, d.wind_reg[d.idx])
            for a in range(3):
                jac_eq[:, a, k_wind + a] = -integ[:, a]
        jac_eq[..., k_cur:k_bias] = d_current.reshape(k, 3, 2 * b)
        occupancy = np.einsum("kj,kjb->kb", d.w, d.onehot)
        k_drift = k_bias + 3 * b
        drift_cols = k_drift + np.cumsum(self.drift_free) - 1  # the unknown of each free harmonic
        for a in range(3):
            jac_eq[:, a, k_bias + a : k_bias + 3 * b : 3] = -occupancy
            for c in range(2):
                if self.drift_free[2 * a + c]:
                    jac_eq[:, a, drift_cols[2 * a + c]] = -d.drift_int[:, a, c]
        rows_j: list[np.ndarray] = [(jac_eq / sigma[None, :, None]).reshape(3 * k, self.size)]
        if d.log_current is not None:
            c, sn = np.cos(d.psi[d.idx]), np.sin(d.psi[d.idx])
            share = d.onehot / d.idx.shape[1]  # (k, h+1, B)
            du = np.stack([np.einsum("kj,kjb->kb", c, share), np.einsum("kj,kjb->kb", sn, share)], axis=-1)
            dv = np.stack([np.einsum("kj,kjb->kb", -sn, share), np.einsum("kj,kjb->kb", c, share)], axis=-1)
            cur = v["current"]
            model = np.stack([np.einsum("kbc,bc->k", du, cur), np.einsum("kbc,bc->k", dv, cur)], axis=1)
            scale = self.est.log_std_mps / math.sqrt(d.idx.shape[1])
            jl = np.zeros((k, 2, self.size))
            jl[:, 0, k_cur:k_bias] = du.reshape(k, 2 * b)
            jl[:, 1, k_cur:k_bias] = dv.reshape(k, 2 * b)
            ok = np.isfinite(d.log_current)
            rows_r.append(((model - d.log_current) / scale)[ok])
            rows_j.append((jl / scale)[ok])
        env = np.concatenate([v["current"], v["bias"]], axis=1)
        rows_r.append((np.diff(env, axis=0) / self.walk).reshape(-1))
        jw = np.zeros((b - 1, 5, self.size))
        for comp in range(5):
            col = k_cur + comp if comp < 2 else k_bias + comp - 2
            stride = 2 if comp < 2 else 3
            for blk in range(b - 1):
                jw[blk, comp, col + stride * (blk + 1)] = 1.0 / self.walk[comp]
                jw[blk, comp, col + stride * blk] = -1.0 / self.walk[comp]
        rows_j.append(jw.reshape(-1, self.size))
        x = np.concatenate([v["hull"], v["wind"], v["current"][0], v["bias"][0], v["drift"]])
        rows_r.append(np.linalg.solve(self.chol, x - self.mean))
        dx = np.zeros((N_POSTERIOR, self.size))
        dx[np.flatnonzero(self.free), np.arange(nf)] = 1.0
        if self.with_wind:
            dx[_WIND, k_wind : k_wind + 3] = np.eye(3)
        dx[_CURRENT, k_cur : k_cur + 2] = np.eye(2)
        dx[_BIAS, k_bias : k_bias + 3] = np.eye(3)
        dx[np.arange(N_PARAMS + 8, N_POSTERIOR)[self.drift_free], drift_cols[self.drift_free]] = 1.0
        rows_j.append(np.linalg.solve(self.chol, dx))
        return np.concatenate(rows_r), np.concatenate(rows_j) * self.scale[None, :]

    def residuals(self, z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """All residuals, whitened: equation error, speed log, random walks, arrival cost."""
        return self._evaluate(z, sigma)[0]

    def jacobian(self, z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """The Jacobian of :meth:`residuals` in ``z``."""
        return self._evaluate(z, sigma)[1]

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
        """The optimum from ``z0`` and the whitened Jacobian there."""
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
        mean = np.concatenate([v["hull"], v["wind"], v["current"][-1], v["bias"][-1], v["drift"]])
        cov = 0.5 * (cov + cov.T)  # (symmetric to the last digit: stored as its upper triangle)
        posterior = SeaPosterior(mean, cov, float(window.t_s[-1]))
        hull = admissible(v["hull"], self.est.prior)
        std = np.sqrt(np.maximum(np.diag(cov)[:N_PARAMS], 0.0))
        identified = self.free & (std < self.est.identified_ratio * self.est.hull_prior_std())
        wind = latest_wind(self.data.winds, window.t_s)
        environment = Environment(
            current_ne_mps=(float(v["current"][-1, 0]), float(v["current"][-1, 1])),
            current_std_mps=float(np.sqrt(max(float(np.mean(np.diag(cov)[_CURRENT])), 0.0))),
            wind_coefficients=self.est.coefficients.with_vector(np.maximum(v["wind"], 0.0)),
            bias_force=(float(v["bias"][-1, 0]), float(v["bias"][-1, 1]), float(v["bias"][-1, 2])),
            wind_speed_mps=wind[0],
            wind_from_rad=wind[1],
            wave_drift=tuple(float(h) for h in v["drift"]),
        )
        track = EnvironmentTrack(float(window.t_s[0]), self.est.block_s, v["current"].copy(), v["bias"].copy())
        return SeaEstimate(hull, std, identified, environment=environment, posterior=posterior, track=track)


def _median_wind(winds: np.ndarray | None) -> float:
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
