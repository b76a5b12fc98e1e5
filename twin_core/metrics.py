"""Per-episode metrics (the columns of the paper's Tables 1-4) and their aggregation.

Naming: ``*_avg`` is the mean of the absolute value, ``*_mean`` the mean of the signed value,
``*_std`` the standard deviation of the signed value, ``*_max`` the largest absolute value
(as the paper distinguishes "avg" and "mean"). Heading errors in degrees, surge errors in m/s,
cross-track errors in metres.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np


def _series_stats(prefix: str, values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {f"{prefix}_avg": math.nan, f"{prefix}_mean": math.nan, f"{prefix}_std": math.nan, f"{prefix}_max": math.nan}
    return {
        f"{prefix}_avg": float(np.mean(np.abs(values))),
        f"{prefix}_mean": float(np.mean(values)),
        f"{prefix}_std": float(np.std(values)),
        f"{prefix}_max": float(np.max(np.abs(values))),
    }


def episode_metrics(
    *,
    cte_m: Sequence[float],
    heading_err_rad: Sequence[float],
    surge_err_mps: Sequence[float],
    dt_s: float,
    goal_reached: bool,
    waypoints_reached: int,
    waypoints_passed: int,
    infeasible_solves: int,
    solve_ms: Sequence[float],
    min_target_distance_m: float,
    min_static_distance_m: float,
    collisions: int,
    groundings: int,
    termination: str,
    total_reward: float | None = None,
) -> dict[str, Any]:
    """Metrics of one episode. ``steps`` counts control steps (NMPC solves)."""
    cte = np.asarray(cte_m, dtype=float)
    steps = int(cte.size)
    out: dict[str, Any] = {k + "_m": v for k, v in _series_stats("cte", cte).items()}
    out.update({k + "_deg": v for k, v in _series_stats("heading_err", np.degrees(np.asarray(heading_err_rad, dtype=float))).items()})
    out.update({k + "_mps": v for k, v in _series_stats("surge_err", np.asarray(surge_err_mps, dtype=float)).items()})
    solve = np.asarray(solve_ms, dtype=float)
    out.update(
        steps=steps,
        duration_s=steps * dt_s,
        goal_reached=bool(goal_reached),
        waypoints_reached=int(waypoints_reached),
        waypoints_passed=int(waypoints_passed),
        infeasible_solves=int(infeasible_solves),
        min_distance_m=float(min(min_target_distance_m, min_static_distance_m)),
        min_target_distance_m=float(min_target_distance_m),
        min_static_distance_m=float(min_static_distance_m),
        collisions=int(collisions),
        groundings=int(groundings),
        termination=termination,
        nmpc_solve_ms_median=float(np.median(solve)) if solve.size else math.nan,
        nmpc_solve_ms_p99=float(np.percentile(solve, 99)) if solve.size else math.nan,
    )
    if total_reward is not None:
        out["reward"] = float(total_reward)
    return out


_AGG_MEAN_KEYS = (
    "cte_avg_m", "cte_mean_m", "cte_std_m", "cte_max_m",
    "heading_err_avg_deg", "heading_err_mean_deg", "heading_err_std_deg", "heading_err_max_deg",
    "surge_err_avg_mps", "surge_err_mean_mps", "surge_err_std_mps", "surge_err_max_mps",
    "steps", "duration_s", "infeasible_solves", "nmpc_solve_ms_median",
)


def aggregate(episodes: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Averages over episodes, goal rate in percent, totals of failures and safety events."""
    eps = list(episodes)
    if not eps:
        return {"episodes": 0}
    out: dict[str, Any] = {"episodes": len(eps)}
    for key in _AGG_MEAN_KEYS:
        vals = np.array([e[key] for e in eps if key in e], dtype=float)
        vals = vals[np.isfinite(vals)]
        out[key] = float(np.mean(vals)) if vals.size else math.nan
    # the largest CTE over all episodes, not the mean of maxima, is what Tables 1-4 call max
    out["cte_max_over_episodes_m"] = float(max(e["cte_max_m"] for e in eps))
    out["goals_reached_pct"] = 100.0 * sum(bool(e["goal_reached"]) for e in eps) / len(eps)
    out["infeasible_solves_total"] = int(sum(e["infeasible_solves"] for e in eps))
    out["collisions_total"] = int(sum(e["collisions"] for e in eps))
    out["groundings_total"] = int(sum(e["groundings"] for e in eps))
    out["min_distance_m"] = float(min(e["min_distance_m"] for e in eps))
    if all("reward" in e for e in eps):
        rewards = np.array([e["reward"] for e in eps], dtype=float)
        out["reward_avg"] = float(rewards.mean())
        out["reward_std"] = float(rewards.std())
    return out
