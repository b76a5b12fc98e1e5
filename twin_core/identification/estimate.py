"""The estimate of a vessel's model parameters, and the interface every estimator has."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from twin_core.guidance import Route
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import PARAM_NAMES, VesselParams


@dataclass
class Estimate:
    """Parameters with their per-parameter standard deviation (14, :data:`PARAM_NAMES` order)
    and which of them the data determined (True) rather than the prior (False)."""

    params: VesselParams
    std: np.ndarray
    identified: np.ndarray
    #: per axis (surge, sway, yaw) the std of the damping force D(nu_r) nu_r over its rms, along
    #: the window's velocities through the water (None: the estimator does not state it)
    force_rel_std: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: params, std and identified by parameter name."""
        return {
            "params": self.params.to_dict(),
            "std": dict(zip(PARAM_NAMES, self.std.tolist(), strict=True)),
            "identified": dict(zip(PARAM_NAMES, [bool(v) for v in self.identified], strict=True)),
        }


class Estimator(Protocol):
    """Anything that estimates the model from a telemetry window (least squares, the joint
    estimator at sea, an ``ls-correction`` DRL policy): ``update``, the one name of the role."""

    def update(self, window: TelemetryWindow) -> Estimate:
        """The estimate from ``window``; raises when it cannot make one (the caller reports it)."""
        ...


class RouteEstimator(Protocol):
    """An :class:`Estimator` that may need the route the window was sailed on (a DRL policy whose
    observation is eq. 11): :class:`twin_core.rl.policy.DRLEstimator`."""

    def update(self, window: TelemetryWindow, route: Route) -> Estimate:
        """The estimate from ``window`` (any rate) sailed along ``route`` (the vessel's route, as
        the twin's pass has it: :attr:`twin_core.twin.VesselContext.route`)."""
        ...
