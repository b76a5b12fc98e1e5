"""What crosses the process boundary between the worker (:mod:`service.compute.worker`, in the API's
process) and the worker processes (:mod:`service.compute.passes`): a pass, a prediction or a what-if to
run, and what came of it. Plain dataclasses of twin_core's types and numpy arrays, so they pickle."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin_core.colav import TargetShip
from twin_core.environment import Environment
from twin_core.geodesy import Origin
from twin_core.guidance import Route
from twin_core.twin import Prediction, TwinConfig, TwinRevision
from twin_core.vessel import VesselParams


@dataclass(frozen=True)
class PassJob:
    """One online-twin pass of one vessel (:func:`service.compute.passes.twin_pass`).

    * ``previous``: the vessel's latest revision, the state the pass starts from;
    * ``samples``: its telemetry window, (n, 14) rows of t x y psi u v r tau_u tau_r u_w v_w
      wind_speed_mps wind_angle_rad heading_from_cog (:data:`twin_core.telemetry.SAMPLE_COLUMNS`,
      NaN where a sample has no input, sensor field or flag), oldest first;
    * ``route``: the vessel's route (NED metres), or None; ``registered``: its clean-hull model;
    * ``config``: the twin's settings (window, estimation interval, validation);
    * ``allow_estimation`` / ``force_estimation``: the scheduler's estimation budget (may this
      pass estimate; must it, a deferred estimation catching up);
    * ``origin``: the vessel's origin now (the revision's position is about it), or None;
    * ``targets``: the AIS targets the pass's prediction keeps clear of, at the last sample's t;
    * ``prediction_horizon``: steps (1 s) of the pass's prediction."""

    vessel_id: str
    previous: TwinRevision
    samples: np.ndarray
    route: Route | None
    registered: VesselParams | None
    config: TwinConfig
    allow_estimation: bool = True
    force_estimation: bool = False
    origin: Origin | None = None
    targets: tuple[TargetShip, ...] = ()
    prediction_horizon: int = 10


@dataclass(frozen=True)
class PassResult:
    """What a pass made: the new ``revision`` (None: nothing new to publish) with ``position``,
    the last sample as :func:`service.views.positions.position_at` stores it; whether it ``estimated``
    (a new model fit); its ``prediction`` (None, with ``prediction_error`` saying why: the
    revision stands without one), the NMPC ``solves``, ``solver_failures`` and ``solver_retries`` of it; the
    ``trail`` of the path since the previous revision at about 1 Hz, [[t, x, y], ...] (s, m); the
    ``targets`` the prediction kept clear of; ``elapsed_s``, the pass's compute time (s)."""

    revision: TwinRevision | None
    elapsed_s: float
    position: dict[str, Any] | None = None
    estimated: bool = False
    prediction: Prediction | None = None
    prediction_error: str | None = None
    solves: int = 0
    solver_failures: int = 0
    solver_retries: int = 0
    trail: list[list[float]] = field(default_factory=list)
    targets: tuple[TargetShip, ...] = ()

    def body(self) -> dict[str, Any]:
        """The revision's JSON document as the store keeps it: ``TwinRevision.to_dict()`` and
        the ``position``. Only for a result with a revision."""
        if self.revision is None:
            raise ValueError("a pass without a revision has no body")
        return {**self.revision.to_dict(), "position": self.position}


@dataclass(frozen=True)
class PredictionJob:
    """An on-demand prediction (:func:`service.compute.passes.prediction`): ``horizon`` steps of 1 s
    from ``state`` [x, y, psi, u, v, r] (m, rad, m/s, rad/s) at vessel time ``t_s`` with the
    twin of ``revision``, along ``route`` (or holding heading and speed), keeping clear of
    ``targets`` (at ``t_s``)."""

    vessel_id: str
    revision: TwinRevision
    state: tuple[float, ...]
    t_s: float
    route: Route | None
    horizon: int
    targets: tuple[TargetShip, ...] = ()


@dataclass(frozen=True)
class SimulateJob:
    """A what-if replay (:func:`service.compute.passes.simulate`, :func:`twin_core.whatif.simulate`): the
    model ``params`` in ``environment`` from ``state`` [x, y, psi, u, v, r], each row of ``inputs``
    (n, 2) [tau_u, tau_r] held for ``dt_s``; ``winds`` (n, 2) [speed, FROM] per row, or None (the
    environment's wind, held)."""

    params: VesselParams
    environment: Environment
    state: tuple[float, ...]
    inputs: np.ndarray
    dt_s: float
    winds: np.ndarray | None = None
