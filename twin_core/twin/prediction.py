"""The twin's predicted trajectory: the NMPC run on the twin's model in the twin's environment
from a measured state.

The body force on top of the model (the NMPC's ``d``), one rule: while the revision's environment
is not calm (it has a current, a known wind, a nonzero bias or a wave drift), its ``bias_force`` is
the residual force the joint estimator fitted beside the current, the wind and the drift, so ``d`` = the bias and the
observer's ``disturbance_estimate`` is not added (it estimates the same residual, on top of a model
with neither current nor wind: adding both would count it twice). In a calm environment (nothing
estimated yet, or an estimate of none) ``d`` = the observer's ``disturbance_estimate``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from twin_core.arrays import Vector
from twin_core.colav import ObstacleField, TargetShip
from twin_core.environment import Environment, EnvironmentBatch
from twin_core.guidance import LOSGuidance, Route, nearest_leg
from twin_core.nmpc import NMPC
from twin_core.twin.state import TwinRevision
from twin_core.vessel import step_many
from twin_core.whatif import MAX_SUBSTEP_S

#: what drives a predicted trajectory (never the vessel's own inputs, which it may not report): the
#: route with LOS guidance, or holding the start state's heading and speed
InputModel = Literal["route", "hold"]
INPUT_MODELS: dict[InputModel, str] = {
    "route": "the NMPC on the twin's model following the route (LOS guidance)",
    "hold": "the NMPC on the twin's model holding the heading and speed of the start state",
}


@dataclass
class Prediction:
    """States (N+1, 6) at times ``t_s`` (N+1,) under inputs (N, 2), and how the solves went."""

    t_s: np.ndarray  # (N+1,)
    states: np.ndarray  # (N+1, 6)
    inputs: np.ndarray  # (N, 2)
    solver_status: str
    solver_failures: int
    solves: int
    #: solves the first solver failed and the retry solver solved again (NMPCConfig.retry)
    solver_retries: int = 0
    #: what drove it: a key of :data:`INPUT_MODELS`
    input_model: InputModel = "hold"

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t_s.tolist(),
            "states": self.states.tolist(),
            "inputs": self.inputs.tolist(),
            "solver_status": self.solver_status,
            "solver_failures": self.solver_failures,
            "solver_retries": self.solver_retries,
            "input_model": INPUT_MODELS[self.input_model],
        }


def is_calm(environment: Environment) -> bool:
    """No current, no known wind, no bias and no wave drift: the environment adds nothing to the model."""
    return (
        not environment.has_wind
        and not any(environment.current_ne_mps)
        and not any(environment.bias_force)
        and not any(environment.wave_drift)
    )


def model_disturbance(revision: TwinRevision) -> np.ndarray:
    """The body force [X, Y, N] the prediction adds to the model in the revision's environment
    (the module's rule): the environment's bias unless it is calm, else the observer's estimate."""
    if is_calm(revision.environment):
        return np.asarray(revision.disturbance_estimate, float).reshape(3)
    return np.asarray(revision.environment.bias_force, float).reshape(3)


def predict(
    nmpc: NMPC,
    revision: TwinRevision,
    state: Vector,
    t_s: float,
    route: Route | None,
    horizon: int,
    targets: Sequence[TargetShip] = (),
) -> Prediction:
    """The NMPC's predicted trajectory from ``state`` with the twin's model, weights and
    environment (the body force on top: :func:`model_disturbance`). ``horizon`` steps of the NMPC's
    dt: up to its own horizon this is the solution's plan; beyond it, the receding-horizon loop run
    on the twin model in the same environment, each applied input held for dt (the equations of
    :func:`twin_core.whatif.simulate`: ``step_many`` with the environment at every RK4 stage).
    References from LOS guidance on the route, resumed at the nearest leg; without a route, hold the
    current heading and speed. ``targets`` (other ships at ``t_s``, moving at constant velocity) are
    the APF obstacles of every solve, as in the closed loop of twin_core.simulation."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    x = np.asarray(state, float).reshape(6).copy()
    dt = nmpc.config.dt_s
    nmpc.reset()
    nmpc.set_model(revision.params)
    nmpc.set_weights(revision.weights)
    nmpc.set_environment(revision.environment)
    d = model_disturbance(revision)
    nmpc.set_disturbance(d)
    obstacles = ObstacleField(targets=list(targets))
    slots = nmpc.config.max_obstacles
    nmpc.set_obstacles(obstacles.slots(x, slots))
    guidance = None
    if route is not None:
        guidance = LOSGuidance(route)
        guidance.leg_index = nearest_leg(route, x[:2])
    hold = (float(x[2]), float(x[3]))

    def refs(xk: np.ndarray) -> tuple[float, float]:
        if guidance is None:
            return hold
        g = guidance.update(xk, dt)
        return g.psi_des_rad, g.u_des_mps

    first = nmpc.solve(x, *refs(x))
    failures, solves, retries = int(not first.success), 1, int(first.retried)
    n_plan = nmpc.config.horizon
    if horizon <= n_plan:
        states, inputs = first.states[: horizon + 1], first.inputs[:horizon]
    else:
        trajectory, applied = [x.copy()], []
        sol = first
        # the what-if's equations: the environment (its bias included) at every RK4 stage, plus
        # the observer's estimate where the environment is calm (then it has no bias)
        batch = EnvironmentBatch.of(revision.environment, 1)
        d_extra = d.reshape(1, 3) if is_calm(revision.environment) else None
        substeps = max(int(np.ceil(dt / MAX_SUBSTEP_S - 1e-9)), 1)
        for k in range(horizon):
            if k > 0:
                nmpc.set_obstacles(obstacles.slots(x, slots))
                sol = nmpc.solve(x, *refs(x))
                solves += 1
                failures += int(not sol.success)
                retries += int(sol.retried)
            tau = sol.tau
            x = step_many(
                revision.params, x.reshape(1, 6), np.reshape(tau, (1, 2)), np.array([dt]), d_extra, substeps, batch
            )[0]
            obstacles.advance(dt)
            trajectory.append(x.copy())
            applied.append(np.asarray(tau, float))
        states, inputs = np.array(trajectory), np.array(applied)
    t = t_s + dt * np.arange(len(states))
    status = first.status if first.success else f"failed: {first.status}"
    model: InputModel = "hold" if route is None else "route"
    return Prediction(t, np.asarray(states), np.asarray(inputs), status, failures, solves, retries, model)
