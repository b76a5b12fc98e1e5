"""Request and response bodies of API v1, in one place."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from service.api.schemas_environment import EnvironmentOut
from twin_core.vessel import PARAM_NAMES

VESSEL_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"

#: accepted magnitudes of telemetry (beyond them a sample is an error, not a vessel)
LIMITS = {
    "t": (0.0, 1.0e10),  # s, vessel clock (0 = wherever the gateway starts counting, or unix time)
    "x": (-1.0e7, 1.0e7),  # m north of the vessel's origin
    "y": (-1.0e7, 1.0e7),  # m east
    "lat": (-90.0, 90.0),  # deg north (instead of x, y: needs the vessel's origin)
    "lon": (-180.0, 180.0),  # deg east
    "psi": (-2.0 * math.pi, 2.0 * math.pi),  # rad; wrapped to [-pi, pi) on the way in
    "u": (-10.0, 30.0),  # m/s
    "v": (-15.0, 15.0),  # m/s
    "r": (-3.0, 3.0),  # rad/s
    "tau_u": (-1.0e6, 1.0e6),  # N
    "tau_r": (-1.0e6, 1.0e6),  # N m
    # the optional sensor fields (twin_core.telemetry.SENSOR_FIELDS)
    "u_w": (-10.0, 30.0),  # m/s, surge relative to the water (a speed log)
    "v_w": (-15.0, 15.0),  # m/s, sway relative to the water (a two-axis log)
    "wind_speed_mps": (0.0, 80.0),  # m/s, apparent wind (an anemometer)
    "wind_angle_rad": (-2.0 * math.pi, 2.0 * math.pi),  # rad FROM off the bow; wrapped to [-pi, pi)
}

#: what the optional sensor fields of a sample are (the schemas' descriptions, in and out)
SENSOR_DESCRIPTIONS = {
    "u_w": "m/s: surge velocity relative to the water (a speed log: NMEA VHW or VBW)",
    "v_w": "m/s: sway velocity relative to the water, positive to starboard (a two-axis log: NMEA VBW)",
    "wind_speed_mps": "m/s: apparent wind speed (an anemometer: NMEA MWV)",
    "wind_angle_rad": "rad: the angle the apparent wind comes FROM off the bow, positive to starboard, in [-pi, pi)",
}
#: the inputs of a sample: optional, for vessels that do not report their actuators
TAU_DESCRIPTIONS = {
    name: f"{what}, within [-1e6, 1e6]; optional: leave it out when the vessel does not report it (stored as "
    "absent, never 0; the twin identifies no hull from samples without both inputs; null is refused)"
    for name, what in (("tau_u", "N: surge force applied from t on"), ("tau_r", "N m: yaw moment applied from t on"))
}
HEADING_FROM_COG_DESCRIPTION = (
    "true: psi is the course over ground, not a measured heading (a gateway's approximation for a vessel "
    "without a heading sensor; its v is 0 by construction): the twin reads no sway or yaw from such samples"
)
#: in a posted sample: which field a sensor field needs beside it
_SENSOR_NEEDS = {"u_w": None, "v_w": "u_w", "wind_speed_mps": "wind_angle_rad", "wind_angle_rad": "wind_speed_mps"}


def _bounded(name: str, required: bool = True, description: str | None = None):
    lo, hi = LIMITS[name]
    # an optional field defaults to None but is still typed float: an explicit null is refused
    return Field(... if required else None, ge=lo, le=hi, allow_inf_nan=False, description=description)


def _sensor(name: str):
    lo, hi = LIMITS[name]
    needs = _SENSOR_NEEDS[name]
    if name == "wind_angle_rad":
        text = SENSOR_DESCRIPTIONS[name].replace("in [-pi, pi)", "within [-2 pi, 2 pi], wrapped to [-pi, pi)")
    else:
        text = f"{SENSOR_DESCRIPTIONS[name]}, within [{lo:g}, {hi:g}]"
    text += "; optional: leave it out when not measured (null is refused)"
    return _bounded(name, required=False, description=text + (f", only with {needs}" if needs else ""))


def wrap_pi(v: float) -> float:
    """An angle [rad] wrapped to [-pi, pi)."""
    w = (v + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w  # (just below -pi the modulo rounds up to +pi)


#: in the JSON schema: a position is x and y, or lat and lon (never both)
POSITION_SCHEMA: dict[str, Any] = {"oneOf": [{"required": ["x", "y"]}, {"required": ["lat", "lon"]}]}


def _one_position(model: Sample | TargetIn) -> None:
    """x and y, or lat and lon: one pair, whole. Messages start with the field they name."""
    xy = (model.x is not None, model.y is not None)
    geo = (model.lat is not None, model.lon is not None)
    if any(geo) and any(xy):
        raise ValueError(f"{'lat' if geo[0] else 'lon'}: give x and y, or lat and lon, not both")
    if any(geo):
        if not all(geo):
            raise ValueError(f"{'lon' if geo[0] else 'lat'}: Field required (lat and lon come together)")
        return
    if not all(xy):
        raise ValueError(f"{'y' if xy[0] else 'x'}: Field required (a position is x and y, or lat and lon)")


def _sensors_together(model: Sample) -> None:
    """v_w only with u_w, the wind speed and angle together. Messages start with the missing field."""
    if model.v_w is not None and model.u_w is None:
        raise ValueError("u_w: Field required (v_w comes with u_w: a two-axis log gives both)")
    if (model.wind_speed_mps is None) != (model.wind_angle_rad is None):
        missing = "wind_angle_rad" if model.wind_angle_rad is None else "wind_speed_mps"
        raise ValueError(f"{missing}: Field required (wind_speed_mps and wind_angle_rad come together)")


class Sample(BaseModel):
    """One telemetry sample: the position (NED ``x``/``y`` in m, or ``lat``/``lon`` in deg about
    the vessel's origin), heading (``heading_from_cog``: it is the course over ground), body
    velocities over ground and, when the vessel reports them, the inputs applied from ``t`` on;
    optionally what a speed log (``u_w``, ``v_w``) and an anemometer (``wind_speed_mps``,
    ``wind_angle_rad``: the apparent wind) measured at ``t``."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=POSITION_SCHEMA)

    t: float = _bounded("t")
    x: float = _bounded("x", required=False)
    y: float = _bounded("y", required=False)
    lat: float = _bounded("lat", required=False)
    lon: float = _bounded("lon", required=False)
    psi: float = _bounded("psi")
    u: float = _bounded("u")
    v: float = _bounded("v")
    r: float = _bounded("r")
    tau_u: float = _bounded("tau_u", required=False, description=TAU_DESCRIPTIONS["tau_u"])
    tau_r: float = _bounded("tau_r", required=False, description=TAU_DESCRIPTIONS["tau_r"])
    heading_from_cog: bool = Field(False, description=HEADING_FROM_COG_DESCRIPTION)
    u_w: float = _sensor("u_w")
    v_w: float = _sensor("v_w")
    wind_speed_mps: float = _sensor("wind_speed_mps")
    wind_angle_rad: float = _sensor("wind_angle_rad")

    @field_validator("psi", "wind_angle_rad")
    @classmethod
    def _wrap_angle(cls, v: float) -> float:
        return wrap_pi(v)

    @model_validator(mode="after")
    def _position(self) -> Sample:
        _one_position(self)
        _sensors_together(self)
        return self


class PositionOut(BaseModel):
    """Where the vessel was at ``t``: NED metres, heading, and lat/lon when it has an origin."""

    t: float
    x: float
    y: float
    psi: float
    lat: float | None = None
    lon: float | None = None


def _sensor_out(name: str):
    return Field(None, description=f"{SENSOR_DESCRIPTIONS[name]}; null where the sample had none")


class SampleOut(PositionOut):
    """A stored sample: NED position, and its latitude/longitude when the vessel has an origin
    (null otherwise); the inputs and the sensor fields null where the sample had none."""

    u: float
    v: float
    r: float
    tau_u: float | None = Field(None, description="N; null: the vessel did not report it")
    tau_r: float | None = Field(None, description="N m; null: the vessel did not report it")
    heading_from_cog: bool = Field(False, description=HEADING_FROM_COG_DESCRIPTION)
    u_w: float | None = _sensor_out("u_w")
    v_w: float | None = _sensor_out("v_w")
    wind_speed_mps: float | None = _sensor_out("wind_speed_mps")
    wind_angle_rad: float | None = _sensor_out("wind_angle_rad")


class TelemetryBatch(BaseModel):
    """A batch of telemetry samples of one vessel, ``t`` strictly increasing (and not ahead of the
    service's clock by more than the allowed skew)."""

    model_config = ConfigDict(extra="forbid")

    samples: list[Sample] = Field(..., min_length=1)

    @model_validator(mode="after")
    def _increasing(self, info: ValidationInfo) -> TelemetryBatch:
        s = self.samples
        for i in range(1, len(s)):
            if not s[i].t > s[i - 1].t:
                raise ValueError(
                    f"samples[{i}].t: t must increase strictly within a batch ({s[i].t} after {s[i - 1].t})"
                )
        # the service passes max_t (its clock + the allowed skew); t increases, so the last tells
        max_t = (info.context or {}).get("max_t")
        if max_t is not None and s and s[-1].t > max_t:
            i = next(k for k in range(len(s)) if s[k].t > max_t)
            raise ValueError(
                f"samples[{i}].t: {s[i].t} is in the future (the vessel clock counts from the unix "
                f"epoch or later, so t cannot exceed the service's unix time + the allowed skew, {max_t:.0f})"
            )
        return self


class ErrorItem(BaseModel):
    """One error of a 422: its pydantic location, the field it names, the reason and the error type."""

    loc: list[str | int]
    field: str
    msg: str
    type: str | None = None


class ErrorOut(BaseModel):
    """Every refusal (4xx, 503): ``message`` is ``"<field>: <reason>"``."""

    detail: str | list[ErrorItem]
    message: str
    field: str | None = None


class ReadTokenCreate(BaseModel):
    """A read-only token to issue: for ``vessel_id``, or for the fleet (absent or null)."""

    model_config = ConfigDict(extra="forbid")

    #: the vessel the token may read; absent or null: every vessel (and /metrics)
    vessel_id: str | None = Field(None, pattern=VESSEL_ID_PATTERN)
    label: str | None = Field(None, max_length=200)


class ReadTokenOut(BaseModel):
    """A read-only token as listed (never the token itself); ``created_at`` unix time, s."""

    token_id: str
    vessel_id: str | None
    label: str | None
    created_at: float


class ReadTokenCreated(ReadTokenOut):
    """A newly issued read-only token, with the token (shown once)."""

    token: str = Field(..., description="shown once; stored hashed")


class GatewayTokenOut(BaseModel):
    """A vessel's new gateway token."""

    vessel_id: str
    gateway_token: str = Field(..., description="the new token, shown once; the old one no longer works")


class IngestResponse(BaseModel):
    """A telemetry batch as stored: samples new (``accepted``) and already stored (``duplicates``),
    and the batch's last ``t`` (s)."""

    accepted: int
    duplicates: int
    last_t: float | None


class OriginIn(BaseModel):
    """The geodetic point of the vessel's NED origin (WGS84, on the sea surface)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    lat: float = Field(..., ge=-90.0, le=90.0, allow_inf_nan=False, description="deg north")
    lon: float = Field(..., ge=-180.0, le=180.0, allow_inf_nan=False, description="deg east")


class VesselCreate(BaseModel):
    """A vessel to register: its id, a name, the model (Telemetron) with overrides, an origin."""

    model_config = ConfigDict(extra="forbid")

    vessel_id: str = Field(..., pattern=VESSEL_ID_PATTERN)
    name: str | None = Field(None, max_length=200)
    model: Literal["telemetron"] = "telemetron"
    #: where the vessel's NED frame is on the Earth; without it, positions are x/y only
    origin: OriginIn | None = None
    #: overrides of the Telemetron values, by PARAM_NAMES
    params: dict[str, float] | None = None

    @field_validator("params")
    @classmethod
    def _param_names(cls, v: dict[str, float] | None) -> dict[str, float] | None:
        if v is None:
            return v
        unknown = sorted(set(v) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; names are {list(PARAM_NAMES)}")
        bad = [k for k, x in v.items() if not math.isfinite(x)]
        if bad:
            raise ValueError(f"parameter(s) {bad} must be finite")
        return v


class RouteIn(BaseModel):
    """Waypoints in NED metres (``waypoints``: [x north, y east]) or, for a vessel with an origin,
    in degrees (``waypoints_latlon``: [lat, lon]); one speed per leg."""

    model_config = ConfigDict(extra="forbid")

    waypoints: list[tuple[float, float]] | None = Field(None, min_length=2, max_length=1000)
    waypoints_latlon: list[tuple[float, float]] | None = Field(None, min_length=2, max_length=1000)
    speeds: list[float] = Field(..., min_length=1, max_length=999)

    @model_validator(mode="after")
    def _shape(self) -> RouteIn:
        if (self.waypoints is None) == (self.waypoints_latlon is None):
            raise ValueError("waypoints: give waypoints ([x, y] m) or waypoints_latlon ([lat, lon] deg), one of them")
        points = self.waypoints if self.waypoints is not None else self.waypoints_latlon
        assert points is not None  # (one of the two, just checked)
        if len(self.speeds) != len(points) - 1:
            raise ValueError(f"speeds: need one speed per leg ({len(points) - 1}), got {len(self.speeds)}")
        for i, (a, b) in enumerate(points):
            if self.waypoints is not None and not (
                math.isfinite(a) and math.isfinite(b) and max(abs(a), abs(b)) <= 1.0e7
            ):
                raise ValueError(f"waypoints[{i}]: coordinates must be finite metres within 1e7")
            if self.waypoints_latlon is not None and not (abs(a) <= 90.0 and abs(b) <= 180.0):  # (NaN fails too)
                raise ValueError(f"waypoints_latlon[{i}]: must be [lat, lon] with |lat| <= 90 and |lon| <= 180 deg")
        for i, v in enumerate(self.speeds):
            if not (math.isfinite(v) and 0.0 < v <= 30.0):
                raise ValueError(f"speeds[{i}]: must be in (0, 30] m/s, got {v}")
        return self


class VesselOut(BaseModel):
    """A registered vessel: its model (``params`` by name), route, origin, when it was registered
    (unix s), the telemetry stored (count, newest ``t``) and its latest revision's number."""

    vessel_id: str
    name: str | None
    model: str
    params: dict[str, float]
    route: dict[str, Any] | None
    origin: dict[str, float] | None = Field(None, description="{lat, lon} of the NED origin, deg")
    created_at: float
    telemetry_count: int
    last_t: float | None
    revision: int | None


class VesselCreated(VesselOut):
    """A newly registered vessel, with its gateway token (shown once)."""

    gateway_token: str = Field(..., description="shown once; stored hashed")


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


class Page(BaseModel):
    """A page of a listing, oldest first; ``next_since`` continues it (null on the last page)."""

    items: list[dict[str, Any]]
    next_since: float | int | None


class TargetIn(BaseModel):
    """One report of another ship (an AIS target): where it was at ``t`` (the vessel's telemetry
    clock), its course and speed over ground; predicted at constant velocity from there."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=POSITION_SCHEMA)

    target_id: str = Field(..., pattern=r"^[A-Za-z0-9_.\-]{1,64}$", description="e.g. the MMSI")
    t: float = _bounded("t")
    x: float = _bounded("x", required=False)
    y: float = _bounded("y", required=False)
    lat: float = _bounded("lat", required=False)
    lon: float = _bounded("lon", required=False)
    sog_mps: float = Field(..., ge=0.0, le=60.0, allow_inf_nan=False, description="speed over ground, m/s")
    cog_rad: float = Field(
        ...,
        ge=-2.0 * math.pi,
        le=2.0 * math.pi,
        allow_inf_nan=False,
        description="course over ground, rad from north, clockwise",
    )
    length_m: float = Field(10.0, gt=0.0, le=500.0, allow_inf_nan=False)
    name: str | None = Field(None, max_length=64)

    @model_validator(mode="after")
    def _position(self) -> TargetIn:
        _one_position(self)
        return self


class TargetsIn(BaseModel):
    """Reports of other ships (1 to 1000)."""

    model_config = ConfigDict(extra="forbid")

    targets: list[TargetIn] = Field(..., min_length=1, max_length=1000)


class TargetsAck(BaseModel):
    """Target reports as stored."""

    accepted: int = Field(..., description="reports newer than the stored one of their target")
    stale: int = Field(..., description="reports not newer than the stored one (left as it was)")
    active: int = Field(..., description="targets the prediction now keeps clear of")


class TargetOut(BaseModel):
    """A vessel's target (the newest report of it), its age and whether it is still an obstacle."""

    target_id: str
    t: float
    x: float
    y: float
    lat: float | None = None
    lon: float | None = None
    sog_mps: float
    cog_rad: float
    length_m: float
    name: str | None
    age_s: float = Field(..., description="vessel time since the report")
    active: bool = Field(..., description="younger than the expiry (ASV_TWIN_TARGET_TTL_S)")


class TargetsOut(BaseModel):
    """A vessel's AIS targets, their ages counted to its latest sample."""

    vessel_id: str
    t_s: float | None = Field(..., description="the vessel time the ages count to (its latest sample)")
    ttl_s: float
    targets: list[TargetOut]


class TelemetryPage(BaseModel):
    """A page of stored telemetry, oldest first."""

    items: list[SampleOut]
    next_since: float | None = Field(None, description="pass as since= for the next page; null on the last")
