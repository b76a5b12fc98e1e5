"""The body and the answer of ``POST /v1/vessels/{id}/simulate``: a what-if replay of the twin's
model in its environment (:func:`twin_core.whatif.simulate`) from a state, under given inputs.

Every refusal names its field: ``inputs[3]`` (a row that is not [tau_u, tau_r]),
``inputs[3][0]`` (a number that is not finite or out of range), ``dt``, ``wind.speed_mps``,
``wind[2].from_rad``, ``wind`` (a list that is not one per input), ``current.north_mps``,
``state.psi`` (missing), ``state.lat`` (x/y and lat/lon both given, or lat/lon for a vessel
without an origin), ``state.y`` (half a position)."""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidatorFunctionWrapHandler,
    field_validator,
    model_validator,
)

from service.api.schemas.common import LIMITS, POSITION_SCHEMA, bounded, one_position, wrap_pi
from service.api.schemas.twin import EnvironmentOut, WindOut

#: the most input rows (steps) of one replay, and the range of the step (s)
MAX_STEPS = 600
DT_RANGE_S = (0.05, 5.0)
#: the most wind (m/s) and current (m/s) a what-if takes
MAX_WIND_MPS = 80.0
MAX_CURRENT_MPS = 10.0


def _wrapped(v: float) -> float:
    """An angle in [-pi, pi) as it is (schemas.wrap_pi's modulo would move it by an ulp), else wrapped."""
    return v if -math.pi <= v < math.pi else wrap_pi(v)


class StateIn(BaseModel):
    """Where the replay starts: the position (NED ``x``/``y`` m, or ``lat``/``lon`` deg for a
    vessel with an origin), the heading and the body velocities, ``u``, ``v`` over ground (as in
    telemetry)."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=POSITION_SCHEMA)

    x: float = bounded("x", required=False, description="m north of the vessel's origin")
    y: float = bounded("y", required=False, description="m east of the vessel's origin")
    lat: float = bounded("lat", required=False, description="deg north (instead of x, y: needs an origin)")
    lon: float = bounded("lon", required=False, description="deg east")
    psi: float = bounded("psi", description="rad, clockwise from north; within [-2 pi, 2 pi], wrapped to [-pi, pi)")
    u: float = bounded("u", description="m/s: surge velocity over ground, body frame")
    v: float = bounded("v", description="m/s: sway velocity over ground, body frame, positive to starboard")
    r: float = bounded("r", description="rad/s: yaw rate, positive turning to starboard")

    @field_validator("psi")
    @classmethod
    def _wrap(cls, v: float) -> float:
        return _wrapped(v)


class WindIn(BaseModel):
    """A true wind (over ground): its speed and the direction it comes FROM."""

    model_config = ConfigDict(extra="forbid", strict=True)

    speed_mps: float = Field(..., ge=0.0, le=MAX_WIND_MPS, allow_inf_nan=False, description="m/s, true wind speed")
    from_rad: float = Field(
        ...,
        ge=-2.0 * math.pi,
        le=2.0 * math.pi,
        allow_inf_nan=False,
        description="rad: where the wind comes FROM, clockwise from north; within [-2 pi, 2 pi], wrapped to [-pi, pi)",
    )

    @field_validator("from_rad")
    @classmethod
    def _wrap(cls, v: float) -> float:
        return _wrapped(v)


class CurrentIn(BaseModel):
    """A current over ground in NED, where it flows TO."""

    model_config = ConfigDict(extra="forbid", strict=True)

    north_mps: float = Field(..., ge=-MAX_CURRENT_MPS, le=MAX_CURRENT_MPS, allow_inf_nan=False, description="m/s")
    east_mps: float = Field(..., ge=-MAX_CURRENT_MPS, le=MAX_CURRENT_MPS, allow_inf_nan=False, description="m/s")


_Tau = Annotated[float, Field(strict=True, ge=LIMITS["tau_u"][0], le=LIMITS["tau_u"][1], allow_inf_nan=False)]
#: one input row, [tau_u (N), tau_r (N m)]
InputRow = Annotated[list[_Tau], Field(min_length=2, max_length=2)]


class SimulateIn(BaseModel):
    """A what-if: from ``state`` (default: the vessel's latest stored sample), each row of
    ``inputs`` held for ``dt`` seconds, in the twin's environment or with the given ``wind`` and
    ``current`` in its place. The rows are used as given; the replay saturates them to the hull's
    limits (tau_u in [-6550, 13100] N, tau_r in [-2580, 2580] N m for the Telemetron), as the
    vessel's machinery would."""

    model_config = ConfigDict(extra="forbid")

    state: StateIn | None = Field(None, description="default: the latest stored sample's state")
    inputs: list[InputRow] = Field(
        ..., min_length=1, max_length=MAX_STEPS, description="[[tau_u (N), tau_r (N m)], ...], each held for dt"
    )
    dt: float = Field(
        1.0,
        ge=DT_RANGE_S[0],
        le=DT_RANGE_S[1],
        allow_inf_nan=False,
        strict=True,
        description="s: how long each input row is held (RK4 sub-steps of at most 0.25 s)",
    )
    wind: WindIn | list[WindIn] | None = Field(
        None,
        description="the true wind: one, held over the replay, or a list with one per input row; "
        "default: the twin's latest wind, held (none known: no wind force)",
    )
    current: CurrentIn | None = Field(None, description="default: the twin's current estimate")

    @field_validator("wind", mode="wrap")
    @classmethod
    def _one_wind_or_a_list(cls, value: Any, handler: ValidatorFunctionWrapHandler) -> Any:
        # the errors of the form that was sent only (not pydantic's of each form of the union),
        # so that a refusal names wind.speed_mps or wind[3].from_rad
        try:
            return handler(value)
        except ValidationError as exc:
            if not isinstance(value, list | dict):
                raise ValueError("give one {speed_mps, from_rad} or a list of them, one per input row") from None
            form = "list[WindIn]" if isinstance(value, list) else "WindIn"
            errors: list[Any] = [
                {
                    "type": e["type"],
                    "loc": e["loc"][1:],
                    "input": e["input"],
                    **({"ctx": e["ctx"]} if "ctx" in e else {}),
                }
                for e in exc.errors()
                if e["loc"] and e["loc"][0] == form
            ]
            raise ValidationError.from_exception_data(exc.title, errors) from None

    @model_validator(mode="after")
    def _whole(self) -> SimulateIn:
        # messages start with the field they name (service.api.errors.name_error)
        if isinstance(self.wind, list) and len(self.wind) != len(self.inputs):
            raise ValueError(f"wind: a list needs one wind per input row ({len(self.inputs)}), got {len(self.wind)}")
        if self.state is not None:
            one_position(self.state, "state.")
        return self


class SimulateOut(BaseModel):
    """A what-if replay: ``t`` (s from its start), ``states`` [x, y, psi, u, v, r] (one row more
    than the inputs; m NED, rad, m/s over ground, rad/s), with lat/lon per row when the vessel has
    an origin; the revision whose model ran, and the environment it ran in."""

    vessel_id: str
    revision: int = Field(..., description="the twin revision whose model and environment were used")
    dt_s: float
    sample_t: float | None = Field(
        ..., description="vessel time (s) of the stored sample the replay started from; null: the request's state"
    )
    t: list[float]
    states: list[list[float]]
    geodetic: list[list[float]] | None = Field(
        None, description="[lat, lon] (deg) of each state, when the vessel has an origin"
    )
    environment: EnvironmentOut = Field(
        ...,
        description="what the replay used: the twin's environment with the request's wind and current in "
        "its place (a given current has std_mps 0; with a wind per input, wind is the first row's)",
    )
    winds: list[WindOut] | None = Field(None, description="the wind of each input row, when the request gave a list")
