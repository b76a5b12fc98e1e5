"""Fixed NMPC tunings by name: the controllers that run without a policy.

One registry (:data:`TUNINGS`) of named weights, and weights read from a JSON file
(``{"Q": [6], "R": [2], "W": [6]}``); ``asv-twin evaluate`` and ``asv-twin train --weights-centre``
take either:

* ``baseline``: the manual tuning of this project (:meth:`NMPCWeights.baseline`): a heading
  weight 8, surge 1, yaw rate 40, small input weights 0.05 / 0.5, slack weights 2 / 0.5 / 10,
  found by a sweep over seeded scenarios;
* ``naive``: the first guess of an engineer who has not tuned this vessel yet (:func:`naive`),
  the role of the paper's poorly tuned manual baseline in its Table 1;
* ``mid``: the centre of the action space of the weights policy (``models/weights.zip``, the
  default :class:`~twin_core.rl.actions.WeightBounds`): what that policy's zero action gives, the
  start its training explored around.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from twin_core.nmpc import NMPCWeights
from twin_core.rl.actions import WeightBounds
from twin_core.rl.reward import reward_for_step
from twin_core.simulation import ClosedLoop
from twin_core.vessel import VesselParams

if TYPE_CHECKING:
    from twin_core.nmpc import NMPC
    from twin_core.rl.env import EnvConfig
    from twin_core.scenarios import Scenario
    from twin_core.simulation import Episode


def naive() -> NMPCWeights:
    """Unit weights on every term: Q = I, R = I, W = I (eq. 10).

    The textbook start of an MPC tuning before any experiment: every error and every input
    counts alike. The inputs of our OCP are normalised (full thrust and full yaw moment are 1)
    while the errors are in SI units, so the guess reads as "a heading error of 1 rad costs as
    much as full thrust" -- plausible on paper, and nothing in it was chosen by running the vessel.

    It breaks the exact-Hessian SQP (its solves fail, not its closed loop), the paper's early-training
    solver errors; how: docs/design-notes.md (twin_core.rl.tunings), ``benchmarks/naive_solvers.py``."""
    return NMPCWeights(Q=(1.0,) * 6, R=(1.0, 1.0), W=(1.0,) * 6)


def mid() -> NMPCWeights:
    """The centre of the weights policy's action space (its zero action)."""
    return WeightBounds().centre()


#: the named tunings, by name
TUNINGS: dict[str, Callable[[], NMPCWeights]] = {"baseline": NMPCWeights.baseline, "naive": naive, "mid": mid}


def weights_from_json(text: str, source: str) -> NMPCWeights:
    """Weights from a JSON object ``{"Q": [6], "R": [2], "W": [6]}``; ValueError naming ``source``
    and what is wrong."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source}: not a JSON object ({exc})") from exc
    try:
        return NMPCWeights(Q=data["Q"], R=data["R"], W=data["W"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{source}: need Q (6), R (2), W (6) non-negative numbers: {exc!s}") from exc


def is_weights_file(name: str) -> bool:
    return name.lower().endswith(".json")


def is_tuning(name: str) -> bool:
    """Does ``name`` name fixed weights (a registry name or a ``.json`` file)?"""
    return name in TUNINGS or is_weights_file(name)


def tuning(name: str) -> NMPCWeights:
    """The weights named ``name``: a :data:`TUNINGS` name or a JSON file (FileNotFoundError when it
    does not exist, ValueError when it is not weights or the name is unknown)."""
    if name in TUNINGS:
        return TUNINGS[name]()
    if is_weights_file(name):
        path = Path(name)
        if not path.is_file():
            raise FileNotFoundError(f"weights file {name} does not exist")
        return weights_from_json(path.read_text(), name)
    raise ValueError(f"unknown tuning {name!r}: one of {', '.join(TUNINGS)} or a .json weights file")


def fixed_episode(scenario: Scenario, controller: str, cfg: EnvConfig, nmpc: NMPC) -> Episode:
    """An episode of a fixed controller: its tuning (``true-model``: the baseline's) with the stale
    nominal model, or with the true vessel's for ``true-model``."""
    model = scenario.true_params if controller == "true-model" else VesselParams.telemetron()
    weights = NMPCWeights.baseline() if controller == "true-model" else tuning(controller)
    loop = ClosedLoop(scenario, model, weights, cfg.simulation_config(), nmpc)
    total = 0.0
    while not loop.done:
        total += reward_for_step(loop.step(), scenario.t_max_s, cfg.reward)["total"]
    return loop.episode(total_reward=total)
