"""Figures in the manner of the paper: an episode's path, CTE, heading and surge (Fig. 4/6/7), one
controller (:func:`plot_episode`) or several side by side (:func:`plot_comparison`), and training
curves (Fig. 3/5, :func:`plot_training_curves`). The ``draw_*`` functions each fill one panel and
take an :class:`EpisodeTrace`: an :class:`~twin_core.simulation.Episode`, or a trajectory read back
from an evaluation's CSV (:class:`twin_core.experiments.report.Trajectory`). Matplotlib runs with the Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from twin_core.colav import CircleObstacle, PolygonObstacle
from twin_core.scenarios import Scenario

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from twin_core.simulation import Episode

DESIRED = "goldenrod"


class EpisodeTrace(Protocol):
    """What the episode panels draw (the attributes of :class:`~twin_core.simulation.Episode`)."""

    @property
    def scenario(self) -> Scenario: ...
    @property
    def t_s(self) -> np.ndarray: ...  # (T,) [s], time of each control step
    @property
    def states(self) -> np.ndarray: ...  # (T+1, 6): x north [m], y east [m], psi [rad], u [m/s], v [m/s], r [rad/s]
    @property
    def u_des_mps(self) -> np.ndarray: ...  # (T,) [m/s]
    @property
    def cte_m(self) -> np.ndarray: ...  # (T,) [m], signed
    @property
    def target_positions(self) -> np.ndarray: ...  # (T+1, n_targets, 2) north, east [m]

    def headings_unwrapped_rad(self) -> tuple[np.ndarray, np.ndarray]: ...


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_path(ax: Axes, trace: EpisodeTrace, title: str = "trajectory") -> None:
    """The ASV's path over the desired route with its waypoints, the static obstacles and the
    target ships' tracks; east to the right, north up, equal aspect, metres."""
    from matplotlib.patches import Circle

    sc = trace.scenario
    for obstacle in sc.statics:
        if isinstance(obstacle, PolygonObstacle):
            v = np.array(obstacle.vertices_ne + obstacle.vertices_ne[:1])
            ax.fill(v[:, 1], v[:, 0], color="tan", alpha=0.6, lw=0)
        elif isinstance(obstacle, CircleObstacle):
            ax.add_patch(
                Circle((obstacle.center_ne[1], obstacle.center_ne[0]), obstacle.radius_m, color="tan", alpha=0.6)
            )
    wps = np.array(sc.route.waypoints)
    ax.plot(wps[:, 1], wps[:, 0], ":", color=DESIRED, lw=2, label="desired path")
    ax.plot(wps[:, 1], wps[:, 0], "o", color=DESIRED)
    ax.plot(trace.states[:, 1], trace.states[:, 0], "k-", lw=1.5, label="ASV path")
    if trace.target_positions.size:
        for j in range(trace.target_positions.shape[1]):
            tp = trace.target_positions[:, j, :]
            ax.plot(tp[:, 1], tp[:, 0], "r-", lw=1.2, label="target ship" if j == 0 else None)
            ahead = tp[min(15, len(tp) - 1)]  # its heading: an arrow over its first 15 s
            ax.annotate(
                "", xy=(ahead[1], ahead[0]), xytext=(tp[0, 1], tp[0, 0]), arrowprops=dict(arrowstyle="-|>", color="r")
            )
            # where both were at the closest point of approach
            k = int(np.nanargmin(np.hypot(*(trace.states[:, :2] - tp).T)))
            ax.plot(
                [trace.states[k, 1], tp[k, 1]],
                [trace.states[k, 0], tp[k, 0]],
                "o--",
                color="grey",
                ms=4,
                lw=0.8,
                label="at CPA" if j == 0 else None,
            )
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)


def draw_cte(ax: Axes, trace: EpisodeTrace, title: str = "CTE") -> None:
    """Signed cross-track error [m] over time [s]."""
    ax.plot(trace.t_s, trace.cte_m, "b-")
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cross-track error [m]")
    ax.set_title(title)


def draw_heading(ax: Axes, trace: EpisodeTrace, title: str = "heading") -> None:
    """Heading psi against the desired psi_des [deg], unwrapped, over time [s]."""
    psi, psi_des = trace.headings_unwrapped_rad()
    ax.plot(trace.t_s, np.degrees(psi_des), "--", color=DESIRED, label="psi_des")
    ax.plot(trace.t_s, np.degrees(psi), "k-", label="psi")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heading [deg]")
    ax.legend(fontsize=8)
    ax.set_title(title)


def draw_surge(ax: Axes, trace: EpisodeTrace, title: str = "surge") -> None:
    """Surge speed u against the desired u_des [m/s] over time [s]."""
    ax.plot(trace.t_s, trace.u_des_mps, "--", color=DESIRED, label="u_des")
    ax.plot(trace.t_s, trace.states[:-1, 3], "k-", label="u")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("surge speed [m/s]")
    ax.legend(fontsize=8)
    ax.set_title(title)


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    _pyplot().close(fig)
    return out


def plot_episode(episode: Episode, path: str | Path, title: str | None = None) -> Path:
    """Write a 2x2 PNG: path over the desired route (east right, north up), CTE, heading, surge."""
    plt = _pyplot()
    sc = episode.scenario
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    draw_path(axes[0, 0], episode)
    draw_cte(axes[0, 1], episode)
    draw_heading(axes[1, 0], episode)
    draw_surge(axes[1, 1], episode)
    m = episode.metrics
    fig.suptitle(
        title
        or (
            f"{sc.name} seed {sc.seed} ({sc.disturbances.name}): {m['termination']}, CTE avg {m['cte_avg_m']:.2f} m, "
            f"max {m['cte_max_m']:.1f} m, {m['infeasible_solves']} failed solves"
        )
    )
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def plot_comparison(
    traces: Sequence[tuple[str, EpisodeTrace]], path: str | Path, title: str = "", dpi: int = 90
) -> Path:
    """The paper's Fig. 4/6/7 layout, one column per ``(label, trace)``: (a), (b) the paths on
    common axes, then (c), (d) each controller's CTE, heading and surge over time (rows share
    their y axis)."""
    plt = _pyplot()
    n = len(traces)
    fig = plt.figure(figsize=(6.2 * n, 13.5))
    grid = fig.add_gridspec(4, n, height_ratios=(3.2, 1, 1, 1))
    path_axes: list[Axes] = []
    rows: list[list[Axes]] = [[], [], []]
    for col, (label, trace) in enumerate(traces):
        ax = fig.add_subplot(grid[0, col])
        draw_path(ax, trace, title=f"({chr(97 + col)}) {label}")
        path_axes.append(ax)
        for row, draw in enumerate((draw_cte, draw_heading, draw_surge)):
            share = rows[row][0] if rows[row] else None
            ax = fig.add_subplot(grid[1 + row, col], sharey=share)
            draw(ax, trace, title=f"({chr(97 + n + col)}) {label}: {('CTE', 'heading', 'surge')[row]}")
            rows[row].append(ax)
    if n > 1:  # the same window on every path panel (the box, not the limits, keeps the aspect equal)
        lims = np.array([[*a.dataLim.intervalx, *a.dataLim.intervaly] for a in path_axes])
        pad = 0.04 * max(np.ptp(lims[:, :2]), np.ptp(lims[:, 2:]))
        for a in path_axes:
            a.set_aspect("equal", adjustable="box")
            a.set_xlim(lims[:, 0].min() - pad, lims[:, 1].max() + pad)
            a.set_ylim(lims[:, 2].min() - pad, lims[:, 3].max() + pad)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, dpi)


TRAINING_PANELS: tuple[tuple[str, str], ...] = (
    ("reward", "average episode reward"),
    ("cte_avg_m", "CTE avg [m]"),
    ("goals_reached_pct", "goals reached [%]"),
    ("heading_err_avg_deg", "heading error avg [deg]"),
    ("infeasible_solves", "infeasible solves per episode"),
)


@dataclass(frozen=True)
class Curves:
    """One run's training curves: ``mean[key]`` (and, where known, ``std[key]``) at each of
    ``timesteps`` (env steps), for the keys of :data:`TRAINING_PANELS`."""

    label: str
    timesteps: np.ndarray
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray] = field(default_factory=dict)


def plot_training_curves(runs: Sequence[Curves], path: str | Path, title: str = "", dpi: int = 90) -> Path:
    """The paper's Fig. 3/5: reward, CTE, goals reached, heading error (and infeasible solves where
    any run has them) over time steps, each run's mean with a shaded +-1 std band."""
    plt = _pyplot()
    panels = [(k, name) for k, name in TRAINING_PANELS if any(k in r.mean for r in runs)]
    cols = 2 if len(panels) <= 4 else 3
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.5 * cols, 3.8 * nrows), squeeze=False)
    for ax, (key, name) in zip(axes.flat, panels, strict=False):
        for i, run in enumerate(runs):
            if key not in run.mean:
                continue
            color = f"C{i}"
            ax.plot(run.timesteps, run.mean[key], color=color, lw=1.4, label=run.label)
            if key in run.std:
                ax.fill_between(
                    run.timesteps,
                    run.mean[key] - run.std[key],
                    run.mean[key] + run.std[key],
                    color=color,
                    alpha=0.25,
                    lw=0,
                )
        ax.set_xlabel("time steps")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)  # which run(s), and over how many episodes
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, dpi)
