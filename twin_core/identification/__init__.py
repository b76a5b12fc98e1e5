"""Model-parameter estimators behind one interface, and the twin-fidelity measures.

``Estimator.update(window) -> Estimate`` (parameters + per-parameter standard deviation; one that
needs the route, ``RouteEstimator.update(window, route)``):

* :class:`~twin_core.identification.least_squares.LeastSquaresEstimator`: eq. (4) with a prior
  around the stale model, refined by output error;
* :class:`twin_core.rl.policy.DRLEstimator`: a PPO policy trained in ``model`` mode, run over the
  window as it runs in the loop or correcting least squares' fit of it (it lives with the other
  policies, so that nothing here imports the learning code).

:mod:`~twin_core.identification.fidelity`: how well a model predicts the vessel (the twin's 30 s
open-loop error), and the comparisons of an estimate with the truth.
"""

from twin_core.identification.estimate import Estimate, Estimator
from twin_core.identification.fidelity import (
    damping_force_error,
    episode_telemetry,
    open_loop_error,
    open_loop_errors,
    relative_errors,
    replay,
    smooth_states,
)
from twin_core.identification.least_squares import LeastSquaresEstimator

__all__ = [
    "Estimate",
    "Estimator",
    "LeastSquaresEstimator",
    "damping_force_error",
    "episode_telemetry",
    "open_loop_error",
    "open_loop_errors",
    "relative_errors",
    "replay",
    "smooth_states",
]
