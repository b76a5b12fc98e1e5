"""What the worker processes run: one online-twin pass, one prediction or one what-if, for one vessel.

Functions here take and return the dataclasses of :mod:`service.compute.jobs` (twin_core types and numpy
arrays), which pickle across the process boundary; the policies and the NMPC solver are loaded once
per process and reused. Run on threads of the API's process instead (``TwinWorker(processes=False)``)
they load no policies: :func:`init_process` is what names them.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from service.compute import faults
from service.compute.jobs import PassJob, PassResult, PredictionJob, SimulateJob
from service.settings import Settings
from twin_core.colav import TargetShip
from twin_core.compiled import CompileConfig
from twin_core.guidance import Route
from twin_core.nmpc import NMPCSolver
from twin_core.replay_kernel import use_compile_config
from twin_core.twin import Prediction, TwinRevision
from twin_core.whatif import WhatIf
from twin_core.whatif import simulate as whatif_simulate

if TYPE_CHECKING:
    from twin_core.nmpc import NMPC
    from twin_core.rl.policy import DRLEstimator, WeightsAdvisor


@dataclass(frozen=True)
class ProcessSetup:
    """What a compute process is told when it starts (it pickles to a spawned process or a Ray
    actor): where the policies are (loaded on first use; None: none), its CPU niceness, the
    NMPC's solver for predictions, where the compiled solvers are cached (None: the library's
    default, ``~/.cache/asv-twin``) and the faults injected (:mod:`service.compute.faults`)."""

    weights_policy: str | None = None
    model_policy: str | None = None
    nice: int = 10
    nmpc_solver: NMPCSolver = "rti"
    cache_dir: str | None = None
    faults: str = ""

    @classmethod
    def of(cls, settings: Settings, nice: int | None = None) -> ProcessSetup:
        """The service's ``settings`` (``nice``: in place of ``settings.worker_nice``)."""
        return cls(
            str(settings.weights_policy) if settings.weights_policy else None,
            str(settings.model_policy) if settings.model_policy else None,
            settings.worker_nice if nice is None else nice,
            settings.nmpc_solver,
            str(settings.cache_dir) if settings.cache_dir else None,
            settings.faults,
        )

    def compile_config(self) -> CompileConfig:
        """Where this process's compiled functions are cached."""
        return CompileConfig() if self.cache_dir is None else CompileConfig(cache_dir=Path(self.cache_dir))


@dataclass
class _ProcessState:
    """What this process was told when it started (:func:`init_process`; None: nothing). What it
    loads from it (the policies, the NMPC) is loaded on first use, once: the cached functions below."""

    setup: ProcessSetup | None = None


_PROCESS = _ProcessState()


def init_process(setup: ProcessSetup | None = None, die_with_parent: bool = True) -> None:
    """Process initializer: one torch thread, a lower CPU priority than the API's, and what
    ``setup`` says (policies, solver, cache); ``die_with_parent``: a worker process of the API's
    own (a Ray actor's process belongs to its cluster, which ends it with its owner). Torch is
    imported, with one thread, where a policy is loaded (the prediction process loads none)."""
    setup = setup or ProcessSetup()
    if die_with_parent:
        _die_with_parent()
    # behind the API: requests first, passes with what is left
    try:
        os.nice(setup.nice)
    except OSError:
        pass
    _PROCESS.setup = setup
    use_compile_config(setup.compile_config())
    faults.configure(faults.parse(setup.faults))


def _setup() -> ProcessSetup:
    return _PROCESS.setup or ProcessSetup(nice=0)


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


def _checked_prediction(
    vessel_id: str | None,
    revision: TwinRevision,
    state: Any,
    t_s: float,
    route: Route | None,
    horizon: int,
    targets: tuple[TargetShip, ...] = (),
) -> Prediction:
    """twin_core.twin.predict (``targets`` at ``t_s``), refusing a trajectory that is not finite."""
    from twin_core.twin import predict

    faults.check(faults.FaultKind.NMPC, vessel_id)
    pred = predict(_nmpc(), revision, state, t_s, route, horizon, targets=targets)
    if not (np.all(np.isfinite(pred.states)) and np.all(np.isfinite(pred.inputs))):
        raise FloatingPointError(f"the predicted trajectory is not finite (solver: {pred.solver_status})")
    return pred


def _one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)


@functools.cache
def _weights_advisor() -> WeightsAdvisor | None:
    """The weights policy of the setup, loaded once (None: none there)."""
    from twin_core.rl.policy import WeightsAdvisor

    _one_torch_thread()
    path = _setup().weights_policy
    return WeightsAdvisor(path) if path and os.path.exists(path) else None


@functools.cache
def _drl_estimator() -> DRLEstimator | None:
    """The DRL model estimator of the setup, loaded once (None: none there)."""
    from twin_core.rl.policy import DRLEstimator

    _one_torch_thread()
    path = _setup().model_policy
    return DRLEstimator(path) if path and os.path.exists(path) else None


@functools.cache
def _nmpc() -> NMPC:
    """The NMPC of the setup's solver, built (or loaded from the cache) once."""
    from twin_core.nmpc import NMPC, NMPCConfig

    setup = _setup()
    return NMPC(NMPCConfig.of_solver(setup.nmpc_solver, cache_dir=str(setup.compile_config().cache_dir)))


def warm_up() -> bool:
    """Load everything once so that the first real pass is not the slow one: the policies, the
    NMPC's solvers and the replay kernel (each built, or loaded from the cache, here)."""
    _weights_advisor()
    _drl_estimator()
    return warm_up_requests()


def warm_up_requests() -> bool:
    """What predictions and what-if replays need (the prediction process's warm-up: no policies):
    the NMPC's solvers and the replay kernel, built or loaded from the cache."""
    from twin_core.replay_kernel import replay_kernel

    _nmpc()
    replay_kernel()
    return True


def twin_pass(job: PassJob) -> PassResult:
    """One online-twin pass (twin_core.twin.update) on the job's telemetry window, and the
    prediction from its last sample. The result has the new revision (or None: nothing new) with
    the ``position`` of the last sample (about the job's origin, with its lat/lon), whether it
    estimated, the prediction or why there is none, the trail since the previous revision and
    the compute time."""
    from service.views.positions import position_at
    from twin_core.telemetry import TelemetryWindow
    from twin_core.twin import EstimationBudget, TwinTools, VesselContext, update

    started = time.perf_counter()
    previous = job.previous
    samples = np.asarray(job.samples, float)
    drl = _drl_estimator()
    rev = update(
        previous,
        TelemetryWindow.from_samples(samples),
        VesselContext(route=job.route, registered=job.registered),
        job.config,
        TwinTools(faults.FailingEstimator(drl, job.vessel_id) if drl is not None else None, _weights_advisor()),
        EstimationBudget(allow=job.allow_estimation, force=job.force_estimation),
    )
    if rev is None:
        return PassResult(revision=None, elapsed_s=time.perf_counter() - started)
    last = samples[-1]
    position = position_at(float(last[0]), float(last[1]), float(last[2]), float(last[3]), job.origin)
    prediction, prediction_error = None, None
    try:  # the revision stands without its prediction (reported)
        prediction = _checked_prediction(
            job.vessel_id, rev, samples[-1, 1:7], float(samples[-1, 0]), job.route, job.prediction_horizon, job.targets
        )
    except Exception as exc:  # noqa: BLE001
        prediction_error = f"{type(exc).__name__}: {exc}"[:300]
    # the path since the last revision at about 1 Hz, for the live view
    new = samples[samples[:, 0] > (previous.t_s if previous.t_s is not None else -np.inf)]
    step = max(int(round(len(new) / max(new[-1, 0] - new[0, 0], 1e-9))) if len(new) > 1 else 1, 1)
    trail = new[::step, :3].tolist()
    return PassResult(
        revision=rev,
        elapsed_s=time.perf_counter() - started,
        position=position,
        estimated=rev.last_estimation_t_s != previous.last_estimation_t_s,
        prediction=prediction,
        prediction_error=prediction_error,
        solves=prediction.solves if prediction is not None else 0,
        solver_failures=prediction.solver_failures if prediction is not None else 0,
        solver_retries=prediction.solver_retries if prediction is not None else 0,
        trail=trail,
        targets=job.targets,  # what the prediction kept clear of, for the live view
    )


def simulate(job: SimulateJob) -> WhatIf:
    """A what-if replay (see :class:`service.compute.jobs.SimulateJob`); a model that blows up gives NaN or
    inf quietly (the route refuses it), a ValueError for what the replay cannot take."""
    with np.errstate(over="ignore", invalid="ignore"):
        return whatif_simulate(job.params, job.environment, np.array(job.state, float), job.inputs, job.dt_s, job.winds)


def prediction(job: PredictionJob) -> Prediction:
    """An on-demand prediction (see :class:`service.compute.jobs.PredictionJob`); a FloatingPointError
    for a trajectory that is not finite, the NMPC's exception for one that failed."""
    return _checked_prediction(job.vessel_id, job.revision, job.state, job.t_s, job.route, job.horizon, job.targets)
