"""What the worker processes run: one online-twin pass, or one prediction, for one vessel.

Functions here take and return plain data (dicts, numpy arrays) so that they cross a process
boundary; the policies and the NMPC solver are loaded once per process and reused.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

_PROCESS: dict[str, Any] = {}


def init_process(weights_policy: str | None, model_policy: str | None, nice: int = 10) -> None:
    """Process initializer: one torch thread, a lower CPU priority than the API's, and where the
    policies are (loaded on first use)."""
    import torch

    torch.set_num_threads(1)
    # behind the API: requests first, passes with what is left
    try:
        os.nice(nice)
    except OSError:
        pass
    _PROCESS["weights_policy"] = weights_policy
    _PROCESS["model_policy"] = model_policy


def _weights_advisor():
    if "weights_advisor" not in _PROCESS:
        from twin_core.twin import WeightsAdvisor

        path = _PROCESS.get("weights_policy")
        _PROCESS["weights_advisor"] = WeightsAdvisor(path) if path and os.path.exists(path) else None
    return _PROCESS["weights_advisor"]


def _drl_estimator():
    if "drl_estimator" not in _PROCESS:
        from twin_core.identification import DRLEstimator

        path = _PROCESS.get("model_policy")
        _PROCESS["drl_estimator"] = DRLEstimator(path) if path and os.path.exists(path) else None
    return _PROCESS["drl_estimator"]


def _nmpc():
    if "nmpc" not in _PROCESS:
        from twin_core.nmpc import NMPC, NMPCConfig

        _PROCESS["nmpc"] = NMPC(NMPCConfig())
    return _PROCESS["nmpc"]


def _route(route: dict[str, Any] | None):
    from twin_core.guidance import Route

    return Route.from_dict(route) if route else None


def warm_up() -> bool:
    """Load everything once so that the first real pass is not the slow one."""
    _weights_advisor()
    _drl_estimator()
    _nmpc()
    return True


def twin_pass(job: dict[str, Any]) -> dict[str, Any]:
    """job: ``previous`` (TwinRevision dict), ``samples`` (n, 9: t x y psi u v r tau_u tau_r),
    ``route`` (dict or None), ``registered`` (the clean-hull params dict), ``config`` (TwinConfig
    fields), ``prediction_horizon``."""
    from twin_core.twin import TwinConfig, TwinRevision, predict, update
    from twin_core.vessel import VesselParams

    started = time.perf_counter()
    previous = TwinRevision.from_dict(job["previous"])
    samples = np.asarray(job["samples"], float)
    route = _route(job.get("route"))
    cfg = TwinConfig(**job.get("config", {}))
    registered = VesselParams.from_dict(job["registered"]) if job.get("registered") else None
    rev = update(previous, samples[:, 0], samples[:, 1:7], samples[:, 7:9], route=route, config=cfg,
                 drl_estimator=_drl_estimator(), weights_advisor=_weights_advisor(), registered=registered)
    out: dict[str, Any] = {"revision": None, "elapsed_s": 0.0, "solves": 0, "solver_failures": 0}
    if rev is not None:
        out["revision"] = rev.to_dict()
        pred = predict(_nmpc(), rev, samples[-1, 1:7], float(samples[-1, 0]), route, int(job.get("prediction_horizon", 10)))
        out["prediction"] = pred.to_dict()
        out["solves"], out["solver_failures"] = pred.solves, pred.solver_failures
        # the path since the last revision at about 1 Hz, for the live view
        new = samples[samples[:, 0] > (previous.t_s if previous.t_s is not None else -np.inf)]
        step = max(int(round(len(new) / max(new[-1, 0] - new[0, 0], 1e-9))) if len(new) > 1 else 1, 1)
        out["trail"] = new[::step, :3].tolist()
    out["elapsed_s"] = time.perf_counter() - started
    return out


def prediction(job: dict[str, Any]) -> dict[str, Any]:
    """job: ``revision`` (TwinRevision dict), ``state`` (6), ``t_s``, ``route``, ``horizon``."""
    from twin_core.twin import TwinRevision, predict

    rev = TwinRevision.from_dict(job["revision"])
    pred = predict(_nmpc(), rev, job["state"], float(job["t_s"]), _route(job.get("route")), int(job["horizon"]))
    return {**pred.to_dict(), "solves": pred.solves}
