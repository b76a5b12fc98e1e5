"""clients.simulated_vessel: the sample layout and rate, inputs held over a control step, the
measurement noise (seeded, of TelemetryNoise's standard deviations), the fouling of the hull, and
run_vessel / LatLonClient / RecordingClient posting through the real GatewayClient to a stand-in
of the service's HTTP on loopback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clients.gateway import GatewayClient
from clients.simulated_vessel import (
    SAMPLE_FIELDS,
    FoulingSchedule,
    LatLonClient,
    RecordingClient,
    SimulatedVessel,
    SimulatedVesselConfig,
    default_route,
    run_vessel,
    samples_to_arrays,
)
from tests.clients.http_stub import Reply, Request, StubServer
from twin_core.geodesy import Origin, geodetic_to_ned
from twin_core.nmpc import NMPCWeights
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
    assert all(list(s) == list(SAMPLE_FIELDS) for s in samples)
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
    with StubServer(service) as server, GatewayClient(server.url, "gw") as client:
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
    with StubServer(ok) as server, GatewayClient(server.url) as client:
        gateway = LatLonClient(client, origin)
        assert gateway.post_telemetry("v-6", samples)["accepted"] == 4
        assert gateway.batch_size == client.batch_size  # the rest passes through
        gateway.post_telemetry("v-6", [])
    sent = server.requests[0].body["samples"]
    assert len(server.requests) == 1  # no samples, no request (the client sends none either)
    assert [list(s) for s in sent] == [["t", "psi", "u", "v", "r", "tau_u", "tau_r", "lat", "lon"]] * 4
    x, y = geodetic_to_ned([s["lat"] for s in sent], [s["lon"] for s in sent], Origin(*origin))
    assert np.allclose(x, [s["x"] for s in samples], atol=1e-6) and np.allclose(y, [s["y"] for s in samples], atol=1e-6)
    assert [s["psi"] for s in sent] == [s["psi"] for s in samples]
