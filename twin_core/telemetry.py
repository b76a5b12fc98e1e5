"""Telemetry of one vessel as the twin sees it: the sample layout, windows of samples and the
ways to cut them (the latest stretch without a gap, the tail, decimation, the agent's 1 s grid),
and the measurement noise of a small vessel's sensors.

A window holds ``states[i]`` = [x, y, psi, u, v, r] (m, m, rad, m/s, m/s, rad/s; NED, body
velocities over ground) measured at ``t_s[i]`` (s, vessel time) and ``inputs[i]`` = [tau_u,
tau_r] (N, N m) applied from ``t_s[i]`` to ``t_s[i + 1]`` (NaN where the vessel did not report
one), ``heading_from_cog[i]`` (the heading is the course over ground, not measured), and
optionally ``sensors[i]`` =
[u_w, v_w, wind_speed_mps, wind_angle_rad] (:data:`SENSOR_FIELDS`), NaN where a sample lacks one:
the body velocity relative to the water from a speed log (m/s; a single-axis log gives u_w only)
and the apparent wind from an anemometer (m/s, and the angle it comes FROM off the bow, rad,
positive to starboard, in [-pi, pi)).
"""

from __future__ import annotations

import builtins
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

#: the fields of one telemetry sample, in the order of every array and table of them
TELEMETRY_FIELDS = ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")
#: the inputs among them (NaN where the vessel did not report one)
INPUT_FIELDS = ("tau_u", "tau_r")
#: the optional sensor fields of a sample (NaN in arrays where a sample lacks one), in this order
SENSOR_FIELDS = ("u_w", "v_w", "wind_speed_mps", "wind_angle_rad")
#: the flags of a sample (1.0 set, NaN not: as stored, NULL where not set), in this order
FLAG_FIELDS = ("heading_from_cog",)
#: every column of a sample array: the required fields (tau_u, tau_r NaN where absent), the sensor
#: fields, the flags
SAMPLE_COLUMNS = TELEMETRY_FIELDS + SENSOR_FIELDS + FLAG_FIELDS
#: the widths a sample array may have: the required fields, with the sensor fields, with the flags
_WIDTHS = (len(TELEMETRY_FIELDS), len(TELEMETRY_FIELDS) + len(SENSOR_FIELDS), len(SAMPLE_COLUMNS))


@dataclass
class TelemetryWindow:
    """Samples of the vessel: ``states[i]`` (6) at ``t_s[i]``, ``inputs[i]`` (tau_u, tau_r) applied
    from ``t_s[i]`` to ``t_s[i + 1]`` (NaN: not reported). ``path_observations`` (n, 11), eq. (11)
    at each sample, is what a DRL estimator needs on top (1 Hz, the agent's step).

    Raises ValueError for fewer than 2 samples, times that do not increase strictly, states that
    are not finite, or inputs that are infinite."""

    t_s: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    path_observations: np.ndarray | None = None
    #: (n, 4) in :data:`SENSOR_FIELDS` order, NaN where absent; None: no sensor fields at all
    sensors: np.ndarray | None = None
    #: (n,) bool: the sample's heading is its course over ground; None: every heading measured
    heading_from_cog: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, float).reshape(-1)
        n = self.t_s.size
        self.states = np.asarray(self.states, float).reshape(n, 6)
        self.inputs = np.asarray(self.inputs, float).reshape(n, 2)
        if self.sensors is not None:
            self.sensors = np.asarray(self.sensors, float).reshape(n, len(SENSOR_FIELDS))
            if np.all(np.isnan(self.sensors)):
                self.sensors = None
        if self.heading_from_cog is not None:
            self.heading_from_cog = np.asarray(self.heading_from_cog, bool).reshape(n)
            if not self.heading_from_cog.any():
                self.heading_from_cog = None
        if n < 2:
            raise ValueError("a telemetry window needs at least 2 samples")
        if np.any(np.diff(self.t_s) <= 0.0):
            raise ValueError("telemetry times must increase strictly")
        if not (np.all(np.isfinite(self.states)) and not np.any(np.isinf(self.inputs))):
            raise ValueError("telemetry states must be finite, and inputs finite or NaN (not reported)")

    @classmethod
    def from_samples(cls, samples: np.ndarray) -> TelemetryWindow:
        """A window of ``samples``: (n, 9) rows in :data:`TELEMETRY_FIELDS` order, (n, 13) with the
        sensor fields, or (n, 14) in :data:`SAMPLE_COLUMNS` order (NaN where absent)."""
        samples = np.asarray(samples, float)
        width = samples.shape[1] if samples.ndim == 2 else len(TELEMETRY_FIELDS)
        if width not in _WIDTHS:
            raise ValueError(f"samples need {', '.join(map(str, _WIDTHS))} columns, got {width}")
        samples = samples.reshape(-1, width)
        n_req, n_sensed = _WIDTHS[0], _WIDTHS[1]
        sensors = samples[:, n_req:n_sensed] if width >= n_sensed else None
        from_cog = samples[:, SAMPLE_COLUMNS.index("heading_from_cog")] > 0.5 if width == len(SAMPLE_COLUMNS) else None
        return cls(samples[:, 0], samples[:, 1:7], samples[:, 7:9], sensors=sensors, heading_from_cog=from_cog)

    def sensor(self, name: str) -> np.ndarray:
        """The column (n,) of the sensor field ``name`` (NaN where absent, all NaN without sensors)."""
        if self.sensors is None:
            return np.full(self.t_s.size, np.nan)
        return self.sensors[:, SENSOR_FIELDS.index(name)]

    @property
    def identifiable(self) -> np.ndarray:
        """(n,) bool: the samples a hull can be identified from, with both inputs and a measured
        heading."""
        ok: np.ndarray = np.all(np.isfinite(self.inputs), axis=1)
        return ok if self.heading_from_cog is None else ok & ~self.heading_from_cog

    @property
    def has_inputs(self) -> bool:
        """Every sample has both inputs."""
        return bool(np.all(np.isfinite(self.inputs)))

    @property
    def has_log(self) -> bool:
        """Every sample has u_w (a speed log)."""
        return bool(np.all(np.isfinite(self.sensor("u_w"))))

    @property
    def has_anemometer(self) -> bool:
        """Every sample has the apparent wind."""
        return bool(np.all(np.isfinite(self.sensor("wind_speed_mps"))))

    @property
    def rate_hz(self) -> float:
        """The median sample rate (Hz)."""
        return 1.0 / float(np.median(np.diff(self.t_s)))

    @property
    def span_s(self) -> float:
        """From the first sample to the last (s)."""
        return float(self.t_s[-1] - self.t_s[0])

    def slice(self, start: int, stop: int | None = None) -> TelemetryWindow:
        """Samples ``start`` to ``stop`` (Python slice indices; at least 2 must remain)."""
        return self.take(slice(start, stop))

    def take(self, index: builtins.slice | np.ndarray) -> TelemetryWindow:
        """The samples at ``index`` (a slice or indices, in time order; at least 2)."""
        obs = None if self.path_observations is None else self.path_observations[index]
        sensors = None if self.sensors is None else self.sensors[index]
        from_cog = None if self.heading_from_cog is None else self.heading_from_cog[index]
        return TelemetryWindow(self.t_s[index], self.states[index], self.inputs[index], obs, sensors, from_cog)


def contiguous_tail(t_s: np.ndarray, max_gap_s: float) -> int:
    """Index where the last stretch without a gap longer than ``max_gap_s`` begins."""
    gaps = np.flatnonzero(np.diff(t_s) > max_gap_s)
    return int(gaps[-1] + 1) if gaps.size else 0


def identifiable_tail(window: TelemetryWindow) -> TelemetryWindow | None:
    """The latest unbroken run of samples with both inputs and a measured heading
    (:attr:`TelemetryWindow.identifiable`), if it ends with the window and holds at least two;
    else None (the latest samples say nothing of the hull)."""
    ok = window.identifiable
    if ok.all():
        return window
    if not ok[-1]:
        return None
    start = int(np.flatnonzero(~ok)[-1]) + 1
    return window.slice(start) if window.t_s.size - start >= 2 else None


def since(window: TelemetryWindow, t0_s: float) -> TelemetryWindow:
    """The samples from vessel time ``t0_s`` on (at least the last two)."""
    i = min(int(np.searchsorted(window.t_s, t0_s - 1e-9)), window.t_s.size - 2)
    return window.slice(i)


def tail(window: TelemetryWindow, seconds: float) -> TelemetryWindow:
    """The last ``seconds`` of the window (at least its last two samples)."""
    return since(window, float(window.t_s[-1]) - seconds)


def decimate(window: TelemetryWindow, rate_hz: float) -> TelemetryWindow:
    """Every k-th sample so that the rate is at most ``rate_hz`` (inputs are piecewise constant,
    so picking samples keeps them exact; states are instantaneous measurements)."""
    t = window.t_s
    dt = float(np.median(np.diff(t)))
    k = max(int(math.floor((1.0 / rate_hz) / dt + 1e-9)), 1)
    if (window.t_s.size - 1) // k < 1:  # fewer than two samples would remain: keep the ends
        return window.take(np.array([0, window.t_s.size - 1]))
    return window.take(slice(None, None, k))


def resample_1hz(window: TelemetryWindow) -> TelemetryWindow:
    """The sample at (or just after) each whole second: the agent's 1 s step."""
    t = window.t_s
    grid = np.arange(math.ceil(t[0]), math.floor(t[-1]) + 1.0)
    idx = np.unique(np.clip(np.searchsorted(t, grid - 1e-6), 0, t.size - 1))
    return window.take(idx)


@dataclass(frozen=True)
class TelemetryNoise:
    """White measurement noise of a small vessel's GNSS/INS (standard deviations)."""

    position_m: float = 0.3
    heading_rad: float = math.radians(0.2)
    speed_mps: float = 0.02
    yaw_rate_radps: float = math.radians(0.1)

    def apply(self, window: TelemetryWindow, seed: int) -> TelemetryWindow:
        """The window with seeded noise added to its states (the same seed, the same noise)."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E1E]))
        std = np.array(
            [self.position_m, self.position_m, self.heading_rad, self.speed_mps, self.speed_mps, self.yaw_rate_radps]
        )
        states = window.states + rng.normal(size=window.states.shape) * std
        return dataclasses.replace(window, states=states)
