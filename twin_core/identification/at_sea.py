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
benchmark's vessel, 10 Hz, light and heavy presets): see docs/twin-at-sea.md, "Why this estimator".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from twin_core.environment import WindCoefficients, measured_true_wind, wave_drift_regressors
from twin_core.identification.least_squares import ZERO_PRIOR_STD, LeastSquaresEstimator
from twin_core.identification.sea_estimate import (
    N_POSTERIOR,
    POSTERIOR_BIAS,
    POSTERIOR_CURRENT,
    SeaEstimate,
    SeaPosterior,
)
from twin_core.identification.sea_problem import (
    SeaData,
    SeaProblem,
    correlated_scale,
    damping_force_std,
    relative_velocities,
)
from twin_core.identification.wave_filter import WAVE_CUTOFF_HZ, lowpass
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import N_PARAMS, VesselParams

#: the wind coefficients' prior std at the least (a coefficient's prior is relative to its value)
MIN_COEFFICIENT_STD = 0.02


@dataclass
class SeaEstimator:
    """See the module docstring. ``prior``/``prior_rel_std``: the hull's prior without a posterior;
    ``coefficients``: the wind coefficients' prior (and the areas)."""

    prior: VesselParams = field(default_factory=VesselParams.telemetron)
    prior_rel_std: float = 0.5
    #: a hull's mass and inertia are known far better than its damping (its displacement, its
    #: registered model); at sea, where the closed loop's answer to the waves correlates the
    #: accelerations with the inputs, a looser prior lets the fit drive them to their bounds
    mass_prior_rel_std: float = 0.2
    #: fit the masses too (False: held where the arrival cost has them). At sea the heading and
    #: speed loops answer the waves, so the accelerations correlate with the inputs' noise, which can
    #: drive an equation-error fit of the masses to their bounds (docs/design-notes.md)
    fit_masses: bool = True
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
    forgetting_s: float = 450.0
    interval_s: float = 2.0
    #: the low-pass of every signal in the equation error (Hz): below the waves' encounter band
    filter_cutoff_hz: float = WAVE_CUTOFF_HZ
    #: a window shorter than this after the posterior's end: the whole window is used instead
    min_new_s: float = 30.0
    #: the wind coefficients are fitted only in a window whose measured true wind is this strong
    #: (its median); in lighter air the wind's share of the air force (2 u V + V^2 in q-units) is
    #: within the sensors' noise and a fit drives the coefficients to their bounds (docs/design-notes.md):
    #: they stay where the arrival cost has them, and the force is applied with them
    min_wind_mps: float = 2.0
    log_std_mps: float = 0.05
    #: a parameter counts as determined when its posterior std is below this fraction of the prior's
    identified_ratio: float = 0.2
    #: per solve (the problem is nearly linear: Gauss-Newton needs a few; a cap bounds the worst case)
    max_evaluations: int = 30

    # --- the prior: the arrival cost, or the stated prior -------------------------------------
    def hull_prior_std(self) -> np.ndarray:
        """The stated prior's std of the 14 hull parameters (``prior_rel_std`` of each value, the
        masses m11, m22, m33 ``mass_prior_rel_std`` of theirs)."""
        p = self.prior.to_vector()
        rel = np.full(N_PARAMS, self.prior_rel_std)
        rel[[0, 1, 4]] = self.mass_prior_rel_std
        return np.asarray(np.where(p == 0.0, np.maximum(ZERO_PRIOR_STD, 1e-6), np.abs(p) * rel))

    def arrival(self, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of [hull, wind, current, bias] for the window from ``t0_s`` to
        ``t1_s``: the posterior's covariance grown by the forgetting over the time since it (to the
        window's end: old data weigh less against each new window's), and the environment's by its
        random walk from the posterior to the window's start."""
        if self.posterior is not None:
            cov = self.posterior.cov * math.exp(max(t1_s - self.posterior.t_s, 0.0) / self.forgetting_s)
            gap = max(t0_s - self.posterior.t_s, 0.0)
            walk = np.zeros(N_POSTERIOR)
            walk[POSTERIOR_CURRENT] = self.current_walk_mps**2 * gap
            walk[POSTERIOR_BIAS] = np.asarray(self.bias_walk) ** 2 * gap
            return self.posterior.mean.copy(), cov + np.diag(walk)
        mean = np.concatenate([self.prior.to_vector(), self.coefficients.vector(), np.zeros(5 + 6)])
        std = np.concatenate(
            [
                self.hull_prior_std(),
                # (a coefficient fitted to 0 keeps a prior that can move it again)
                np.maximum(np.abs(self.coefficients.vector()) * self.coefficient_rel_std, MIN_COEFFICIENT_STD),
                np.full(2, self.current_prior_std_mps),
                np.asarray(self.bias_prior_std),
                np.full(6, self.drift_prior_std),
            ]
        )
        return mean, np.diag(std**2)

    @property
    def edge_s(self) -> float:
        """How long the low-pass's start and end transients last (s): the zero-phase filter is not
        time-invariant there, so the filtered equation does not hold; no interval is fitted there."""
        return 1.5 / self.filter_cutoff_hz if self.filter_cutoff_hz > 0.0 else 0.0

    def span(self, window: TelemetryWindow) -> tuple[float, float]:
        """The vessel times (from, to) the fit uses of ``window``: after the posterior (without
        one: from the window's start) to the window's end, each ``edge_s`` in from the window's
        ends; at least ``min_new_s`` (then some data count twice, which the forgetting tolerates).
        A window too short for the edges is used whole."""
        t0, t1 = float(window.t_s[0]), float(window.t_s[-1])
        edge = self.edge_s if t1 - t0 >= 2.0 * self.edge_s + 2.0 * self.interval_s else 0.0
        end = t1 - edge
        start = t0 + edge if self.posterior is None else max(self.posterior.t_s, t0 + edge)
        if end - start < self.min_new_s:
            start = max(end - self.min_new_s, t0 + edge)
        return start, end

    def new_data(self, window: TelemetryWindow) -> TelemetryWindow:
        """The part of ``window`` the fit reads: its :meth:`span` and the ``edge_s`` before it,
        the filter's run-in."""
        start, _ = self.span(window)
        i = int(np.searchsorted(window.t_s, start - self.edge_s - 1e-9))
        return window.slice(max(min(i, window.t_s.size - 2), 0))

    # --- the data --------------------------------------------------------------------------
    def _data(self, window: TelemetryWindow, t_from: float, t_to: float) -> SeaData:
        t = window.t_s
        n = t.size
        h = max(int(round(self.interval_s * window.rate_hz)), 1)
        first = int(np.searchsorted(t, t_from - 1e-9))
        starts = np.arange(first, n - h, h)
        starts = starts[t[starts + h] <= t_to + 1e-9]
        if starts.size == 0:
            raise ValueError(f"window too short for one {self.interval_s} s interval")
        raw = [window.states[:, 3:], window.inputs]
        if window.has_anemometer:
            speed, angle = window.sensor("wind_speed_mps"), window.sensor("wind_angle_rad")
            st = window.states
            raw.append(self.coefficients.regressors_apparent(speed, angle, st[:, 3], st[:, 4]))
        # one filter for every signal of the equation (velocities, inputs, wind regressors), below
        # the waves' encounter band: the filtered equation holds for its linear terms, and the
        # first-order wave motion (which no term models) is gone before the fit
        filtered = lowpass(np.concatenate(raw, axis=1), window.rate_hz, self.filter_cutoff_hz)
        nu = filtered[:, :3]
        tau = filtered[:, 3:5]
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
        t_from, t_to = float(t[starts[0]]), float(t[starts[-1] + h])
        block = np.maximum(np.floor((t - t_from) / self.block_s).astype(int), 0)
        n_blocks = int(block[starts[-1] + h]) + 1
        block = np.minimum(block, n_blocks - 1)
        psi = window.states[:, 2]
        drift = lowpass(
            np.asarray(wave_drift_regressors(psi), float).reshape(6, n).T, window.rate_hz, self.filter_cutoff_hz
        )
        return SeaData(
            idx=idx,
            w=w,
            dnu=nu[idx[:, -1]] - nu[idx[:, 0]],
            int_tau=np.einsum("kj,kjc->kc", w, tau[idx]),  # the filtered inputs, as the velocities
            log_current=log,
            nu=window.states[:, 3:],
            psi=psi,
            wind_reg=filtered[:, 5:8] if window.has_anemometer else None,
            winds=measured_true_wind(window),
            drift_int=np.einsum("kj,kjac->kac", w, drift.reshape(n, 3, 2)[idx]),
            block=block,
            n_blocks=n_blocks,
            t_from_s=t_from,
            t_to_s=t_to,
            rate_hz=window.rate_hz,
            cutoff_hz=self.filter_cutoff_hz,
        )

    # --- the fit ---------------------------------------------------------------------------
    def update(self, window: TelemetryWindow) -> SeaEstimate:
        """The joint estimate from the new part of ``window`` (see :meth:`new_data`)."""
        t_from, t_to = self.span(window)
        window = self.new_data(window)
        data = self._data(window, t_from, t_to)
        arrival = self.arrival(data.t_from_s, data.t_to_s)
        free = LeastSquaresEstimator(prior=self.prior).excited(window)
        if not self.fit_masses:
            free[:5] = False
        problem = SeaProblem(self, data, free, *arrival)
        sigma = np.ones(3)
        z = np.zeros(problem.size)
        for _ in range(2):  # the noise scales per axis and the robust weights from a fit, then the fit
            z, jac = problem.solve(z, sigma)
            v = problem.values(z)
            floor = 1e-6 * (1.0 + np.abs(data.int_tau).mean())
            sigma = np.maximum(correlated_scale(problem.equation_residuals(v).reshape(-1, 3)), floor)
            log = problem.log_residuals(v)
            if log is not None:
                problem.log_sigma = np.maximum(correlated_scale(log), problem.log_sigma_floor)
            problem.reweight(z, sigma)
        z, jac = problem.solve(z, sigma)
        result = problem.estimate(z, jac, window)
        # the posterior carries every excited parameter on; the proposal moves only what it
        # determines (:meth:`_determined`: at one speed, extra damping and a steady force are the
        # same thing), the others stay where the arrival cost has them, and the environment is
        # fitted again with them held
        determined = self._determined(result, data, free)
        if np.array_equal(determined, free):
            return dataclasses.replace(result, identified=determined)
        held = SeaProblem(self, data, determined, *arrival)
        held.log_sigma, held.weights_eq, held.weights_log = problem.log_sigma, problem.weights_eq, problem.weights_log
        z, jac = held.solve(np.zeros(held.size), sigma)
        proposal = held.estimate(z, jac, window)
        # (the proposal's own std: the held parameters' is the arrival's, where they are held)
        return dataclasses.replace(proposal, identified=determined, posterior=result.posterior)

    def _determined(self, result: SeaEstimate, data: SeaData, free: np.ndarray) -> np.ndarray:
        """Which free parameters the window determines: a mass when its posterior std is below
        ``identified_ratio`` of the stated prior's; an axis's damping (all its free coefficients
        together: linear, quadratic and cubic terms are nearly collinear over one window's speeds,
        their sum is what the data measure) when the std of the damping force along the window's
        velocities is below ``identified_ratio`` of the stated prior's."""
        assert result.posterior is not None
        cov = result.posterior.cov[:N_PARAMS, :N_PARAMS]
        prior = np.diag(self.hull_prior_std() ** 2)
        determined = free & (np.sqrt(np.maximum(np.diag(cov), 0.0)) < self.identified_ratio * self.hull_prior_std())
        determined[5:] = False
        assert result.track is not None
        nu_r = relative_velocities(data, result.track.current_ne_mps)
        post = damping_force_std(cov, nu_r)
        stated = damping_force_std(prior, nu_r)
        for axis in range(3):
            cols = np.array([5 + axis, 8 + axis, 11 + axis])
            if post[axis] < self.identified_ratio * stated[axis]:
                determined[cols] = free[cols]
        return determined
