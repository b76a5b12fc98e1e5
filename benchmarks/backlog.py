"""Backlogs through the service: a voyage uploaded at once against the same voyage streamed.

A gateway that was offline uploads its voyage at once (store-and-forward). The voyage: 900 s of
10 Hz telemetry of a simulated Telemetron whose damping steps up by 30% at t = 60 s, sailed
offline with the stale (clean-hull) model (no twin to follow), generated first. Then, in one real
service (uvicorn on loopback, SQLite in a temp dir, the default settings), per disturbance case:

* backlog: the whole log posted to one vessel in batches of 500 as fast as they are accepted,
  then waited for until the twin has caught up (a revision at the last sample);
* stream: the same log to a second vessel at 10x real time (1 s of vessel time every 0.1 s of
  wall time), then waited for until caught up. Its id is chosen with the backlog vessel's phase
  in the update interval (service.compute.scheduler: by the id), so that both have the same pass times:
  the twin's estimate depends on where its windows end, and the comparison is of the order of
  the passes, not of their phase.

For both: the revisions and estimations made, the twin's final 30 s open-loop position error
over the stale model's on the last 120 s (twin_core.identification.open_loop_error, as
benchmarks/drift.py scores), the surge / sway / yaw damping-force errors against the truth, the
largest lag seen while posting (vessel time between the newest sample and the newest revision),
how long the twin took to catch up after the last post, and the wall time. Target: the backlog's
figures within 10% of the stream's.

    .venv/bin/python benchmarks/backlog.py                       # calm and light disturbances
    .venv/bin/python benchmarks/backlog.py --disturbances off --out runs/bench/backlog.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients.fleet import register
from clients.local_service import LocalService
from clients.service_client import ServiceClient
from clients.simulated_vessel import FoulingSchedule, SimulatedVessel, SimulatedVesselConfig, samples_to_arrays
from service.compute.scheduler import Scheduler
from twin_core.identification import damping_force_error, open_loop_error
from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import VesselParams

STEP_T_S = 60.0


def same_phase_id(prefix: str, like: str) -> str:
    """``prefix-k`` for the first k whose pass times are those of vessel ``like``."""
    phases = Scheduler(update_interval_s=1.0, min_pass_gap_s=0.0, workers=1, estimation_share=1.0)
    return next(f"{prefix}-{k}" for k in range(100_000) if phases.phase_s(f"{prefix}-{k}") == phases.phase_s(like))


def voyage(duration_s: float, rate_hz: float, disturbances: str, seed: int) -> tuple[SimulatedVessel, list[dict]]:
    """The log of a vessel sailed offline with the stale model (``SimulatedVessel.step`` until
    ``duration_s``), and the vessel (its truth at the end)."""
    sim = SimulatedVessel(
        SimulatedVesselConfig(
            seed=seed, rate_hz=rate_hz, disturbances=disturbances, fouling=FoulingSchedule(steps=((STEP_T_S, 0.3),))
        )
    )
    log: list[dict] = []
    while sim.t_s < duration_s - 1e-9:
        log.extend(sim.step())
    return sim, log


def score(twin: dict, sim: SimulatedVessel, log: list[dict], rate_hz: float) -> dict[str, float]:
    """The twin's model on the last 120 s of the log against the stale model and the truth."""
    t, X, U = samples_to_arrays(log[-int(120 * rate_hz) :])
    window = TelemetryWindow(t, X, U)
    est = VesselParams.from_grouped(twin["params"])
    e_twin = float(open_loop_error(est, window).mean())
    e_stale = float(open_loop_error(sim.nominal, window).mean())
    force = damping_force_error(est, sim.true_params(), X[:, 3:])
    return {
        "twin_m": e_twin,
        "stale_m": e_stale,
        "ratio": e_twin / e_stale,
        "surge_force_err": float(force[0]),
        "sway_force_err": float(force[1]),
        "yaw_force_err": float(force[2]),
    }


def revisions(client: ServiceClient, vessel_id: str) -> list[dict]:
    """Every revision of the vessel that has seen data, oldest first."""
    out: list[dict] = []
    since = None
    while True:
        page = client.twin_history(vessel_id, since=since, limit=1000)
        out.extend(r for r in page["items"] if r["t_s"] is not None)
        if page["next_since"] is None:
            return out
        since = page["next_since"]


def lag(client: ServiceClient, vessel_id: str) -> float:
    twin = client.get_twin(vessel_id) or {}
    return float((twin.get("worker") or {}).get("lag_s") or 0.0)


def caught_up(client: ServiceClient, vessel_id: str, last_t: float, timeout_s: float) -> dict:
    """The twin once a revision has seen the last sample (TimeoutError after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        twin = client.get_twin(vessel_id) or {}
        if twin.get("t_s") is not None and twin["t_s"] >= last_t - 1e-6:
            return twin
        time.sleep(0.2)
    raise TimeoutError(f"{vessel_id}: no revision at t = {last_t} within {timeout_s} s")


def post_backlog(client: ServiceClient, vessel_id: str, log: list[dict], batch: int) -> float:
    """All at once, in batches of ``batch`` as fast as they are accepted; the largest lag seen."""
    for k in range(0, len(log), batch):
        client.post_telemetry(vessel_id, log[k : k + batch])
    return lag(client, vessel_id)


def post_stream(client: ServiceClient, vessel_id: str, log: list[dict], rate_hz: float, speedup: float) -> float:
    """1 s of vessel time every 1 / ``speedup`` s of wall time; the largest lag seen (read every
    10 s of vessel time)."""
    per_s = int(round(rate_hz))
    wall0 = time.monotonic()
    worst = 0.0
    for k, start in enumerate(range(0, len(log), per_s)):
        client.post_telemetry(vessel_id, log[start : start + per_s])
        if k % 10 == 9:
            worst = max(worst, lag(client, vessel_id))
        ahead = (k + 1) / speedup - (time.monotonic() - wall0)
        if ahead > 0.0:
            time.sleep(ahead)
    return worst


def run_mode(
    service: LocalService, mode: str, vessel_id: str, sim: SimulatedVessel, log: list[dict], args: argparse.Namespace
) -> dict[str, Any]:
    admin = ServiceClient(service.url, service.admin_token)
    client = admin.with_token(register(admin, vessel_id))
    client.put_route(vessel_id, sim.route.waypoints, sim.route.speeds)
    started = time.monotonic()
    if mode == "backlog":
        worst = post_backlog(client, vessel_id, log, args.batch)
    else:
        worst = post_stream(client, vessel_id, log, args.rate_hz, args.speedup)
    posted = time.monotonic()
    twin = caught_up(client, vessel_id, log[-1]["t"], args.timeout)
    done = time.monotonic()
    revs = revisions(client, vessel_id)
    ts = [r["t_s"] for r in revs]
    estimations = {r["last_estimation_t_s"] for r in revs if r["last_estimation_t_s"] is not None}
    deferred = (twin.get("worker") or {}).get("estimations_deferred")
    client.close()
    admin.close()
    return {
        "mode": mode,
        "vessel_id": vessel_id,
        "revisions": len(revs),
        "in_order": all(b > a for a, b in itertools.pairwise(ts)),
        "estimations": len(estimations),
        "estimator": twin["estimator"],
        "max_lag_s": worst,
        "catch_up_s": done - posted,
        "wall_s": done - started,
        "estimations_deferred_at_end": deferred,
        "revision_t_s": ts,
        "history": [{k: r.get(k) for k in ("t_s", "estimator", "last_estimation_t_s", "drift_detected")} for r in revs],
        **score(twin, sim, log, args.rate_hz),
    }


def table(results: list[dict]) -> str:
    lines = [
        "| disturbances | posted | revisions | estimations | 30 s error twin / stale [m] | ratio | "
        "surge / sway / yaw damping-force error [%] | max lag while posting [s] | caught up after the last post [s] "
        "| wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        how = "at once (batches of 500)" if r["mode"] == "backlog" else "streamed at 10x"
        lines.append(
            f"| {r['disturbances']} | {how} | {r['revisions']} | {r['estimations']} | "
            f"{r['twin_m']:.2f} / {r['stale_m']:.2f} | {r['ratio']:.3f} | "
            f"{100 * r['surge_force_err']:.1f} / {100 * r['sway_force_err']:.1f} / {100 * r['yaw_force_err']:.1f} | "
            f"{r['max_lag_s']:.0f} | {r['catch_up_s']:.1f} | {r['wall_s']:.0f} |"
        )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--disturbances", nargs="+", default=["off", "light"], choices=["off", "light"])
    ap.add_argument("--duration", type=float, default=900.0, help="vessel time [s]")
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--batch", type=int, default=500, help="samples per request of the backlog")
    ap.add_argument("--speedup", type=float, default=10.0, help="of the stream")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall time [s] to wait for a twin to catch up")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp, LocalService(Path(tmp)) as service:
        for dist in args.disturbances:
            sim, log = voyage(args.duration, args.rate_hz, dist, args.seed)
            ids = {"backlog": f"backlog-{dist}", "stream": same_phase_id(f"stream-{dist}", f"backlog-{dist}")}
            for mode in ("backlog", "stream"):
                res = {"disturbances": dist, **run_mode(service, mode, ids[mode], sim, log, args)}
                results.append(res)
                print(
                    f"{dist} {mode}: {res['revisions']} revisions ({res['estimations']} estimations, in order: "
                    f"{res['in_order']}), ratio {res['ratio']:.3f}, wall {res['wall_s']:.0f} s",
                    flush=True,
                )
    print()
    print(table(results))
    for dist in args.disturbances:
        a, b = (next(r for r in results if r["disturbances"] == dist and r["mode"] == m) for m in ("backlog", "stream"))
        print(f"\n{dist}: backlog / stream, 30 s error ratio {a['ratio'] / b['ratio']:.3f}", end="")
        for k in ("surge_force_err", "sway_force_err", "yaw_force_err"):
            print(f", {k} {a[k] / max(b[k], 1e-12):.3f}", end="")
    print()
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(results, indent=1, default=float))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
