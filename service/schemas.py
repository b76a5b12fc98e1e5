"""Request and response bodies of API v1, in one place."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from twin_core.vessel import PARAM_NAMES

VESSEL_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"

#: accepted magnitudes of telemetry (beyond them a sample is an error, not a vessel)
LIMITS = {
    "t": (0.0, 1.0e10),  # s, vessel clock (0 = wherever the gateway starts counting, or unix time)
    "x": (-1.0e7, 1.0e7),  # m north of the vessel's origin
    "y": (-1.0e7, 1.0e7),  # m east
    "psi": (-2.0 * math.pi, 2.0 * math.pi),  # rad; wrapped to [-pi, pi) on the way in
    "u": (-10.0, 30.0),  # m/s
    "v": (-15.0, 15.0),  # m/s
    "r": (-3.0, 3.0),  # rad/s
    "tau_u": (-1.0e6, 1.0e6),  # N
    "tau_r": (-1.0e6, 1.0e6),  # N m
}


def _bounded(name: str):
    lo, hi = LIMITS[name]
    return Field(..., ge=lo, le=hi, allow_inf_nan=False)


class Sample(BaseModel):
    """One telemetry sample: NED pose, body velocities and the inputs applied from ``t`` on."""

    model_config = ConfigDict(extra="forbid", strict=True)

    t: float = _bounded("t")
    x: float = _bounded("x")
    y: float = _bounded("y")
    psi: float = _bounded("psi")
    u: float = _bounded("u")
    v: float = _bounded("v")
    r: float = _bounded("r")
    tau_u: float = _bounded("tau_u")
    tau_r: float = _bounded("tau_r")

    @field_validator("psi")
    @classmethod
    def _wrap_heading(cls, v: float) -> float:
        w = (v + math.pi) % (2.0 * math.pi) - math.pi
        return w - 2.0 * math.pi if w >= math.pi else w  # (just below -pi the modulo rounds up to +pi)


class TelemetryBatch(BaseModel):
    model_config = ConfigDict(extra="forbid")

    samples: list[Sample] = Field(..., min_length=1)

    @model_validator(mode="after")
    def _increasing(self, info: ValidationInfo) -> "TelemetryBatch":
        s = self.samples
        for i in range(1, len(s)):
            if not s[i].t > s[i - 1].t:
                raise ValueError(f"samples[{i}].t: t must increase strictly within a batch "
                                 f"({s[i].t} after {s[i - 1].t})")
        # the service passes max_t (its clock + the allowed skew); t increases, so the last tells
        max_t = (info.context or {}).get("max_t")
        if max_t is not None and s and s[-1].t > max_t:
            i = next(k for k in range(len(s)) if s[k].t > max_t)
            raise ValueError(f"samples[{i}].t: {s[i].t} is in the future (the vessel clock counts from the unix "
                             f"epoch or later, so t cannot exceed the service's unix time + the allowed skew, {max_t:.0f})")
        return self


class ErrorItem(BaseModel):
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
    model_config = ConfigDict(extra="forbid")

    #: the vessel the token may read; absent or null: every vessel (and /metrics)
    vessel_id: str | None = Field(None, pattern=VESSEL_ID_PATTERN)
    label: str | None = Field(None, max_length=200)


class ReadTokenOut(BaseModel):
    token_id: str
    vessel_id: str | None
    label: str | None
    created_at: float


class ReadTokenCreated(ReadTokenOut):
    token: str = Field(..., description="shown once; stored hashed")


class GatewayTokenOut(BaseModel):
    vessel_id: str
    gateway_token: str = Field(..., description="the new token, shown once; the old one no longer works")


class IngestResponse(BaseModel):
    accepted: int
    duplicates: int
    last_t: float | None


class VesselCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    vessel_id: str = Field(..., pattern=VESSEL_ID_PATTERN)
    name: str | None = Field(None, max_length=200)
    model: Literal["telemetron"] = "telemetron"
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
    model_config = ConfigDict(extra="forbid")

    waypoints: list[tuple[float, float]] = Field(..., min_length=2, max_length=1000)
    speeds: list[float] = Field(..., min_length=1, max_length=999)

    @model_validator(mode="after")
    def _shape(self) -> "RouteIn":
        if len(self.speeds) != len(self.waypoints) - 1:
            raise ValueError(f"speeds: need one speed per leg ({len(self.waypoints) - 1}), got {len(self.speeds)}")
        for i, (x, y) in enumerate(self.waypoints):
            if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > 1.0e7:
                raise ValueError(f"waypoints[{i}]: coordinates must be finite metres within 1e7")
        for i, s in enumerate(self.speeds):
            if not (math.isfinite(s) and 0.0 < s <= 30.0):
                raise ValueError(f"speeds[{i}]: must be in (0, 30] m/s, got {s}")
        return self


class VesselOut(BaseModel):
    vessel_id: str
    name: str | None
    model: str
    params: dict[str, float]
    route: dict[str, Any] | None
    created_at: float
    telemetry_count: int
    last_t: float | None
    revision: int | None


class VesselCreated(VesselOut):
    gateway_token: str = Field(..., description="shown once; stored hashed")


class GroupedParams(BaseModel):
    m11: float
    m22: float
    m23: float
    m32: float
    m33: float
    d_l: list[float]
    d_q: list[float]
    d_c: list[float]


class TwinOut(BaseModel):
    vessel_id: str
    revision: int
    updated_at: float
    t_s: float | None
    last_estimation_t_s: float | None = Field(None, description="vessel time of the latest estimation's data")
    params: GroupedParams
    estimator: str
    uncertainty: dict[str, Any] | None = None
    disturbance_estimate: list[float]
    prediction_error: dict[str, Any]
    drift_detected: bool
    estimator_errors: dict[str, str] = Field(default_factory=dict)
    worker: dict[str, Any] | None = None


class WeightsOut(BaseModel):
    vessel_id: str
    revision: int
    Q: list[float]
    R: list[float]
    W: list[float]


class PredictionOut(BaseModel):
    vessel_id: str
    revision: int
    horizon: int
    dt_s: float
    t: list[float]
    states: list[list[float]]
    inputs: list[list[float]]
    solver_status: str
    solver_failures: int


class Page(BaseModel):
    items: list[dict[str, Any]]
    next_since: float | int | None


class TelemetryPage(BaseModel):
    items: list[Sample]
    next_since: float | None = Field(None, description="pass as since= for the next page; null on the last")
