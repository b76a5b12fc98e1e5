"""The joint hull-and-environment estimator against least squares, and the 30 s replay floor at sea.

Telemetry of the true Telemetron (+30% damping from t = 60 s) sailing its route closed loop with
its own NMPC in the calm, light and heavy presets, 10 Hz, GNSS/INS noise, a two-axis log and an
anemometer with their noise (or without them). Reported:

1. single windows (no posterior): the damping-force error per axis (rms over the velocities sailed
   relative to the water) of least squares (twin_core.identification.LeastSquaresEstimator) and of
   the joint estimator (twin_core.identification.at_sea.SeaEstimator) on the same windows;
2. accumulated: the joint estimator over consecutive 60 s windows, each from the previous
   posterior (as the twin runs it), at the end of 600 s after the step, and its current error;
3. the floor: the mean 30 s open-loop end-position error of the TRUE hull replayed from the true
   state with the exact wind, current and mean wave drift (only the first-order wave forces
   missing), and with the exact disturbance (0 m: the replay is the simulator);
4. the mean wave drift the accumulated joint estimate holds (the amplitudes of its heading
   harmonics per axis, twin_core.environment.wave_drift_force) against the truth's at the mean
   wave height, and the first-order wave forces' rms (what no model predicts) in quartering and
   beam seas, against the yaw damping's moment at 0.08 rad/s.

    .venv/bin/python benchmarks/at_sea_estimators.py
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients.simulated_vessel import default_route
from twin_core.disturbances import Disturbance, DisturbanceConfig, wave_drift_force_body, wind_force_body
from twin_core.environment import apparent_wind, current_body
from twin_core.guidance import LOSGuidance
from twin_core.identification import LeastSquaresEstimator, damping_force_error
from twin_core.identification.at_sea import SeaEstimator
from twin_core.nmpc import NMPC, NMPCConfig, NMPCWeights
from twin_core.observer import DisturbanceObserver
from twin_core.rl.env import DriftConfig
from twin_core.telemetry import TelemetryNoise, TelemetryWindow, decimate
from twin_core.vessel import VesselParams, wrap_angle
from twin_core.vessel import step as vessel_step

STEP_T_S = 60.0


def sail(preset: str, seed: int, duration_s: float, nmpc: NMPC, rate_hz: int = 10) -> dict[str, np.ndarray]:
    """The closed-loop voyage: noisy telemetry and sensors, and the truth (states, current)."""
    nominal = VesselParams.telemetron()
    route = default_route(seed)
    dist = Disturbance(DisturbanceConfig.preset(preset), seed)
    nmpc.set_model(nominal)
    nmpc.set_weights(NMPCWeights.baseline())
    nmpc.reset()
    guidance, observer = LOSGuidance(route), DisturbanceObserver(nominal)
    a, b = route.leg(0)
    x = np.array([a[0], a[1], math.atan2(b[1] - a[1], b[0] - a[0]), route.speeds[0], 0.0, 0.0])
    observer.reset(x[3:])
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xA75E]))
    nz = TelemetryNoise()
    std = np.array([nz.position_m, nz.position_m, nz.heading_rad, nz.speed_mps, nz.speed_mps, nz.yaw_rate_radps])
    sensor_std = np.array([0.03, 0.03, 0.2, math.radians(2.0)])
    rows: dict[str, list] = {k: [] for k in ("t", "states", "inputs", "sensors", "true", "current")}
    for k in range(int(duration_s)):
        g = guidance.update(x, 1.0)
        if g.finished:
            guidance.reset()
            g = guidance.update(x, 1.0)
        nmpc.set_disturbance(observer.estimate)
        tau = nominal.limits.saturate(nmpc.solve(x, g.psi_des_rad, g.u_des_mps).tau)
        for j in range(rate_hz):
            t = k + j / rate_hz
            truth = DriftConfig.apply(nominal, 1.0, 1.3 if t >= STEP_T_S else 1.0)
            u_c, v_c = dist.current_body(t, x)
            speed, from_rad = dist.wind(t)
            # (in calm air an anemometer on a moving hull reads the own motion)
            aws, awa = apparent_wind(speed, from_rad, x[2], x[3], x[4])
            rows["t"].append(t)
            rows["states"].append(x + rng.normal(size=6) * std)
            rows["inputs"].append(tau)
            rows["sensors"].append(np.array([x[3] - u_c, x[4] - v_c, aws, awa]) + rng.normal(size=4) * sensor_std)
            rows["true"].append(x.copy())
            rows["current"].append(dist.current_ned(t))
            x = vessel_step(truth, x, tau, 1.0 / rate_hz, d=dist.tau_d, nu_current=dist.current_body, t0=t)
        observer.update(x[3:], tau, 1.0)
    out = {k: np.array(v) for k, v in rows.items()}
    out["states"][:, 2] = wrap_angle(out["states"][:, 2])
    out["sensors"][:, 2] = np.maximum(out["sensors"][:, 2], 0.0)
    out["sensors"][:, 3] = wrap_angle(out["sensors"][:, 3])
    return out


def window(data: dict[str, np.ndarray], i0: int, i1: int, sensors: bool) -> TelemetryWindow:
    s = data["sensors"][i0:i1] if sensors else np.full((i1 - i0, 4), np.nan)
    w = TelemetryWindow(data["t"][i0:i1], data["states"][i0:i1], data["inputs"][i0:i1], sensors=s)
    return decimate(w, 5.0)


def relative_velocities(data: dict[str, np.ndarray], i0: int, i1: int) -> np.ndarray:
    x, c = data["true"][i0:i1], data["current"][i0:i1]
    u_c, v_c = current_body((c[:, 0], c[:, 1]), x[:, 2], np.sin, np.cos)
    return np.stack([x[:, 3] - u_c, x[:, 4] - v_c, x[:, 5]], axis=1)


def floor_m(preset: str, seed: int, data: dict[str, np.ndarray], rate_hz: int = 10) -> float:
    """The true hull replayed 30 s from the true state in the exact wind, current and mean wave
    drift (no first-order wave force): the mean end-position error."""
    dist = Disturbance(DisturbanceConfig.preset(preset), seed)
    truth = DriftConfig.apply(VesselParams.telemetron(), 1.0, 1.3)

    def mean_forces(t: float, x: np.ndarray) -> tuple[float, float, float]:
        speed, from_rad = dist.wind(t)
        wind = wind_force_body(dist.config.wind, speed, from_rad, x) if speed > 0.0 else (0.0, 0.0, 0.0)
        hs = dist.significant_wave_height_m(t)
        drift = wave_drift_force_body(dist.config.waves, hs, dist.waves_from_rad, x[2]) if hs > 0.0 else (0, 0, 0)
        return wind[0] + drift[0], wind[1] + drift[1], wind[2] + drift[2]

    errors = []
    n = 30 * rate_hz
    for s in range(int(2 * STEP_T_S * rate_hz), len(data["t"]) - n - 1, 10 * rate_hz):
        x = data["true"][s].copy()
        for k in range(n):
            t = float(data["t"][s + k])
            x = vessel_step(
                truth, x, data["inputs"][s + k], 1.0 / rate_hz, d=mean_forces, nu_current=dist.current_body, t0=t
            )
        errors.append(math.dist(x[:2], data["true"][s + n, :2]))
    return float(np.mean(errors))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["off", "light", "heavy"])
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--duration", type=float, default=STEP_T_S + 600.0)
    args = ap.parse_args()
    nmpc = NMPC(NMPCConfig())
    truth = DriftConfig.apply(VesselParams.telemetron(), 1.0, 1.3)
    single, accumulated, floors = [], [], []
    drifts: list[tuple[str, np.ndarray, np.ndarray]] = []
    for preset in args.presets:
        data = sail(preset, args.seed, args.duration, nmpc)
        for sensors in (True, False):
            for i0, i1 in ((1200, 4200), (3600, 6600)):  # 300 s windows after the step
                nu_r = relative_velocities(data, i0, i1)
                w = window(data, i0, i1, sensors)
                cells = []
                for est in (LeastSquaresEstimator(), SeaEstimator()):
                    started = time.perf_counter()
                    e = est.update(w)
                    f = damping_force_error(e.params, truth, nu_r)
                    cells.append((f, time.perf_counter() - started))
                single.append((preset, sensors, (i0 / 10, i1 / 10), cells))
            posterior, e = None, None
            for t_end in np.arange(STEP_T_S + 60.0, args.duration + 1e-6, 60.0):
                i1 = int(t_end * 10)
                i0 = max(i1 - 3000, int(STEP_T_S * 10))
                e = SeaEstimator(posterior=posterior).update(window(data, i0, i1, sensors))
                posterior = e.posterior
            assert e is not None
            n = len(data["t"])
            f = damping_force_error(e.params, truth, relative_velocities(data, n - 1200, n))
            c_err = math.dist(e.environment.current_ne_mps, data["current"][-1])
            accumulated.append((preset, sensors, f, c_err, e.environment.wind_coefficients.vector()))
            if sensors and preset != "off":
                h = np.asarray(e.environment.wave_drift)
                drifts.append((preset, np.hypot(h[0::2], h[1::2]), true_drift(preset)))
        floors.append((preset, floor_m(preset, args.seed, data)))
        print(f"{preset}: done", flush=True)
    print("\n1. Single 300 s windows (no posterior): damping-force error surge / sway / yaw [%]\n")
    print("| preset | log + anemometer | window [s] | least squares | joint (at_sea) | time LS / joint [s] |")
    print("|---|---|---|---|---|---|")
    for preset, sensors, span, cells in single:
        (f_ls, t_ls), (f_j, t_j) = cells
        fmt = lambda f: " / ".join(f"{100 * v:.1f}" for v in f)  # noqa: E731
        print(
            f"| {preset} | {'yes' if sensors else 'no'} | {span[0]:.0f}-{span[1]:.0f} | {fmt(f_ls)} | {fmt(f_j)} "
            f"| {t_ls:.2f} / {t_j:.2f} |"
        )
    print("\n2. Accumulated: the joint estimator over 60 s windows from its posterior, 600 s after the step\n")
    print(
        "| preset | log + anemometer | surge / sway / yaw [%] | current error [m/s] "
        "| c_x, c_y, c_n (truth 0.7, 0.8, 0.1) |"
    )
    print("|---|---|---|---|---|")
    for preset, sensors, f, c_err, coef in accumulated:
        print(
            f"| {preset} | {'yes' if sensors else 'no'} | {' / '.join(f'{100 * v:.1f}' for v in f)} | {c_err:.3f} "
            f"| {', '.join(f'{v:.2f}' for v in coef)} |"
        )
    print("\n3. The 30 s replay floor: the true hull from the true state, exact wind, current and mean drift\n")
    print("| preset | mean end-position error [m] |")
    print("|---|---|")
    for preset, f in floors:
        print(f"| {preset} | {f:.1f} |")
    print("\n4. The mean wave drift (accumulated joint estimate, log and anemometer) and the first-order waves\n")
    print("| preset | drift amplitude X / Y [N], N [N m]: estimate | truth | first-order rms X / Y [N], N [N m] |")
    print("|---|---|---|---|")
    yaw_damping = truth.to_dict()["d_l_r"] * 0.08 + truth.to_dict()["d_c_r"] * 0.08**3
    for preset, est, true in drifts:
        first = "; ".join(
            f"{name} {' / '.join(f'{v:.0f}' for v in first_order_rms(preset, args.seed, rel))}"
            for name, rel in (("quartering", math.pi / 4), ("beam", math.pi / 2))
        )
        print(
            f"| {preset} | {' / '.join(f'{v:.0f}' for v in est)} | {' / '.join(f'{v:.0f}' for v in true)} | {first} |"
        )
    print(f"\n(the yaw damping's moment at 0.08 rad/s: {yaw_damping:.0f} N m)")
    return 0


def true_drift(preset: str) -> np.ndarray:
    """The truth's mean drift amplitudes a_x, a_y (N), a_n (N m) at the preset's mean wave height."""
    cfg = DisturbanceConfig.preset(preset).waves
    # the drift from dead ahead (surge), abeam (sway) and 45 degrees off the bow (yaw)
    gammas = (0.0, math.pi / 2, math.pi / 4)
    return -np.array([wave_drift_force_body(cfg, cfg.hs_m, 0.0, -g)[axis] for axis, g in enumerate(gammas)])


def first_order_rms(preset: str, seed: int, relative_rad: float, speed_mps: float = 3.0) -> np.ndarray:
    """The rms of the first-order wave force [X, Y, N] (the simulator's wave force less its mean
    drift) over 600 s on a straight course at ``relative_rad`` off the waves' direction."""
    dist = Disturbance(DisturbanceConfig.preset(preset), seed)
    psi = dist.waves_from_rad - relative_rad
    rows = []
    for t in np.arange(0.0, 600.0, 0.1):
        x = np.array([speed_mps * t * math.cos(psi), speed_mps * t * math.sin(psi), psi, speed_mps, 0.0, 0.0])
        mean = wave_drift_force_body(dist.config.waves, dist.significant_wave_height_m(t), dist.waves_from_rad, psi)
        rows.append(np.subtract(dist.wave_force_body(t, x), mean))
    return np.sqrt(np.mean(np.square(rows), axis=0))


if __name__ == "__main__":
    raise SystemExit(main())
