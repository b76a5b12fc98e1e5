"""The paper's Tables 1-5 on held-out episodes, ours beside the paper's figures: docs/results.md.

    .venv/bin/python benchmarks/results.py [--episodes 100] [--ray] [--only 1 5]   (make results)

Each table is one ``asv-twin evaluate`` run (printed under the table, as it ran) into
``runs/results/tN``, drawn by ``asv-twin report``; the figures are copied to docs/results/ and
docs/results.md is written from the summaries. The paper's figures are those its text states
(Tables 1, 2 and 5; Tables 3 and 4 it describes in words). Every evaluation starts at seed 10000,
which no training saw.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin_core.experiments.paper_tables import identification_lines
from twin_core.experiments.report import choose_episodes

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs" / "results"
DOCS = ROOT / "docs"
FIGURES = DOCS / "results"

#: (label, aggregate key, format) of the rows shown for Tables 1-4
ROWS = (
    ("reward avg", "reward_avg", ".2f"),
    ("CTE avg [m]", "cte_avg_m", ".2f"),
    ("CTE max [m]", "cte_max_over_episodes_m", ".2f"),
    ("goals reached [%]", "goals_reached_pct", ".0f"),
    ("time steps", "steps", ".1f"),
    ("infeasible solves", "infeasible_solves_total", "d"),
    ("solves retried", "solve_retries_total", "d"),
    ("heading error avg [deg]", "heading_err_avg_deg", ".2f"),
    ("heading error max [deg]", "heading_err_max_over_episodes_deg", ".2f"),
    ("surge error avg [m/s]", "surge_err_avg_mps", ".3f"),
)


@dataclass(frozen=True)
class Table:
    key: str
    title: str
    args: tuple[str, ...]
    #: the paper's figures by aggregate key: (DRL, baseline)
    paper: dict[str, tuple[float, float]] = field(default_factory=dict)
    paper_words: str = ""


TABLES = (
    Table(
        "1",
        "Table 1: path following in calm water, PPO-tuned from the naive tuning vs the naive tuning",
        ("--compare", "models/weights-from-naive.zip", "naive"),
        paper={"reward_avg": (97.53, -669.96), "cte_avg_m": (2.38, 10.36), "goals_reached_pct": (100.0, 27.0)},
    ),
    Table(
        "1p",
        "Table 1 as the paper ran it: the same, with the paper's NMPC (no retry of a failed solve)",
        ("--compare", "models/weights-from-naive.zip", "naive", "--nmpc-retry", "off"),
        paper={"reward_avg": (97.53, -669.96), "cte_avg_m": (2.38, 10.36), "goals_reached_pct": (100.0, 27.0)},
        paper_words="Without the retry, the exact-Hessian SQP stops at its first step without a QP from the "
        "second solve on with the naive weights (the eigen-clip convexification of its indefinite Lagrangian "
        "Hessian fails), and the boat runs out its last plan: the paper's failing baseline.",
    ),
    Table(
        "1b",
        "Table 1 (our own tuning): the shipped weights policy vs the manual baseline, calm water",
        ("--compare", "models/weights.zip", "baseline"),
        paper={"reward_avg": (97.53, -669.96), "cte_avg_m": (2.38, 10.36), "goals_reached_pct": (100.0, 27.0)},
    ),
    Table(
        "2",
        "Table 2: path following with disturbances (light: the weights-disturbances policy's training sea)",
        ("--compare", "models/weights-disturbances.zip", "baseline"),
        paper={
            "cte_avg_m": (2.90, 14.47),
            "cte_max_over_episodes_m": (28.12, 60.36),
            "goals_reached_pct": (94.0, 24.0),
            "heading_err_max_over_episodes_deg": (0.54, 1.12),
            "surge_err_avg_mps": (0.04, 0.21),
        },
        paper_words="The paper's maximum heading error (0.54 vs 1.12 deg) cannot be the largest error of an "
        "episode whose route turns by up to 90 degrees; it does not say what it is. Ours is the largest over "
        "all episodes, at a waypoint's turn.",
    ),
    Table(
        "3",
        "Table 3: the crossing give-way scenario with disturbances (light)",
        ("--compare", "models/weights-disturbances.zip", "baseline", "--scenario", "crossing_give_way"),
        paper_words="The paper (in words): both COLREG-compliant; the DRL-tuned NMPC has the lower CTE, fewer "
        "time steps, smaller heading errors and slightly better surge control.",
    ),
    Table(
        "4",
        "Table 4: the NMPC predicting with the DRL agent's model vs with the true model (drift setting)",
        ("--compare", "models/model-drift-closed-loop.zip", "true-model"),
        paper_words="The paper (in words): with the agent's model the NMPC is comparable to the true model: "
        "higher reward, lower average and maximum CTE, a slightly larger CTE std.",
    ),
    Table(
        "5",
        "Table 5: identification in the drift setting from noisy 10 Hz telemetry: the DRL identifier, "
        "least squares and the null",
        ("--policy", "models/model-drift.zip"),
        paper_words="Targets (issue 17): the DRL identifier's mean relative error below the null's and least "
        "squares', its 30 s fidelity at most least squares'. Its episodes are the baseline controller's (it "
        "acts on the telemetry afterwards, not in the loop).",
    ),
    Table(
        "5c",
        "Table 5, closed-loop agent: the agent of Table 4 identifying in the drift setting (noisy 10 Hz)",
        ("--policy", "models/model-drift-closed-loop.zip"),
    ),
    Table(
        "5p",
        "Table 5 in the paper's setting (truth-centred: the actions centred on the truth), the closed-loop agent",
        ("--policy", "models/model-drift-closed-loop.zip", "--identification", "truth-centred"),
        paper_words="Here the null is the truth itself (the zero action of actions centred on it): the setting "
        "measures how far an agent strays from a model it is handed, which answering zero does perfectly.",
    ),
)

#: the paper's Table 5 as the issue reads it (mean and max relative error over the parameters)
PAPER_T5 = {"mean_rel_error_pct": 2.6, "max_rel_error_pct": 10.0}


def _fmt(value: Any, spec: str) -> str:
    if value is None:
        return "-"
    return format(int(value), spec) if spec == "d" else format(float(value), spec)


def _asv_twin() -> list[str]:
    exe = Path(sys.executable).parent / "asv-twin"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "twin_core.cli.main"]


def run_table(t: Table, episodes: int, ray: bool, reuse: bool) -> tuple[str, list[dict[str, Any]], float]:
    """Evaluate and draw table ``t`` (``reuse``: take the run already under runs/results/tN):
    (the command as shown, the summaries, wall seconds)."""
    out = RUNS / f"t{t.key}"
    ran = out / "command.json"
    if not (reuse and ran.exists()):
        shutil.rmtree(out, ignore_errors=True)
        args = ["evaluate", *t.args, "--episodes", str(episodes), "--seed", "10000"]
        args += ["--out", str(out.relative_to(ROOT))] + (["--ray"] if ray else [])
        started = time.perf_counter()
        subprocess.run([*_asv_twin(), *args], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - started
        ran.write_text(json.dumps({"command": "asv-twin " + " ".join(shlex.quote(a) for a in args), "wall_s": wall}))
    data = json.loads((out / "summary.json").read_text())
    summaries = data.get("compare", [data])
    if len(summaries) > 1 and not (out / "report").is_dir():
        subprocess.run([*_asv_twin(), "report", str(out)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    done = json.loads(ran.read_text())
    return done["command"], summaries, float(done["wall_s"])


def _figures(t: Table, summaries: list[dict[str, Any]]) -> list[str]:
    """Copy table ``t``'s report figures to docs/results/ (the training curves where the report
    found them, and the paths of the episode whose CTE differs most between the two controllers);
    their Markdown. The Table 5 runs have none: their point is the estimates."""
    if len(summaries) < 2:
        return []
    FIGURES.mkdir(parents=True, exist_ok=True)
    report = RUNS / f"t{t.key}" / "report"
    seed = choose_episodes(summaries)[-1]
    lines = []
    for png, caption in (
        (report / "training.png", "training curves"),
        (report / f"paths_{seed}.png", f"episode {seed}"),
    ):
        target = FIGURES / f"t{t.key}_{png.name}"
        if png.exists():
            shutil.copyfile(png, target)
            lines.append(f"![{caption}](results/{target.name})")
        elif png.name == "training.png" and target.exists():  # (drawn where the training logs were)
            lines.append(f"![{caption} (from the training run's logs, drawn where they were)](results/{target.name})")
    return lines


def _conditions(summaries: list[dict[str, Any]]) -> str:
    return "; ".join(
        f"{s['controller']}: disturbances {s['env']['disturbances']}, identification {s['env']['identification']}"
        for s in summaries
    )


def table_md(t: Table, command: str, summaries: list[dict[str, Any]], wall_s: float) -> list[str]:
    spec = summaries[0]["spec"]
    lines = [
        f"## {t.title}",
        "",
        f"{spec['episodes']} episodes, seeds {spec['seed']}..{spec['seed'] + spec['episodes'] - 1}, scenario "
        f"{spec['scenario'] or 'random'}, NMPC retry of a failed solve: {spec.get('nmpc_retry', '-')}. "
        f"Conditions: {_conditions(summaries)}.",
        "",
    ]
    if t.key.startswith("5"):
        s = summaries[0]
        lines += [
            f"Paper (Table 5, as the issue reads it): mean relative error {PAPER_T5['mean_rel_error_pct']}%, "
            f"max {PAPER_T5['max_rel_error_pct']}%.",
        ]
        # (its sections one level below the table's)
        ident = identification_lines(s["controller"], s["identification"], spec["fidelity_horizon_s"])
        lines += [f"#{line}" if line.startswith("## ") else line for line in ident]
        lines += ["", t.paper_words] if t.paper_words else []
    else:
        names = [s["controller"] for s in summaries]
        head = "| metric | " + " | ".join(f"ours: {n}" for n in names)
        head += " | paper: DRL | paper: baseline |" if t.paper else " |"
        lines += [head, "|---" * (len(names) + 1 + (2 if t.paper else 0)) + "|"]
        for label, key, fmt in ROWS:
            row = f"| {label} | " + " | ".join(_fmt(s["aggregate"].get(key), fmt) for s in summaries)
            if t.paper:
                drl, base = t.paper.get(key, (None, None))
                row += f" | {_fmt(drl, fmt if fmt != 'd' else '.0f')} | {_fmt(base, fmt if fmt != 'd' else '.0f')}"
            lines.append(row + " |")
        if any("colreg" in s for s in summaries):
            lines.append(
                "| COLREG compliant [%] | "
                + " | ".join(_fmt(s.get("colreg", {}).get("compliant_pct"), ".0f") for s in summaries)
                + (" | both | both |" if t.paper else " |")
            )
        if t.paper_words:
            lines += ["", t.paper_words]
    lines += ["", f"Command ({wall_s:.0f} s here): `{command}`", ""]
    lines += _figures(t, summaries)
    return [*lines, ""]


def _met(ok: bool) -> str:
    return "met" if ok else "**missed**"


def targets_md(done: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Issue 17's targets (and issue 24's naive tuning with the retry) against the tables that ran."""
    rows = []
    if "1p" in done:
        naive = done["1p"][1]["aggregate"]
        rows.append(
            (
                "`naive` <= 40% goals, the paper's NMPC (`--nmpc-retry off`)",
                f"{naive['goals_reached_pct']:.0f}% ({naive['infeasible_solves_total']} failed solves)",
                naive["goals_reached_pct"] <= 40,
            )
        )
    if "1" in done:
        policy, naive = (s["aggregate"] for s in done["1"])
        rows.append(
            (
                "`naive` with the retry (issue 24): 0 solves left failed, goals and CTE reported",
                f"{naive['infeasible_solves_total']} failed ({naive['solve_retries_total']} retried); "
                f"{naive['goals_reached_pct']:.0f}% goals, CTE avg {naive['cte_avg_m']:.2f} m",
                naive["infeasible_solves_total"] == 0,
            )
        )
        rows.append(
            (
                "`weights-from-naive` >= 95% goals, CTE avg <= 2.38 m",
                f"{policy['goals_reached_pct']:.0f}%, {policy['cte_avg_m']:.3f} m",
                policy["goals_reached_pct"] >= 95 and policy["cte_avg_m"] <= 2.38,
            )
        )
    if "5" in done:
        ident = done["5"][0]["identification"]
        drl, ls, null = (ident[k]["mean_rel_error_pct"] for k in ("drl", "least_squares", "null"))
        f_drl, f_ls = (ident["fidelity"][k]["mean_m"] for k in ("drl", "least_squares"))
        rows.append(
            (
                "DRL identifier: mean rel error below null and least squares; fidelity <= least squares'",
                f"{drl:.2f}% vs {null:.2f}% / {ls:.2f}%; {f_drl:.2f} m vs {f_ls:.2f} m",
                drl < min(null, ls) and f_drl <= f_ls,
            )
        )
    if "5p" in done:
        t5 = done["5p"][0]["identification"]["drl"]
        mean, top = t5["mean_rel_error_pct"], t5["max_rel_error_pct"]
        ours = f"{mean:.2f}% / {top:.2f}%"
        rows.append(("truth-centred: mean / max rel error <= 2.6% / 10%", ours, mean <= 2.6 and top <= 10))
    lines = ["## Targets", "", "| target (100 held-out episodes) | ours | |", "|---|---|---|"]
    lines += [f"| {what} | {ours} | {_met(ok)} |" for what, ours, ok in rows]
    same = "Every `--compare` table below ran both columns under the same conditions (each table states them)."
    return [*lines, "", same, ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--ray", action="store_true", help="evaluate on a local Ray (the same summaries)")
    parser.add_argument("--only", nargs="+", default=None, help="these tables only (keys: 1 1p 1b 2 3 4 5 5c 5p)")
    parser.add_argument("--out", default=str(DOCS / "results.md"))
    parser.add_argument("--reuse", action="store_true", help="the evaluations already under runs/results (docs only)")
    args = parser.parse_args()
    tables = [t for t in TABLES if args.only is None or t.key in args.only]
    lines = [
        "# The paper's experiments, reproduced",
        "",
        "Generated by `make results` (`benchmarks/results.py`); every number below comes from the command under "
        "its table, on held-out seeds (10000 on) no training saw. Paper figures are those its text states. "
        "The machine: 2 cores, no GPU.",
        "",
    ]
    body: list[str] = []
    done: dict[str, list[dict[str, Any]]] = {}
    for t in tables:
        command, summaries, wall = run_table(t, args.episodes, args.ray, args.reuse)
        done[t.key] = summaries
        body += table_md(t, command, summaries, wall)
        print(f"table {t.key}: {wall:.0f} s", flush=True)
    Path(args.out).write_text("\n".join([*lines, *targets_md(done), *body]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
