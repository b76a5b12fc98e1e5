"""The closed loop: true vessel + disturbances + observer + guidance + NMPC, one episode.

Per control step k (t = k dt):
  1. the NMPC solves from the measured state x_k with the references of the guidance at x_k,
     the observer's estimate d_hat (eq. 10e) and the obstacle fields around x_k;
  2. the true vessel (its own parameters, which may differ from the NMPC's model) moves under
     tau_k, wind, waves and current for dt (RK4 with sub-steps);
  3. the observer and the guidance update at x_{k+1}; waypoint events, collisions and groundings
     are detected there.
The episode ends at the goal, on a collision or grounding, when the last waypoint is passed
without being reached, or at t_max.

:class:`ClosedLoop` is usable step by step (the RL environment sets weights or model parameters
between steps) or whole (:meth:`ClosedLoop.run`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core import episode_metrics as metrics_mod
from twin_core.colav import APFConfig, ObstacleField
from twin_core.disturbances import Disturbance
from twin_core.guidance import GuidanceOutput, LOSConfig, LOSGuidance, WaypointEvent
from twin_core.nmpc import NMPC, NMPCConfig, NMPCSolution, NMPCWeights
from twin_core.observer import DisturbanceObserver, ObserverConfig
from twin_core.scenarios import Scenario
from twin_core.vessel import VesselParams, wrap_angle
from twin_core.vessel import step as vessel_step


@dataclass(frozen=True)
class SimulationConfig:
    dt_s: float = 1.0
    vessel_substeps: int = 4
    nmpc: NMPCConfig = field(default_factory=NMPCConfig)
    los: LOSConfig = field(default_factory=LOSConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    apf: APFConfig = field(default_factory=APFConfig)
    use_observer: bool = True
    record_predictions: bool = True
    #: scale the APF field weights with the heading weight (Q_psi + W_psi) relative to the manual
    #: baseline's (1 for the baseline), so that a retuned, stiffer heading weight does not weaken
    #: collision avoidance against it. Off by default: with the DRL weights it widens the CPA but
    #: costs COLREG compliance and solves (docs/design-notes.md, twin_core.simulation).
    apf_follows_heading_weight: bool = False


@dataclass
class StepInfo:
    """What one control step produced (what the reward of eq. 12-16 needs, and more)."""

    t_s: float
    state: np.ndarray  # x_{k+1}
    tau: np.ndarray  # applied over [t_k, t_k+1]
    solution: NMPCSolution
    guidance: GuidanceOutput  # at x_{k+1}
    events: list[WaypointEvent]
    collision: bool
    grounding: bool
    done: bool
    termination: str | None


@dataclass
class Episode:
    """A finished episode: trajectory arrays (one row per control step) and metrics."""

    scenario: Scenario
    t_s: np.ndarray
    states: np.ndarray  # (T+1, 6), includes the final state
    inputs: np.ndarray  # (T, 2)
    psi_des_rad: np.ndarray  # (T,)
    u_des_mps: np.ndarray
    cte_m: np.ndarray
    d_hat: np.ndarray  # (T, 3)
    d_true: np.ndarray  # (T, 3) body-frame equivalent force of wind, waves and current
    solve_ok: np.ndarray
    solve_ms: np.ndarray
    iterations: np.ndarray
    predictions: np.ndarray | None  # (T, N+1, 6)
    target_positions: np.ndarray  # (T+1, n_targets, 2)
    metrics: dict[str, Any]

    def headings_unwrapped_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(psi, psi_des) per step, unwrapped and on the same branch, for plotting."""
        psi = np.unwrap(self.states[:-1, 2])
        return psi, psi + np.angle(np.exp(1j * (self.psi_des_rad - psi)))

    def trajectory_columns(self) -> dict[str, np.ndarray]:
        """Columns of trajectory.csv (one row per control step, the state before the step)."""
        s = self.states[:-1]
        return {
            "t_s": self.t_s,
            "x_m": s[:, 0],
            "y_m": s[:, 1],
            "psi_rad": s[:, 2],
            "u_mps": s[:, 3],
            "v_mps": s[:, 4],
            "r_radps": s[:, 5],
            "tau_u_n": self.inputs[:, 0],
            "tau_r_nm": self.inputs[:, 1],
            "psi_des_rad": self.psi_des_rad,
            "u_des_mps": self.u_des_mps,
            "cte_m": self.cte_m,
            "d_hat_x_n": self.d_hat[:, 0],
            "d_hat_y_n": self.d_hat[:, 1],
            "d_hat_n_nm": self.d_hat[:, 2],
            "d_true_x_n": self.d_true[:, 0],
            "d_true_y_n": self.d_true[:, 1],
            "d_true_n_nm": self.d_true[:, 2],
            "solve_ok": self.solve_ok.astype(int),
            "solve_ms": self.solve_ms,
        }


_BASELINE_HEADING_WEIGHT = NMPCWeights.baseline().Q[2] + NMPCWeights.baseline().W[2]


def apf_weight_scale(weights: NMPCWeights) -> float:
    """(Q_psi + W_psi) relative to the baseline's: the factor on the APF weights (see SimulationConfig)."""
    return (weights.Q[2] + weights.W[2]) / _BASELINE_HEADING_WEIGHT


class ClosedLoop:
    def __init__(
        self,
        scenario: Scenario,
        controller_params: VesselParams | None = None,
        weights: NMPCWeights | None = None,
        config: SimulationConfig | None = None,
        nmpc: NMPC | None = None,
    ) -> None:
        self.config = config or SimulationConfig()
        self.scenario = scenario
        self.true_params = scenario.true_params
        self.controller_params = controller_params or VesselParams.telemetron()
        self.nmpc = nmpc or NMPC(self.config.nmpc, self.controller_params, weights or NMPCWeights.baseline())
        if nmpc is not None:
            self.nmpc.set_model(self.controller_params)
            if weights is not None:
                self.nmpc.set_weights(weights)
        self.reset()

    # --- run-time changes (the RL agent's actions) ------------------------------------------------
    def set_weights(self, weights: NMPCWeights) -> None:
        self.nmpc.set_weights(weights)

    def set_controller_params(self, params: VesselParams) -> None:
        self.controller_params = params
        self.nmpc.set_model(params)
        self.observer.set_model(params)

    # --- episode ------------------------------------------------------------------------------------
    def reset(self) -> GuidanceOutput:
        sc = self.scenario
        self.t_s = 0.0
        self.k = 0
        self.state = np.array(sc.start_state, dtype=float)
        self.disturbance = Disturbance(sc.disturbances, sc.seed)
        self.field = ObstacleField(list(sc.statics), list(sc.targets), self.config.apf)
        self.guidance = LOSGuidance(sc.route, self.config.los)
        self.observer = DisturbanceObserver(self.controller_params, self.config.observer)
        self.observer.reset(self.state[3:])
        self.nmpc.reset()
        self.done = False
        self.termination: str | None = None
        self.collisions = 0
        self.groundings = 0
        self.infeasible = 0
        self.retries = 0
        self.min_target_distance_m = self.field.min_target_distance_m(self.state[:2])
        self.min_static_distance_m = self.field.min_static_distance_m(self.state[:2])
        self.guidance_out = self.guidance.update(self.state)
        self._rec: dict[str, list[Any]] = {
            k: []
            for k in (
                "t",
                "state",
                "tau",
                "psi_des",
                "u_des",
                "cte",
                "d_hat",
                "d_true",
                "ok",
                "ms",
                "it",
                "pred",
                "targets",
            )
        }
        self._rec["state"].append(self.state.copy())
        self._rec["targets"].append(self._target_positions())
        return self.guidance_out

    def _target_positions(self) -> np.ndarray:
        return np.array([t.position_ne for t in self.field.targets], dtype=float).reshape(len(self.field.targets), 2)

    def _d_hat(self) -> np.ndarray:
        return self.observer.estimate if self.config.use_observer else np.zeros(3)

    def step(self) -> StepInfo:
        """One control step: solve, apply the input to the true vessel for ``dt_s``, update the
        observer and guidance, record, and check how the episode ends (RuntimeError once over)."""
        if self.done:
            raise RuntimeError("episode is over; call reset()")
        cfg = self.config
        x = self.state
        g = self.guidance_out
        d_hat = self._d_hat()
        sol = self._solve(x, g, d_hat)
        tau = sol.tau
        self._record_control(g, d_hat, sol, x)
        dist = self.disturbance
        x_next = vessel_step(
            self.true_params,
            x,
            tau,
            cfg.dt_s,
            d=dist.tau_d,
            nu_current=dist.current_body,
            substeps=cfg.vessel_substeps,
            t0=self.t_s,
        )
        self.t_s += cfg.dt_s
        self.k += 1
        self.field.advance(cfg.dt_s)
        self.state = x_next
        if cfg.use_observer:
            self.observer.update(x_next[3:], tau, cfg.dt_s)
        self.guidance_out = self.guidance.update(x_next, cfg.dt_s)
        self._rec["state"].append(x_next.copy())
        self._rec["targets"].append(self._target_positions())
        collision, grounding = self._contacts(x_next)
        self.termination = self._termination(x_next, collision, grounding)
        self.done = self.termination is not None
        return StepInfo(
            self.t_s,
            x_next,
            tau,
            sol,
            self.guidance_out,
            self.guidance_out.events,
            collision,
            grounding,
            self.done,
            self.termination,
        )

    def _solve(self, x: np.ndarray, g: GuidanceOutput, d_hat: np.ndarray) -> NMPCSolution:
        """The NMPC's solve from ``x`` with the observer's estimate and the obstacles' fields."""
        cfg = self.config
        self.nmpc.set_disturbance(d_hat)
        if cfg.nmpc.max_obstacles:
            slots = self.field.slots(x, cfg.nmpc.max_obstacles)
            scale = apf_weight_scale(self.nmpc.weights) if cfg.apf_follows_heading_weight else 1.0
            if scale != 1.0:
                slots = [dataclasses.replace(slot, weight=slot.weight * scale) for slot in slots]
            self.nmpc.set_obstacles(slots)
        sol = self.nmpc.solve(x, g.psi_des_rad, g.u_des_mps)
        if not sol.success:
            self.infeasible += 1
        if sol.retried:
            self.retries += 1
        return sol

    def _record_control(self, g: GuidanceOutput, d_hat: np.ndarray, sol: NMPCSolution, x: np.ndarray) -> None:
        rec = self._rec
        rec["t"].append(self.t_s)
        rec["tau"].append(sol.tau.copy())
        rec["psi_des"].append(g.psi_des_rad)
        rec["u_des"].append(g.u_des_mps)
        rec["cte"].append(g.cte_m)
        rec["d_hat"].append(d_hat.copy())
        rec["d_true"].append(self.disturbance.equivalent_force_body(self.t_s, x, self.true_params))
        rec["ok"].append(sol.success)
        rec["ms"].append(sol.solve_time_ms)
        rec["it"].append(sol.iterations)
        if self.config.record_predictions:
            rec["pred"].append(sol.states.copy())

    def _contacts(self, x_next: np.ndarray) -> tuple[bool, bool]:
        """(collision, grounding) at ``x_next``, counted; the closest distances so far kept."""
        d_target = self.field.min_target_distance_m(x_next[:2])
        d_static = self.field.min_static_distance_m(x_next[:2])
        self.min_target_distance_m = min(self.min_target_distance_m, d_target)
        self.min_static_distance_m = min(self.min_static_distance_m, d_static)
        collision = d_target < self.config.apf.collision_distance_m
        grounding = d_static < 0.0
        self.collisions += int(collision)
        self.groundings += int(grounding)
        return collision, grounding

    def _termination(self, x_next: np.ndarray, collision: bool, grounding: bool) -> str | None:
        """How the episode ends at ``x_next`` (None: it goes on)."""
        if not np.all(np.isfinite(x_next)):
            return "diverged"
        if collision:
            return "collision"
        if grounding:
            return "grounding"
        if self.guidance_out.finished:
            return "goal" if self.guidance_out.goal_reached else "goal_passed"
        if self.t_s >= self.scenario.t_max_s - 1e-9:
            return "t_max"
        return None

    def run(self) -> Episode:
        while not self.done:
            self.step()
        return self.episode()

    def episode(self, total_reward: float | None = None) -> Episode:
        rec = self._rec
        states = np.array(rec["state"])
        n = len(rec["t"])
        psi_des = np.array(rec["psi_des"])
        u_des = np.array(rec["u_des"])
        heading_err = np.array([wrap_angle(a - b) for a, b in zip(psi_des, states[:n, 2], strict=True)])
        surge_err = u_des - states[:n, 3]
        m = metrics_mod.episode_metrics(
            cte_m=rec["cte"],
            heading_err_rad=heading_err,
            surge_err_mps=surge_err,
            dt_s=self.config.dt_s,
            goal_reached=self.guidance.goal_reached,
            waypoints_reached=self.guidance.waypoints_reached,
            waypoints_passed=self.guidance.waypoints_passed,
            infeasible_solves=self.infeasible,
            solve_retries=self.retries,
            solve_ms=rec["ms"],
            min_target_distance_m=self.min_target_distance_m,
            min_static_distance_m=self.min_static_distance_m,
            collisions=self.collisions,
            groundings=self.groundings,
            termination=self.termination or "running",
            total_reward=total_reward,
        )
        return Episode(
            scenario=self.scenario,
            t_s=np.array(rec["t"]),
            states=states,
            inputs=np.array(rec["tau"]).reshape(n, 2),
            psi_des_rad=psi_des,
            u_des_mps=u_des,
            cte_m=np.array(rec["cte"]),
            d_hat=np.array(rec["d_hat"]).reshape(n, 3),
            d_true=np.array(rec["d_true"]).reshape(n, 3),
            solve_ok=np.array(rec["ok"], dtype=bool),
            solve_ms=np.array(rec["ms"]),
            iterations=np.array(rec["it"]),
            predictions=np.array(rec["pred"]) if rec["pred"] else None,
            target_positions=np.array(rec["targets"]),
            metrics=m,
        )


def simulate(
    scenario: Scenario,
    controller_params: VesselParams | None = None,
    weights: NMPCWeights | None = None,
    config: SimulationConfig | None = None,
    nmpc: NMPC | None = None,
) -> Episode:
    """Run one whole episode."""
    return ClosedLoop(scenario, controller_params, weights, config, nmpc).run()
