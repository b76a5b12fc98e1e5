"""What-if: the twin's latest model in its environment (or a given wind and current), replayed
from a state under given inputs (:func:`twin_core.whatif.simulate`), in the worker's prediction
process, within this replica's request slots (:mod:`service.api.request_slots`)."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
from fastapi import APIRouter

from service.api.deps import Svc, Vessel, current_origin, latest_revision, origin_lock
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.schemas.twin import EnvironmentOut, WindOut
from service.api.schemas.whatif import SimulateIn, SimulateOut, StateIn
from service.compute.jobs import SimulateJob
from service.store.records import INVALID_REVISION
from service.views.positions import latlon_of_states
from twin_core.environment import Environment
from twin_core.geodesy import Origin, geodetic_to_ned

router = APIRouter(responses=ERRORS)


@router.post(
    "/v1/vessels/{vessel_id}/simulate",
    response_model=SimulateOut,
    responses={
        409: {"description": "no state given and no sample stored, or the twin cannot replay it"},
        503: {"description": "every request slot of this replica is busy (Retry-After)"},
    },
)
async def simulate_vessel(vessel: Vessel, svc: Svc, body: SimulateIn) -> SimulateOut:
    """A what-if replay with the latest revision's model and environment: from ``state`` (default:
    the latest stored sample) each input row held for ``dt`` s, saturated to the hull's limits,
    with the request's ``wind`` (one held, or one per row) and ``current`` in place of the
    twin's. Read access, as GET .../twin. At most ``ASV_TWIN_MAX_SIMULATE_S`` (600 s) of vessel
    time (inputs x dt; 422 naming ``inputs`` beyond). It runs in the prediction process, at most
    ``ASV_TWIN_REQUEST_SLOTS`` such requests at once (503 naming ``simulate``, with Retry-After,
    beyond). 409 naming ``state`` when no state is given and the vessel has sent no telemetry; 409
    naming ``twin`` when the revision is no valid twin or the replay does not stay finite; 422
    naming ``state.lat`` for lat/lon on a vessel without origin."""
    vid = vessel.vessel_id
    vessel_time_s, cap_s = len(body.inputs) * body.dt, svc.settings.max_simulate_s
    if vessel_time_s > cap_s * (1.0 + 1e-12):
        raise FieldError(
            422,
            "inputs",
            f"{len(body.inputs)} inputs x dt {body.dt:g} s = {vessel_time_s:g} s of vessel time, over the cap "
            f"of {cap_s:g} s per replay (ASV_TWIN_MAX_SIMULATE_S)",
        )
    rev = latest_revision(svc, vid)
    try:
        twin = rev.twin
    except INVALID_REVISION as exc:
        raise FieldError(409, "twin", f"revision {rev.revision} of {vid!r} is no valid twin: {exc}"[:400]) from exc
    async with origin_lock(svc, vid):  # the state and the answer's lat/lon in one frame
        origin = current_origin(svc, vid, vessel)
        if body.state is not None:
            state, sample_t = _state_ned(body.state, origin, vid), None
        else:
            last = await asyncio.to_thread(svc.store.telemetry.latest, vid)
            if last is None:
                raise FieldError(
                    409, "state", f"vessel {vid!r} has sent no telemetry yet: give the state to start from"
                )
            state, sample_t = last.state, last.t
    environment, winds = _environment(twin.environment, body)
    job = SimulateJob(twin.params, environment, tuple(state), np.array(body.inputs, float), body.dt, winds)
    try:
        result = await svc.request_slots.run("simulate", svc.worker.simulate, job)
    except ValueError as exc:
        raise FieldError(409, "twin", f"the twin of {vid!r} cannot replay this: {exc}"[:400]) from exc
    if not np.isfinite(result.states).all():
        raise FieldError(
            409,
            "twin",
            f"the replay of the twin of {vid!r} does not stay finite from this state (try a smaller dt)",
        )
    states = result.states.tolist()
    return SimulateOut(
        vessel_id=vid,
        revision=rev.revision,
        dt_s=body.dt,
        sample_t=sample_t,
        t=result.t_s.tolist(),
        states=states,
        geodetic=latlon_of_states(states, origin),
        environment=EnvironmentOut.model_validate(result.environment.to_dict()),
        winds=None if winds is None else [WindOut(speed_mps=s, from_rad=f) for s, f in winds.tolist()],
    )


def _state_ned(state: StateIn, origin: Origin | None, vessel_id: str) -> list[float]:
    """[x, y, psi, u, v, r] of the request's state, its lat/lon placed about ``origin``."""
    if state.x is not None and state.y is not None:
        x, y = state.x, state.y
    else:
        if origin is None:
            raise FieldError(
                422,
                "state.lat",
                f"vessel {vessel_id!r} has no origin, so lat/lon cannot be placed in its frame: send x/y",
            )
        n, e = geodetic_to_ned(state.lat, state.lon, origin)
        x, y = float(n), float(e)
    return [x, y, state.psi, state.u, state.v, state.r]


def _environment(twin: Environment, body: SimulateIn) -> tuple[Environment, np.ndarray | None]:
    """The twin's environment with the request's current (std 0: given) and wind in its place,
    and the wind per input row ((n, 2): speed, FROM) when the request gave a list."""
    env, winds = twin, None
    if body.current is not None:
        env = dataclasses.replace(
            env, current_ne_mps=(body.current.north_mps, body.current.east_mps), current_std_mps=0.0
        )
    if isinstance(body.wind, list):
        winds = np.array([[w.speed_mps, w.from_rad] for w in body.wind], float)
        env = dataclasses.replace(env, wind_speed_mps=float(winds[0, 0]), wind_from_rad=float(winds[0, 1]))
    elif body.wind is not None:
        env = dataclasses.replace(env, wind_speed_mps=body.wind.speed_mps, wind_from_rad=body.wind.from_rad)
    return env, winds
