"""The reward of eq. (12)-(16), term by term, with its constants in one config.

r(t) = r_path + r_solver_error + r_goal_reached + r_goal_passed, where
  r_path         = (u / u_des) * (1 + cos psi_err) / 2 * 1 / (|cte| + 1)        (12)
  r_solver_error = lambda1 / ((t / t_max)^2 + gamma1)   if the NMPC solve failed (13)
  r_goal_reached = lambda2 / (cte^2 + gamma2)           per waypoint reached     (14)
  r_goal_passed  = lambda3 * cte^2                      per waypoint passed      (15)
The paper gives the signs (lambda1 << 0, lambda2 > 0, lambda3 < 0) but not the values; ours are
in :class:`RewardConfig`. ``fidelity_weight`` adds a term that is not in the paper (0 = off):
minus the mean squared normalised one-step prediction residual of the controller's model, for
identification agents that observe those residuals.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

from twin_core.guidance import WaypointEvent
from twin_core.simulation import StepInfo
from twin_core.vessel import wrap_angle


@dataclass(frozen=True)
class RewardConfig:
    #: solver-error penalty scale (eq. 13): -10 / (0 + 0.1) = -100 for a failure at t = 0,
    #: -9.1 at t = t_max; the early failures, which end the useful part of an episode, cost most.
    lambda1: float = -10.0
    gamma1: float = 0.1
    #: waypoint bonus (eq. 14): 10 for a waypoint reached dead on the line, 5 at 1 m, 0.1 at 10 m.
    lambda2: float = 10.0
    gamma2: float = 1.0
    #: waypoint-missed penalty (eq. 15): -0.5 cte^2, i.e. -50 for a waypoint passed 10 m off.
    lambda3: float = -0.5
    #: identification extension (not in the paper): weight of the prediction-residual term.
    fidelity_weight: float = 0.0

    def __post_init__(self) -> None:
        if not self.lambda1 < 0.0:
            raise ValueError(f"lambda1 must be negative (eq. 13 punishes solver errors), got {self.lambda1}")
        if not self.lambda2 > 0.0:
            raise ValueError(f"lambda2 must be positive, got {self.lambda2}")
        if not self.lambda3 < 0.0:
            raise ValueError(f"lambda3 must be negative, got {self.lambda3}")
        if not (self.gamma1 > 0.0 and self.gamma2 > 0.0):
            raise ValueError("gamma1 and gamma2 must be positive (they avoid a division by zero)")
        if self.fidelity_weight < 0.0:
            raise ValueError(f"fidelity_weight must be >= 0, got {self.fidelity_weight}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def path_reward(u_mps: float, u_des_mps: float, heading_err_rad: float, cte_m: float) -> float:
    """Eq. (12): speed term x heading term x CTE term."""
    speed = u_mps / u_des_mps if abs(u_des_mps) > 1e-9 else 0.0
    return speed * (1.0 + math.cos(heading_err_rad)) / 2.0 * (1.0 / (abs(cte_m) + 1.0))


def solver_error_reward(t_s: float, t_max_s: float, cfg: RewardConfig) -> float:
    """Eq. (13), for a step whose solve failed."""
    return cfg.lambda1 / ((t_s / t_max_s) ** 2 + cfg.gamma1)


def goal_reached_reward(cte_m: float, cfg: RewardConfig) -> float:
    """Eq. (14), for a waypoint reached with cross-track error ``cte_m``."""
    return cfg.lambda2 / (cte_m**2 + cfg.gamma2)


def goal_passed_reward(cte_m: float, cfg: RewardConfig) -> float:
    """Eq. (15), for a waypoint passed (not reached) with cross-track error ``cte_m``."""
    return cfg.lambda3 * cte_m**2


def step_reward(
    *,
    t_s: float,
    t_max_s: float,
    u_mps: float,
    u_des_mps: float,
    heading_err_rad: float,
    cte_m: float,
    solver_failed: bool,
    events: Iterable[WaypointEvent],
    cfg: RewardConfig,
    residual_sq: float = 0.0,
) -> dict[str, Any]:
    """Eq. (16) with its terms: ``{"total", "path", "solver_error", "goal_reached", "goal_passed", "fidelity"}``."""
    terms = {
        "path": path_reward(u_mps, u_des_mps, heading_err_rad, cte_m),
        "solver_error": solver_error_reward(t_s, t_max_s, cfg) if solver_failed else 0.0,
        "goal_reached": 0.0,
        "goal_passed": 0.0,
        "fidelity": -cfg.fidelity_weight * residual_sq,
    }
    for ev in events:
        if ev.kind == "reached":
            terms["goal_reached"] += goal_reached_reward(ev.cte_m, cfg)
        else:
            terms["goal_passed"] += goal_passed_reward(ev.cte_m, cfg)
    terms["total"] = sum(terms.values())
    return terms


def reward_for_step(info: StepInfo, t_max_s: float, cfg: RewardConfig, residual_sq: float = 0.0) -> dict[str, Any]:
    """Eq. (16) for one closed-loop step (state, references and events after the step)."""
    g, x = info.guidance, info.state
    terms = step_reward(
        t_s=info.t_s,
        t_max_s=t_max_s,
        u_mps=float(x[3]),
        u_des_mps=g.u_des_mps,
        heading_err_rad=wrap_angle(g.psi_des_rad - float(x[2])),
        cte_m=g.cte_m,
        solver_failed=not info.solution.success,
        events=info.events,
        cfg=cfg,
        residual_sq=residual_sq,
    )
    if not math.isfinite(terms["total"]):  # a diverged state: the worst solver-error penalty
        terms["total"] = cfg.lambda1 / cfg.gamma1
    return terms
