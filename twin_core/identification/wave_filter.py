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
    nyquist = 0.5 * rate_hz
    if cutoff_hz <= 0.0 or cutoff_hz >= nyquist or len(columns) < 16:
        return columns
    from scipy.signal import filtfilt

    b, a = _butterworth(cutoff_hz / nyquist)
    return np.asarray(filtfilt(b, a, columns, axis=0))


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
