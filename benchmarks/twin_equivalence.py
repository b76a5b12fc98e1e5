"""Behaviour unchanged? This checkout's twin against an earlier revision's, on the same inputs.

Runs, in this checkout and in a git worktree of ``--against REV`` (each in its own process, the
same interpreter), a fixed sequence of online-twin passes over simulated telemetry (a +30% damping
step in calm water, with and without validation, and a fouling hull under light disturbances; the
DRL model estimator and the weights advisor of models/ on most passes, estimations deferred and
forced on some, the registered model on every other one) and one closed-loop episode (crossing
give-way, light disturbances: the NMPC, the observer, the guidance). Compares every revision's
JSON and the episode's states, inputs and observer estimates for exact equality.

    .venv/bin/python benchmarks/twin_equivalence.py --against eb9932a

Revisions before the twin became a package (``twin_core.twin.update(previous, t, X, U, ...)``)
are run through their own API; the results are compared as data.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _revisions import ROOT, run_side, worktree


def _passes() -> dict[str, list[dict[str, Any] | None]]:
    """The revisions of every pass of every case (None: the pass had nothing new)."""
    import twin_core.twin as tw
    from clients.simulated_vessel import FoulingSchedule, SimulatedVessel, SimulatedVesselConfig, samples_to_arrays
    from twin_core.vessel import VesselParams

    new_api = hasattr(tw, "VesselContext")
    if new_api:
        from twin_core.rl.policy import DRLEstimator, WeightsAdvisor
        from twin_core.telemetry import TelemetryWindow
    else:  # the API before the twin package
        from twin_core.identification import DRLEstimator
        from twin_core.twin import WeightsAdvisor
    drl = DRLEstimator("models/model-drift.zip")
    advisor = WeightsAdvisor("models/weights-disturbances.zip")

    def run(prev: Any, t: Any, x: Any, u: Any, route: Any, cfg: Any, k: int) -> Any:
        allow, force = k % 7 != 3, k % 11 == 5
        registered = VesselParams.telemetron() if k % 2 else None
        d, a = (drl, advisor) if k % 3 != 2 else (None, None)
        if new_api:
            return tw.update(
                prev,
                TelemetryWindow(t, x, u),
                tw.VesselContext(route, registered),
                cfg,
                tw.TwinTools(d, a),
                tw.EstimationBudget(allow, force),
            )
        return tw.update(
            prev,
            t,
            x,
            u,
            route=route,
            config=cfg,
            drl_estimator=d,
            weights_advisor=a,
            force_estimation=force,
            registered=registered,
            allow_estimation=allow,
        )

    step = FoulingSchedule(steps=((150.0, 0.3),))
    cases = {
        "step": (SimulatedVesselConfig(seed=6, disturbances="off", fouling=step), 420, tw.TwinConfig()),
        "step_validated": (
            SimulatedVesselConfig(seed=6, disturbances="off", fouling=step),
            420,
            tw.TwinConfig(validation_s=60.0),
        ),
        "light": (
            SimulatedVesselConfig(seed=3, disturbances="light", fouling=FoulingSchedule(rate_per_hour=0.6)),
            500,
            tw.TwinConfig(score="with_disturbance_m"),
        ),
    }
    out: dict[str, list[dict[str, Any] | None]] = {}
    for name, (vessel_cfg, seconds, cfg) in cases.items():
        sim = SimulatedVessel(vessel_cfg)
        samples: list[dict[str, float]] = []
        for _ in range(seconds):
            samples += sim.step()
        t, x, u = samples_to_arrays(samples)
        rev = tw.TwinRevision.initial(sim.nominal)
        revisions: list[dict[str, Any] | None] = []
        for k, end in enumerate(range(40, seconds + 1, 10)):
            m = t <= end
            nxt = run(rev, t[m][-3000:], x[m][-3000:], u[m][-3000:], sim.route, cfg, k)
            rev = nxt if nxt is not None else rev
            revisions.append(None if nxt is None else nxt.to_dict())
        out[name] = revisions
    return out


def _episode() -> dict[str, Any]:
    from twin_core.scenarios import crossing_give_way
    from twin_core.simulation import simulate

    ep = simulate(crossing_give_way(1, "light"))
    return {
        "states": ep.states.tolist(),
        "inputs": ep.inputs.tolist(),
        "d_hat": ep.d_hat.tolist(),
        "termination": ep.metrics["termination"],
    }


def _run_here(out: str) -> None:
    import twin_core

    code = str(Path(twin_core.__file__).resolve().parent)
    Path(out).write_text(json.dumps({"code": code, "passes": _passes(), "episode": _episode()}, default=float))


def _in(tree: Path, out: Path) -> dict[str, Any]:
    """Both runs of the checkout at ``tree`` (its code first on the path), read back."""
    return run_side(str(Path(__file__).resolve()), tree, out)


def _differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(set(a) | set(b))
        out = []
        for k in keys:
            if k in a and k in b:
                out += _differences(a[k], b[k], f"{path}.{k}")
            else:
                out.append(f"{path}.{k}: only in {'this checkout' if k in b else 'the other'}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} vs {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} vs {b!r}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", default="HEAD", help="the git revision to compare with (default HEAD)")
    ap.add_argument("--run", default=None, help=argparse.SUPPRESS)  # (one side, into this JSON file)
    args = ap.parse_args()
    if args.run:
        _run_here(args.run)
        return 0
    with worktree(args.against) as other:
        theirs = _in(other, other.parent / "theirs.json")
        ours = _in(ROOT, other.parent / "ours.json")
    print(f"compared: {theirs.pop('code')} ({args.against}) and {ours.pop('code')} (this checkout)")
    diffs = _differences(theirs, ours)
    revisions = sum(r is not None for case in ours["passes"].values() for r in case)
    estimators = sorted({r["estimator"] for case in ours["passes"].values() for r in case if r is not None})
    print(
        f"{revisions} revisions in {len(ours['passes'])} cases (published estimators: {', '.join(estimators)}); "
        f"one closed-loop episode of {len(ours['episode']['inputs'])} steps ({ours['episode']['termination']})"
    )
    if diffs:
        print(f"{len(diffs)} differences against {args.against}:")
        print("\n".join(diffs[:40]))
        return 1
    print(f"identical to {args.against}, to the last digit")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
