"""Action mappings: NMPC weights by eq. (17)-(19), model parameters by eq. (26)-(27).

Weights: ``w = lb + a * (ub - lb)`` per entry, ``a`` in [0, 1]. Only the diagonal entries that
act in the OCP are actions: the state error of eq. (9) is identically zero in x, y and v (the
references are a heading and a surge speed, the yaw-rate reference is 0), so the entries of Q and
W on those rows change nothing and are held at their baseline. That leaves Q_psi, Q_u, Q_r,
R_tau_u, R_tau_r, W_psi, W_u, W_r: 8 actions.

Model: ``p = p_orig + alpha * a * p_orig`` per parameter, ``a`` in [-1, 1] (eq. 26-27 applied to
the entries of M and of D_l, D_q, D_c, whose Hadamard form acts entry by entry). A parameter whose
original value is 0 uses 1000 instead (the paper's "scaled by the factor 1000"), so the agent can
still move it: it then spans +-alpha * 1000. The Coriolis matrix follows from M by eq. (24) in
the dynamics, so it is not an action. Negative damping or an indefinite mass matrix is clipped
to the nearest admissible model (damping >= 0, m22 m33 - m23 m32 > 0).

The policy acts in [-1, 1] on every entry (what PPO's Gaussian expects); the environment maps a
weight action to the paper's [0, 1] by ``(a + 1) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin_core.arrays import Vector
from twin_core.nmpc import ERROR_ROWS, NMPCWeights
from twin_core.vessel import N_PARAMS, PARAM_NAMES, VesselParams

#: names of the weight actions, in action order
WEIGHT_ACTION_NAMES: tuple[str, ...] = ("Q_psi", "Q_u", "Q_r", "R_tau_u", "R_tau_r", "W_psi", "W_u", "W_r")
N_WEIGHT_ACTIONS = len(WEIGHT_ACTION_NAMES)
N_MODEL_ACTIONS = N_PARAMS
#: nominal used in eq. (26)-(27) for a parameter whose original value is 0
ZERO_NOMINAL = 1000.0


@dataclass(frozen=True)
class WeightBounds:
    """Lower and upper bounds of the 8 weight actions (eq. 17-19), around the manual baseline.

    Baseline: Q_psi 8, Q_u 1, Q_r 40, R 0.05 / 0.5, W_psi 2, W_u 0.5, W_r 10. The bounds reach
    about 25x above and 8x below it: where a sweep over seeded scenarios moved the closed-loop
    cost (docs/design-notes.md, twin_core.rl.actions).
    """

    lower: tuple[float, ...] = (1.0, 0.2, 1.0, 0.005, 0.005, 0.0, 0.0, 0.0)
    upper: tuple[float, ...] = (200.0, 5.0, 100.0, 0.5, 1.0, 50.0, 2.5, 50.0)

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != (N_WEIGHT_ACTIONS,) or hi.shape != (N_WEIGHT_ACTIONS,):
            raise ValueError(f"weight bounds need {N_WEIGHT_ACTIONS} entries ({', '.join(WEIGHT_ACTION_NAMES)})")
        if np.any(lo < 0.0) or np.any(hi < lo):
            raise ValueError("weight bounds must satisfy 0 <= lower <= upper")

    @classmethod
    def centred_on(cls, weights: NMPCWeights) -> WeightBounds:
        """Bounds whose centre (the zero action) is ``weights``' 8 action entries: [0, 2 w] each,
        the widest such range of eq. (17)-(19) (linear in the action) with non-negative weights."""
        w = weight_action_entries(weights)
        return cls(lower=(0.0,) * N_WEIGHT_ACTIONS, upper=tuple(float(x) for x in 2.0 * w))

    def centre(self) -> NMPCWeights:
        """The weights of the zero action (the middle of every range; inactive rows from the baseline)."""
        return weights_from_action(np.full(N_WEIGHT_ACTIONS, 0.5), self)


def weight_action_entries(weights: NMPCWeights) -> np.ndarray:
    """The 8 entries of ``weights`` that are actions, in :data:`WEIGHT_ACTION_NAMES` order."""
    return np.array(
        [weights.Q[row] for row in ERROR_ROWS] + list(weights.R) + [weights.W[row] for row in ERROR_ROWS], dtype=float
    )


def weights_from_action(
    a01: Vector, bounds: WeightBounds | None = None, template: NMPCWeights | None = None
) -> NMPCWeights:
    """Eq. (17)-(19): ``a01`` in [0, 1]^8 (clipped) -> NMPC weights; inactive rows from ``template``."""
    b = bounds or WeightBounds()
    a = np.clip(np.asarray(a01, dtype=float).reshape(N_WEIGHT_ACTIONS), 0.0, 1.0)
    lo, hi = np.asarray(b.lower), np.asarray(b.upper)
    w = lo + a * (hi - lo)
    base = template or NMPCWeights.baseline()
    q, wv = list(base.Q), list(base.W)
    for j, row in enumerate(ERROR_ROWS):
        q[row] = w[j]
        wv[row] = w[5 + j]
    return NMPCWeights(Q=tuple(q), R=(w[3], w[4]), W=tuple(wv))


@dataclass(frozen=True)
class ModelActionConfig:
    """Eq. (26)-(27): the original parameters and the action range coefficient alpha."""

    alpha: float = 0.25
    original: VesselParams = field(default_factory=VesselParams.telemetron)

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")

    def nominal_vector(self) -> np.ndarray:
        """The per-parameter scale of the action: the original value, or 1000 where it is 0."""
        p = self.original.to_vector()
        return np.where(p == 0.0, ZERO_NOMINAL, p)


def model_from_action(a: Vector, cfg: ModelActionConfig | None = None) -> VesselParams:
    """Eq. (26)-(27): ``a`` in [-1, 1]^14 (clipped, :data:`PARAM_NAMES` order) -> model parameters."""
    c = cfg or ModelActionConfig()
    act = np.clip(np.asarray(a, dtype=float).reshape(N_MODEL_ACTIONS), -1.0, 1.0)
    return admissible_model(c.original.to_vector() + c.alpha * act * c.nominal_vector(), c.original)


def admissible_model(vector: Vector, like: VesselParams) -> VesselParams:
    """The parameters of ``vector`` (:data:`PARAM_NAMES` order) made admissible, with ``like``'s
    actuator limits: damping >= 0, and the (v, r) block of M positive definite (its off-diagonals
    shrunk where needed)."""
    p = np.array(vector, dtype=float).reshape(N_MODEL_ACTIONS)
    p[5:] = np.maximum(p[5:], 0.0)
    det_margin = 0.5 * p[1] * p[4]
    if p[2] * p[3] > det_margin:
        s = np.sqrt(det_margin / (p[2] * p[3]))
        p[2] *= s
        p[3] *= s
    return VesselParams.from_vector(p, limits=like.limits)


def action_from_model(params: VesselParams, cfg: ModelActionConfig | None = None) -> np.ndarray:
    """Inverse of :func:`model_from_action` (unclipped): the action that gives ``params``."""
    c = cfg or ModelActionConfig()
    return np.asarray((params.to_vector() - c.original.to_vector()) / (c.alpha * c.nominal_vector()))


__all__ = [
    "N_MODEL_ACTIONS",
    "N_WEIGHT_ACTIONS",
    "PARAM_NAMES",
    "WEIGHT_ACTION_NAMES",
    "ZERO_NOMINAL",
    "ModelActionConfig",
    "WeightBounds",
    "action_from_model",
    "admissible_model",
    "model_from_action",
    "weight_action_entries",
    "weights_from_action",
]
