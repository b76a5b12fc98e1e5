"""Twin fidelity: how well a model predicts what the vessel did.

:func:`open_loop_error` is the twin's measure: from a measured state, replay the recorded inputs
for 30 s with a model and compare the end position with the measured one. :func:`replay` makes
the telemetry a gateway would stream from a closed-loop episode; :func:`relative_errors` and
:func:`damping_force_error` compare an estimate with the truth.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.disturbances import Disturbance
from twin_core.environment import Environment, EnvironmentBatch, EnvironmentTrack, held_true_wind
from twin_core.identification.wave_filter import WAVE_CUTOFF_HZ, wave_filtered
from twin_core.replay_kernel import held_values, replay_kernel
from twin_core.telemetry import TelemetryNoise, TelemetryWindow
from twin_core.vessel import VesselParams, damping_matrix, wrap_angle
from twin_core.vessel import step as vessel_step


def smooth_states(window: TelemetryWindow, window_s: float = 1.0) -> np.ndarray:
    """The states through a local quadratic fit over about ``window_s`` (Savitzky-Golay; heading
    unwrapped first): most of the measurement noise goes, the kinks where tau jumps stay."""
    states = window.states.copy()
    n = int(round(window_s * window.rate_hz)) // 2 * 2 + 1
    if n < 5 or len(states) <= n:
        return states
    from scipy.signal import savgol_filter

    states[:, 2] = np.unwrap(states[:, 2])
    out = np.asarray(savgol_filter(states, n, 2, axis=0))
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def open_loop_error(
    params: VesselParams,
    window: TelemetryWindow,
    horizon_s: float = 30.0,
    stride_s: float = 10.0,
    substeps_per_sample: int = 1,
    smooth_start: bool = True,
    disturbance: np.ndarray | None = None,
    environment: Environment | None = None,
) -> np.ndarray:
    """End-position errors (m) of open-loop replays of ``horizon_s`` starting every ``stride_s``:
    from the measured state (smoothed over 1 s, as a twin's state estimate would be, unless
    ``smooth_start`` is off) with the recorded inputs, against the measured end position.
    ``disturbance`` (n, 3), body-frame force estimates per sample (a disturbance observer's): each
    replay holds the one at its start, as the NMPC does over its horizon; None = no disturbance.
    ``environment``: the twin's current, wind coefficients and bias, and the true wind measured
    up to each replay's start (the window's anemometer over 10 s,
    :func:`twin_core.environment.held_true_wind`, else the environment's) held over it, as
    the what-if replay (:func:`twin_core.whatif.simulate`) does; None: calm water."""
    return open_loop_errors(
        params, window, horizon_s, stride_s, [disturbance], substeps_per_sample, smooth_start, environment
    )[0]


def open_loop_errors(
    params: VesselParams,
    window: TelemetryWindow,
    horizon_s: float,
    stride_s: float,
    disturbances: Sequence[np.ndarray | None],
    substeps_per_sample: int = 1,
    smooth_start: bool = True,
    environment: Environment | None = None,
    track: EnvironmentTrack | None = None,
    with_bias: bool = True,
) -> list[np.ndarray]:
    """:func:`open_loop_error` for several disturbance choices at once (one batch of replays).
    ``track``: the current (and with ``with_bias`` the bias) at each replay's start from it
    instead of the environment's."""
    starts, ends = replay_starts(window.t_s, horizon_s, stride_s)
    if not starts.size:
        return [np.zeros(0) for _ in disturbances]
    start_states = smooth_states(window) if smooth_start else window.states
    sets = len(disturbances)
    d = np.concatenate(
        [np.zeros((starts.size, 3)) if dist is None else np.asarray(dist, float)[starts] for dist in disturbances]
    )
    s0, e0 = np.tile(starts, sets), np.tile(ends, sets)
    env = _replay_environment(window, s0, environment, track, with_bias)
    x = _replay(params, window, s0, e0[:, None], start_states, d, env, substeps_per_sample)[:, 0]
    err = np.hypot(x[:, 0] - window.states[e0, 0], x[:, 1] - window.states[e0, 1])
    return list(err.reshape(sets, starts.size))


def replay_starts(t_s: np.ndarray, horizon_s: float, stride_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The sample indices where replays of ``horizon_s`` start, every ``stride_s``, and where each
    ends (only replays that end inside the window)."""
    starts, ends = [], []
    start = 0
    while start < t_s.size:
        end = int(np.searchsorted(t_s, t_s[start] + horizon_s - 1e-9))
        if end >= t_s.size:
            break
        starts.append(start)
        ends.append(end)
        nxt = int(np.searchsorted(t_s, t_s[start] + stride_s - 1e-9))
        start = max(nxt, start + 1)
    return np.array(starts, int), np.array(ends, int)


def _replay_environment(
    window: TelemetryWindow,
    starts: np.ndarray,
    environment: Environment | None,
    track: EnvironmentTrack | None,
    with_bias: bool,
) -> EnvironmentBatch | None:
    """The environment each replay from ``starts`` holds (None: calm water)."""
    if environment is None:
        return None
    winds = held_true_wind(window)
    env = EnvironmentBatch.of(environment, len(starts), None if winds is None else winds[starts])
    if track is not None:
        current, bias = track.at(window.t_s[starts])
        env = dataclasses.replace(env, current_ne_mps=current, bias_force=bias if with_bias else env.bias_force)
    return env


def _replay(
    params: VesselParams,
    window: TelemetryWindow,
    starts: np.ndarray,
    marks: np.ndarray,
    start_states: np.ndarray,
    d: np.ndarray,
    env: EnvironmentBatch | None,
    substeps_per_sample: int = 1,
) -> np.ndarray:
    """Every replay at once from ``start_states[starts]`` with the window's inputs (saturated),
    each sample step in ``substeps_per_sample`` RK4 steps (the compiled kernel,
    :mod:`twin_core.replay_kernel`): the states (k, m, 6) at the sample indices ``marks`` (k, m)
    of each (increasing; a replay that reached its last mark stays put)."""
    t, sub = window.t_s, max(int(substeps_per_sample), 1)
    last = marks[:, -1]
    n = max(int((last - starts).max()), 1)
    index = starts[:, None] + np.arange(n)[None, :]
    j = np.minimum(index, t.size - 2)
    dt_s = np.where(index < last[:, None], np.diff(t)[j], 0.0) / sub
    tau = np.clip(window.inputs[j], params.limits.tau_lower, params.limits.tau_upper)
    x0 = start_states[starts]
    states = replay_kernel().run(
        x0, np.repeat(tau, sub, axis=1), np.repeat(dt_s, sub, axis=1), held_values(params, d, env)
    )
    steps = marks - starts[:, None]  # sample steps to each mark
    rows = np.arange(len(starts))[:, None]
    out = states[rows, np.maximum(steps * sub - 1, 0)]
    return np.asarray(np.where((steps == 0)[..., None], x0[:, None, :], out))


#: the horizons (s) of the at-sea fidelity replays
SEA_HORIZONS_S = (5.0, 10.0, 30.0)


def sea_replay_errors(
    params: VesselParams,
    window: TelemetryWindow,
    environment: Environment | None = None,
    track: EnvironmentTrack | None = None,
    horizons_s: Sequence[float] = SEA_HORIZONS_S,
    stride_s: float = 10.0,
    cutoff_hz: float = WAVE_CUTOFF_HZ,
) -> np.ndarray:
    """Twin fidelity at sea, per replay (S,): open-loop replays from wave-filtered states with the
    wave-filtered inputs (:func:`~twin_core.identification.wave_filter.wave_filtered`: the waves'
    first-order motion is what no model predicts, and a replay started from it carries it on),
    scored at each of ``horizons_s`` against the wave-filtered track by the position error plus
    the heading error times the hull's length (a heading 0.1 rad off counts as 0.85 m on an 8.45 m
    hull), summed over the horizons (m). ``environment``/``track`` as for :func:`open_loop_errors`
    (no bias: it is a force at the heading it was fitted at)."""
    smooth = wave_filtered(window, cutoff_hz)
    horizons = sorted(horizons_s)
    starts, _ = replay_starts(window.t_s, horizons[-1], stride_s)
    if not starts.size:
        return np.zeros(0)
    t = window.t_s
    marks = np.stack([np.searchsorted(t, t[starts] + h - 1e-9) for h in horizons], axis=1)
    env = _replay_environment(window, starts, environment, track, with_bias=False)
    if env is not None:
        env = dataclasses.replace(env, bias_force=np.zeros_like(env.bias_force))
    x = _replay(params, smooth, starts, marks, smooth.states, np.zeros((starts.size, 3)), env)
    target = smooth.states[marks]  # (S, m, 6)
    position = np.hypot(x[..., 0] - target[..., 0], x[..., 1] - target[..., 1])
    heading = np.abs(wrap_angle(x[..., 2] - target[..., 2]))
    return np.asarray(np.sum(position + HULL_LENGTH_M * heading, axis=1))


#: the heading error's weight in the at-sea fidelity (m per rad): the hull's length
HULL_LENGTH_M = 8.45


def replay(
    true_params: VesselParams,
    x0: Vector,
    inputs_1hz: np.ndarray,
    dt_s: float = 1.0,
    rate_hz: float = 10.0,
    disturbance: Disturbance | None = None,
) -> TelemetryWindow:
    """Telemetry at ``rate_hz`` of the true vessel under inputs held for ``dt_s`` each (what a gateway
    streams); with the same inputs and start it retraces the closed-loop episode."""
    sub = max(int(round(dt_s * rate_hz)), 1)
    h = dt_s / sub
    states = [np.asarray(x0, float)]
    inputs = []
    t = [0.0]
    x = states[0]
    for k, tau in enumerate(np.asarray(inputs_1hz, float)):
        for j in range(sub):
            tk = k * dt_s + j * h
            d = disturbance.tau_d if disturbance is not None else None
            nu_c = disturbance.current_body if disturbance is not None else (0.0, 0.0)
            x = vessel_step(true_params, x, tau, h, d=d, nu_current=nu_c, t0=tk)
            states.append(x)
            inputs.append(tau)
            t.append(tk + h)
    inputs.append(inputs[-1] if inputs else np.zeros(2))
    return TelemetryWindow(np.array(t), np.array(states), np.array(inputs))


def episode_telemetry(episode: Any, rate_hz: float, noise: bool) -> TelemetryWindow:
    """What a gateway would have streamed of a closed-loop ``episode`` (a simulation ``Episode``):
    its inputs replayed on its scenario's true vessel and disturbances at ``rate_hz``, with the
    seeded sensor noise of :class:`~twin_core.telemetry.TelemetryNoise` unless ``noise`` is off."""
    sc = episode.scenario
    dist = Disturbance(sc.disturbances, sc.seed) if sc.disturbances.name != "off" else None
    window = replay(sc.true_params, episode.states[0], episode.inputs, rate_hz=rate_hz, disturbance=dist)
    return TelemetryNoise().apply(window, seed=sc.seed) if noise else window


def relative_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """|estimate - truth| / |truth| per parameter; NaN where the truth is 0 (no relative error)."""
    truth = np.asarray(truth, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(truth != 0.0, np.abs(np.asarray(estimate) - truth) / np.abs(truth), np.nan)


def damping_force_error(estimate: VesselParams, truth: VesselParams, nu: np.ndarray) -> np.ndarray:
    """Relative error per axis (surge, sway, yaw) of the damping force D(nu) nu at the velocities
    ``nu`` (n, 3) sailed: rms(estimate - truth) / rms(truth). What the data can tell apart; the
    individual linear/quadratic/cubic coefficients at one speed cannot be."""
    nu = np.asarray(nu, float).reshape(-1, 3)
    f_est = np.array([damping_matrix(estimate, n) @ n for n in nu])
    f_true = np.array([damping_matrix(truth, n) @ n for n in nu])
    rms_error = np.sqrt(np.mean((f_est - f_true) ** 2, axis=0))
    return np.asarray(rms_error / np.maximum(np.sqrt(np.mean(f_true**2, axis=0)), 1e-12))
