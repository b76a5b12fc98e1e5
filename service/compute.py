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

    _die_with_parent()
    torch.set_num_threads(1)
    # behind the API: requests first, passes with what is left
    try:
        os.nice(nice)
    except OSError:
        pass
    _PROCESS["weights_policy"] = weights_policy
    _PROCESS["model_policy"] = model_policy


def _die_with_parent() -> None:
    """Linux: the kernel ends this process when the service's process dies (a kill -9 leaves no
    worker behind to hold the store or the CPU)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent was already gone before the call
            os._exit(0)
    except (OSError, AttributeError):
        pass


def _checked_prediction(vessel_id: str | None, *args, targets: list[dict[str, Any]] | None = None):
    """twin_core.twin.predict (``targets``: TargetShip dicts at the start time), refusing a
    trajectory that is not finite."""
    from service import faults
    from twin_core.colav import TargetShip
    from twin_core.twin import predict

    faults.check("nmpc", vessel_id)
    pred = predict(_nmpc(), *args, targets=[TargetShip.from_dict(t) for t in targets or []])
    if not (np.all(np.isfinite(pred.states)) and np.all(np.isfinite(pred.inputs))):
        raise FloatingPointError(f"the predicted trajectory is not finite (solver: {pred.solver_status})")
    return pred


def _weights_advisor():
    if "weights_advisor" not in _PROCESS:
        from twin_core.rl.policy import WeightsAdvisor

        path = _PROCESS.get("weights_policy")
        _PROCESS["weights_advisor"] = WeightsAdvisor(path) if path and os.path.exists(path) else None
    return _PROCESS["weights_advisor"]


def _drl_estimator():
    if "drl_estimator" not in _PROCESS:
        from twin_core.rl.policy import DRLEstimator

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
    """job: ``vessel_id``, ``previous`` (TwinRevision dict), ``samples`` (n, 9: t x y psi u v r
    tau_u tau_r), ``route`` (dict or None), ``registered`` (the clean-hull params dict), ``config``
    (TwinConfig fields), ``prediction_horizon``, ``targets`` (TargetShip dicts at the last sample's
    t), ``origin`` (the vessel's, or None), ``allow_estimation`` / ``force_estimation`` (the
    scheduler's estimation budget). Returns the revision (or None; its body has the ``position``
    of the last sample, with the origin its x/y are about and its lat/lon), whether it estimated, the prediction
    or why there is none, the compute time."""
    from service.faults import FailingEstimator
    from service.positions import position_at
    from twin_core.geodesy import Origin
    from twin_core.telemetry import TelemetryWindow
    from twin_core.twin import EstimationBudget, TwinConfig, TwinRevision, TwinTools, VesselContext, update
    from twin_core.vessel import VesselParams

    started = time.perf_counter()
    previous = TwinRevision.from_dict(job["previous"])
    samples = np.asarray(job["samples"], float)
    route = _route(job.get("route"))
    cfg = TwinConfig(**job.get("config", {}))
    registered = VesselParams.from_dict(job["registered"]) if job.get("registered") else None
    vessel_id = job.get("vessel_id")
    drl = _drl_estimator()
    rev = update(
        previous,
        TelemetryWindow.from_samples(samples),
        VesselContext(route=route, registered=registered),
        cfg,
        TwinTools(FailingEstimator(drl, vessel_id) if drl is not None else None, _weights_advisor()),
        EstimationBudget(allow=bool(job.get("allow_estimation", True)), force=bool(job.get("force_estimation", False))),
    )
    out: dict[str, Any] = {
        "revision": None,
        "elapsed_s": 0.0,
        "solves": 0,
        "solver_failures": 0,
        "prediction": None,
        "prediction_error": None,
    }
    if rev is not None:
        last = samples[-1]
        out["revision"] = {
            **rev.to_dict(),
            "position": position_at(
                float(last[0]), float(last[1]), float(last[2]), float(last[3]), Origin.from_dict(job.get("origin"))
            ),
        }
        out["estimated"] = rev.last_estimation_t_s != previous.last_estimation_t_s
        try:  # the revision stands without its prediction (reported)
            pred = _checked_prediction(
                vessel_id,
                rev,
                samples[-1, 1:7],
                float(samples[-1, 0]),
                route,
                int(job.get("prediction_horizon", 10)),
                targets=job.get("targets"),
            )
        except Exception as exc:  # noqa: BLE001
            out["prediction_error"] = f"{type(exc).__name__}: {exc}"[:300]
        else:
            out["prediction"] = pred.to_dict()
            out["solves"], out["solver_failures"] = pred.solves, pred.solver_failures
        # the path since the last revision at about 1 Hz, for the live view
        new = samples[samples[:, 0] > (previous.t_s if previous.t_s is not None else -np.inf)]
        step = max(int(round(len(new) / max(new[-1, 0] - new[0, 0], 1e-9))) if len(new) > 1 else 1, 1)
        out["trail"] = new[::step, :3].tolist()
        out["targets"] = job.get("targets") or []  # what the prediction kept clear of, for the live view
    out["elapsed_s"] = time.perf_counter() - started
    return out


def prediction(job: dict[str, Any]) -> dict[str, Any]:
    """job: ``vessel_id``, ``revision`` (TwinRevision dict), ``state`` (6), ``t_s``, ``route``, ``horizon``,
    ``targets`` (TargetShip dicts at ``t_s``)."""
    from twin_core.twin import TwinRevision

    rev = TwinRevision.from_dict(job["revision"])
    pred = _checked_prediction(
        job.get("vessel_id"),
        rev,
        job["state"],
        float(job["t_s"]),
        _route(job.get("route")),
        int(job["horizon"]),
        targets=job.get("targets"),
    )
    return {**pred.to_dict(), "solves": pred.solves}
