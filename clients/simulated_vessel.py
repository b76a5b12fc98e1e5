"""A physical vessel for demos and tests: the true Telemetron whose hull fouls as it sails.

The vessel is twin_core's physics (eq. 1-8, RK4) with the disturbances of
:mod:`twin_core.disturbances`, sailing a closed route over and over with its own NMPC, LOS guidance
and disturbance observer, like the real boat's autopilot. Its damping grows with fouling (a rate
per hour, steps at given times, or both). It emits telemetry samples at ``rate_hz`` (the inputs held
over each 1 s control step, as the controller applies them), with GNSS/INS-like noise, and takes
the model and weights its controller uses from the twin (:meth:`SimulatedVessel.use_twin`).

Samples (:meth:`SimulatedVessel.step`) are the service's JSON with NED positions: ``{"t", "x", "y",
"psi", "u", "v", "r", "tau_u", "tau_r"}`` (SAMPLE_FIELDS; s, m, rad, m/s, rad/s, N, N m), t
rounded to the microsecond, psi wrapped to (-pi, pi]. With ``noise`` the six states carry white
Gaussian noise of :class:`twin_core.telemetry.TelemetryNoise`'s standard deviations (0.3 m,
0.2 deg, 0.02 m/s, 0.1 deg/s), seeded by the vessel's seed; the inputs are exact.

Sensors (``SimulatedVesselConfig.sensors``, a tuple of SENSORS; default ``("log2",
"anemometer")``, ``()`` for none) add the optional sensor fields of the service's samples, after
the nine above (:data:`twin_core.telemetry.SENSOR_FIELDS` order):

* ``"log"``: a speed log, ``u_w`` (m/s): the surge velocity relative to the water, the true
  ``u`` minus the body-frame current (``Disturbance.current_body``); ``"log2"``: a two-axis
  (Doppler) log, ``u_w`` and ``v_w`` (the sway relative to the water, positive to starboard).
  One of the two at most.
* ``"anemometer"``: the apparent wind, ``wind_speed_mps`` (m/s) and ``wind_angle_rad`` (the angle
  it comes FROM off the bow, positive to starboard, [-pi, pi)), of the true wind
  (``Disturbance.wind``) seen from the true state moving over ground
  (:func:`twin_core.environment.apparent_wind`). In calm air it is the vessel's own motion: ahead
  at speed U, ``wind_speed_mps`` = U from ``wind_angle_rad`` = 0.

With ``noise`` they carry white Gaussian noise of :class:`SensorNoise` (0.03 m/s on u_w and v_w,
0.2 m/s on the wind speed, clipped at 0, and 2 deg on its angle), from a random stream of their
own (seeded by the vessel's seed; four draws per sample whichever sensors are fitted), so the
noise of the states is the same with or without them. :func:`samples_to_sensors` gives their
(n, 4) array, NaN where a sample has none, beside :func:`samples_to_arrays`.

It speaks HTTP only through :mod:`clients.service_client` (see :func:`run_vessel`).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from clients.constants import DEFAULT_SIMULATED_SENSORS, SIMULATED_SENSORS
from twin_core.disturbances import Disturbance, DisturbanceConfig
from twin_core.environment import apparent_wind
from twin_core.guidance import LOSGuidance, Route
from twin_core.nmpc import NMPC, NMPCConfig, NMPCWeights
from twin_core.observer import DisturbanceObserver
from twin_core.rl.env import DriftConfig
from twin_core.telemetry import SENSOR_FIELDS, TELEMETRY_FIELDS, TelemetryNoise
from twin_core.vessel import VesselParams, wrap_angle
from twin_core.vessel import step as vessel_step

SAMPLE_FIELDS = TELEMETRY_FIELDS
#: the sensors a simulated vessel may carry (SimulatedVesselConfig.sensors; the module docstring)
SENSORS = SIMULATED_SENSORS
#: the sample fields each sensor gives
SENSOR_GIVES = {"log": ("u_w",), "log2": ("u_w", "v_w"), "anemometer": ("wind_speed_mps", "wind_angle_rad")}


@dataclass(frozen=True)
class SensorNoise:
    """White measurement noise of the optional sensors (standard deviations): the speed log's
    ``log_mps`` on u_w and v_w, the anemometer's ``wind_speed_mps`` and ``wind_angle_rad``."""

    log_mps: float = 0.03
    wind_speed_mps: float = 0.2
    wind_angle_rad: float = math.radians(2.0)

    def std(self) -> np.ndarray:
        """The four standard deviations in SENSOR_FIELDS order."""
        return np.array([self.log_mps, self.log_mps, self.wind_speed_mps, self.wind_angle_rad])


@dataclass(frozen=True)
class FoulingSchedule:
    """Damping factor of the hull over vessel time: ``1 + rate_per_hour * t / 3600`` plus each
    step ``(t_s, increment)`` once ``t >= t_s``. Applies to every damping entry (d_l, d_q, d_c)."""

    rate_per_hour: float = 0.0
    steps: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not math.isfinite(self.rate_per_hour) or self.rate_per_hour < 0.0:
            raise ValueError(f"rate_per_hour must be finite and >= 0, got {self.rate_per_hour}")
        for t, inc in self.steps:
            if not (math.isfinite(t) and math.isfinite(inc)) or inc <= -1.0:
                raise ValueError(f"fouling step ({t}, {inc}) must be finite with increment > -1")

    def factor(self, t_s: float) -> float:
        """The damping factor (1 = the clean hull) at vessel time ``t_s`` [s] (0 before t = 0)."""
        return 1.0 + self.rate_per_hour * max(t_s, 0.0) / 3600.0 + sum(inc for t, inc in self.steps if t_s >= t)


def default_route(seed: int = 0) -> Route:
    """A closed loop of about 1.6 km with a speed change and a turn on every leg (excites surge,
    sway and yaw), rotated and scaled a little per seed so that vessels differ."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0A7E]))
    rot = float(rng.uniform(-math.pi, math.pi))
    scale = float(rng.uniform(0.9, 1.1))
    corners = np.array([(0.0, 0.0), (450.0, 0.0), (450.0, 300.0), (150.0, 380.0), (0.0, 250.0), (0.0, 0.0)]) * scale
    c, s = math.cos(rot), math.sin(rot)
    pts = corners @ np.array([[c, s], [-s, c]])
    speeds = (3.0, 6.0, 4.0, 7.0, 5.0)
    return Route(tuple((float(x), float(y)) for x, y in pts), speeds)


@dataclass
class SimulatedVesselConfig:
    """A simulated vessel: ``seed`` (route, disturbances, noise), telemetry at ``rate_hz`` [Hz, 1 to
    100] with ``control_dt_s`` [s] a whole number of samples, a ``disturbances`` preset (off, light,
    heavy), ``noise`` on the measured states, the ``fouling`` of its hull. Invalid values are a
    ValueError naming the field."""

    seed: int = 0
    rate_hz: float = 10.0
    control_dt_s: float = 1.0
    disturbances: str = "light"
    noise: bool = True
    fouling: FoulingSchedule = field(default_factory=FoulingSchedule)
    #: the clean hull; None = Telemetron
    nominal: VesselParams | None = None
    route: Route | None = None
    #: (lat, lon) in deg of the vessel's NED origin (registered with the service), or None
    origin: tuple[float, float] | None = None
    #: post positions as lat/lon (about ``origin``) instead of x/y, as a GNSS-fed gateway does
    send_latlon: bool = False
    #: the optional sensors it carries, of SENSORS ("log" or "log2", "anemometer"); () for none
    sensors: tuple[str, ...] = DEFAULT_SIMULATED_SENSORS
    #: their noise (with ``noise``)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    #: its samples carry tau_u and tau_r (False: a vessel that does not report its actuators)
    reports_inputs: bool = True

    def __post_init__(self) -> None:
        if self.send_latlon and self.origin is None:
            raise ValueError("send_latlon needs an origin")
        self.sensors = tuple(self.sensors)
        unknown = [name for name in self.sensors if name not in SENSORS]
        if unknown:
            raise ValueError(f"sensors: unknown {unknown}; the sensors are {', '.join(SENSORS)}")
        if "log" in self.sensors and "log2" in self.sensors:
            raise ValueError("sensors: 'log' (u_w) or 'log2' (u_w and v_w), not both")
        if not (1.0 <= self.rate_hz <= 100.0):
            raise ValueError(f"rate_hz must be in [1, 100], got {self.rate_hz}")
        n = self.rate_hz * self.control_dt_s
        if abs(n - round(n)) > 1e-9:
            raise ValueError("rate_hz * control_dt_s must be a whole number of samples per control step")


class SimulatedVessel:
    """The true vessel of ``config`` (at the start of its route, at the first leg's speed) with
    its own NMPC (``nmpc``: one to share a built solver; None: a new one), LOS guidance and
    disturbance observer. ``t_s``: its clock [s]; ``laps``: routes completed; ``recent_nu``: the
    true (u, v, r) of the last 2 min of samples."""

    def __init__(self, config: SimulatedVesselConfig | None = None, nmpc: NMPC | None = None) -> None:
        self.config = cfg = config or SimulatedVesselConfig()
        self.nominal = cfg.nominal or VesselParams.telemetron()
        self.route = cfg.route or default_route(cfg.seed)
        self.disturbance = Disturbance(DisturbanceConfig.preset(cfg.disturbances), cfg.seed)
        self.nmpc = nmpc or NMPC(NMPCConfig())
        self.nmpc.set_model(self.nominal)
        self.nmpc.set_weights(NMPCWeights.baseline())
        self.guidance = LOSGuidance(self.route)
        self.observer = DisturbanceObserver(self.nominal)
        a, b = self.route.leg(0)
        course = math.atan2(b[1] - a[1], b[0] - a[0])
        self.state = np.array([a[0], a[1], course, self.route.speeds[0], 0.0, 0.0])
        self.observer.reset(self.state[3:])
        self.t_s = 0.0
        self.laps = 0
        self._noise = TelemetryNoise()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x5E45]))
        self._noise_std = np.array(
            [
                self._noise.position_m,
                self._noise.position_m,
                self._noise.heading_rad,
                self._noise.speed_mps,
                self._noise.speed_mps,
                self._noise.yaw_rate_radps,
            ]
        )
        self._sensor_rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 0x5E45, 0x5E50]))
        self._sensor_fields = {name for sensor in cfg.sensors for name in SENSOR_GIVES[sensor]}
        self.solver_failures = 0
        self.recent_nu: deque[np.ndarray] = deque(maxlen=int(120 * cfg.rate_hz))  # the last 2 min of true velocities

    def true_params(self, t_s: float | None = None) -> VesselParams:
        """The fouled hull's parameters at vessel time ``t_s`` [s] (None: now)."""
        f = self.config.fouling.factor(self.t_s if t_s is None else t_s)
        return DriftConfig.apply(self.nominal, 1.0, f)

    def use_twin(self, params: VesselParams | None = None, weights: NMPCWeights | None = None) -> None:
        """The controller takes the twin's model and recommended weights."""
        if params is not None:
            self.nmpc.set_model(params)
            self.observer.set_model(params)
        if weights is not None:
            self.nmpc.set_weights(weights)

    def _sample(self, t: float, x: np.ndarray, tau: np.ndarray) -> dict[str, float]:
        """The telemetry of state ``x`` with inputs ``tau`` at ``t`` (measurement noise added)."""
        meas = x + (self._rng.normal(size=6) * self._noise_std if self.config.noise else 0.0)
        psi = math.atan2(math.sin(meas[2]), math.cos(meas[2]))
        sample = {
            "t": round(t, 6),
            "x": float(meas[0]),
            "y": float(meas[1]),
            "psi": psi,
            "u": float(meas[3]),
            "v": float(meas[4]),
            "r": float(meas[5]),
        }
        if self.config.reports_inputs:
            sample.update(tau_u=float(tau[0]), tau_r=float(tau[1]))
        if self.config.sensors:
            sample.update(self.sensor_readings(t, x))
        return sample

    def true_sensors(self, t: float, x: np.ndarray) -> tuple[float, float, float, float]:
        """What perfect sensors read at ``t`` in true state ``x``: (u_w, v_w) [m/s], the body
        velocity relative to the water, and the apparent wind (speed [m/s], angle FROM off the bow
        [rad, [-pi, pi)])."""
        u_c, v_c = self.disturbance.current_body(t, x)
        speed, from_rad = self.disturbance.wind(t)
        aws, awa = apparent_wind(speed, from_rad, float(x[2]), float(x[3]), float(x[4]))
        return float(x[3] - u_c), float(x[4] - v_c), aws, awa

    def sensor_readings(self, t: float, x: np.ndarray) -> dict[str, float]:
        """The fields of the fitted sensors at ``t`` in true state ``x`` (with their noise, when
        the vessel has noise), in SENSOR_FIELDS order."""
        values = np.array(self.true_sensors(t, x))
        if self.config.noise:  # (four draws whatever is fitted: each sensor's noise is its own)
            values = values + self._sensor_rng.normal(size=4) * self.config.sensor_noise.std()
        values[2] = max(values[2], 0.0)
        values[3] = wrap_angle(float(values[3]))
        return {name: float(v) for name, v in zip(SENSOR_FIELDS, values, strict=True) if name in self._sensor_fields}

    def step(self) -> list[dict[str, float]]:
        """One control step: guidance, NMPC, then ``rate_hz * control_dt_s`` physics steps; the
        telemetry samples taken at the start of each (inputs applied from then on)."""
        cfg = self.config
        g = self.guidance.update(self.state, cfg.control_dt_s)
        if g.finished:  # a closed route: start the next lap
            self.guidance.reset()
            self.laps += 1
            g = self.guidance.update(self.state, cfg.control_dt_s)
        self.nmpc.set_disturbance(self.observer.estimate)
        sol = self.nmpc.solve(self.state, g.psi_des_rad, g.u_des_mps)
        self.solver_failures += int(not sol.success)
        tau = self.nominal.limits.saturate(sol.tau)
        n = int(round(cfg.rate_hz * cfg.control_dt_s))
        h = cfg.control_dt_s / n
        samples = []
        x = self.state
        for j in range(n):
            t = self.t_s + j * h
            samples.append(self._sample(t, x, tau))
            self.recent_nu.append(x[3:].copy())
            x = vessel_step(
                self.true_params(t), x, tau, h, d=self.disturbance.tau_d, nu_current=self.disturbance.current_body, t0=t
            )
        self.observer.update(x[3:], tau, cfg.control_dt_s)
        self.state = x
        self.t_s += cfg.control_dt_s
        return samples


class RecordingClient:
    """A gateway client that keeps every sample it posts in ``sent`` (for scoring the twin against
    them); the calls go on to ``client`` (a :class:`clients.service_client.ServiceClient`)."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self.sent: list[dict[str, float]] = []

    def post_telemetry(self, vessel_id: str, samples: list[dict[str, float]]) -> dict[str, Any]:
        """Keep the samples, then post them (the client's acknowledgement)."""
        self.sent.extend(samples)
        return self.client.post_telemetry(vessel_id, samples)

    def get_twin(self, vessel_id: str, etag: str | None = None) -> dict[str, Any] | None:
        """The client's :meth:`~clients.service_client.ServiceClient.get_twin`."""
        return self.client.get_twin(vessel_id, etag)

    def get_weights(self, vessel_id: str) -> dict[str, Any]:
        """The client's :meth:`~clients.service_client.ServiceClient.get_weights`."""
        return self.client.get_weights(vessel_id)


class LatLonClient:
    """A gateway client that posts the vessel's x/y samples as lat/lon about ``origin`` (what a
    gateway with a GNSS receiver sends); everything else passes through."""

    def __init__(self, client: Any, origin: tuple[float, float]) -> None:
        from twin_core.geodesy import Origin

        self.client = client
        self.origin = Origin(*origin)

    def post_telemetry(self, vessel_id: str, samples: list[dict[str, float]]) -> dict[str, Any]:
        """Post the samples with ``lat``/``lon`` [deg] in place of ``x``/``y`` (the rest as they are)."""
        from twin_core.geodesy import ned_to_geodetic

        if not samples:
            return self.client.post_telemetry(vessel_id, samples)
        lat, lon = ned_to_geodetic([s["x"] for s in samples], [s["y"] for s in samples], self.origin)
        geo = [
            {**{k: v for k, v in s.items() if k not in ("x", "y")}, "lat": float(a), "lon": float(b)}
            for s, a, b in zip(samples, lat, lon, strict=True)
        ]
        return self.client.post_telemetry(vessel_id, geo)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.client, name)


def samples_to_arrays(samples: list[dict[str, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (n), states (n, 6), inputs (n, 2)) of telemetry samples (NaN inputs where not reported)."""
    nan = math.nan
    a = np.array([[s.get(k, nan) for k in SAMPLE_FIELDS] for s in samples], float).reshape(-1, len(SAMPLE_FIELDS))
    return a[:, 0], a[:, 1:7], a[:, 7:9]


def samples_to_sensors(samples: list[dict[str, float]]) -> np.ndarray:
    """(n, 4): the sensor fields of telemetry samples in SENSOR_FIELDS order (u_w, v_w,
    wind_speed_mps, wind_angle_rad), NaN where a sample has none: with :func:`samples_to_arrays`,
    ``TelemetryWindow(t, states, inputs, sensors=samples_to_sensors(samples))``."""
    nan = math.nan
    rows = [[s.get(k, nan) for k in SENSOR_FIELDS] for s in samples]
    return np.array(rows, float).reshape(-1, len(SENSOR_FIELDS))


@dataclass
class RunReport:
    """What :func:`run_vessel` did: vessel time sailed [s], samples posted, twin updates taken."""

    vessel_id: str
    vessel_time_s: float = 0.0
    samples_sent: int = 0
    twin_updates_applied: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)


def run_vessel(
    client: Any,
    vessel_id: str,
    vessel: SimulatedVessel,
    duration_s: float,
    speedup: float = 0.0,
    batch_s: float = 1.0,
    twin_poll_s: float = 10.0,
    follow_twin: bool = True,
    on_poll: Callable[[SimulatedVessel, dict[str, Any] | None], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunReport:
    """Sail ``duration_s`` of vessel time, posting telemetry through ``client``
    (:class:`clients.service_client.ServiceClient`) every ``batch_s`` and taking the twin's model and
    weights every ``twin_poll_s``. ``speedup`` paces vessel time at that multiple of wall time
    (0 = as fast as it computes)."""
    report = RunReport(vessel_id)
    buffer: list[dict[str, float]] = []
    wall0 = time.monotonic()
    next_post = batch_s
    next_poll = twin_poll_s
    etag: str | None = None
    while vessel.t_s < duration_s - 1e-9:
        if should_stop is not None and should_stop():
            break
        buffer.extend(vessel.step())
        if vessel.t_s >= next_post - 1e-9:
            client.post_telemetry(vessel_id, buffer)
            report.samples_sent += len(buffer)
            buffer = []
            next_post += batch_s
        if vessel.t_s >= next_poll - 1e-9:
            next_poll += twin_poll_s
            twin = client.get_twin(vessel_id, etag=etag)
            if twin is not None:
                etag = str(twin["revision"])
                if follow_twin:
                    weights = client.get_weights(vessel_id)
                    vessel.use_twin(
                        VesselParams.from_grouped(twin["params"]),
                        NMPCWeights(Q=weights["Q"], R=weights["R"], W=weights["W"]),
                    )
                    report.twin_updates_applied += 1
            if on_poll is not None:
                on_poll(vessel, twin)
        if speedup > 0.0:
            ahead = vessel.t_s / speedup - (time.monotonic() - wall0)
            if ahead > 0.0:
                time.sleep(ahead)
    if buffer:
        client.post_telemetry(vessel_id, buffer)
        report.samples_sent += len(buffer)
    report.vessel_time_s = vessel.t_s
    return report
