"""What-if simulation: the twin's model in its environment, from a state, under given inputs.

:func:`simulate` is the replay behind ``POST /v1/vessels/{id}/simulate``; the twin's fidelity
measure (:func:`twin_core.identification.fidelity.open_loop_errors`) steps its replays with the same
equations (:func:`twin_core.vessel.step_many` with a :class:`twin_core.environment.EnvironmentBatch`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin_core.environment import Environment, EnvironmentBatch
from twin_core.vessel import VesselParams, step_many

#: RK4 sub-steps per input (dt up to 5 s: about 1 s per sub-step at most)
MAX_SUBSTEP_S = 0.25


@dataclass(frozen=True)
class WhatIf:
    """A simulated trajectory: times (n+1,) from 0, states (n+1, 6) [x, y, psi, u, v, r] with u, v
    over ground, and the environment it was run in."""

    t_s: np.ndarray
    states: np.ndarray
    environment: Environment


def simulate(
    params: VesselParams,
    environment: Environment,
    state: np.ndarray,
    inputs: np.ndarray,
    dt_s: float,
    winds: np.ndarray | None = None,
) -> WhatIf:
    """From ``state`` (6), each input [tau_u, tau_r] held for ``dt_s``: the model ``params`` with
    the current, wind (``winds`` (n, 2) true speed and FROM direction per input, else the
    environment's, held) and bias of ``environment``. Inputs are saturated to the hull's limits."""
    inputs = np.asarray(inputs, float).reshape(-1, 2)
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    n = len(inputs)
    substeps = max(int(np.ceil(dt_s / MAX_SUBSTEP_S - 1e-9)), 1)
    x = np.asarray(state, float).reshape(1, 6)
    held = EnvironmentBatch.of(environment, 1)
    out = [x[0].copy()]
    for k in range(n):
        env = held if winds is None else EnvironmentBatch.of(environment, 1, np.asarray(winds, float)[k : k + 1])
        x = step_many(params, x, inputs[k : k + 1], np.array([dt_s]), substeps=substeps, environment=env)
        out.append(x[0].copy())
    return WhatIf(dt_s * np.arange(n + 1), np.array(out), environment)
