"""Per-episode metrics (the columns of the paper's Tables 1-4) and their aggregation.

Naming: ``*_avg`` is the mean of the absolute value, ``*_mean`` the mean of the signed value,
``*_std`` the standard deviation of the signed value, ``*_max`` the largest absolute value
(as the paper distinguishes "avg" and "mean"). Heading errors in degrees, surge errors in m/s,
cross-track errors in metres.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.vessel import wrap_angle


def _series_stats(prefix: str, values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {
            f"{prefix}_avg": math.nan,
            f"{prefix}_mean": math.nan,
            f"{prefix}_std": math.nan,
            f"{prefix}_max": math.nan,
        }
    return {
        f"{prefix}_avg": float(np.mean(np.abs(values))),
        f"{prefix}_mean": float(np.mean(values)),
        f"{prefix}_std": float(np.std(values)),
        f"{prefix}_max": float(np.max(np.abs(values))),
    }


def episode_metrics(
    *,
    cte_m: Vector,
    heading_err_rad: Vector,
    surge_err_mps: Vector,
    dt_s: float,
    goal_reached: bool,
    waypoints_reached: int,
    waypoints_passed: int,
    infeasible_solves: int,
    solve_ms: Vector,
    min_target_distance_m: float,
    min_static_distance_m: float,
    collisions: int,
    groundings: int,
    termination: str,
    total_reward: float | None = None,
    solve_retries: int = 0,
) -> dict[str, Any]:
    """Metrics of one episode. ``steps`` counts control steps (NMPC solves); ``infeasible_solves``
    those that failed (after a retry: the controller used its previous plan), ``solve_retries``
    those that the first solver failed and were solved again (``NMPCConfig.retry``)."""
    cte = np.asarray(cte_m, dtype=float)
    steps = int(cte.size)
    out: dict[str, Any] = {k + "_m": v for k, v in _series_stats("cte", cte).items()}
    out.update(
        {
            k + "_deg": v
            for k, v in _series_stats("heading_err", np.degrees(np.asarray(heading_err_rad, dtype=float))).items()
        }
    )
    out.update({k + "_mps": v for k, v in _series_stats("surge_err", np.asarray(surge_err_mps, dtype=float)).items()})
    solve = np.asarray(solve_ms, dtype=float)
    out.update(
        steps=steps,
        duration_s=steps * dt_s,
        goal_reached=bool(goal_reached),
        waypoints_reached=int(waypoints_reached),
        waypoints_passed=int(waypoints_passed),
        infeasible_solves=int(infeasible_solves),
        solve_retries=int(solve_retries),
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
    "cte_avg_m",
    "cte_mean_m",
    "cte_std_m",
    "cte_max_m",
    "heading_err_avg_deg",
    "heading_err_mean_deg",
    "heading_err_std_deg",
    "heading_err_max_deg",
    "surge_err_avg_mps",
    "surge_err_mean_mps",
    "surge_err_std_mps",
    "surge_err_max_mps",
    "steps",
    "duration_s",
    "infeasible_solves",
    "solve_retries",
    "nmpc_solve_ms_median",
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
    # the largest value over all episodes, not the mean of maxima, is what Tables 1-4 call max
    for key, unit in (("cte", "m"), ("heading_err", "deg"), ("surge_err", "mps")):
        maxima = [e[f"{key}_max_{unit}"] for e in eps if math.isfinite(e.get(f"{key}_max_{unit}", math.nan))]
        out[f"{key}_max_over_episodes_{unit}"] = float(max(maxima)) if maxima else math.nan
    out["goals_reached_pct"] = 100.0 * sum(bool(e["goal_reached"]) for e in eps) / len(eps)
    out["infeasible_solves_total"] = int(sum(e["infeasible_solves"] for e in eps))
    out["solve_retries_total"] = int(sum(e.get("solve_retries", 0) for e in eps))
    out["collisions_total"] = int(sum(e["collisions"] for e in eps))
    out["groundings_total"] = int(sum(e["groundings"] for e in eps))
    out["min_distance_m"] = float(min(e["min_distance_m"] for e in eps))
    if all("reward" in e for e in eps):
        rewards = np.array([e["reward"] for e in eps], dtype=float)
        out["reward_avg"] = float(rewards.mean())
        out["reward_std"] = float(rewards.std())
    return out


def give_way_compliance(
    own_states: np.ndarray,
    target_positions_ne: np.ndarray,
    target_velocity_ne: Vector,
    route_course_rad: float,
    collision_distance_m: float = 10.0,
    min_course_change_deg: float = 5.0,
    min_speed_reduction: float = 0.25,
    dt_s: float = 1.0,
) -> dict[str, Any]:
    """COLREG rules 15/16 for a crossing target on our starboard side, from one episode.

    ``own_states`` (T, 6) and ``target_positions_ne`` (T, 2) at the same times, ``dt_s`` apart.
    Compliant when (a) the closest point of approach (CPA) stays beyond ``collision_distance_m``,
    (b) we pass astern: where our track crosses the target's, the target is already past (our
    position along the target's course, relative to the target, is negative), and (c) we give way
    by course or speed (rule 16 with rule 8: "alteration of course and/or speed"): before the CPA
    the first change of our course over ground of at least ``min_course_change_deg`` off the route
    is to starboard (never to port first), or our speed over ground drops by at least
    ``min_speed_reduction``. Course over ground (over 10 s), not heading: a heading crabbed into a
    current is no course change, and the first-order wave motion is no course change either.
    """
    own = np.asarray(own_states, float)
    tgt = np.asarray(target_positions_ne, float)
    n = min(len(own), len(tgt))
    own, tgt = own[:n], tgt[:n]
    rel = own[:, :2] - tgt
    dist = np.hypot(rel[:, 0], rel[:, 1])
    k_cpa = int(np.argmin(dist))
    v = np.asarray(target_velocity_ne, float)
    v_hat = v / max(float(np.hypot(*v)), 1e-9)
    along = rel @ v_hat  # our position along the target's course, relative to it
    lateral = rel[:, 0] * v_hat[1] - rel[:, 1] * v_hat[0]  # which side of the target's track we are on
    crossings = np.nonzero(np.sign(lateral[1:]) != np.sign(lateral[:-1]))[0]
    passed_astern = bool(crossings.size) and bool(np.all(along[crossings] < 0.0))
    # course and speed over ground over a 10 s baseline: waves rock a 1 s course by several degrees
    lag = max(int(round(10.0 / dt_s)), 1)
    end = max(k_cpa, lag)
    step = (own[lag : end + 1, :2] - own[: end + 1 - lag, :2]) / lag
    cog_dev = np.degrees([wrap_angle(math.atan2(dy, dx) - route_course_rad) for dx, dy in step])
    sog = np.hypot(step[:, 0], step[:, 1]) / dt_s
    substantial = np.nonzero(np.abs(cog_dev) >= min_course_change_deg)[0]
    port_first = bool(substantial.size) and bool(cog_dev[substantial[0]] < 0.0)
    starboard = bool(substantial.size) and not port_first
    initial_sog = float(np.median(sog[:5])) if sog.size else 0.0
    slowed = bool(sog.size) and initial_sog > 0.0 and float(sog.min()) <= (1.0 - min_speed_reduction) * initial_sog
    return {
        "cpa_m": float(dist[k_cpa]),
        "cpa_time_s": float(k_cpa * dt_s),
        "crossed_target_track": bool(crossings.size),
        "passed_astern": passed_astern,
        "starboard_action": starboard,
        "speed_action": slowed,
        "port_turn_first": port_first,
        "max_starboard_deviation_deg": float(cog_dev.max(initial=0.0)),
        "min_speed_ratio": float(sog.min() / initial_sog) if initial_sog > 0.0 else math.nan,
        "colreg_compliant": bool(
            dist[k_cpa] > collision_distance_m and passed_astern and not port_first and (starboard or slowed)
        ),
    }
