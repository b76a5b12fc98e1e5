"""``asv-twin report``: the paper's figures and tables from an evaluation directory.

An evaluation directory (``asv-twin evaluate --policy X`` or ``--compare A B``) holds
``summary.json``, ``summary.md`` and, per controller, each episode's trajectory
``episodes/<controller dir>/<seed>.csv`` (:func:`write_trajectory`) with the scenario it ran
``episodes/<controller dir>/<seed>.yaml``. :func:`make_report` writes from it:

- ``training.png``: Fig. 3/5, the training curves (rolling mean over 100 episodes, +-1 std) of the
  runs given, or of the evaluated policies' runs (their model card's ``run_dir``);
- ``paths_<seed>.png``: Fig. 4/6/7 for chosen episodes, the controllers' paths side by side over
  the route, obstacles and target ships, then their CTE, heading and surge over time;
- ``tables.md``: Tables 1-5 (:func:`format_summary_md`, also ``evaluate``'s ``summary.md``), the
  chosen episodes' own metrics, and the figures embedded.

Problems with the inputs raise :class:`ReportError` naming the file.
"""

from __future__ import annotations

import csv
import json
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from twin_core.arrays import Vector
from twin_core.experiments.paper_tables import EPISODE_ROWS, format_summary_md, metric_table
from twin_core.scenarios import Scenario

if TYPE_CHECKING:
    from twin_core.experiments.plotting import Curves
    from twin_core.simulation import Episode

ROLLING_WINDOW = 100  # episodes, as the paper's Fig. 3 and 5


class ReportError(Exception):
    """An input of the report is missing or malformed; the message names the file."""


# ---------------------------------------------------------------------------------------------
# Trajectories of an evaluation
# ---------------------------------------------------------------------------------------------

STATE_COLUMNS = ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps")
TRAJECTORY_COLUMNS = ("t_s", *STATE_COLUMNS, "psi_des_rad", "u_des_mps", "cte_m")


def controller_dirnames(controllers: Sequence[str]) -> list[str]:
    """The folder under ``episodes/`` of each controller: ``baseline``, ``true-model`` or the policy
    file's stem, made safe for a path and unique (``-2``, ``-3`` ... on a clash)."""
    names: list[str] = []
    for c in controllers:
        base = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(c).stem).strip("._") or "controller"
        name, k = base, 2
        while name in names:
            name, k = f"{base}-{k}", k + 1
        names.append(name)
    return names


def write_trajectory(episode: Episode, path: str | Path) -> None:
    """One episode as CSV (``%.6g``): a row per state, the final state's included, so T+1 rows.
    Columns :data:`TRAJECTORY_COLUMNS` (time [s]; x north, y east [m]; psi [rad]; u, v [m/s];
    r [rad/s]; psi_des [rad], u_des [m/s] and signed CTE [m] of the guidance at that state, blank
    ("nan") on the final row, which has no step), then ``target<j>_x_m``, ``target<j>_y_m`` (north,
    east [m]) of each target ship, j from 1."""
    n = len(episode.t_s)
    step = np.full(n + 1, np.nan)
    cols = [np.append(episode.t_s, float(episode.metrics["duration_s"]))]  # t_k = k dt; the final state at T dt
    cols += [episode.states[:, j] for j in range(6)]
    for series in (episode.psi_des_rad, episode.u_des_mps, episode.cte_m):
        col = step.copy()
        col[:n] = series
        cols.append(col)
    names = list(TRAJECTORY_COLUMNS)
    for j in range(episode.target_positions.shape[1]):
        cols += [episode.target_positions[:, j, 0], episode.target_positions[:, j, 1]]
        names += [f"target{j + 1}_x_m", f"target{j + 1}_y_m"]
    np.savetxt(path, np.column_stack(cols), fmt="%.6g", delimiter=",", header=",".join(names), comments="")


def episode_writer(directory: Path) -> Callable[[Episode], None]:
    """What ``evaluate(on_episode=...)`` calls: writes ``<seed>.csv`` and the scenario ``<seed>.yaml``."""
    directory.mkdir(parents=True, exist_ok=True)

    def write(episode: Episode) -> None:
        seed = episode.scenario.seed
        write_trajectory(episode, directory / f"{seed}.csv")
        episode.scenario.save(directory / f"{seed}.yaml")

    return write


@dataclass(frozen=True)
class Trajectory:
    """An episode read back from :func:`write_trajectory`'s CSV: the arrays the figures draw, named
    as on :class:`~twin_core.simulation.Episode` (a :class:`twin_core.experiments.plotting.EpisodeTrace`)."""

    scenario: Scenario
    t_s: np.ndarray  # (T,) [s]
    states: np.ndarray  # (T+1, 6)
    psi_des_rad: np.ndarray  # (T,)
    u_des_mps: np.ndarray  # (T,)
    cte_m: np.ndarray  # (T,)
    target_positions: np.ndarray  # (T+1, n_targets, 2)

    def headings_unwrapped_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(psi, psi_des) per step, unwrapped and on the same branch: Episode's rule, on these arrays."""
        from twin_core.simulation import Episode

        return Episode.headings_unwrapped_rad(self)  # type: ignore[arg-type]


def read_trajectory(csv_path: str | Path, scenario_path: str | Path) -> Trajectory:
    """The :class:`Trajectory` of ``csv_path`` with its scenario; :class:`ReportError` if malformed."""
    csv_path, scenario_path = Path(csv_path), Path(scenario_path)
    try:
        scenario = Scenario.load(scenario_path)
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
        raise ReportError(f"{scenario_path}: not a scenario file ({exc})") from exc
    try:
        with csv_path.open() as fh:
            header = fh.readline().strip().split(",")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an empty file is an error, not a warning
            data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError, UserWarning) as exc:
        raise ReportError(f"{csv_path}: not a trajectory CSV ({exc})") from exc
    missing = [c for c in TRAJECTORY_COLUMNS if c not in header]
    if missing or data.shape[1] != len(header) or len(data) < 2:
        raise ReportError(
            f"{csv_path}: not a trajectory CSV (need the columns {', '.join(TRAJECTORY_COLUMNS)} "
            f"and at least 2 rows; missing {', '.join(missing) or 'none'}, {len(data)} rows)"
        )
    col = {name: data[:, i] for i, name in enumerate(header)}
    n_targets = sum(1 for name in header if re.fullmatch(r"target\d+_x_m", name))
    try:
        targets = (
            np.stack(
                [np.column_stack([col[f"target{j}_x_m"], col[f"target{j}_y_m"]]) for j in range(1, n_targets + 1)],
                axis=1,
            )
            if n_targets
            else np.zeros((len(data), 0, 2))
        )
    except KeyError as exc:
        raise ReportError(f"{csv_path}: target column {exc} missing") from exc
    return Trajectory(
        scenario=scenario,
        t_s=col["t_s"][:-1],
        states=np.column_stack([col[c] for c in STATE_COLUMNS]),
        psi_des_rad=col["psi_des_rad"][:-1],
        u_des_mps=col["u_des_mps"][:-1],
        cte_m=col["cte_m"][:-1],
        target_positions=targets,
    )


# ---------------------------------------------------------------------------------------------
# Training curves
# ---------------------------------------------------------------------------------------------


def rolling_mean_std(values: Vector | np.ndarray, window: int = ROLLING_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Trailing rolling mean and (population) standard deviation over the last ``window`` values,
    the first ones over the values so far; NaNs are left out of their windows."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return x.copy(), x.copy()
    windows = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.full(window - 1, np.nan), x]), window)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a window of NaNs only: NaN
        return np.nanmean(windows, axis=1), np.nanstd(windows, axis=1)


def _read_csv_rows(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except (OSError, csv.Error, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: unreadable ({exc})") from exc


def _column(rows: list[dict[str, str]], key: str, path: Path) -> np.ndarray:
    try:
        return np.array([float(r[key]) if r.get(key) not in (None, "") else np.nan for r in rows], dtype=float)
    except (KeyError, ValueError) as exc:
        raise ReportError(f"{path}: column {key!r} missing or not numeric ({exc})") from exc


def load_training_curves(run_dir: str | Path, label: str | None = None, window: int = ROLLING_WINDOW) -> Curves | None:
    """The curves of a training run: from its ``episodes.csv`` (one row per episode; the rolling
    mean and std over ``window`` episodes), else SB3's ``logs/progress.csv`` (100-episode means at
    each rollout's end, no std; the label says so); None if it has neither."""
    from twin_core.experiments.plotting import Curves

    run = Path(run_dir)
    label = label or run.name
    episodes = run / "episodes.csv"
    if episodes.exists():
        rows = _read_csv_rows(episodes)
        if not rows:
            raise ReportError(f"{episodes}: no episodes in it")
        steps = _column(rows, "timesteps", episodes)
        raw = {
            "reward": _column(rows, "reward", episodes),
            "cte_avg_m": _column(rows, "cte_avg_m", episodes),
            "goals_reached_pct": 100.0 * _column(rows, "goal_reached", episodes),
            "heading_err_avg_deg": _column(rows, "heading_err_avg_deg", episodes),
        }
        if "infeasible_solves" in rows[0]:
            raw["infeasible_solves"] = _column(rows, "infeasible_solves", episodes)
        stats = {k: rolling_mean_std(v, window) for k, v in raw.items()}
        return Curves(
            label=f"{label} ({len(rows)} episodes)",
            timesteps=steps,
            mean={k: m for k, (m, _) in stats.items()},
            std={k: s for k, (_, s) in stats.items()},
        )
    progress = run / "logs" / "progress.csv"
    if progress.exists():
        rows = [r for r in _read_csv_rows(progress) if r.get("episode/reward") not in (None, "")]
        if not rows:
            raise ReportError(f"{progress}: no episode/* rows (no episode had finished at any rollout's end)")
        keys = ("reward", "cte_avg_m", "goals_reached_pct", "heading_err_avg_deg", "infeasible_solves")
        mean = {k: _column(rows, f"episode/{k}", progress) for k in keys if f"episode/{k}" in rows[0]}
        return Curves(
            label=f"{label} (logs/progress.csv: 100-episode means, no std)",
            timesteps=_column(rows, "time/total_timesteps", progress),
            mean=mean,
        )
    return None


def _card_run_dir(controller: str) -> tuple[Path | None, str]:
    """(the run dir of a policy's training, per its model card, or None; a note saying why not)."""
    card_path = Path(controller).with_suffix(".yaml")
    if not card_path.exists():
        return None, f"{controller}: no model card {card_path}"
    try:
        card = yaml.safe_load(card_path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ReportError(f"{card_path}: not a model card ({exc})") from exc
    run_dir = card.get("run_dir") if isinstance(card, dict) else None
    if not run_dir:
        return None, f"{card_path} names no run_dir (trained before cards recorded it)"
    for candidate in (card_path.parent / run_dir, Path(run_dir)):  # relative to the card, else to the cwd
        if (candidate / "episodes.csv").exists() or (candidate / "logs" / "progress.csv").exists():
            return candidate, ""
    return None, f"{card_path}: its run_dir {run_dir} holds no episodes.csv or logs/progress.csv"


def training_runs(
    summaries: Sequence[dict[str, Any]], explicit: Sequence[str | Path], note: Callable[[str], None]
) -> list[tuple[Path, str]]:
    """(run dir, label) of the curves to draw: ``explicit`` ones (which must exist), else those of the
    evaluated policies' model cards; what is not found is passed to ``note``."""
    if explicit:
        runs = [Path(r) for r in explicit]
        for r in runs:
            if not r.is_dir():
                raise ReportError(f"--training {r}: no such directory")
        return [(r, r.name) for r in runs]
    from twin_core.rl.evaluation import is_fixed_controller

    found: list[tuple[Path, str]] = []
    for s in summaries:
        controller = s["controller"]
        if is_fixed_controller(controller):
            continue
        run, why = _card_run_dir(controller)
        if run is None:
            note(why)
        else:
            found.append((run, Path(controller).stem))
    return found


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def load_summaries(eval_dir: str | Path) -> list[dict[str, Any]]:
    """The controllers' summaries in ``eval_dir/summary.json`` (one, or the two of ``--compare``)."""
    root = Path(eval_dir)
    if not root.is_dir():
        raise ReportError(f"{root}: no such directory (an `asv-twin evaluate --out` directory)")
    path = root / "summary.json"
    if not path.exists():
        raise ReportError(f"{path}: missing; {root} is not an `asv-twin evaluate --out` directory")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: not JSON ({exc})") from exc
    summaries = data.get("compare", [data]) if isinstance(data, dict) else None
    if not isinstance(summaries, list) or not summaries:
        raise ReportError(f'{path}: neither a summary nor {{"compare": [summaries]}}')
    for s in summaries:
        missing = [
            k for k in ("controller", "spec", "env", "aggregate", "episodes") if not isinstance(s, dict) or k not in s
        ]
        if missing:
            raise ReportError(f"{path}: a summary lacks {', '.join(missing)}")
        bad_spec = [k for k in ("episodes", "seed", "scenario") if k not in s["spec"]]
        bad_env = [k for k in ("disturbances", "identification") if k not in s["env"]]
        if bad_spec or bad_env or not all(isinstance(e, dict) and "seed" in e for e in s["episodes"]):
            raise ReportError(
                f"{path}: malformed summary of {s['controller']!r} "
                f"(spec needs episodes, seed, scenario; env disturbances, identification; episodes a seed each)"
            )
    return summaries


def choose_episodes(summaries: Sequence[dict[str, Any]], requested: Sequence[int] | None = None) -> list[int]:
    """Seeds to draw: ``requested`` (each must have been evaluated), else the first seed and, with two
    controllers, the seed whose CTE avg differs most between them."""
    per_controller = [{int(e["seed"]): e for e in s["episodes"]} for s in summaries]
    common = [seed for seed in per_controller[0] if all(seed in p for p in per_controller)]
    if requested:
        absent = [seed for seed in requested if seed not in common]
        if absent:
            raise ReportError(f"--episode {absent[0]}: not an evaluated seed (evaluated: {_seed_range(common)})")
        return list(dict.fromkeys(requested))
    if not common:
        return []
    chosen = [common[0]]
    if len(per_controller) == 2:

        def gap(seed: int) -> float:
            a, b = (p[seed].get("cte_avg_m") for p in per_controller)
            d = abs(float(a) - float(b)) if a is not None and b is not None else math.nan
            return d if math.isfinite(d) else -1.0

        widest = max(common, key=gap)
        if widest != chosen[0]:
            chosen.append(widest)
    return chosen


def _seed_range(seeds: Sequence[int]) -> str:
    return f"{min(seeds)}..{max(seeds)}" if seeds else "none"


def _episode_section(summaries: Sequence[dict[str, Any]], seed: int, figure: str) -> list[str]:
    names = [s["controller"] for s in summaries]
    records = [next(e for e in s["episodes"] if int(e["seed"]) == seed) for s in summaries]
    terminations = ", ".join(f"{n}: {r.get('termination', '?')}" for n, r in zip(names, records, strict=True))
    return [
        "",
        f"### Episode seed {seed} ({records[0].get('scenario', '?')}; {terminations})",
        "",
        f"![paths and metrics, seed {seed}]({figure})",
        "",
        *metric_table(names, EPISODE_ROWS, records),
    ]


def make_report(
    eval_dir: str | Path,
    out: str | Path | None = None,
    training: Sequence[str | Path] = (),
    episodes: Sequence[int] | None = None,
    note: Callable[[str], None] = print,
) -> list[Path]:
    """Write ``training.png``, ``paths_<seed>.png`` and ``tables.md`` of ``eval_dir`` to ``out``
    (default ``eval_dir/report``); return the paths written. ``note`` gets what was skipped and why."""
    from twin_core.experiments.plotting import plot_comparison, plot_training_curves

    root = Path(eval_dir)
    summaries = load_summaries(root)
    out_dir = Path(out) if out is not None else root / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [s["controller"] for s in summaries]
    written: list[Path] = []
    figures_md: list[str] = []

    curves = []
    for run, label in training_runs(summaries, training, note):
        c = load_training_curves(run, label)
        if c is None:
            note(f"{run}: no episodes.csv or logs/progress.csv; no training curves from it")
        else:
            curves.append(c)
    if curves:
        title = (
            "training: rolling mean over 100 episodes, shaded +-1 std"
            if all(c.std for c in curves)
            else "training: rolling means over 100 episodes (SB3 progress.csv: no std band)"
        )
        written.append(plot_training_curves(curves, out_dir / "training.png", title=title))
        figures_md += [
            "",
            "## Training curves (Fig. 3/5)",
            "",
            "![training curves](training.png)",
            "",
            "Runs: " + "; ".join(c.label for c in curves) + ".",
        ]
    else:
        note("no training run found (pass --training RUN_DIR); training.png skipped")

    seeds = choose_episodes(summaries, episodes)
    dirs = [root / "episodes" / d for d in controller_dirnames(names)]
    if not all(d.is_dir() for d in dirs):
        if episodes:
            raise ReportError(f"{root / 'episodes'}: no trajectories of {', '.join(names)} (evaluate writes them)")
        note(f"{root / 'episodes'}: no trajectories (evaluated before evaluate wrote them?); path figures skipped")
        seeds = []
    if seeds:
        figures_md += ["", "## Episodes (Fig. 4/6/7)"]
    for seed in seeds:
        traces = [
            (f"{chr(65 + i)}: {n}", read_trajectory(d / f"{seed}.csv", d / f"{seed}.yaml"))
            for i, (n, d) in enumerate(zip(names, dirs, strict=True))
        ]
        sc = traces[0][1].scenario
        figure = out_dir / f"paths_{seed}.png"
        written.append(
            plot_comparison(traces, figure, title=f"{sc.name}, seed {seed}, disturbances {sc.disturbances.name}")
        )
        figures_md += _episode_section(summaries, seed, figure.name)

    tables = out_dir / "tables.md"
    tables.write_text(format_summary_md(summaries) + "\n".join(figures_md) + ("\n" if figures_md else ""))
    written.append(tables)
    return written
