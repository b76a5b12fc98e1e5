"""Evaluation on seeded episodes that training never saw: the paper's Tables 1-5.

A controller is fixed weights (a tuning of :mod:`twin_core.rl.tunings`: ``baseline``, ``naive``,
``mid``, or a ``.json`` weights file; the NMPC predicts with the stale nominal model),
``"true-model"`` (baseline weights, the NMPC predicting with the true vessel's parameters) or the
path of a policy saved by ``asv-twin train`` (or ``asv-twin train-identifier``). :func:`evaluate`
runs ``episodes`` scenarios with seeds ``seed + i`` (random ones like training's, or a named
scenario) and returns per-episode metrics, their aggregate (the columns of Tables 1-4), the COLREG
check of a crossing give-way scenario (Table 3), and, in an identification setting, Table 5 for
the DRL agent, for least squares and for the null (the zero action's model, the centre of the
actions) on the same episodes -- each from the same noisy telemetry -- plus the twin fidelity (30 s
open-loop position error) of each estimate against the stale model's. :func:`compare_spec` puts
two controllers under the same conditions. With a Ray address the episodes run as Ray tasks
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

from twin_core import episode_metrics as metrics_mod
from twin_core.identification import LeastSquaresEstimator, episode_telemetry, open_loop_error, relative_errors
from twin_core.nmpc import NMPC, NMPC_RETRIES, NMPC_SOLVERS, NMPCRetry, NMPCSolver
from twin_core.rl.env import DRAWN_TRUTH, EnvConfig, TwinEnv, draw_scenario
from twin_core.rl.policy import DRLEstimator, load_policy, policy_env_config, policy_files
from twin_core.rl.tunings import fixed_episode, is_tuning
from twin_core.scenarios import Scenario, make_scenario
from twin_core.simulation import Episode
from twin_core.vessel import PARAM_NAMES, VesselParams


def is_fixed_controller(controller: str) -> bool:
    """Does ``controller`` run without a policy (a tuning, or ``true-model``)?"""
    return controller == "true-model" or is_tuning(controller)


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
    #: the NMPC's retry of a failed solve, for every controller of a run ("off": the paper's NMPC)
    nmpc_retry: NMPCRetry = "gauss-newton"
    #: the NMPC's solver for every controller of a run (sqp, or the real-time iteration)
    nmpc_solver: NMPCSolver = "sqp"

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.nmpc_retry not in NMPC_RETRIES:
            raise ValueError(f"nmpc_retry must be one of {NMPC_RETRIES}, got {self.nmpc_retry!r}")
        if self.nmpc_solver not in NMPC_SOLVERS:
            raise ValueError(f"nmpc_solver must be one of {NMPC_SOLVERS}, got {self.nmpc_solver!r}")


def env_config(spec: EvalSpec, base: EnvConfig | None) -> EnvConfig:
    """The environment the episodes of ``spec`` run in: ``base`` (the policy's; the default env
    for the fixed controllers) with the spec's disturbances and identification where it sets them,
    and its NMPC retry and solver."""
    cfg = base or EnvConfig()
    changes: dict[str, Any] = {} if cfg.nmpc_retry == spec.nmpc_retry else {"nmpc_retry": spec.nmpc_retry}
    if cfg.nmpc_solver != spec.nmpc_solver:
        changes["nmpc_solver"] = spec.nmpc_solver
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
    if cfg.identification in DRAWN_TRUTH:
        scenario = dataclasses.replace(scenario, true_params=cfg.drift.draw(VesselParams.telemetron(), seed))
    return scenario


def compare_spec(controllers: Sequence[str], spec: EvalSpec) -> EvalSpec:
    """``spec`` with the conditions every controller of one table runs under: the disturbances and
    identification ``spec`` sets, else those of the first policy's card (a fixed controller has
    none of its own: off, none). Two policies whose cards differ where ``spec`` sets nothing are a
    conflict: ValueError naming both and the flag that settles it."""
    policies = [c for c in controllers if not is_fixed_controller(c)]
    cards = [(c, policy_env_config(c)) for c in policies]
    changes: dict[str, Any] = {}
    for key, flag, default in (
        ("disturbances", "--disturbances", "off"),
        ("identification", "--identification", "none"),
    ):
        if getattr(spec, key) is not None:
            continue
        values = [(c, getattr(cfg, key)) for c, cfg in cards]
        if len({v for _c, v in values}) > 1:
            said = " and ".join(f"{c} ({key} {v})" for c, v in values)
            raise ValueError(f"{said} were trained in different conditions: choose one for both with {flag}")
        changes[key] = values[0][1] if values else default
    return dataclasses.replace(spec, **changes) if changes else spec


def _policy_episode(env: TwinEnv, policy: Any, scenario: Scenario) -> Episode:
    """The episode of a policy in its env, acting deterministically."""
    obs, _ = env.reset(options={"scenario": scenario})
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, _info = env.step(action)
        done = terminated or truncated
    assert env.loop is not None
    return env.loop.episode(total_reward=env.total_reward)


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
        # an ls-correction identifier acts on the telemetry after the episode, not in the loop:
        # its episodes are the baseline controller's
        in_loop = model is not None and cfg.identifier == "closed-loop"
        self.env = TwinEnv(cfg) if in_loop else None
        self.nmpc = self.env.nmpc if self.env is not None else NMPC(cfg.simulation_config().nmpc)
        self.drl = DRLEstimator(policy=model, env_config=cfg) if model is not None and cfg.controls_model else None
        self.estimate = _estimates(controller, cfg)

    def run(self, spec: EvalSpec, i: int) -> tuple[Episode, dict[str, Any]]:
        """Episode ``i`` of ``spec`` (seed ``spec.seed + i``) and its record: the metrics, the
        COLREG check of a crossing, and in an identification setting the estimates and fidelity."""
        scenario = episode_scenario(spec, self.cfg, i)
        if self.env is not None:
            ep = _policy_episode(self.env, self.model, scenario)
        else:
            fixed = self.controller if self.model is None else "baseline"
            ep = fixed_episode(scenario, fixed, self.cfg, self.nmpc)
        rec: dict[str, Any] = {"seed": scenario.seed, "scenario": scenario.name, **ep.metrics}
        colreg = crossing_check(ep)
        if colreg is not None:
            rec["colreg"] = colreg
        if self.estimate and len(ep.inputs) >= 2:
            rec["identification"] = identify_episode(ep, spec, self.cfg, self.drl)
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
    if policy is None and not is_fixed_controller(controller):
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

    files = None if is_fixed_controller(controller) else PolicyFiles.read(controller)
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


def identify_episode(ep: Episode, spec: EvalSpec, cfg: EnvConfig, drl: DRLEstimator | None) -> dict[str, Any]:
    """Table 5's raw data of one episode: the truth, and from the episode's telemetry (replayed at
    ``spec.telemetry_rate_hz``, noisy unless ``spec.telemetry_noise`` is off) the estimates of
    least squares, the DRL agent (as the service runs it: :meth:`DRLEstimator.update`) and the
    null (the zero action's model), each with its twin fidelity; the stale and true models' too."""
    sc = ep.scenario
    truth = sc.true_params
    stale = VesselParams.telemetron()
    window = episode_telemetry(ep, spec.telemetry_rate_hz, spec.telemetry_noise)
    out: dict[str, Any] = {"truth": truth.to_vector().tolist()}
    models: dict[str, VesselParams] = {"stale": stale, "true": truth}
    ls = LeastSquaresEstimator(prior=stale).update(window)
    out["least_squares"] = {
        "estimate": ls.params.to_vector().tolist(),
        "std": ls.std.tolist(),
        "identified": ls.identified.tolist(),
    }
    models["least_squares"] = ls.params
    null = cfg.model_original(truth)
    out["null"] = {"estimate": null.to_vector().tolist()}
    models["null"] = null
    if drl is not None:
        est = drl.update(window, sc.route, truth=truth, least_squares=ls)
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
    for name in ("drl", "least_squares", "null"):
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
