"""clients.simulated_vessel: the sample layout and rate, inputs held over a control step, the
measurement noise (seeded, of TelemetryNoise's standard deviations), the optional sensors (the
speed log and the anemometer: calm-water identities, by hand in wind and current, their noise,
withheld when configured), the fouling of the hull, and run_vessel / LatLonClient /
RecordingClient posting through the real ServiceClient to a stand-in of the service's HTTP on
loopback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clients.service_client import ServiceClient
from clients.simulated_vessel import (
    SAMPLE_FIELDS,
    FoulingSchedule,
    LatLonClient,
    RecordingClient,
    SensorNoise,
    SimulatedVessel,
    SimulatedVesselConfig,
    default_route,
    run_vessel,
    samples_to_arrays,
    samples_to_sensors,
)
from tests.clients.http_stub import Reply, Request, StubServer
from twin_core.environment import true_wind
from twin_core.geodesy import Origin, geodetic_to_ned
from twin_core.nmpc import NMPCWeights
from twin_core.telemetry import SAMPLE_COLUMNS, SENSOR_FIELDS, TelemetryWindow
from twin_core.vessel import VesselParams


def sail(config: SimulatedVesselConfig, steps: int) -> tuple[SimulatedVessel, list[dict[str, float]]]:
    vessel = SimulatedVessel(config)
    out: list[dict[str, float]] = []
    for _ in range(steps):
        out += vessel.step()
    return vessel, out


def test_sample_layout_rate_and_held_inputs():
    vessel, samples = sail(SimulatedVesselConfig(seed=1, rate_hz=10.0, disturbances="off", noise=False), 3)
    assert len(samples) == 30 and vessel.t_s == 3.0
    # the default: a two-axis log, an anemometer (the sample has no flag: its heading is measured)
    assert all(list(s) == [c for c in SAMPLE_COLUMNS if c != "heading_from_cog"] for s in samples)
    assert SAMPLE_FIELDS == ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")
    assert [s["t"] for s in samples] == [round(0.1 * k, 6) for k in range(30)]
    for step in range(3):  # the inputs of a control step are held over its samples
        block = samples[10 * step : 10 * step + 10]
        assert len({(s["tau_u"], s["tau_r"]) for s in block}) == 1
    limits = vessel.nominal.limits
    assert all(limits.tau_u_min_n <= s["tau_u"] <= limits.tau_u_max_n for s in samples)
    assert all(abs(s["tau_r"]) <= limits.tau_r_max_nm for s in samples)
    # it starts on the route's first waypoint, heading along the first leg at its speed
    (x0, y0), (x1, y1) = vessel.route.leg(0)
    first = samples[0]
    assert (first["x"], first["y"], first["u"], first["v"], first["r"]) == (x0, y0, vessel.route.speeds[0], 0.0, 0.0)
    assert first["psi"] == pytest.approx(math.atan2(y1 - y0, x1 - x0))
    t, states, inputs = samples_to_arrays(samples)
    assert t.shape == (30,) and states.shape == (30, 6) and inputs.shape == (30, 2)
    assert states[5, 3] == samples[5]["u"] and inputs[5, 1] == samples[5]["tau_r"]


def test_noise_has_the_telemetry_standard_deviations_and_is_seeded():
    config = dict(seed=4, rate_hz=100.0, disturbances="light")
    _v, clean = sail(SimulatedVesselConfig(**config, noise=False), 10)
    _v, noisy = sail(SimulatedVesselConfig(**config, noise=True), 10)
    _v, again = sail(SimulatedVesselConfig(**config, noise=True), 10)
    assert noisy == again  # the same seed, the same samples, bit for bit
    # the noise does not reach the vessel: the clean samples are its true states, the inputs the same
    assert [(s["tau_u"], s["tau_r"]) for s in noisy] == [(s["tau_u"], s["tau_r"]) for s in clean]
    n = len(clean)
    assert n == 1000
    expected = {"x": 0.3, "y": 0.3, "psi": math.radians(0.2), "u": 0.02, "v": 0.02, "r": math.radians(0.1)}
    for key, std in expected.items():
        e = np.array([a[key] - b[key] for a, b in zip(noisy, clean, strict=True)])
        if key == "psi":
            e = np.angle(np.exp(1j * e))
        # 1000 draws: the sample standard deviation within 10 % (about 4.5 of its own sigmas)
        assert np.std(e) == pytest.approx(std, rel=0.1), key
        assert abs(np.mean(e)) < 0.15 * std, key
    _v, other = sail(SimulatedVesselConfig(seed=5, rate_hz=100.0, disturbances="light", noise=True), 1)
    assert other[0]["x"] != noisy[0]["x"]


def test_recent_velocities_are_the_true_ones():
    vessel, samples = sail(SimulatedVesselConfig(seed=2, rate_hz=5.0, noise=False), 4)
    assert [tuple(nu) for nu in vessel.recent_nu] == [(s["u"], s["v"], s["r"]) for s in samples]
    assert vessel.recent_nu.maxlen == 600  # 2 min at 5 Hz


def test_fouling_schedule_and_the_true_hull():
    f = FoulingSchedule(rate_per_hour=0.3, steps=((120.0, 0.3),))
    assert f.factor(0.0) == 1.0 and f.factor(-60.0) == 1.0
    assert f.factor(119.0) == pytest.approx(1.0 + 0.3 * 119.0 / 3600.0)
    assert f.factor(120.0) == pytest.approx(1.31) and f.factor(1800.0) == pytest.approx(1.45)
    vessel = SimulatedVessel(SimulatedVesselConfig(fouling=FoulingSchedule(rate_per_hour=0.3)))
    nominal, fouled = vessel.nominal.to_vector(), vessel.true_params(1800.0).to_vector()
    assert np.array_equal(fouled[:5], nominal[:5])  # masses unchanged
    assert np.allclose(fouled[5:], 1.15 * nominal[5:])  # every damping entry x 1.15
    assert np.array_equal(vessel.true_params().to_vector(), nominal)  # t_s = 0: the clean hull
    with pytest.raises(ValueError, match="rate_per_hour"):
        FoulingSchedule(rate_per_hour=-0.1)
    with pytest.raises(ValueError, match="increment > -1"):
        FoulingSchedule(steps=((10.0, -1.0),))


def test_config_refusals():
    with pytest.raises(ValueError, match=r"rate_hz must be in \[1, 100\]"):
        SimulatedVesselConfig(rate_hz=0.5)
    with pytest.raises(ValueError, match="whole number of samples"):
        SimulatedVesselConfig(rate_hz=3.0, control_dt_s=0.5)
    with pytest.raises(ValueError, match="send_latlon needs an origin"):
        SimulatedVesselConfig(send_latlon=True)


def test_default_route_closed_and_per_seed():
    a, b = default_route(0), default_route(1)
    assert a.waypoints[0] == a.waypoints[-1] and len(a.waypoints) == 6 and a.speeds == (3.0, 6.0, 4.0, 7.0, 5.0)
    legs = [math.dist(p, q) for p, q in zip(a.waypoints, a.waypoints[1:], strict=False)]
    scale = legs[0] / 450.0  # the first leg of the unscaled loop is 450 m
    assert 0.9 <= scale <= 1.1
    assert legs[1] == pytest.approx(300.0 * scale) and legs[3] == pytest.approx(math.hypot(150.0, 130.0) * scale)
    assert a.waypoints != b.waypoints and default_route(0).waypoints == a.waypoints


class TwinService:
    """Telemetry acknowledged; the twin at revision 5 (damping x 1.2) once, then 304; its weights."""

    def __init__(self) -> None:
        vector = VesselParams.telemetron().to_vector()
        vector[5:] *= 1.2
        self.params = VesselParams.from_vector(vector)

    def __call__(self, request: Request) -> Reply:
        if request.path.endswith("/telemetry"):
            batch = request.body["samples"]
            return Reply(202, {"accepted": len(batch), "duplicates": 0, "last_t": batch[-1]["t"]})
        if request.path.endswith("/twin"):
            if request.headers.get("if-none-match") == '"5"':
                return Reply(304)
            return Reply(200, {"revision": 5, "params": self.params.to_grouped()})
        if request.path.endswith("/weights"):
            w = NMPCWeights.baseline()
            return Reply(200, {"revision": 5, "Q": [2 * q for q in w.Q], "R": list(w.R), "W": list(w.W)})
        return Reply(404, {"detail": "Not Found"})


def test_run_vessel_posts_each_second_and_follows_the_twin():
    service = TwinService()
    polled: list[object] = []
    with StubServer(service) as server, ServiceClient(server.url, "gw") as client:
        recorder = RecordingClient(client)
        vessel = SimulatedVessel(SimulatedVesselConfig(seed=3, rate_hz=10.0, disturbances="off"))
        report = run_vessel(recorder, "v-3", vessel, 5.0, twin_poll_s=2.0, on_poll=lambda _v, twin: polled.append(twin))
    assert server.paths() == [
        "POST /v1/vessels/v-3/telemetry",
        "POST /v1/vessels/v-3/telemetry",
        "GET /v1/vessels/v-3/twin",
        "GET /v1/vessels/v-3/weights",
        "POST /v1/vessels/v-3/telemetry",
        "POST /v1/vessels/v-3/telemetry",
        "GET /v1/vessels/v-3/twin",
        "POST /v1/vessels/v-3/telemetry",
    ]
    posted = [s for r in server.requests if r.path.endswith("/telemetry") for s in r.body["samples"]]
    assert [len(r.body["samples"]) for r in server.requests if r.path.endswith("/telemetry")] == [10] * 5
    assert posted == recorder.sent and len(posted) == 50
    assert "if-none-match" not in server.requests[2].headers and server.requests[6].headers["if-none-match"] == '"5"'
    assert (report.vessel_time_s, report.samples_sent, report.twin_updates_applied) == (5.0, 50, 1)
    assert polled[0] is not None and polled[1] is None  # the second poll: 304, nothing new
    assert vessel.nmpc.params == service.params  # the controller sails on the twin's model
    assert list(vessel.nmpc.weights.Q) == [2 * q for q in NMPCWeights.baseline().Q]  # and on its weights


def test_latlon_client_posts_lat_lon_about_the_origin():
    origin = (63.44, 10.4)
    _v, samples = sail(SimulatedVesselConfig(seed=6, rate_hz=2.0, noise=False, origin=origin), 2)
    ok = lambda r: Reply(202, {"accepted": len(r.body["samples"]), "duplicates": 0, "last_t": None})  # noqa: E731
    with StubServer(ok) as server, ServiceClient(server.url) as client:
        gateway = LatLonClient(client, origin)
        assert gateway.post_telemetry("v-6", samples)["accepted"] == 4
        assert gateway.batch_size == client.batch_size  # the rest passes through
        gateway.post_telemetry("v-6", [])
    sent = server.requests[0].body["samples"]
    assert len(server.requests) == 1  # no samples, no request (the client sends none either)
    assert [list(s) for s in sent] == [["t", "psi", "u", "v", "r", "tau_u", "tau_r", *SENSOR_FIELDS, "lat", "lon"]] * 4
    x, y = geodetic_to_ned([s["lat"] for s in sent], [s["lon"] for s in sent], Origin(*origin))
    assert np.allclose(x, [s["x"] for s in samples], atol=1e-6) and np.allclose(y, [s["y"] for s in samples], atol=1e-6)
    assert [s["psi"] for s in sent] == [s["psi"] for s in samples]


# --- the optional sensors -----------------------------------------------------------------------
def test_in_calm_water_the_log_reads_u_v_and_the_wind_is_the_vessel_s_own_motion():
    vessel, samples = sail(SimulatedVesselConfig(seed=1, rate_hz=10.0, disturbances="off", noise=False), 5)
    for s in samples:
        assert (s["u_w"], s["v_w"]) == (s["u"], s["v"])  # no current: through the water = over ground
        assert s["wind_speed_mps"] == pytest.approx(math.hypot(s["u"], s["v"]), abs=1e-12)
        # the air comes from where the hull is heading: angle atan2(v, u) off the bow
        assert s["wind_angle_rad"] == pytest.approx(math.atan2(s["v"], s["u"]), abs=1e-12)
    first = samples[0]  # at the first leg's speed, straight ahead: 3 m/s of head wind from the bow
    assert (first["wind_speed_mps"], first["wind_angle_rad"]) == (vessel.route.speeds[0], 0.0) == (3.0, 0.0)
    # sliding to port at 1 m/s while making 4 m/s ahead: 4.1231 m/s of air from 14.04 deg to port
    u_w, v_w, speed, angle = vessel.true_sensors(5.0, np.array([0.0, 0.0, 2.0, 4.0, -1.0, 0.1]))
    assert (u_w, v_w) == (4.0, -1.0)
    assert speed == pytest.approx(4.123106, abs=1e-6) and angle == pytest.approx(-0.244979, abs=1e-6)


def test_the_log_subtracts_the_current_and_the_anemometer_sees_the_wind_by_hand():
    vessel = SimulatedVessel(SimulatedVesselConfig(seed=2, disturbances="off", noise=False))
    vessel.disturbance.current_ned = lambda t: (0.5, 0.0)  # type: ignore[method-assign]  # 0.5 m/s flowing north
    vessel.disturbance.wind = lambda t: (10.0, math.pi / 2)  # type: ignore[method-assign]  # 10 m/s from the east
    # heading north at 5 m/s: the current from astern (u_w = 5 - 0.5); the air moves west at 10 m/s,
    # relative to the hull (-5, -10) in body axes: 11.1803 m/s from atan2(10, 5) = 63.43 deg to starboard
    u_w, v_w, speed, angle = vessel.true_sensors(0.0, np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0]))
    assert (u_w, v_w) == (4.5, 0.0)
    assert speed == pytest.approx(11.180340, abs=1e-6) and angle == pytest.approx(1.107149, abs=1e-6)
    # heading east at 5 m/s, 1 m/s to starboard: the current is on the port beam (v_c = -0.5, so
    # v_w = 1.5); the wind is dead ahead, 10 + 5 m/s, and the sway adds 1 m/s of air from starboard
    u_w, v_w, speed, angle = vessel.true_sensors(0.0, np.array([0.0, 0.0, math.pi / 2, 5.0, 1.0, 0.0]))
    assert u_w == pytest.approx(0.0 + 5.0, abs=1e-12) and v_w == pytest.approx(1.5, abs=1e-12)
    assert speed == pytest.approx(math.hypot(15.0, 1.0), abs=1e-12)  # 15.033296
    assert angle == pytest.approx(math.atan2(1.0, 15.0), abs=1e-12)  # 0.066568 rad to starboard
    # twin_core's true wind of that apparent wind is the 10 m/s from the east again
    assert true_wind(speed, angle, math.pi / 2, 5.0, 1.0) == pytest.approx((10.0, math.pi / 2), abs=1e-12)


def test_in_wind_and_current_the_sensors_are_the_true_relative_velocities():
    config = SimulatedVesselConfig(seed=3, rate_hz=10.0, disturbances="light", noise=False)
    _vessel, samples = sail(config, 3)
    replay = SimulatedVessel(config)  # the same seed: the same wind and current
    for s in samples:
        t, x = s["t"], np.array([s[k] for k in ("x", "y", "psi", "u", "v", "r")])
        vn, ve = replay.disturbance.current_ned(t)
        c, sn = math.cos(x[2]), math.sin(x[2])
        assert s["u_w"] == pytest.approx(x[3] - (c * vn + sn * ve), abs=1e-12)
        assert s["v_w"] == pytest.approx(x[4] - (-sn * vn + c * ve), abs=1e-12)
        assert true_wind(s["wind_speed_mps"], s["wind_angle_rad"], x[2], x[3], x[4]) == pytest.approx(
            replay.disturbance.wind(t), abs=1e-9
        )
    assert 0.15 < math.hypot(vn, ve) < 0.35 and abs(samples[0]["u_w"] - samples[0]["u"]) > 0.01  # light: ~0.25 m/s


def test_sensor_noise_has_its_standard_deviations_and_leaves_the_state_noise_as_it_was():
    config = dict(seed=4, rate_hz=100.0, disturbances="light")
    _v, clean = sail(SimulatedVesselConfig(**config, noise=False), 10)
    _v, noisy = sail(SimulatedVesselConfig(**config, noise=True), 10)
    _v, again = sail(SimulatedVesselConfig(**config, noise=True), 10)
    _v, bare = sail(SimulatedVesselConfig(**config, noise=True, sensors=()), 10)
    assert noisy == again  # seeded
    assert [{k: s[k] for k in SAMPLE_FIELDS} for s in noisy] == bare  # the states' noise is its own stream
    assert SensorNoise() == SensorNoise(0.03, 0.2, math.radians(2.0))
    expected = {"u_w": 0.03, "v_w": 0.03, "wind_speed_mps": 0.2, "wind_angle_rad": math.radians(2.0)}
    for key, std in expected.items():
        e = np.array([a[key] - b[key] for a, b in zip(noisy, clean, strict=True)])
        if key == "wind_angle_rad":
            e = np.angle(np.exp(1j * e))
        assert np.std(e) == pytest.approx(std, rel=0.1), key  # 1000 draws, as for the states
        assert abs(np.mean(e)) < 0.15 * std, key
    # each sensor's noise is the same whichever others are fitted
    _v, log_only = sail(SimulatedVesselConfig(**config, noise=True, sensors=("log2",)), 1)
    assert [s["u_w"] for s in log_only] == [s["u_w"] for s in noisy[:100]]


@pytest.mark.parametrize(
    ("sensors", "fields"),
    [
        ((), ()),
        (("log",), ("u_w",)),
        (("log2",), ("u_w", "v_w")),
        (("anemometer",), ("wind_speed_mps", "wind_angle_rad")),
        (["anemometer", "log"], ("u_w", "wind_speed_mps", "wind_angle_rad")),
    ],
)
def test_sensors_are_withheld_when_not_fitted(sensors, fields):
    _v, samples = sail(SimulatedVesselConfig(seed=5, rate_hz=2.0, disturbances="light", sensors=sensors), 2)
    assert all(list(s) == [*SAMPLE_FIELDS, *fields] for s in samples)
    S = samples_to_sensors(samples)
    assert S.shape == (4, 4)
    for j, name in enumerate(SENSOR_FIELDS):
        assert np.isfinite(S[:, j]).all() == (name in fields) and (name in fields or np.isnan(S[:, j]).all())


def test_samples_to_sensors_and_the_window_a_benchmark_builds():
    _v, samples = sail(SimulatedVesselConfig(seed=6, rate_hz=5.0, disturbances="light"), 2)
    samples[3] = {k: v for k, v in samples[3].items() if k not in SENSOR_FIELDS}  # one without sensors
    t, X, U = samples_to_arrays(samples)
    S = samples_to_sensors(samples)
    assert S.shape == (10, 4) and S[0].tolist() == [samples[0][k] for k in SENSOR_FIELDS]
    assert np.isnan(S[3]).all() and np.isfinite(np.delete(S, 3, axis=0)).all()
    window = TelemetryWindow(t, X, U, sensors=S)
    assert window.sensor("v_w")[1] == samples[1]["v_w"] and not window.has_log
    assert samples_to_sensors([]).shape == (0, 4)


def test_sensor_config_refusals():
    with pytest.raises(ValueError, match=r"sensors: unknown \['sonar'\]; the sensors are log, log2, anemometer"):
        SimulatedVesselConfig(sensors=("log2", "sonar"))
    with pytest.raises(ValueError, match=r"'log' \(u_w\) or 'log2' \(u_w and v_w\), not both"):
        SimulatedVesselConfig(sensors=("log", "log2"))


def test_gateway_sim_sensors_option_and_fleet_configs():
    import argparse

    from clients.cli import register_gateway_sim
    from clients.fleet import fleet_configs

    sub = argparse.ArgumentParser().add_subparsers()
    register_gateway_sim(sub)
    parser = sub.choices["gateway-sim"]
    assert parser.parse_args([]).sensors == ("log2", "anemometer")
    assert parser.parse_args(["--sensors", "none"]).sensors == ()
    assert parser.parse_args(["--sensors", "log, anemometer"]).sensors == ("log", "anemometer")
    for bad in ("sonar", "log,log2"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--sensors", bad])
    configs = fleet_configs(2, 0.3, 10.0, "off", 7, sensors=("log",))
    assert [c.sensors for c in configs] == [("log",), ("log",)] and [c.seed for c in configs] == [7, 8]
    assert fleet_configs(1, 0.3, 10.0, "off", 7)[0].sensors == ("log2", "anemometer")
