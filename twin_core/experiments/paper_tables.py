"""The paper's table layout (Tables 1-5) of evaluation summaries, in Markdown: one row per
metric, one column per controller (with two, which is better), each controller's conditions, and
per identification setting Table 5 of each estimator beside its null."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

# ---------------------------------------------------------------------------------------------
# Tables (the layout of the paper's Tables 1-5)
# ---------------------------------------------------------------------------------------------

SUMMARY_ROWS: tuple[tuple[str, str, str, str], ...] = (
    # label, aggregate key, format, better: "high" | "low" | "zero" (closest to 0)
    ("reward avg", "reward_avg", ".2f", "high"),
    ("reward std", "reward_std", ".2f", "low"),
    ("CTE avg [m]", "cte_avg_m", ".2f", "low"),
    ("CTE mean [m]", "cte_mean_m", ".2f", "zero"),
    ("CTE std [m]", "cte_std_m", ".2f", "low"),
    ("CTE max [m]", "cte_max_over_episodes_m", ".2f", "low"),
    ("time steps", "steps", ".1f", "low"),
    ("duration [s]", "duration_s", ".1f", "low"),
    ("goals reached [%]", "goals_reached_pct", ".0f", "high"),
    ("infeasible solves", "infeasible_solves_total", "d", "low"),
    ("solves retried", "solve_retries_total", "d", "low"),
    ("heading error avg [deg]", "heading_err_avg_deg", ".3f", "low"),
    ("heading error mean [deg]", "heading_err_mean_deg", ".3f", "zero"),
    ("heading error std [deg]", "heading_err_std_deg", ".3f", "low"),
    ("heading error max [deg]", "heading_err_max_over_episodes_deg", ".2f", "low"),
    ("surge error avg [m/s]", "surge_err_avg_mps", ".3f", "low"),
    ("surge error mean [m/s]", "surge_err_mean_mps", ".3f", "zero"),
    ("surge error std [m/s]", "surge_err_std_mps", ".3f", "low"),
    ("surge error max [m/s]", "surge_err_max_over_episodes_mps", ".2f", "low"),
    ("collisions", "collisions_total", "d", "low"),
    ("min distance to obstacles [m]", "min_distance_m", ".1f", "high"),
)

EPISODE_ROWS: tuple[tuple[str, str, str, str], ...] = (
    # the same for one episode's metrics (an entry of a summary's "episodes")
    ("reward", "reward", ".2f", "high"),
    ("CTE avg [m]", "cte_avg_m", ".2f", "low"),
    ("CTE max [m]", "cte_max_m", ".2f", "low"),
    ("time steps", "steps", "d", "low"),
    ("goal reached", "goal_reached", "d", "high"),
    ("infeasible solves", "infeasible_solves", "d", "low"),
    ("solves retried", "solve_retries", "d", "low"),
    ("heading error avg [deg]", "heading_err_avg_deg", ".3f", "low"),
    ("heading error max [deg]", "heading_err_max_deg", ".2f", "low"),
    ("surge error avg [m/s]", "surge_err_avg_mps", ".3f", "low"),
    ("surge error max [m/s]", "surge_err_max_mps", ".2f", "low"),
    ("min distance to obstacles [m]", "min_distance_m", ".1f", "high"),
)


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(int(value), spec) if spec == "d" else format(float(value), spec)


def _better(values: list[Any], rule: str) -> str:
    vals = [float(v) if v is not None else math.nan for v in values]
    if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
        return ""
    a, b = vals
    if rule == "zero":
        a, b = abs(a), abs(b)
    if math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
        return "="
    first_better = a > b if rule == "high" else a < b
    return "A" if first_better else "B"


def metric_table(
    names: Sequence[str], rows: Sequence[tuple[str, str, str, str]], records: Sequence[dict[str, Any]]
) -> list[str]:
    """Markdown rows: one per metric, one column per controller (``records[i]`` holds its values),
    and with two controllers a column saying which is better."""
    header = "| metric | " + " | ".join(f"{chr(65 + i)}: {n}" for i, n in enumerate(names)) + " |"
    compare = len(names) == 2
    lines = [header + (" better |" if compare else ""), "|---" * (len(names) + 1 + compare) + "|"]
    for label, key, fmt, rule in rows:
        values = [r.get(key) for r in records]
        row = f"| {label} | " + " | ".join(_fmt(v, fmt) for v in values) + " |"
        if compare:
            row += f" {_better(values, rule)} |"
        lines.append(row)
    return lines


def format_summary_md(summaries: list[dict[str, Any]]) -> str:
    """The paper's table layout: one row per metric, one column per controller, under a header
    that states each controller's conditions."""
    names = [s["controller"] for s in summaries]
    spec = summaries[0]["spec"]
    lines = [
        f"# Evaluation: {' vs '.join(names)}",
        "",
        f"{spec['episodes']} episodes, seeds {spec['seed']}..{spec['seed'] + spec['episodes'] - 1}, "
        f"scenario {spec['scenario'] or 'random (training generator)'}, "
        f"NMPC retry of a failed solve: {spec.get('nmpc_retry', 'off (before the retry existed)')}.",
        "",
    ]
    lines += [
        f"- {chr(65 + i) if len(summaries) > 1 else 'conditions'}: {s['controller']}: mode {s['env']['mode']}, "
        f"disturbances {s['env']['disturbances']}, identification {s['env']['identification']}"
        for i, s in enumerate(summaries)
    ]
    lines.append("")
    lines += metric_table(names, SUMMARY_ROWS, [s["aggregate"] for s in summaries])
    lines += _colreg_lines(names, summaries)
    for s in summaries:
        if s.get("identification"):
            lines += identification_lines(s["controller"], s["identification"], spec["fidelity_horizon_s"])
    return "\n".join(lines) + "\n"


def _colreg_lines(names: Sequence[str], summaries: Sequence[dict[str, Any]]) -> list[str]:
    if not any("colreg" in s for s in summaries):
        return []
    lines = [
        "",
        "## COLREG (crossing give-way, rules 15/16)",
        "",
        "| | " + " | ".join(names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    for label, key, fmt in (
        ("compliant [%]", "compliant_pct", ".0f"),
        ("passed astern [%]", "passed_astern_pct", ".0f"),
        ("starboard course change [%]", "starboard_action_pct", ".0f"),
        ("speed reduction [%]", "speed_action_pct", ".0f"),
        ("port turn first [%]", "port_turn_first_pct", ".0f"),
        ("CPA min [m]", "cpa_min_m", ".1f"),
        ("CPA mean [m]", "cpa_mean_m", ".1f"),
    ):
        lines.append(f"| {label} | " + " | ".join(_fmt(s.get("colreg", {}).get(key), fmt) for s in summaries) + " |")
    return lines


#: Table 5's estimators, in the order of the tables: the agent, least squares, the null
ESTIMATORS = (("drl", "DRL agent"), ("least_squares", "least squares"), ("null", "null (zero action)"))


def identification_lines(controller: str, ident: dict[str, Any], horizon_s: float) -> list[str]:
    """Table 5 of each estimator, a summary of all three side by side, and the twin fidelity."""
    present = [(key, label) for key, label in ESTIMATORS if key in ident]
    fid = ident.get("fidelity", {})
    lines = [
        "",
        f"## Table 5 summary ({controller}): {ident['episodes']} episodes, relative errors over the "
        "parameters whose truth is not 0",
        "",
        f"| estimator | mean rel error [%] | max rel error [%] | max in any episode [%] | "
        f"fidelity {horizon_s:.0f} s mean [m] | fidelity / stale |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in present:
        t5, f = ident[key], fid.get(key, {})
        lines.append(
            f"| {label} | {t5['mean_rel_error_pct']:.2f} | {t5['max_rel_error_pct']:.2f} | "
            f"{t5['max_rel_error_any_episode_pct']:.2f} | {_fmt(f.get('mean_m'), '.2f')} | "
            f"{_fmt(f.get('ratio_to_stale'), '.3f')} |"
        )
    for key, label in present:
        lines += _table5_lines(controller, label, ident[key], ident["episodes"])
    if fid:
        lines += [
            "",
            f"## Twin fidelity ({controller}): open-loop position error after {horizon_s:.0f} s",
            "",
            "| model | mean [m] | max [m] | mean / stale |",
            "|---|---|---|---|",
        ]
        for name, f in fid.items():
            lines.append(f"| {name} | {f['mean_m']:.2f} | {f['max_m']:.2f} | {_fmt(f['ratio_to_stale'], '.3f')} |")
    return lines


def _table5_lines(controller: str, label: str, t5: dict[str, Any], episodes: int) -> list[str]:
    identified = "identified_pct" in t5["rows"][0]
    lines = [
        "",
        f"## Table 5 ({controller}): {label} estimate vs ground truth, {episodes} episodes",
        "",
        "| parameter | truth mean | estimate mean | estimate std | abs error | rel error [%] | rel error max [%] |"
        + (" identified [%] |" if identified else ""),
        "|---|---|---|---|---|---|---|" + ("---|" if identified else ""),
    ]
    for r in t5["rows"]:
        row = (
            f"| {r['parameter']} | {r['truth_mean']:.2f} | {r['estimate_mean']:.2f} | {r['estimate_std']:.2f} | "
            f"{r['abs_error']:.2f} | {_fmt(r['rel_error_pct'], '.2f')} | {_fmt(r['rel_error_max_pct'], '.2f')} |"
        )
        lines.append(row + (f" {r['identified_pct']:.0f} |" if identified else ""))
    lines += [
        "",
        f"Mean relative error {t5['mean_rel_error_pct']:.2f}%, max (over parameters, of the mean) "
        f"{t5['max_rel_error_pct']:.2f}%, max in any episode {t5['max_rel_error_any_episode_pct']:.2f}%.",
    ]
    return lines
