"""What a joint hull + environment estimation at sea gives: the hull estimate with the environment
at the window's end and along it (:class:`SeaEstimate`), and the posterior that the next window's
arrival cost starts from (:class:`SeaPosterior`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core.environment import Environment, EnvironmentTrack
from twin_core.identification.estimate import Estimate
from twin_core.vessel import N_PARAMS

#: the posterior's layout: 14 hull parameters, 3 wind coefficients, current (north, east), bias
#: (X, Y, N), the mean wave drift's 6 heading harmonics (:func:`~twin_core.environment.wave_drift_force`)
N_POSTERIOR = N_PARAMS + 3 + 2 + 3 + 6
POSTERIOR_WIND = slice(N_PARAMS, N_PARAMS + 3)
POSTERIOR_CURRENT = slice(N_PARAMS + 3, N_PARAMS + 5)
POSTERIOR_BIAS = slice(N_PARAMS + 5, N_PARAMS + 8)
POSTERIOR_DRIFT = slice(N_PARAMS + 8, N_POSTERIOR)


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
    #: speed-log residuals beyond ROBUST_SCALE sigmas in the window (a spiking log), down-weighted
    outliers: int = 0
