"""The twin at sea on vessels it does not know: manoeuvres x seas x sensors x seeds.

Each vessel is drawn by :mod:`benchmarks.sea_vessels` (its own physics, hull, wind areas and
coefficients, current, waves, drift and sensors; never handed to the twin) and sails a manoeuvre
closed loop under its own autopilot. Its telemetry (5 Hz) goes through the twin's passes as the
service's worker runs them (:func:`twin_core.twin.online.update`, default :class:`TwinConfig`,
the registered model Telemetron's clean hull), a pass every 60 s of vessel time (an estimation in each).

Per cell (manoeuvre, sea, sensors) over its seeds it prints:

* surge / sway / yaw: the median and worst damping-force error of the final published hull (rms
  over the velocities sailed through the water, :func:`damping_force_error`), and the stale hull's;
* cur: the median error of the current the twin states (m/s; only where it states one: a log, or a
  current it determined, std below half of it), and how many of the vessels it stated one for;
* worse: the fraction of published revisions worse than the stale hull in any axis, and (2s)
  beyond their own stated 2 sigma;
* cov: the 1-sigma coverage of the truth (fraction of axes x vessels whose force error is within
  the stated sigma of the final hull, its uncertainty's ``damping_force_rel_std``);
* fid (log + anemometer cells only): the fidelity excess over the floor, (twin - true hull) /
  (stale - true hull), of the at-sea fidelity measure (:func:`sea_replay_errors`) on the last
  300 s: the twin in its environment,
  every other hull in its own (the joint estimator's on the same data with that hull held), and
  (old) the same for the measure before (30 s end position from raw starts; median); pairs: the
  share of hull pairs 10% apart in one axis (the true hull against it x 0.9 and x 1.1 per axis)
  the measure ranks right, and the old measure on the same pairs;
* t: the median vessel time at which the published hull first meets the cell's median targets
  (s; "-" never);
* bias: the median signed damping-force error of the final hull per axis (:func:`damping_force_bias`:
  > 0 it damps more than the truth, < 0 less), and mass/true: its m11, m22, m33 over the truth's.

``--without`` takes parts out of the drawn sea (first-order wave forces, the mean drift, the current,
the wind, the GNSS noise): a diagnosis of which part makes the twin wrong.

Seeds: held-out 1000 + i (the figures), training i (for anything that learns); separate ranges.

    .venv/bin/python benchmarks/at_sea_matrix.py                       # the whole matrix, held out
    .venv/bin/python benchmarks/at_sea_matrix.py --manoeuvres zigzag --seas heavy --seeds 3
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks import sea_vessels as sv
from twin_core.environment import Environment
from twin_core.identification import damping_force_error
from twin_core.identification.at_sea import SeaEstimator
from twin_core.identification.fidelity import open_loop_errors, sea_replay_errors
from twin_core.telemetry import TelemetryWindow, tail
from twin_core.twin.online import VesselContext, update
from twin_core.twin.state import AXES, TwinConfig, TwinRevision
from twin_core.twin.steps import without_bias
from twin_core.vessel import VesselParams, damping_matrix

#: the issue's targets per sensors: median and worst (surge, sway, yaw)
TARGETS = {
    "log+anemometer": ((0.04, 0.07, 0.08), (0.08, 0.12, 0.15)),
    "log": ((0.06, 0.10, 0.12), None),
    "none": (None, None),
}
PASS_EVERY_S = 60.0
HELD_OUT_BASE = 1000


def stated_sigma(rev: TwinRevision) -> np.ndarray:
    """The published hull's stated relative std of the damping force per axis (the uncertainty it
    was published with; inf where none is stated)."""
    u = rev.uncertainty
    if u is None or u.damping_force_rel_std is None:
        return np.full(3, np.inf)
    return np.array([u.damping_force_rel_std[a] for a in AXES])


def run_vessel(job: dict) -> dict:
    """One vessel through the twin: its revisions' errors, and the fidelity figures at the end."""
    samples = np.asarray(job["samples"])
    truth = VesselParams.from_vector(np.asarray(job["truth"]))
    stale = VesselParams.telemetron()
    nu = np.asarray(job["nu_sailed"])
    window = TelemetryWindow.from_samples(samples)
    cfg = TwinConfig()
    rev = TwinRevision.initial(stale)
    vessel = VesselContext(registered=stale)
    e_stale = damping_force_error(stale, truth, nu)
    history = []
    last_params = stale.to_vector()
    started = time.perf_counter()
    for t_pass in np.arange(60.0, samples[-1, 0] + 1e-9, PASS_EVERY_S):
        i = int(np.searchsorted(window.t_s, t_pass + 1e-9))
        lo = int(np.searchsorted(window.t_s, t_pass - cfg.window_s - 60.0))
        new = update(rev, window.slice(lo, i), vessel, cfg)
        if new is None:
            continue
        rev = new
        changed = not np.allclose(rev.params.to_vector(), last_params)
        if changed:
            last_params = rev.params.to_vector()
        e = damping_force_error(rev.params, truth, nu)
        sigma = stated_sigma(rev)
        env = rev.environment
        history.append(
            {
                "t": float(t_pass),
                "changed": bool(changed),
                "err": e.tolist(),
                "sigma": [float(x) if np.isfinite(x) else None for x in sigma],
                "current": list(env.current_ne_mps),
                "current_std": float(env.current_std_mps),
            }
        )
    compute_s = time.perf_counter() - started
    out = {
        **{k: job[k] for k in ("manoeuvre", "sea", "sensors", "seed")},
        "stale_err": e_stale.tolist(),
        "bias": damping_force_bias(rev.params, truth, nu).tolist(),
        "mass_ratio": (rev.params.to_vector()[[0, 1, 4]] / truth.to_vector()[[0, 1, 4]]).tolist(),
        "history": history,
        "true_current": job["true_current"],
        "compute_s": compute_s,
    }
    if job["sensors"] != "log+anemometer":  # the fidelity target is stated for these (and it costs)
        return out
    try:
        return {**out, **_fidelity(window, rev, stale, truth)}
    except Exception as exc:  # noqa: BLE001 - one vessel's failure is reported, the matrix goes on
        return {**out, "fidelity_error": f"{type(exc).__name__}: {exc}"}


def damping_force_bias(estimate: VesselParams, truth: VesselParams, nu: np.ndarray) -> np.ndarray:
    """Per axis the mean of the damping-force error along the force's own sign over the velocities
    ``nu`` (n, 3), relative to the truth's rms: > 0 the estimate damps more than the truth, < 0 less."""
    f_est = np.array([damping_matrix(estimate, n) @ n for n in nu])
    f_true = np.array([damping_matrix(truth, n) @ n for n in nu])
    signed = np.mean((f_est - f_true) * np.sign(f_true), axis=0)
    return np.asarray(signed / np.maximum(np.sqrt(np.mean(f_true**2, axis=0)), 1e-12))


def _fidelity(window: TelemetryWindow, rev: TwinRevision, stale: VesselParams, truth: VesselParams) -> dict:
    """The fidelity excess over the floor and the pair ranking on the last 300 s (module docstring)."""
    last = tail(window, 300.0)

    def own_environment(params: VesselParams) -> Environment:
        # a hull's environment: the joint estimator's on the same data with the hull held
        held = SeaEstimator(
            prior=params, prior_rel_std=1e-6, mass_prior_rel_std=1e-6, coefficients=rev.environment.wind_coefficients
        )
        return held.update(last).environment

    def new_measure(params: VesselParams, env: Environment) -> float:
        return float(np.mean(sea_replay_errors(params, last, without_bias(env))))

    def old_measure(params: VesselParams, env: Environment) -> float:
        return float(np.mean(open_loop_errors(params, last, 30.0, 10.0, [None], environment=env, with_bias=False)[0]))

    envs = {"twin": rev.environment, "stale": own_environment(stale), "truth": own_environment(truth)}
    hulls = {"twin": rev.params, "stale": stale, "truth": truth}
    new = {k: new_measure(hulls[k], envs[k]) for k in hulls}
    old = {k: old_measure(hulls[k], envs[k]) for k in hulls}
    excess = (new["twin"] - new["truth"]) / max(new["stale"] - new["truth"], 1e-9)
    old_excess = (old["twin"] - old["truth"]) / max(old["stale"] - old["truth"], 1e-9)
    right_new = right_old = total = 0
    tv = truth.to_vector()
    for axis in range(3):
        for factor in (0.9, 1.1):
            other = tv.copy()
            other[[5 + axis, 8 + axis, 11 + axis]] *= factor
            op = VesselParams.from_vector(other)
            env = own_environment(op)
            total += 1
            right_new += new_measure(op, env) > new["truth"]
            right_old += old_measure(op, env) > old["truth"]
    return {"fid_excess": excess, "old_excess": old_excess, "pairs": [right_new, right_old, total]}


#: what ``--without`` can take out of the drawn sea, to see which part makes the twin wrong
ABLATIONS = ("first-order", "drift", "current", "wind", "sensor-noise")


def ablated(truth: sv.Truth, without: list[str]) -> sv.Truth:
    """``truth`` without the parts named (:data:`ABLATIONS`): first-order wave forces, the mean
    wave drift, the current, the wind, the GNSS noise (jumps and log spikes stay)."""
    changes: dict = {}
    if "first-order" in without:
        changes["fo_gain"] = np.zeros_like(truth.fo_gain)
    if "drift" in without:
        changes["drift_coef"] = np.zeros_like(truth.drift_coef)
    if "current" in without:
        changes["current_speed"] = np.zeros_like(truth.current_speed)
    if "wind" in without:
        changes["wind_speed"] = np.zeros_like(truth.wind_speed)
    if "sensor-noise" in without:
        changes["noise_scale"] = np.zeros_like(truth.noise_scale)
    return dataclasses.replace(truth, **changes)


def jobs_for(
    manoeuvre: str,
    seas: list[str],
    seeds: list[int],
    sensors: list[str],
    duration_s: float,
    without: list[str] | None = None,
) -> list[dict]:
    pairs = [(sea, seed) for sea in seas for seed in seeds]
    truth = ablated(sv.draw([p[0] for p in pairs], [p[1] for p in pairs]), without or [])
    voyage = sv.sail(truth, manoeuvre, duration_s, seed=seeds[0])
    jobs = []
    for i, (sea, seed) in enumerate(pairs):
        r = voyage.states[i, ::5, 5]  # 1 Hz
        nu = np.concatenate([voyage.nu_r[i, ::5], r[:, None]], axis=1)
        for sensor in sensors:
            jobs.append(
                {
                    "manoeuvre": manoeuvre,
                    "sea": sea,
                    "sensors": sensor,
                    "seed": seed,
                    "samples": sv.telemetry(truth, voyage, i, sensor),
                    "truth": truth.twin_params_vector(i),
                    "nu_sailed": nu,
                    "true_current": voyage.current[i, -1].tolist(),
                }
            )
    return jobs


def _sig(h: dict) -> np.ndarray:
    return np.array([np.inf if x is None else x for x in h["sigma"]])


def _states_current(h: dict, sensors: str) -> bool:
    c = math.hypot(*h["current"])
    return sensors != "none" or (c > 0 and h["current_std"] < 0.5 * c)


def summarise(rows: list[dict]) -> list[dict]:
    """Per cell, the figures the module docstring lists."""
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["manoeuvre"], r["sea"], r["sensors"]), []).append(r)
    out = []
    for (man, sea, sensors), rs in sorted(cells.items()):
        final = np.array([r["history"][-1]["err"] for r in rs])
        sigma = np.array([_sig(r["history"][-1]) for r in rs])
        stale = np.array([r["stale_err"] for r in rs])
        revs = [(h, np.array(r["stale_err"])) for r in rs for h in r["history"] if h["changed"]]
        worse = [bool(np.any(np.array(h["err"]) > s + 1e-9)) for h, s in revs]
        worse2 = [bool(np.any(np.array(h["err"]) > s + 2 * _sig(h) + 1e-9)) for h, s in revs]
        cur = [
            math.hypot(
                r["history"][-1]["current"][0] - r["true_current"][0],
                r["history"][-1]["current"][1] - r["true_current"][1],
            )
            for r in rs
            if _states_current(r["history"][-1], sensors)
        ]
        median_target = TARGETS[sensors][0]
        times = []
        for r in rs:
            t_hit = None
            if median_target is not None:
                for h in r["history"]:
                    if all(e <= m for e, m in zip(h["err"], median_target, strict=True)):
                        t_hit = h["t"]
                        break
            times.append(t_hit)
        hits = [t for t in times if t is not None]
        fid = [r for r in rs if "pairs" in r]
        pairs = np.array([r["pairs"] for r in fid]).sum(axis=0) if fid else np.full(3, np.nan)
        out.append(
            {
                "cell": f"{man}/{sea}/{sensors}",
                "n": len(rs),
                "median": np.median(final, axis=0).tolist(),
                "worst": final.max(axis=0).tolist(),
                "stale_median": np.median(stale, axis=0).tolist(),
                "bias_median": np.median([r["bias"] for r in rs], axis=0).tolist(),
                "mass_ratio_median": np.median([r["mass_ratio"] for r in rs], axis=0).tolist(),
                "current_err": float(np.median(cur)) if cur else None,
                "current_n": len(cur),
                "worse": float(np.mean(worse)) if worse else 0.0,
                "worse_2s": float(np.mean(worse2)) if worse2 else 0.0,
                "revisions": len(revs),
                "coverage": float(np.mean(final <= sigma)),
                "fid_excess": float(np.median([r["fid_excess"] for r in fid])) if fid else None,
                "old_excess": float(np.median([r["old_excess"] for r in fid])) if fid else None,
                "pairs_new": float(pairs[0] / pairs[2]),
                "pairs_old": float(pairs[1] / pairs[2]),
                "t_target": float(np.median(hits)) if len(hits) * 2 > len(rs) else None,
                "compute_s": float(np.median([r["compute_s"] for r in rs])),
            }
        )
    return out


def _num(x: float | None) -> str:
    return "    -" if x is None or not np.isfinite(x) else f"{x:5.2f}"


def _pct(v: list[float]) -> str:
    return "/".join(f"{100 * x:.0f}" for x in v)


def print_table(cells: list[dict]) -> None:
    print(
        f"{'cell':34s} {'n':>2s} {'median %':>11s} {'worst %':>11s} {'stale %':>11s} {'cur':>9s} "
        f"{'worse':>5s} {'2s':>4s} {'cov':>4s} {'fid':>5s} {'(old)':>5s} {'pairs':>5s} {'(old)':>5s} {'t':>5s} "
        f"{'bias %':>12s} {'mass/true':>14s}"
    )
    for c in cells:
        cur = "-" if c["current_err"] is None else f"{c['current_err']:.3f}/{c['current_n']}"
        t = "-" if c["t_target"] is None else f"{c['t_target']:.0f}"
        errors = f"{_pct(c['median']):>11s} {_pct(c['worst']):>11s} {_pct(c['stale_median']):>11s}"
        print(
            f"{c['cell']:34s} {c['n']:2d} {errors} "
            f"{cur:>9s} {c['worse']:5.2f} {c['worse_2s']:4.2f} {c['coverage']:4.2f} {_num(c['fid_excess'])} "
            f"{_num(c['old_excess'])} {_num(c['pairs_new'])} {_num(c['pairs_old'])} {t:>5s} "
            f"{_pct(c['bias_median']):>12s} {'/'.join(f'{m:.2f}' for m in c['mass_ratio_median']):>14s}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--manoeuvres", nargs="+", default=list(sv.MANOEUVRES), choices=sv.MANOEUVRES)
    ap.add_argument("--seas", nargs="+", default=list(sv.SEAS), choices=sv.SEAS)
    ap.add_argument("--sensors", nargs="+", default=list(sv.SENSORS), choices=sv.SENSORS)
    ap.add_argument("--seeds", type=int, default=5, help="vessels per cell")
    ap.add_argument("--split", choices=("held-out", "training"), default="held-out")
    ap.add_argument("--duration-s", type=float, default=720.0)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", type=Path, help="write every vessel's rows and the cells here")
    ap.add_argument(
        "--without", nargs="*", default=[], choices=ABLATIONS, help="parts of the sea taken out (a diagnosis)"
    )
    args = ap.parse_args()
    base = HELD_OUT_BASE if args.split == "held-out" else 0
    seeds = [base + i for i in range(args.seeds)]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    np.seterr(all="ignore")  # a diverging replay of a bad hull is an infinite error, counted as such
    started = time.perf_counter()
    rows: list[dict] = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for man in args.manoeuvres:
            jobs = jobs_for(man, args.seas, seeds, args.sensors, args.duration_s, args.without)
            rows += list(pool.map(run_vessel, jobs))
    cells = summarise(rows)
    print(
        f"# at-sea matrix, {args.split} seeds {seeds[0]}..{seeds[-1]}, {args.duration_s:.0f} s per vessel, "
        f"{len(rows)} vessels, {time.perf_counter() - started:.0f} s"
        + (f", without {' '.join(args.without)}" if args.without else "")
    )
    print_table(cells)
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "cells": cells}, default=float))


if __name__ == "__main__":
    main()
