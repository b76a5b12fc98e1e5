"""The twin as served: a revision (model, uncertainty, disturbance estimate, environment, the
worker's status), the recommended NMPC weights and a predicted trajectory. The environment is
:meth:`twin_core.environment.Environment.to_dict`, each part with its units and conventions."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from service.api.schemas.common import PositionOut


class CurrentOut(BaseModel):
    """The current over ground in NED, where it flows TO (m/s), with its standard deviation."""

    north_mps: float = Field(..., description="m/s: the current's velocity over ground toward north")
    east_mps: float = Field(..., description="m/s: the current's velocity over ground toward east")
    std_mps: float = Field(
        ..., description="m/s: the estimate's standard deviation per axis (0: calm water assumed, or a given current)"
    )


class WindOut(BaseModel):
    """The true wind (over ground, not as the moving hull feels it): its speed and where it comes
    FROM, derived from the latest apparent wind an anemometer measured and the vessel's own motion."""

    speed_mps: float = Field(..., description="m/s: true wind speed")
    from_rad: float = Field(
        ..., description="rad: the direction the true wind comes FROM, clockwise from north, in [-pi, pi)"
    )


class WindCoefficientsOut(BaseModel):
    """The hull's wind-force coefficients (Isherwood / Blendermann shapes, Fossen 2021 ch. 10.1)
    and the areas they refer to: from the apparent wind (speed V, angle g FROM off the bow),
    ``X = -c_x cos(g) q A_F``, ``Y = -c_y sin(g) q A_L``, ``N = -c_n sin(2 g) q A_L L`` with
    ``q = rho_air V^2 / 2``."""

    c_x: float = Field(..., description="surge coefficient (dimensionless), with the frontal area")
    c_y: float = Field(..., description="sway coefficient (dimensionless), with the lateral area")
    c_n: float = Field(..., description="yaw coefficient (dimensionless), with the lateral area and the length")
    frontal_area_m2: float = Field(..., description="m2: A_F, the frontal projected area above water")
    lateral_area_m2: float = Field(..., description="m2: A_L, the lateral projected area above water")
    length_m: float = Field(..., description="m: L, the length the yaw moment refers to")


class EnvironmentOut(BaseModel):
    """The environment the twin holds for the vessel (calm water, no wind known, until it has
    estimated one): the current, the latest true wind, the hull's wind coefficients and a bias
    force for what no model explains, and the mean wave drift as six heading harmonics."""

    current: CurrentOut
    wind: WindOut | None = Field(..., description="null: no wind known (no anemometer): no wind force")
    wind_coefficients: WindCoefficientsOut
    bias_force: list[float] = Field(
        ..., min_length=3, max_length=3, description="[X (N), Y (N), N (N m)]: a body-frame force on the hull"
    )
    wave_drift: list[float] = Field(
        ...,
        min_length=6,
        max_length=6,
        description=(
            "[h0, h1, h2, h3 (N), h4, h5 (N m)]: the mean wave drift at heading psi (rad from north) is "
            "X = h0 cos psi + h1 sin psi, Y = h2 cos psi + h3 sin psi, N = h4 cos 2psi + h5 sin 2psi "
            "(a body force that turns with the heading: a sea from one direction)"
        ),
    )


class GroupedParams(BaseModel):
    """A model's parameters: masses by name, each damping group as [u, v, r]."""

    m11: float
    m22: float
    m23: float
    m32: float
    m33: float
    d_l: list[float]
    d_q: list[float]
    d_c: list[float]


class TwinOut(BaseModel):
    """A vessel's latest twin revision: the model, its uncertainty, the disturbance estimate
    ([N, N, N m], body frame), the prediction error (m), drift, the environment (EnvironmentOut)
    and the worker's status."""

    vessel_id: str
    revision: int
    updated_at: float
    t_s: float | None
    position: PositionOut | None = Field(None, description="the last sample the revision has seen")
    last_estimation_t_s: float | None = Field(None, description="vessel time of the latest estimation's data")
    params: GroupedParams
    estimator: str
    uncertainty: dict[str, Any] | None = None
    disturbance_estimate: list[float]
    prediction_error: dict[str, Any]
    drift_detected: bool
    estimator_errors: dict[str, str] = Field(default_factory=dict)
    environment: EnvironmentOut = Field(..., description="the current, true wind, wind coefficients and bias it holds")
    knowledge: dict[str, Any] | None = Field(
        None,
        description=(
            "which parts of the vessel its latest telemetry lets the twin know: hull, current, wind, each "
            "{known, how} (how: measured, identified, or why not, e.g. a vessel that does not report its "
            "actuators), and prediction_inputs (what drives the predicted trajectories); null before the first pass"
        ),
    )
    worker: dict[str, Any] | None = Field(
        None,
        description=(
            "the vessel's online-twin worker: in_flight, passes, faults, last_error, lag_s, last_pass_s, "
            "prediction_error, estimations_deferred, compute (where that replica's passes run: executor, "
            "and per pool, passes and predictions, the processes or Ray actors up and pending, with "
            "cpus_per_actor on Ray), and replica (the replica that runs the vessel; on "
            "another replica, its status as that one last wrote it, at most a heartbeat old); null while "
            "no replica runs the vessel"
        ),
    )


class WeightsOut(BaseModel):
    """The NMPC weights a revision recommends: the diagonals of Q (6), R (2) and W (6)."""

    vessel_id: str
    revision: int
    Q: list[float]
    R: list[float]
    W: list[float]


class PredictionOut(BaseModel):
    """A predicted trajectory: ``t`` (s), ``states`` [x, y, psi, u, v, r] (N+1), ``inputs``
    [tau_u, tau_r] (N), the solver's status, failed solves and solves retried."""

    vessel_id: str
    revision: int
    horizon: int
    dt_s: float
    t: list[float]
    states: list[list[float]]
    inputs: list[list[float]]
    solver_status: str
    solver_failures: int
    solver_retries: int = Field(
        0, description="solves the exact-Hessian SQP failed and the Gauss-Newton SQP solved again"
    )
    input_model: str = Field(
        "", description="what drives the trajectory: the NMPC on the twin's model (never the vessel's own inputs)"
    )
    geodetic: list[list[float]] | None = Field(
        None, description="[lat, lon] (deg) of each state, when the vessel has an origin"
    )
    targets: list[dict[str, Any]] = Field(
        default_factory=list, description="the AIS targets the NMPC kept clear of, at the first t"
    )
