"""Telemetry in and out: a sample (position, heading, velocities, the inputs when reported, the
optional sensor fields), a batch, its acknowledgement and the pages of stored samples."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from service.api.schemas.common import LIMITS, POSITION_SCHEMA, PositionOut, bounded, one_position, wrap_pi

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


def _sensor(name: str):
    lo, hi = LIMITS[name]
    needs = _SENSOR_NEEDS[name]
    if name == "wind_angle_rad":
        text = SENSOR_DESCRIPTIONS[name].replace("in [-pi, pi)", "within [-2 pi, 2 pi], wrapped to [-pi, pi)")
    else:
        text = f"{SENSOR_DESCRIPTIONS[name]}, within [{lo:g}, {hi:g}]"
    text += "; optional: leave it out when not measured (null is refused)"
    return bounded(name, required=False, description=text + (f", only with {needs}" if needs else ""))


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

    t: float = bounded("t")
    x: float = bounded("x", required=False)
    y: float = bounded("y", required=False)
    lat: float = bounded("lat", required=False)
    lon: float = bounded("lon", required=False)
    psi: float = bounded("psi")
    u: float = bounded("u")
    v: float = bounded("v")
    r: float = bounded("r")
    tau_u: float = bounded("tau_u", required=False, description=TAU_DESCRIPTIONS["tau_u"])
    tau_r: float = bounded("tau_r", required=False, description=TAU_DESCRIPTIONS["tau_r"])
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
        one_position(self)
        _sensors_together(self)
        return self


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


class IngestResponse(BaseModel):
    """A telemetry batch as stored: samples new (``accepted``) and already stored (``duplicates``),
    and the batch's last ``t`` (s)."""

    accepted: int
    duplicates: int
    last_t: float | None


class TelemetryPage(BaseModel):
    """A page of stored telemetry, oldest first."""

    items: list[SampleOut]
    next_since: float | None = Field(None, description="pass as since= for the next page; null on the last")
