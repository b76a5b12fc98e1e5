"""Drift correction through the service: a +30% damping step on the simulated vessel, in calm
water and at sea.

A real service (uvicorn on loopback, SQLite in a temp dir) and one simulated Telemetron per case
that sails its route, posts telemetry (with a two-axis speed log and an anemometer unless the case
withholds them) and takes the twin's model and weights (as a vessel would). Its damping steps up by
30% at t = 60 s. Every 10 s of vessel time the twin is read and scored on the last 120 s of the
vessel's telemetry:

* ratio: the twin model's 30 s open-loop position error over the stale (clean-hull) model's, each
  replayed in the twin's environment (twin_core.identification.open_loop_error with the twin's
  Environment: the twin-fidelity measure; in calm water the environment is nil);
* what-if ratio (at sea): the twin's 30 s what-if error (its model in the whole environment it
  estimated, its bias included, as the what-if endpoint replays it; the wind from the anemometer at
  each replay's start) over the clean-hull model's when that is given the true environment: the
  true wind (at each replay's start), the mean current and the mean wave drift over the window
  (:func:`true_wave_drift`; no bias);
* the surge, sway and yaw damping forces D(nu_r) nu_r at the velocities sailed relative to the
  water, against the truth (rms error over rms truth);
* the current: |twin's estimate - the true current| (m/s).

Reported per case: when its targets are first met after the step (vessel time since the step), and
the values at the end. Targets (issue 14): with a log and an anemometer (light, heavy) surge <= 5%,
sway <= 10%, yaw <= 10%, current error <= 0.08 m/s, what-if ratio <= 0.3; without sensors (light)
surge and sway <= 10%, and no published hull worse than the stale one (force error, every axis);
calm water ratio <= 0.1 within 300 s.

    .venv/bin/python benchmarks/drift.py                          # all cases
    .venv/bin/python benchmarks/drift.py --cases calm light-sensors
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients import local_ray
from clients.fleet import register
from clients.local_service import LocalService
from clients.service_client import ServiceClient
from clients.simulated_vessel import (
    FoulingSchedule,
    RecordingClient,
    SimulatedVessel,
    SimulatedVesselConfig,
    run_vessel,
    samples_to_arrays,
    samples_to_sensors,
)
from twin_core.disturbances import G_MPS2, RHO_WATER_KG_M3
from twin_core.environment import NO_WAVE_DRIFT, Environment, apparent_wind, current_body
from twin_core.identification import damping_force_error, open_loop_error
from twin_core.telemetry import TelemetryWindow
from twin_core.twin.steps import without_bias
from twin_core.vessel import VesselParams

STEP_T_S = 60.0


@dataclass(frozen=True)
class Case:
    """One benchmark case: a disturbance preset, the sensors the vessel carries, its rate."""

    name: str
    disturbances: str
    sensors: tuple[str, ...]
    rate_hz: float = 10.0

    def met(self, row: dict) -> bool:
        """Are the case's targets met on ``row``?"""
        f = (row["surge_force_err"], row["sway_force_err"], row["yaw_force_err"])
        if self.disturbances == "off":
            return row["ratio"] <= 0.1
        if self.sensors:
            return (
                f[0] <= 0.05
                and f[1] <= 0.10
                and f[2] <= 0.10
                and row["current_err_mps"] <= 0.08
                and row["whatif_ratio"] <= 0.3
            )
        return f[0] <= 0.10 and f[1] <= 0.10


CASES = {
    "calm": Case("calm", "off", ("log2", "anemometer")),
    "calm-1hz": Case("calm-1hz", "off", ("log2", "anemometer"), 1.0),
    "calm-50hz": Case("calm-50hz", "off", ("log2", "anemometer"), 50.0),
    "light-sensors": Case("light-sensors", "light", ("log2", "anemometer")),
    "heavy-sensors": Case("heavy-sensors", "heavy", ("log2", "anemometer")),
    "light-no-sensors": Case("light-no-sensors", "light", ()),
}


def _true_wind_window(window: TelemetryWindow, vessel: SimulatedVessel) -> TelemetryWindow:
    """The window with its anemometer replaced by the apparent wind of the TRUE wind at each
    sample (in the measured motion, so that the true wind is what a replay derives from it)."""
    sensors = np.full((window.t_s.size, 4), np.nan)
    for i, (t, x) in enumerate(zip(window.t_s, window.states, strict=True)):
        speed, from_rad = vessel.disturbance.wind(float(t))
        sensors[i, 2:] = apparent_wind(speed, from_rad, float(x[2]), float(x[3]), float(x[4]))
    return TelemetryWindow(window.t_s, window.states, window.inputs, sensors=sensors)


def true_wave_drift(vessel: SimulatedVessel, t_s: np.ndarray) -> tuple[float, ...]:
    """The simulated sea's mean wave drift over the times ``t_s`` as the twin's six heading
    harmonics (:func:`twin_core.environment.wave_drift_force`): the drift of
    :func:`twin_core.disturbances.wave_drift_force_body` at the mean significant wave height,
    with gamma = (waves FROM) - psi expanded in cos/sin of psi and 2 psi."""
    dist = vessel.disturbance
    if not getattr(dist, "_waves_on", False):
        return NO_WAVE_DRIFT
    cfg = dist.config.waves
    hs = float(np.mean([dist.significant_wave_height_m(float(tt)) for tt in t_s]))
    scale = 0.5 * RHO_WATER_KG_M3 * G_MPS2 * cfg.length_m * (0.5 * hs) ** 2
    wf = dist.waves_from_rad
    cx, cy, cn = cfg.drift_c_x * scale, cfg.drift_c_y * scale, cfg.drift_c_n * scale * cfg.length_m
    return (
        -cx * math.cos(wf),
        -cx * math.sin(wf),
        -cy * math.sin(wf),
        cy * math.cos(wf),
        -cn * math.sin(2.0 * wf),
        cn * math.cos(2.0 * wf),
    )


def score(twin: dict, vessel: SimulatedVessel, sent: list[dict], rate_hz: float) -> dict:
    n = int(120 * rate_hz)
    recent = sent[-n:]
    t, X, U = samples_to_arrays(recent)
    window = TelemetryWindow(t, X, U, sensors=samples_to_sensors(recent))
    est = VesselParams.from_grouped(twin["params"])
    # the twin's own fidelity measure: its current and wind, not its bias (twin_core.twin.steps.without_bias)
    env = without_bias(Environment.from_dict(twin.get("environment")))
    truth = vessel.true_params()
    e_twin = float(open_loop_error(est, window, environment=env).mean())
    e_stale = float(open_loop_error(vessel.nominal, window, environment=env).mean())
    # the velocities sailed, relative to the water (the true current at each sample)
    cur = np.array([vessel.disturbance.current_ned(float(tt)) for tt in t])
    uc, vc = current_body((cur[:, 0], cur[:, 1]), X[:, 2], np.sin, np.cos)
    nu_r = np.stack([X[:, 3] - uc, X[:, 4] - vc, X[:, 5]], axis=1)
    force = damping_force_error(est, truth, nu_r)
    stale_force = damping_force_error(vessel.nominal, truth, nu_r)
    row = {
        "t_s": vessel.t_s,
        "revision": twin["revision"],
        "estimator": twin["estimator"],
        "twin_m": e_twin,
        "stale_m": e_stale,
        "ratio": e_twin / e_stale,
        "surge_force_err": float(force[0]),
        "sway_force_err": float(force[1]),
        "yaw_force_err": float(force[2]),
        "worse_than_stale": bool(np.any(force > stale_force + 1e-9)),
        "twin_t_s": twin["t_s"],
        "current_err_mps": float(math.dist(env.current_ne_mps, vessel.disturbance.current_ned(vessel.t_s))),
        "whatif_ratio": float("nan"),
    }
    if vessel.config.disturbances != "off":
        true_env = Environment(
            current_ne_mps=(float(cur[:, 0].mean()), float(cur[:, 1].mean())),
            wind_coefficients=vessel.disturbance.config.wind.coefficients(),
            wave_drift=true_wave_drift(vessel, t),
        )
        # the what-if endpoint's replay: the twin's whole environment, its bias included
        whatif_env = Environment.from_dict(twin.get("environment"))
        e_whatif = float(open_loop_error(est, window, environment=whatif_env).mean())
        e_clean = float(open_loop_error(vessel.nominal, _true_wind_window(window, vessel), environment=true_env).mean())
        row.update(whatif_m=e_whatif, clean_true_env_m=e_clean, whatif_ratio=e_whatif / e_clean)
    return row


def run_case(service: LocalService, vessel_id: str, case: Case, duration_s: float, speedup: float, seed: int) -> dict:
    admin = ServiceClient(service.url, service.admin_token)
    client = RecordingClient(admin.with_token(register(admin, vessel_id)))
    sim = SimulatedVessel(
        SimulatedVesselConfig(
            seed=seed,
            rate_hz=case.rate_hz,
            disturbances=case.disturbances,
            sensors=case.sensors,
            fouling=FoulingSchedule(steps=((STEP_T_S, 0.3),)),
        )
    )
    client.client.put_route(vessel_id, sim.route.waypoints, sim.route.speeds)
    rows: list[dict] = []
    last_twin: dict = {}

    def on_poll(vessel: SimulatedVessel, twin: dict | None) -> None:
        if twin is not None:
            last_twin.update(twin)
        if last_twin and vessel.t_s > STEP_T_S + 30:
            rows.append(score(last_twin, vessel, client.sent, case.rate_hz))

    started = time.monotonic()
    run_vessel(client, vessel_id, sim, duration_s, speedup=speedup, twin_poll_s=10.0, follow_twin=True, on_poll=on_poll)
    wall = time.monotonic() - started
    met = [r for r in rows if case.met(r)]
    final = rows[-1] if rows else None
    lag = None
    if final is not None and final["twin_t_s"] is not None:
        lag = final["t_s"] - final["twin_t_s"]
    admin.close()
    return {
        "case": case.name,
        "vessel_id": vessel_id,
        "rate_hz": case.rate_hz,
        "disturbances": case.disturbances,
        "sensors": list(case.sensors),
        "wall_s": wall,
        "met_after_step_s": (met[0]["t_s"] - STEP_T_S) if met else None,
        "met_at_end": bool(final is not None and case.met(final)),
        "ever_worse_than_stale": any(r["worse_than_stale"] for r in rows),
        "final": final,
        "twin_lag_s": lag,
        "passes": (last_twin.get("worker") or {}).get("passes"),
        "compute": (last_twin.get("worker") or {}).get("compute"),
        "rows": rows,
    }


def _table(results: list[dict]) -> str:
    lines = [
        "| case | sensors | targets first met after the step [s] | met at the end | 30 s error twin / stale [m] "
        "| ratio | what-if twin / clean hull in the true wind and current [m] | what-if ratio "
        "| surge / sway / yaw damping-force error [%] | current error [m/s] | a hull worse than stale "
        "| estimator | twin lag [s] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        f = r["final"] or {}
        met = "not within the run" if r["met_after_step_s"] is None else f"{r['met_after_step_s']:.0f}"
        whatif = f"{f['whatif_m']:.2f} / {f['clean_true_env_m']:.2f}" if "whatif_m" in f else "-"
        lines.append(
            f"| {r['case']} ({r['rate_hz']:g} Hz, {r['disturbances']}) | {'+'.join(r['sensors']) or 'none'} | {met} "
            f"| {'yes' if r['met_at_end'] else 'no'} "
            f"| {f.get('twin_m', np.nan):.2f} / {f.get('stale_m', np.nan):.2f} | {f.get('ratio', np.nan):.3f} "
            f"| {whatif} | {f.get('whatif_ratio', np.nan):.3f} "
            f"| {100 * f.get('surge_force_err', np.nan):.1f} / {100 * f.get('sway_force_err', np.nan):.1f} / "
            f"{100 * f.get('yaw_force_err', np.nan):.1f} | {f.get('current_err_mps', np.nan):.3f} "
            f"| {'yes' if r['ever_worse_than_stale'] else 'no'} | {f.get('estimator')} "
            f"| {'-' if r['twin_lag_s'] is None else round(r['twin_lag_s'], 1)} | {r['wall_s']:.0f} |"
        )
    return "\n".join(lines)


def _run_cases(executor: str, args: argparse.Namespace) -> Iterator[dict]:
    """Every case of ``args`` on one service whose passes run on ``executor`` (ray: on a Ray
    cluster started here for the run, the service connected to it by address)."""
    with contextlib.ExitStack() as stack:
        env = {}
        if executor == "ray":
            head = stack.enter_context(local_ray.cluster(num_cpus=args.ray_cpus))
            env = {"ASV_TWIN_EXECUTOR": "ray", "ASV_TWIN_RAY_ADDRESS": head.address, **head.env()}
        elif executor != "local":
            raise SystemExit(f"--executors: {executor!r} is neither local nor ray")
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        service = stack.enter_context(LocalService(Path(tmp), env=env))
        for i, name in enumerate(args.cases):
            res = run_case(service, f"drift-{i}", CASES[name], args.duration, args.speedup, args.seed + i)
            yield {**res, "case": f"{res['case']} ({executor})", "executor": executor}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--cases",
        nargs="+",
        default=["calm", "light-sensors", "heavy-sensors", "light-no-sensors"],
        choices=sorted(CASES),
    )
    ap.add_argument("--duration", type=float, default=STEP_T_S + 600.0, help="vessel time [s]")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--out", default=None, help="write the rows as JSON")
    ap.add_argument(
        "--executors",
        default="local",
        help="local, ray or both (local,ray): each case on a service of each (ray: on a ray start cluster here)",
    )
    ap.add_argument(
        "--ray-cpus",
        type=int,
        default=4,
        help="the CPUs of the ray start cluster (the service keeps its default actors: 3 passes, 1 predictions)",
    )
    args = ap.parse_args()
    results = []
    for executor in args.executors.split(","):
        for res in _run_cases(executor, args):
            results.append(res)
            f = res["final"] or {}
            print(
                f"{res['case']}: met after {res['met_after_step_s']} s, at the end {res['met_at_end']}; "
                f"ratio {f.get('ratio', float('nan')):.3f}, what-if ratio {f.get('whatif_ratio', float('nan')):.3f}, "
                f"surge {100 * f.get('surge_force_err', float('nan')):.1f}%, "
                f"sway {100 * f.get('sway_force_err', float('nan')):.1f}%, "
                f"yaw {100 * f.get('yaw_force_err', float('nan')):.1f}%, "
                f"current {f.get('current_err_mps', float('nan')):.3f} m/s; "
                f"{res['passes']} passes, compute {res['compute']}",
                flush=True,
            )
    print()
    print(_table(results))
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
