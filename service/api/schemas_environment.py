"""The environment of a twin revision as the API serves it (``environment`` of GET .../twin, its
history and stream, and of POST .../simulate): :meth:`twin_core.environment.Environment.to_dict`,
each part documented with its units and conventions."""

from __future__ import annotations

from pydantic import BaseModel, Field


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
