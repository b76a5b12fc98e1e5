"""Drift correction through the service: a +30% damping step on the simulated vessel.

A real service (uvicorn on loopback, SQLite in a temp dir) and one simulated Telemetron per
setting that sails its route, posts telemetry and takes the twin's model and weights (as a
vessel would). Its damping steps up by 30% at t = 60 s. Every 10 s of vessel time the twin is
read and scored on the last 120 s of the vessel's telemetry:

* ratio: the twin model's 30 s open-loop position error over the stale (clean-hull) model's
  (twin_core.identification.open_loop_error, the twin-fidelity measure; target < 0.2);
* the surge and sway damping forces D(nu) nu at the velocities sailed, relative to the truth
  (target within 5%).

Reported: when both targets are first met after the step (vessel time since the step; target:
within 600 s), and the values at the end.

    .venv/bin/python benchmarks/drift.py                 # 10 Hz calm, 1 Hz, 50 Hz, 10 Hz light
    .venv/bin/python benchmarks/drift.py --rates 10 --disturbances off
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients.fleet import register
from clients.gateway import GatewayClient
from clients.local_service import LocalService
from clients.simulated_vessel import (
    FoulingSchedule,
    RecordingClient,
    SimulatedVessel,
    SimulatedVesselConfig,
    run_vessel,
    samples_to_arrays,
)
from twin_core.identification import damping_force_error, open_loop_error
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import VesselParams

STEP_T_S = 60.0


def score(twin: dict, vessel: SimulatedVessel, sent: list[dict], rate_hz: float) -> dict:
    n = int(120 * rate_hz)
    t, X, U = samples_to_arrays(sent[-n:])
    window = TelemetryWindow(t, X, U)
    est = VesselParams.from_grouped(twin["params"])
    truth = vessel.true_params()
    e_twin = float(open_loop_error(est, window).mean())
    e_stale = float(open_loop_error(vessel.nominal, window).mean())
    force = damping_force_error(est, truth, X[:, 3:])
    return {
        "t_s": vessel.t_s,
        "revision": twin["revision"],
        "estimator": twin["estimator"],
        "twin_m": e_twin,
        "stale_m": e_stale,
        "ratio": e_twin / e_stale,
        "surge_force_err": float(force[0]),
        "sway_force_err": float(force[1]),
        "yaw_force_err": float(force[2]),
        "twin_t_s": twin["t_s"],
    }


def run_case(
    service: LocalService,
    vessel_id: str,
    rate_hz: float,
    disturbances: str,
    duration_s: float,
    speedup: float,
    seed: int,
) -> dict:
    admin = GatewayClient(service.url, service.admin_token)
    client = RecordingClient(admin.with_token(register(admin, vessel_id)))
    sim = SimulatedVessel(
        SimulatedVesselConfig(
            seed=seed, rate_hz=rate_hz, disturbances=disturbances, fouling=FoulingSchedule(steps=((STEP_T_S, 0.3),))
        )
    )
    client.client.put_route(vessel_id, sim.route.waypoints, sim.route.speeds)
    rows: list[dict] = []
    last_twin: dict = {}

    def on_poll(vessel: SimulatedVessel, twin: dict | None) -> None:
        if twin is not None:
            last_twin.update(twin)
        if last_twin and vessel.t_s > STEP_T_S + 30:
            rows.append(score(last_twin, vessel, client.sent, rate_hz))

    started = time.monotonic()
    run_vessel(client, vessel_id, sim, duration_s, speedup=speedup, twin_poll_s=10.0, follow_twin=True, on_poll=on_poll)
    wall = time.monotonic() - started
    met = [r for r in rows if r["ratio"] < 0.2 and r["surge_force_err"] < 0.05 and r["sway_force_err"] < 0.05]
    final = rows[-1] if rows else None
    lag = None
    if final is not None and final["twin_t_s"] is not None:
        lag = final["t_s"] - final["twin_t_s"]
    admin.close()
    return {
        "vessel_id": vessel_id,
        "rate_hz": rate_hz,
        "disturbances": disturbances,
        "wall_s": wall,
        "met_after_step_s": (met[0]["t_s"] - STEP_T_S) if met else None,
        "final": final,
        "twin_lag_s": lag,
        "rows": rows,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[10.0, 1.0, 50.0])
    ap.add_argument("--disturbances", nargs="+", default=["off"], choices=["off", "light", "heavy"])
    ap.add_argument(
        "--also-light", action="store_true", default=True, help="add a 10 Hz run with light disturbances (default on)"
    )
    ap.add_argument("--no-light", dest="also_light", action="store_false")
    ap.add_argument("--duration", type=float, default=STEP_T_S + 600.0, help="vessel time [s]")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--out", default=None, help="write the rows as JSON")
    args = ap.parse_args()
    cases = [(r, d) for d in args.disturbances for r in args.rates]
    if args.also_light and ("light", 10.0) not in [(d, r) for r, d in cases]:
        cases.append((10.0, "light"))
    results = []
    with tempfile.TemporaryDirectory() as tmp, LocalService(Path(tmp)) as service:
        for i, (rate, dist) in enumerate(cases):
            res = run_case(service, f"drift-{i}", rate, dist, args.duration, args.speedup, args.seed + i)
            results.append(res)
            f = res["final"] or {}
            print(
                f"{rate:g} Hz {dist}: met after {res['met_after_step_s']} s; "
                f"final ratio {f.get('ratio', float('nan')):.3f}, "
                f"surge {100 * f.get('surge_force_err', float('nan')):.1f}%, "
                f"sway {100 * f.get('sway_force_err', float('nan')):.1f}%",
                flush=True,
            )
    print(
        "\n| telemetry | disturbances | targets met after the step [s] | final 30 s error twin / stale [m] | ratio | "
        "surge / sway / yaw damping-force error [%] | estimator | twin lag [s] | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        f = r["final"] or {}
        met = "not within the run" if r["met_after_step_s"] is None else f"{r['met_after_step_s']:.0f}"
        print(
            f"| {r['rate_hz']:g} Hz | {r['disturbances']} | {met} | "
            f"{f.get('twin_m', np.nan):.2f} / {f.get('stale_m', np.nan):.2f} | {f.get('ratio', np.nan):.3f} | "
            f"{100 * f.get('surge_force_err', np.nan):.1f} / {100 * f.get('sway_force_err', np.nan):.1f} / "
            f"{100 * f.get('yaw_force_err', np.nan):.1f} | {f.get('estimator')} | "
            f"{'-' if r['twin_lag_s'] is None else round(r['twin_lag_s'], 1)} | {r['wall_s']:.0f} |"
        )
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
