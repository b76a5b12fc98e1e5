"""The twin's predicted trajectory: the NMPC run on the twin's model from a measured state."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.colav import ObstacleField, TargetShip
from twin_core.guidance import LOSGuidance, Route, nearest_leg
from twin_core.nmpc import NMPC
from twin_core.twin.state import TwinRevision
from twin_core.vessel import step as vessel_step


@dataclass
class Prediction:
    """States (N+1, 6) at times ``t_s`` (N+1,) under inputs (N, 2), and how the solves went."""

    t_s: np.ndarray  # (N+1,)
    states: np.ndarray  # (N+1, 6)
    inputs: np.ndarray  # (N, 2)
    solver_status: str
    solver_failures: int
    solves: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t_s.tolist(),
            "states": self.states.tolist(),
            "inputs": self.inputs.tolist(),
            "solver_status": self.solver_status,
            "solver_failures": self.solver_failures,
        }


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
    disturbance estimate. ``horizon`` steps of the NMPC's dt: up to its own horizon this is the
    solution's plan; beyond it, the receding-horizon loop run on the twin model (one solve per step).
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
    nmpc.set_disturbance(revision.disturbance_estimate)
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
    failures, solves = int(not first.success), 1
    n_plan = nmpc.config.horizon
    if horizon <= n_plan:
        states, inputs = first.states[: horizon + 1], first.inputs[:horizon]
    else:
        trajectory, applied = [x.copy()], []
        sol = first
        for k in range(horizon):
            if k > 0:
                nmpc.set_obstacles(obstacles.slots(x, slots))
                sol = nmpc.solve(x, *refs(x))
                solves += 1
                failures += int(not sol.success)
            tau = sol.tau
            x = vessel_step(revision.params, x, tau, dt, d=revision.disturbance_estimate, substeps=4)
            obstacles.advance(dt)
            trajectory.append(x.copy())
            applied.append(np.asarray(tau, float))
        states, inputs = np.array(trajectory), np.array(applied)
    t = t_s + dt * np.arange(len(states))
    return Prediction(
        t,
        np.asarray(states),
        np.asarray(inputs),
        first.status if first.success else f"failed: {first.status}",
        failures,
        solves,
    )
