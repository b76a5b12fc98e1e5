"""Evaluation on seeded episodes that training never saw: the paper's Tables 1-5.

A controller is ``"baseline"`` (the manually tuned weights, the stale nominal model),
``"true-model"`` (baseline weights, the NMPC predicting with the true vessel's parameters) or the
path of a policy saved by ``asv-twin train``. :func:`evaluate` runs ``episodes`` scenarios with
seeds ``seed + i`` (random ones like training's, or a named scenario) and returns per-episode
metrics, their aggregate (the columns of Tables 1-4), the COLREG check of a crossing give-way
scenario (Table 3), and, in an identification setting, Table 5 for the DRL agent and for least
squares on the same episodes, plus the twin fidelity (30 s open-loop position error) of each
estimate against the stale model's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin_core import metrics as metrics_mod
from twin_core.disturbances import Disturbance
from twin_core.identification import LeastSquaresEstimator, open_loop_error, relative_errors, replay
from twin_core.nmpc import NMPC, NMPCWeights
from twin_core.rl.env import EnvConfig, TwinEnv, draw_scenario
from twin_core.rl.policy import DRLEstimator, load_policy
from twin_core.rl.reward import reward_for_step
from twin_core.scenarios import Scenario, make_scenario
from twin_core.simulation import ClosedLoop, Episode
from twin_core.telemetry import TelemetryNoise, TelemetryWindow
from twin_core.vessel import PARAM_NAMES, VesselParams

FIXED_CONTROLLERS = ("baseline", "true-model")


@dataclass(frozen=True)
class EvalSpec:
    episodes: int = 100
    seed: int = 10_000
    disturbances: str | None = None  # None: the policy's setting (off for the fixed controllers)
    scenario: str | None = None  # None: random scenarios from the training generator
    identification: str | None = None  # None: the policy's setting (none for the fixed controllers)
    telemetry_rate_hz: float = 10.0
    telemetry_noise: bool = True
    fidelity_horizon_s: float = 30.0

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")


def _env_config(spec: EvalSpec, base: EnvConfig | None) -> EnvConfig:
    cfg = base or EnvConfig()
    changes: dict[str, Any] = {}
    if spec.disturbances is not None:
        changes["disturbances"] = spec.disturbances
    if spec.identification is not None:
        changes["identification"] = spec.identification
    return dataclasses.replace(cfg, **changes) if changes else cfg


def episode_scenario(spec: EvalSpec, cfg: EnvConfig, i: int) -> Scenario:
    seed = spec.seed + i
    if spec.scenario is None:
        return draw_scenario(cfg, seed)
    scenario = make_scenario(spec.scenario, seed, cfg.disturbances)
    if cfg.identification == "drift":
        scenario = dataclasses.replace(scenario, true_params=cfg.drift.draw(VesselParams.telemetron(), seed))
    return scenario


def _fixed_episode(scenario: Scenario, controller: str, cfg: EnvConfig, nmpc: NMPC) -> Episode:
    model = scenario.true_params if controller == "true-model" else VesselParams.telemetron()
    loop = ClosedLoop(scenario, model, NMPCWeights.baseline(), cfg.simulation_config(), nmpc)
    total = 0.0
    while not loop.done:
        total += reward_for_step(loop.step(), scenario.t_max_s, cfg.reward)["total"]
    return loop.episode(total_reward=total)


def _policy_episode(env: TwinEnv, policy: Any, scenario: Scenario) -> tuple[Episode, np.ndarray]:
    """The episode and the eq. (11) part of the observation at every step (what the DRL estimator replays)."""
    obs, _ = env.reset(options={"scenario": scenario})
    observations = []
    done = False
    while not done:
        observations.append(obs[:11].astype(float))
        action, _ = policy.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, _info = env.step(action)
        done = terminated or truncated
    assert env.loop is not None
    return env.loop.episode(total_reward=env.total_reward), np.array(observations)


def telemetry_1hz(ep: Episode, path_observations: np.ndarray | None = None) -> TelemetryWindow:
    n = len(ep.inputs)
    inputs = np.vstack([ep.inputs, ep.inputs[-1:]]) if n else np.zeros((len(ep.states), 2))
    return TelemetryWindow(np.arange(len(ep.states)) * 1.0, ep.states, inputs, path_observations)


def crossing_check(ep: Episode) -> dict[str, Any] | None:
    sc = ep.scenario
    if not sc.targets:
        return None
    return metrics_mod.give_way_compliance(
        ep.states, ep.target_positions[:, 0, :], sc.targets[0].velocity_ne, sc.route.leg_course_rad(0)
    )


def evaluate(
    controller: str,
    spec: EvalSpec,
    policy: tuple[Any, EnvConfig] | None = None,
    on_episode: Callable[[Episode], None] | None = None,
) -> dict[str, Any]:
    """Run the episodes of ``spec`` with ``controller``; see the module docstring. ``on_episode``
    is called with each finished episode (its trajectory; e.g. to write it), in seed order."""
    if policy is None and controller not in FIXED_CONTROLLERS:
        model, env_cfg, _card = load_policy(controller)
        policy = (model, env_cfg)
    base_cfg = policy[1] if policy else None
    cfg = _env_config(spec, base_cfg)
    env = TwinEnv(cfg) if policy else None
    nmpc = env.nmpc if env else NMPC(cfg.simulation_config().nmpc)
    drl = DRLEstimator(policy=policy[0], env_config=cfg) if policy and cfg.controls_model else None
    # the true model is the reference the estimators are measured against, not an estimator
    estimate = cfg.identification != "none" and controller != "true-model"
    records: list[dict[str, Any]] = []
    for i in range(spec.episodes):
        scenario = episode_scenario(spec, cfg, i)
        observations = None
        if env is not None and policy is not None:
            ep, observations = _policy_episode(env, policy[0], scenario)
        else:
            ep = _fixed_episode(scenario, controller, cfg, nmpc)
        if on_episode is not None:
            on_episode(ep)
        rec: dict[str, Any] = {"seed": scenario.seed, "scenario": scenario.name, **ep.metrics}
        colreg = crossing_check(ep)
        if colreg is not None:
            rec["colreg"] = colreg
        if estimate and len(ep.inputs) >= 2:
            rec["identification"] = identify_episode(ep, spec, drl, observations)
        records.append(rec)
    summary: dict[str, Any] = {
        "controller": controller,
        "spec": dataclasses.asdict(spec),
        "env": {"mode": cfg.mode, "disturbances": cfg.disturbances, "identification": cfg.identification},
        "aggregate": metrics_mod.aggregate(records),
        "episodes": records,
    }
    colregs = [r["colreg"] for r in records if "colreg" in r]
    if colregs:
        summary["colreg"] = {
            "episodes": len(colregs),
            "compliant_pct": 100.0 * float(np.mean([c["colreg_compliant"] for c in colregs])),
            "cpa_min_m": float(min(c["cpa_m"] for c in colregs)),
            "cpa_mean_m": float(np.mean([c["cpa_m"] for c in colregs])),
            "passed_astern_pct": 100.0 * float(np.mean([c["passed_astern"] for c in colregs])),
            "starboard_action_pct": 100.0 * float(np.mean([c["starboard_action"] for c in colregs])),
            "speed_action_pct": 100.0 * float(np.mean([c["speed_action"] for c in colregs])),
            "port_turn_first_pct": 100.0 * float(np.mean([c["port_turn_first"] for c in colregs])),
        }
    if estimate:
        summary["identification"] = identification_tables(
            [r["identification"] for r in records if "identification" in r]
        )
    return summary


# ---------------------------------------------------------------------------------------------
# Identification: Table 5 and twin fidelity
# ---------------------------------------------------------------------------------------------


def identify_episode(
    ep: Episode, spec: EvalSpec, drl: DRLEstimator | None, path_observations: np.ndarray | None = None
) -> dict[str, Any]:
    sc = ep.scenario
    truth = sc.true_params
    stale = VesselParams.telemetron()
    dist = Disturbance(sc.disturbances, sc.seed) if sc.disturbances.name != "off" else None
    window = replay(truth, ep.states[0], ep.inputs, rate_hz=spec.telemetry_rate_hz, disturbance=dist)
    if spec.telemetry_noise:
        window = TelemetryNoise().apply(window, seed=sc.seed)
    out: dict[str, Any] = {"truth": truth.to_vector().tolist()}
    models: dict[str, VesselParams] = {"stale": stale, "true": truth}
    ls = LeastSquaresEstimator(prior=stale).update(window)
    out["least_squares"] = {
        "estimate": ls.params.to_vector().tolist(),
        "std": ls.std.tolist(),
        "identified": ls.identified.tolist(),
    }
    models["least_squares"] = ls.params
    if drl is not None:
        est = drl.update(telemetry_1hz(ep, path_observations))
        out["drl"] = {"estimate": est.params.to_vector().tolist(), "std": est.std.tolist()}
        models["drl"] = est.params
    out["fidelity_m"] = {}
    for name, params in models.items():
        err = open_loop_error(params, window, horizon_s=spec.fidelity_horizon_s)
        out["fidelity_m"][name] = {
            "mean": float(err.mean()) if err.size else math.nan,
            "max": float(err.max()) if err.size else math.nan,
            "windows": int(err.size),
        }
    return out


def _table5(estimates: np.ndarray, truths: np.ndarray, identified: np.ndarray | None) -> dict[str, Any]:
    rel = np.array([relative_errors(e, t) for e, t in zip(estimates, truths, strict=True)])
    rows: list[dict[str, Any]] = []
    for j, name in enumerate(PARAM_NAMES):
        row: dict[str, Any] = {
            "parameter": name,
            "truth_mean": float(truths[:, j].mean()),
            "estimate_mean": float(estimates[:, j].mean()),
            "estimate_std": float(estimates[:, j].std()),
            "abs_error": float(np.mean(np.abs(estimates[:, j] - truths[:, j]))),
            "rel_error_pct": float(100.0 * np.nanmean(rel[:, j])) if np.any(np.isfinite(rel[:, j])) else None,
            "rel_error_max_pct": float(100.0 * np.nanmax(rel[:, j])) if np.any(np.isfinite(rel[:, j])) else None,
        }
        if identified is not None:
            row["identified_pct"] = float(100.0 * identified[:, j].mean())
        rows.append(row)
    per_param = [float(r["rel_error_pct"]) for r in rows if r["rel_error_pct"] is not None]
    return {
        "rows": rows,
        "mean_rel_error_pct": float(np.mean(per_param)),
        "max_rel_error_pct": float(np.max(per_param)),
        "max_rel_error_any_episode_pct": float(100.0 * np.nanmax(rel)),
    }


def identification_tables(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    if not records:
        return {}
    truths = np.array([r["truth"] for r in records])
    out: dict[str, Any] = {"episodes": len(records)}
    for name in ("drl", "least_squares"):
        if name in records[0]:
            est = np.array([r[name]["estimate"] for r in records])
            ident = np.array([r[name]["identified"] for r in records]) if "identified" in records[0][name] else None
            out[name] = _table5(est, truths, ident)
    fid: dict[str, Any] = {}
    for name in records[0]["fidelity_m"]:
        means = np.array([r["fidelity_m"][name]["mean"] for r in records], dtype=float)
        maxes = np.array([r["fidelity_m"][name]["max"] for r in records], dtype=float)
        ok = np.isfinite(means)
        fid[name] = {
            "mean_m": float(means[ok].mean()) if ok.any() else math.nan,
            "max_m": float(maxes[ok].max()) if ok.any() else math.nan,
        }
    stale = fid.get("stale", {}).get("mean_m", math.nan)
    for f in fid.values():
        f["ratio_to_stale"] = f["mean_m"] / stale if stale and math.isfinite(stale) and stale > 0 else math.nan
    out["fidelity"] = fid
    return out
