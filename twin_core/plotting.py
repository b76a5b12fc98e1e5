"""Figures of an episode in the manner of the paper's Fig. 4: path, CTE, heading, surge."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin_core.colav import CircleObstacle, PolygonObstacle
from twin_core.simulation import Episode


def plot_episode(episode: Episode, path: str | Path, title: str | None = None) -> Path:
    """Write a 2x2 PNG: path over the desired route (east right, north up), CTE, heading, surge."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = episode.scenario
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    ax = axes[0, 0]
    wps = np.array(sc.route.waypoints)
    for obstacle in sc.statics:
        if isinstance(obstacle, PolygonObstacle):
            v = np.array(obstacle.vertices_ne + obstacle.vertices_ne[:1])
            ax.fill(v[:, 1], v[:, 0], color="tan", alpha=0.6, lw=0)
        elif isinstance(obstacle, CircleObstacle):
            ax.add_patch(plt.Circle((obstacle.center_ne[1], obstacle.center_ne[0]), obstacle.radius_m, color="tan", alpha=0.6))
    ax.plot(wps[:, 1], wps[:, 0], ":", color="goldenrod", lw=2, label="desired path")
    ax.plot(wps[:, 1], wps[:, 0], "o", color="goldenrod")
    ax.plot(episode.states[:, 1], episode.states[:, 0], "k-", lw=1.5, label="ASV path")
    if episode.target_positions.size:
        for j in range(episode.target_positions.shape[1]):
            tp = episode.target_positions[:, j, :]
            ax.plot(tp[:, 1], tp[:, 0], "r-", lw=1.2, label="target ship" if j == 0 else None)
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("trajectory")

    t = episode.t_s
    ax = axes[0, 1]
    ax.plot(t, episode.cte_m, "b-")
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cross-track error [m]")
    ax.set_title("CTE")

    ax = axes[1, 0]
    psi, psi_des = episode.headings_unwrapped_rad()
    ax.plot(t, np.degrees(psi_des), "--", color="goldenrod", label="psi_des")
    ax.plot(t, np.degrees(psi), "k-", label="psi")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heading [deg]")
    ax.legend(fontsize=8)
    ax.set_title("heading")

    ax = axes[1, 1]
    ax.plot(t, episode.u_des_mps, "--", color="goldenrod", label="u_des")
    ax.plot(t, episode.states[:-1, 3], "k-", label="u")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("surge speed [m/s]")
    ax.legend(fontsize=8)
    ax.set_title("surge")

    m = episode.metrics
    fig.suptitle(title or (
        f"{sc.name} seed {sc.seed} ({sc.disturbances.name}): {m['termination']}, CTE avg {m['cte_avg_m']:.2f} m, "
        f"max {m['cte_max_m']:.1f} m, {m['infeasible_solves']} failed solves"
    ))
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
