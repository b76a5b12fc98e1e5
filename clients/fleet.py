"""Simulated fleets against a running service: register vessels, sail them, report the twin.

:func:`sail_fleet` sails each vessel (:class:`clients.simulated_vessel.SimulatedVessel`) in a
thread of its own and returns a :class:`FleetVessel` per vessel; :func:`final_table` and
:func:`format_row` are what ``asv-twin gateway-sim`` and ``asv-twin demo`` print.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from clients.constants import DEFAULT_SIMULATED_SENSORS
from clients.service_client import ServiceClient, ServiceError
from clients.simulated_vessel import (
    FoulingSchedule,
    LatLonClient,
    RunReport,
    SimulatedVessel,
    SimulatedVesselConfig,
    run_vessel,
)
from twin_core.vessel import PARAM_NAMES, VesselParams

#: ``on_row(vessel_id, row)``: called with each row of :func:`sail_fleet` (from the vessel's thread)
RowCallback = Callable[[str, dict[str, Any]], None]
#: a fleet's vessels, each in a frame 0.02 deg of latitude (about 2.2 km) north of the one before
ORIGIN_SPACING_DEG = 0.02


@dataclass
class FleetVessel:
    """One vessel of a fleet: its id and configuration, the ``rows`` of each twin poll (keys: see
    :func:`format_row`), the sail's ``report``, the twin and the true parameters at the end, and
    ``error`` (``"<exception type>: <message>"``) if its thread failed."""

    vessel_id: str
    config: SimulatedVesselConfig
    rows: list[dict[str, Any]] = field(default_factory=list)
    report: RunReport | None = None
    final_twin: dict[str, Any] | None = None
    final_truth: VesselParams | None = None
    error: str | None = None


def register(
    admin: ServiceClient, vessel_id: str, replace: bool = True, origin: tuple[float, float] | None = None
) -> str:
    """Register ``vessel_id`` (with its NED ``origin``, lat/lon deg, if given) and return its
    gateway token; an existing one is deleted first (its token is not recoverable) when ``replace``."""
    try:
        return admin.register(vessel_id, name=f"simulated {vessel_id}", origin=origin)["gateway_token"]
    except ServiceError as exc:
        if exc.status != 409 or not replace:
            raise
        admin.delete_vessel(vessel_id)
        return admin.register(vessel_id, name=f"simulated {vessel_id}", origin=origin)["gateway_token"]


def _row(vessel: SimulatedVessel, twin: dict[str, Any] | None, last: dict[str, Any]) -> dict[str, Any] | None:
    """The twin against the true hull now (``twin`` None: the last twin seen, kept in ``last``)."""
    from twin_core.identification import damping_force_error

    if twin is None:
        twin = last.get("twin")
    if twin is None:
        return None
    last["twin"] = twin
    est = VesselParams.from_grouped(twin["params"])
    truth = vessel.true_params()
    nu = np.array(vessel.recent_nu)
    force = damping_force_error(est, truth, nu) if len(nu) else np.full(3, np.nan)
    stale = damping_force_error(vessel.nominal, truth, nu) if len(nu) else np.full(3, np.nan)
    err = twin.get("prediction_error") or {}
    return {
        "t_s": vessel.t_s,
        "fouling": vessel.config.fouling.factor(vessel.t_s),
        "revision": twin["revision"],
        "estimator": twin["estimator"],
        "force_err": force.tolist(),
        "stale_force_err": stale.tolist(),
        "prediction_m": err.get("model_m"),
        "drift": twin.get("drift_detected"),
    }


def sail_fleet(
    url: str,
    admin_token: str,
    vessels: list[tuple[str, SimulatedVesselConfig]],
    duration_s: float,
    speedup: float,
    poll_s: float = 10.0,
    follow_twin: bool = True,
    on_row: RowCallback | None = None,
) -> list[FleetVessel]:
    """Each vessel in a thread of its own: register (replacing one of the same id), send the route,
    sail ``duration_s`` of vessel time at ``speedup`` times wall time (0: as fast as it computes),
    polling the twin every ``poll_s`` of vessel time (and following it unless not ``follow_twin``).
    Returns when all are done; a vessel that failed has its ``error`` set (nothing is raised)."""
    admin = ServiceClient(url, admin_token)
    fleet = [FleetVessel(vid, cfg) for vid, cfg in vessels]
    row_lock = threading.Lock()  # one vessel's row at a time on the console

    def sail(fv: FleetVessel) -> None:
        try:
            token = register(admin, fv.vessel_id, origin=fv.config.origin)
            client = admin.with_token(token)
            sim = SimulatedVessel(fv.config)
            client.put_route(fv.vessel_id, sim.route.waypoints, sim.route.speeds)
            last: dict[str, Any] = {}

            def on_poll(vessel: SimulatedVessel, twin: dict[str, Any] | None) -> None:
                row = _row(vessel, twin, last)
                if row is not None:
                    fv.rows.append(row)
                    if on_row is not None:
                        with row_lock:
                            on_row(fv.vessel_id, row)

            origin = fv.config.origin
            gateway = LatLonClient(client, origin) if fv.config.send_latlon and origin is not None else client
            fv.report = run_vessel(
                gateway,
                fv.vessel_id,
                sim,
                duration_s,
                speedup=speedup,
                twin_poll_s=poll_s,
                follow_twin=follow_twin,
                on_poll=on_poll,
            )
            fv.final_twin = client.get_twin(fv.vessel_id)
            fv.final_truth = sim.true_params()
            client.close()
        except Exception as exc:  # noqa: BLE001 - report it with the others
            fv.error = f"{type(exc).__name__}: {exc}"

    threads = [threading.Thread(target=sail, args=(fv,), name=f"sim-{fv.vessel_id}") for fv in fleet]
    for t in threads:
        t.start()
        time.sleep(0.2)
    for t in threads:
        t.join()
    admin.close()
    return fleet


def fleet_configs(
    n: int,
    fouling_per_hour: float,
    rate_hz: float,
    disturbances: str,
    seed: int,
    steps: tuple[tuple[float, float], ...] = (),
    origin: tuple[float, float] | None = None,
    send_latlon: bool = False,
    sensors: tuple[str, ...] = DEFAULT_SIMULATED_SENSORS,
) -> list[SimulatedVesselConfig]:
    """``n`` vessels of seeds ``seed`` .. ``seed + n - 1``, fouling ``fouling_per_hour`` (and the
    ``steps``) at ``rate_hz`` telemetry, carrying ``sensors`` (SIMULATED_SENSORS); with an
    ``origin`` (lat, lon deg) each gets its own, ORIGIN_SPACING_DEG of latitude north of the one
    before, so that their routes lie apart on a map."""
    return [
        SimulatedVesselConfig(
            seed=seed + i,
            rate_hz=rate_hz,
            disturbances=disturbances,
            fouling=FoulingSchedule(fouling_per_hour, steps),
            origin=(origin[0] + ORIGIN_SPACING_DEG * i, origin[1]) if origin else None,
            send_latlon=send_latlon,
            sensors=sensors,
        )
        for i in range(n)
    ]


def final_table(fleet: list[FleetVessel]) -> str:
    """Markdown: each vessel's true vs twin parameters at the end."""
    lines = []
    for fv in fleet:
        if fv.error:
            lines.append(f"\n{fv.vessel_id}: failed: {fv.error}")
            continue
        if fv.final_twin is None or fv.final_truth is None:
            continue
        twin = VesselParams.from_grouped(fv.final_twin["params"]).to_vector()
        truth = fv.final_truth.to_vector()
        lines.append(
            f"\n{fv.vessel_id} (revision {fv.final_twin['revision']}, estimator {fv.final_twin['estimator']}, "
            f"vessel time {fv.report.vessel_time_s if fv.report else 0:.0f} s)"
        )
        lines.append("| param | true | twin | error [%] |")
        lines.append("|---|---|---|---|")
        for name, a, b in zip(PARAM_NAMES, truth, twin, strict=True):
            rel = f"{100 * abs(b - a) / abs(a):.1f}" if a != 0 else "-"
            lines.append(f"| {name} | {a:.4g} | {b:.4g} | {rel} |")
    return "\n".join(lines)


def format_row(vessel_id: str, row: dict[str, Any]) -> str:
    """One markdown row under ROW_HEADER: vessel time [s], the true damping factor, the twin's
    revision and estimator, its surge/sway damping-force errors [%] against the stale model's, its
    30 s prediction error [m] and whether it saw a drift."""
    f = row["force_err"]
    s = row["stale_force_err"]
    pm = row["prediction_m"]
    return (
        f"| {vessel_id} | {row['t_s']:6.0f} | {row['fouling']:.3f} | {row['revision']:4d} | {row['estimator']:13s} | "
        f"{100 * f[0]:5.1f} / {100 * f[1]:5.1f} | {100 * s[0]:5.1f} / {100 * s[1]:5.1f} | "
        f"{'-' if pm is None else f'{pm:.2f}'} | {'yes' if row['drift'] else 'no'} |"
    )


def print_each_minute(vessel_id: str, row: dict[str, Any]) -> None:
    """``on_row`` for the console: one row per vessel every 60 s of vessel time."""
    if int(row["t_s"]) % 60 == 0:
        print(format_row(vessel_id, row), flush=True)


ROW_HEADER = (
    "| vessel | t [s] | true damping factor | revision | estimator | twin surge/sway damping-force error [%] | "
    "stale model's [%] | twin 30 s prediction error [m] | drift |\n|---|---|---|---|---|---|---|---|---|"
)
