"""The observation of eq. (11), normalised to [-1, 1], and its identification extension.

eq. (11): [x_s, y_s, psi, u, v, r, cte, psi_des, u_des, psi_err, u_err]. Absolute NED positions
and headings do not generalise across routes, so positions and angles are taken relative to the
route (:class:`ObservationRanges` documents each entry and its range):

  x_s      distance still to go along the active leg to its end waypoint, [0, 800] m -> [-1, 1]
  y_s      signed offset from the line of the next leg (the active one on the last leg), +-400 m
  psi      heading relative to the active leg's course, +-pi
  u, v, r  body velocities, +-10 m/s, +-4 m/s, +-15 deg/s
  cte      cross-track error of the active leg (+ = starboard of it), +-50 m
  psi_des  LOS heading reference relative to the leg's course, +-pi
  u_des    surge reference, +-10 m/s
  psi_err  psi_des - psi (wrapped), +-pi
  u_err    u_des - u, +-5 m/s
Every entry is divided by its range and clipped to [-1, 1].

Extension (off reproduces the paper): the one-step prediction residuals of the controller's model,
measured minus predicted body velocity after each 1 s step (the prediction starts from the
measured state, with the applied input and no disturbance), averaged over the last few steps and
scaled by (0.1 m/s, 0.02 m/s, 0.005 rad/s); in model mode also the model action in force, so the
agent sees both its estimate and how wrong it is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.guidance import GuidanceOutput, LOSGuidance, Route, cross_track, nearest_leg
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import VesselParams, wrap_angle
from twin_core.vessel import step as vessel_step

OBSERVATION_NAMES: tuple[str, ...] = ("x_s", "y_s", "psi", "u", "v", "r", "cte", "psi_des", "u_des", "psi_err", "u_err")
RESIDUAL_NAMES: tuple[str, ...] = ("res_u", "res_v", "res_r")


@dataclass(frozen=True)
class ObservationRanges:
    to_go_m: float = 800.0
    next_leg_offset_m: float = 400.0
    angle_rad: float = math.pi
    u_mps: float = 10.0
    v_mps: float = 4.0
    r_radps: float = math.radians(15.0)
    cte_m: float = 50.0
    u_err_mps: float = 5.0
    residual_scale: tuple[float, float, float] = (0.1, 0.02, 0.005)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def path_observation(
    state: Vector, g: GuidanceOutput, route: Route, ranges: ObservationRanges | None = None
) -> np.ndarray:
    """Eq. (11) for ``state`` with the guidance output ``g`` computed at that state, in [-1, 1]^11."""
    rg = ranges or ObservationRanges()
    x = [float(v) for v in state]
    i = g.leg_index
    a, b = route.leg(i)
    length = float(np.hypot(*(b - a)))
    to_go = min(max(length - g.along_track_m, 0.0), rg.to_go_m)
    j = min(i + 1, route.n_legs - 1)
    na, nb = route.leg(j)
    _, next_offset = cross_track(x[:2], na, nb)
    course = route.leg_course_rad(i)
    psi_err = wrap_angle(g.psi_des_rad - x[2])
    raw = np.array(
        [
            2.0 * to_go / rg.to_go_m - 1.0,
            next_offset / rg.next_leg_offset_m,
            wrap_angle(x[2] - course) / rg.angle_rad,
            x[3] / rg.u_mps,
            x[4] / rg.v_mps,
            x[5] / rg.r_radps,
            g.cte_m / rg.cte_m,
            wrap_angle(g.psi_des_rad - course) / rg.angle_rad,
            g.u_des_mps / rg.u_mps,
            psi_err / rg.angle_rad,
            (g.u_des_mps - x[3]) / rg.u_err_mps,
        ]
    )
    return np.asarray(np.clip(raw, -1.0, 1.0))


def one_step_residual(
    params: VesselParams,
    x_k: Vector,
    tau: Vector,
    x_next: Vector,
    dt_s: float,
    substeps: int,
    ranges: ObservationRanges | None = None,
) -> np.ndarray | None:
    """Measured minus predicted body velocity after one step (the prediction from ``x_k`` with
    ``params``, ``tau`` and no disturbance), divided by the residual scale; None if not finite."""
    rg = ranges or ObservationRanges()
    predicted = vessel_step(params, x_k, tau, dt_s, substeps=substeps)
    res = (np.asarray(x_next, float)[3:] - predicted[3:]) / np.asarray(rg.residual_scale)
    return res if np.all(np.isfinite(res)) else None


def residual_feature(residuals: Sequence[np.ndarray], window: int) -> np.ndarray:
    """The observation's residual entries: the mean of the last ``window`` residuals, in [-1, 1]."""
    recent = residuals[-window:]
    return np.clip(np.mean(recent, axis=0), -1.0, 1.0) if len(recent) else np.zeros(3)


def path_observations(route: Route, window: TelemetryWindow) -> np.ndarray:
    """Eq. (11) at every sample of a 1 Hz window, guidance resumed at the nearest leg."""
    guidance = LOSGuidance(route)
    guidance.leg_index = nearest_leg(route, window.states[0, :2])
    out = []
    prev_t = window.t_s[0]
    for t, x in zip(window.t_s, window.states, strict=True):
        g = guidance.update(x, dt_s=max(float(t - prev_t), 1e-3))
        prev_t = t
        out.append(path_observation(x, g, route))
    return np.array(out)
