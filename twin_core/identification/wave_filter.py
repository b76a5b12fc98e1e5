"""Wave filtering: the slow motion of a vessel, without the waves' first-order motion.

At sea the measured velocities carry the waves' first-order motion, at the encounter frequency
(about 0.15-0.5 Hz for a small craft in a wind sea; lower in following seas), which no
manoeuvring model predicts. Marine control separates it with a wave filter; here, as in
equation-error identification, a zero-phase low-pass below the encounter band applied alike to
every signal that enters one equation (velocities, inputs, regressors), so that the filtered
equation still holds for its linear terms.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from twin_core.telemetry import TelemetryWindow
from twin_core.vessel import wrap_angle

#: below the encounter band of a wind sea (Tp 3-6 s) at a small craft's speeds
WAVE_CUTOFF_HZ = 0.1


def lowpass(columns: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """The columns (n, k) through a zero-phase low-pass (2nd-order Butterworth, forward and
    backward) at ``cutoff_hz``; as they are for no cutoff, one at or above Nyquist, or under 16 rows."""
    if not _filters(len(columns), rate_hz, cutoff_hz):
        return columns
    from scipy.signal import filtfilt

    b, a = _butterworth(cutoff_hz / (0.5 * rate_hz))
    return np.asarray(filtfilt(b, a, columns, axis=0))


def lowpass_integrals(w: np.ndarray, idx: np.ndarray, n: int, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """The linear map (k, n) of :func:`lowpass` followed by the weighted sums of intervals: row i
    of ``G @ X`` is ``sum_j w[i, j] lowpass(X)[idx[i, j]]`` for any columns X (n, ...), exactly
    (the forward-backward filter, its odd extension and its initial conditions are linear in X).
    Built from the filter's adjoint: k backward-forward passes, instead of filtering every
    column an equation needs at every evaluation."""
    k = idx.shape[0]
    rows = np.zeros((n, k))
    np.add.at(rows, (idx.T, np.broadcast_to(np.arange(k), idx.T.shape)), w.T)
    if not _filters(n, rate_hz, cutoff_hz):
        return rows.T
    from scipy.signal import lfilter, lfilter_zi

    b, a = _butterworth(cutoff_hz / (0.5 * rate_hz))
    edge = 3 * max(len(a), len(b))  # filtfilt's default odd extension
    length = n + 2 * edge
    # one pass of filtfilt is L v = T v + g v[0]: the causal filter T from rest plus the response
    # g to its initial state zi v[0]; its adjoint is the anti-causal filter plus e_0 g' v
    g = lfilter(b, a, np.zeros(length), zi=lfilter_zi(b, a))[0]

    def adjoint_pass(v: np.ndarray) -> np.ndarray:
        out = np.array(lfilter(b, a, v[::-1], axis=0)[::-1])
        out[0] += g @ v
        return out

    v = np.zeros((length, k))
    v[edge : edge + n] = rows  # the strip's adjoint
    v = adjoint_pass(adjoint_pass(v[::-1])[::-1])
    out = v[edge : edge + n].copy()
    for i in range(edge):  # the odd extension's adjoint: 2 x[0] - x[edge - i], 2 x[-1] - x[-2 - i]
        out[0] += 2.0 * v[i]
        out[edge - i] -= v[i]
        out[n - 1] += 2.0 * v[n + edge + i]
        out[n - 2 - i] -= v[n + edge + i]
    return np.asarray(out.T)


def _filters(n: int, rate_hz: float, cutoff_hz: float) -> bool:
    """Does :func:`lowpass` filter n rows at ``rate_hz``: a cutoff above 0 and below Nyquist, and
    at least 16 rows (else it leaves them as they are)."""
    return 0.0 < cutoff_hz < 0.5 * rate_hz and n >= 16


@lru_cache(maxsize=16)
def _butterworth(normalised_cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """The 2nd-order Butterworth low-pass at ``normalised_cutoff`` (of Nyquist), designed once."""
    from scipy.signal import butter

    b, a = butter(2, normalised_cutoff)
    return np.asarray(b), np.asarray(a)


def wave_filtered(window: TelemetryWindow, cutoff_hz: float = WAVE_CUTOFF_HZ) -> TelemetryWindow:
    """The window with its states and inputs low-passed at ``cutoff_hz`` (the heading unwrapped
    first, wrapped again after); the sensors as they are."""
    states = window.states.copy()
    states[:, 2] = np.unwrap(states[:, 2])
    both = lowpass(np.concatenate([states, window.inputs], axis=1), window.rate_hz, cutoff_hz)
    states, inputs = both[:, :6].copy(), both[:, 6:]
    states[:, 2] = wrap_angle(states[:, 2])
    return TelemetryWindow(window.t_s, states, inputs, window.path_observations, window.sensors)
