"""Evaluation on seeded episodes that training never saw: the paper's Tables 1-5.

A controller is ``"baseline"`` (the manually tuned weights, the stale nominal model),
``"true-model"`` (baseline weights, the NMPC predicting with the true vessel's parameters) or the
path of a policy saved by ``asv-twin train``. :func:`evaluate` runs ``episodes`` scenarios with
seeds ``seed + i`` (random ones like training's, or a named scenario) and returns per-episode
metrics, their aggregate (the columns of Tables 1-4), the COLREG check of a crossing give-way
scenario (Table 3), and, in an identification setting, Table 5 for the DRL agent and for least
squares on the same episodes, plus the twin fidelity (30 s open-loop position error) of each
estimate against the stale model's. With a Ray address the episodes run as Ray tasks
(:func:`evaluate_on_ray`), to the same summary, digit for digit but for the NMPC's solve times.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twin_core import metrics as metrics_mod
from twin_core.disturbances import Disturbance
from twin_core.identification import LeastSquaresEstimator, open_loop_error, relative_errors, replay
from twin_core.nmpc import NMPC, NMPCWeights
from twin_core.rl.env import EnvConfig, TwinEnv, draw_scenario
from twin_core.rl.policy import DRLEstimator, load_policy, policy_files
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


def env_config(spec: EvalSpec, base: EnvConfig | None) -> EnvConfig:
    """The environment the episodes of ``spec`` run in: ``base`` (the policy's; the default env
    for the fixed controllers) with the spec's disturbances and identification where it sets them."""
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


class EpisodeRunner:
    """What one process runs episodes with: the controller, its environment config, and for a
    policy its loaded model, its :class:`TwinEnv` (whose NMPC it drives) and, for a model-setting
    policy, its DRL estimator; built once per process and reused for every episode.

    Nothing carries over from one episode to the next, so an episode's record does not depend on
    what ran before it in the process (the Ray path relies on it): ``ClosedLoop.reset`` clears the
    NMPC's warm start (plan, multipliers, fallback) and sets its weights and model, the solve sets
    the disturbance estimate and obstacles every step, ``TwinEnv.reset`` starts the actions at
    their originals, the least-squares and DRL estimators start from nothing on each window, and
    the disturbance, drift and telemetry noise are seeded by the scenario's seed."""

    def __init__(self, controller: str, cfg: EnvConfig, model: Any | None = None) -> None:
        self.controller = controller
        self.cfg = cfg
        self.model = model
        self.env = TwinEnv(cfg) if model is not None else None
        self.nmpc = self.env.nmpc if self.env is not None else NMPC(cfg.simulation_config().nmpc)
        self.drl = DRLEstimator(policy=model, env_config=cfg) if model is not None and cfg.controls_model else None
        self.estimate = _estimates(controller, cfg)

    def run(self, spec: EvalSpec, i: int) -> tuple[Episode, dict[str, Any]]:
        """Episode ``i`` of ``spec`` (seed ``spec.seed + i``) and its record: the metrics, the
        COLREG check of a crossing, and in an identification setting the estimates and fidelity."""
        scenario = episode_scenario(spec, self.cfg, i)
        observations = None
        if self.env is not None:
            ep, observations = _policy_episode(self.env, self.model, scenario)
        else:
            ep = _fixed_episode(scenario, self.controller, self.cfg, self.nmpc)
        rec: dict[str, Any] = {"seed": scenario.seed, "scenario": scenario.name, **ep.metrics}
        colreg = crossing_check(ep)
        if colreg is not None:
            rec["colreg"] = colreg
        if self.estimate and len(ep.inputs) >= 2:
            rec["identification"] = identify_episode(ep, spec, self.drl, observations)
        return ep, rec


def _estimates(controller: str, cfg: EnvConfig) -> bool:
    # the true model is the reference the estimators are measured against, not an estimator
    return cfg.identification != "none" and controller != "true-model"


def evaluate(
    controller: str,
    spec: EvalSpec,
    policy: tuple[Any, EnvConfig] | None = None,
    on_episode: Callable[[Episode], None] | None = None,
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Run the episodes of ``spec`` with ``controller``; see the module docstring. ``on_episode``
    is called with each finished episode (its trajectory; e.g. to write it), in seed order.

    With ``ray_address`` (``HOST:PORT`` of a cluster, or ``"local"`` for a Ray of this process's
    own) the episodes run as Ray tasks (:func:`evaluate_on_ray`), to the same summary; ``policy``
    must then be None (the workers load ``controller``'s file)."""
    if ray_address is not None:
        if policy is not None:
            raise ValueError("evaluate on Ray takes the policy's path as controller, not a loaded policy (policy=)")
        return evaluate_on_ray(controller, spec, ray_address, on_episode)
    if policy is None and controller not in FIXED_CONTROLLERS:
        model, env_cfg, _card = load_policy(controller)
        policy = (model, env_cfg)
    cfg = env_config(spec, policy[1] if policy else None)
    runner = EpisodeRunner(controller, cfg, policy[0] if policy else None)
    records: list[dict[str, Any]] = []
    for i in range(spec.episodes):
        ep, rec = runner.run(spec, i)
        if on_episode is not None:
            on_episode(ep)
        records.append(rec)
    return summarize(controller, spec, cfg, records)


def summarize(controller: str, spec: EvalSpec, cfg: EnvConfig, records: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary of the episodes' records (in seed order): what :func:`evaluate` returns."""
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
    if _estimates(controller, cfg):
        summary["identification"] = identification_tables(
            [r["identification"] for r in records if "identification" in r]
        )
    return summary


# ---------------------------------------------------------------------------------------------
# The episodes as Ray tasks
# ---------------------------------------------------------------------------------------------

#: this process's runners (a Ray worker's), by controller, policy digest and environment config
_PROCESS: dict[tuple[str, str | None, EnvConfig], EpisodeRunner] = {}


@dataclass(frozen=True)
class PolicyFiles:
    """A policy saved by ``asv-twin train`` as bytes, its .zip and YAML card: what the Ray tasks
    load it from (a worker on another host needs no copy of the file)."""

    zip_bytes: bytes
    card_text: str

    @classmethod
    def read(cls, path: str | Path) -> PolicyFiles:
        """The files of the policy at ``path``; FileNotFoundError as :func:`load_policy` raises it."""
        zip_path, card = policy_files(path)
        return cls(zip_path.read_bytes(), card.read_text())

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.zip_bytes + self.card_text.encode()).hexdigest()

    def env_config(self) -> EnvConfig:
        return EnvConfig.from_dict(yaml.safe_load(self.card_text)["env"])

    def load_model(self) -> Any:
        """The PPO model, as :func:`load_policy` loads it."""
        from stable_baselines3 import PPO

        return PPO.load(io.BytesIO(self.zip_bytes), device="cpu")


def evaluate_on_ray(
    controller: str, spec: EvalSpec, address: str, on_episode: Callable[[Episode], None] | None = None
) -> dict[str, Any]:
    """:func:`evaluate` with each episode a Ray task (one CPU) on the cluster at ``address``
    (:func:`twin_core.ray_cluster.connect`), gathered in seed order; ``on_episode`` is called with
    each episode as it comes, in seed order. The summary is the local run's: every episode runs
    from a clean start (:class:`EpisodeRunner`) with the config made here, the NMPC's JIT setting
    included (a worker without gcc does not quietly solve another way)."""
    import ray

    from twin_core import ray_cluster

    files = None if controller in FIXED_CONTROLLERS else PolicyFiles.read(controller)
    cfg = env_config(spec, files.env_config() if files else None)
    if cfg.jit is None:
        cfg = dataclasses.replace(cfg, jit=cfg.simulation_config().nmpc.jit)
    episode_scenario(spec, cfg, 0)  # a scenario that does not exist fails here, not in every task
    ray_cluster.connect(address)
    task = ray.remote(num_cpus=1)(run_episode_task)
    files_ref = ray.put(files)  # once, not with every task
    refs = [task.remote(controller, cfg, files_ref, spec, i) for i in range(spec.episodes)]
    records: list[dict[str, Any]] = []
    try:
        for ref in refs:
            ep, rec = ray.get(ref)
            if on_episode is not None:
                on_episode(ep)
            records.append(rec)
    finally:
        for ref in refs[len(records) :]:
            ray.cancel(ref)
    return summarize(controller, spec, cfg, records)


def run_episode_task(
    controller: str, cfg: EnvConfig, files: PolicyFiles | None, spec: EvalSpec, i: int
) -> tuple[Episode, dict[str, Any]]:
    """One episode in a Ray worker: :meth:`EpisodeRunner.run` on this process's runner of the
    controller (built on its first episode: the policy loaded, the solver built or read from the
    disk cache, once per process)."""
    key = (controller, files.digest if files is not None else None, cfg)
    runner = _PROCESS.get(key)
    if runner is None:
        runner = _PROCESS[key] = EpisodeRunner(controller, cfg, files.load_model() if files is not None else None)
    return runner.run(spec, i)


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
