"""The environment of GET twin and the what-if router in process: the environment's documented
shape; POST .../simulate against twin_core.whatif.simulate run directly (to the last digit), from
the latest sample, with a wind per input, from lat/lon with lat/lon out; states by hand (steady
runs in calm water, in a current, in a wind); every refusal naming its field; who may ask."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import pytest

from service.api.schemas.twin import EnvironmentOut
from tests.service.conftest import STORES, Api, refused, samples
from twin_core.environment import Environment, WindCoefficients
from twin_core.geodesy import Origin, geodetic_to_ned
from twin_core.whatif import simulate

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)

M_PER_DEG_LAT = 110_574.3
CALM = {
    "current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0},
    "wind": None,
    "wind_coefficients": {
        "c_x": 0.7,
        "c_y": 0.8,
        "c_n": 0.1,
        "frontal_area_m2": 4.0,
        "lateral_area_m2": 12.0,
        "length_m": 8.45,
    },
    "bias_force": [0.0, 0.0, 0.0],
    "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
}
#: an environment with every part set (what the twin will estimate at sea)
AT_SEA = Environment(
    current_ne_mps=(0.3, -0.2),
    current_std_mps=0.05,
    wind_speed_mps=8.0,
    wind_from_rad=2.5,
    wind_coefficients=WindCoefficients(c_x=0.6, c_y=0.9, c_n=0.12),
    bias_force=(40.0, -25.0, 10.0),
    wave_drift=(-30.0, 12.0, 45.0, -60.0, 8.0, -20.0),
)
REST = {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 0.0, "v": 0.0, "r": 0.0}
#: the Telemetron's surge damping at 5 m/s through the water: d_l_u u + d_q_u u |u| = 50 * 5 + 135 * 25
STEADY_5_MPS_N = 3625.0
#: its wind force at rest in a 10 m/s head wind: c_x rho_air A_F / 2 V^2 = 0.7 * 1.225 * 4 / 2 * 100
HEAD_WIND_10_MPS_N = 171.5


def with_environment(api: Api, vessel_id: str, environment: Environment) -> int:
    """Store the next revision of the vessel with ``environment`` (as the twin's pass would) and
    make it the directory's latest; its number."""
    svc = api.services
    body = {**svc.store.revisions.latest(vessel_id).body, "environment": environment.to_dict()}
    stored = svc.store.revisions.add(vessel_id, body, None)
    assert stored is not None
    svc.directory.set_twin(vessel_id, svc.store.revisions.latest(vessel_id))
    return stored[0]


def post(api: Api, vessel_id: str, body: dict[str, Any], token: str | None = None, status: int = 200) -> Any:
    r = api.post(f"/v1/vessels/{vessel_id}/simulate", body, **({} if token is None else {"token": token}))
    assert r.status_code == status, r.text
    return r.json()


def direct(api: Api, vessel_id: str, state: list[float], inputs: list, dt: float, **over: Any) -> Any:
    """twin_core.whatif.simulate with the latest revision's model and environment (``over``: the
    environment's fields replaced; ``winds``: per input)."""
    twin = api.services.directory.twin(vessel_id).twin
    winds = over.pop("winds", None)
    env = dataclasses.replace(twin.environment, **over)
    return simulate(twin.params, env, np.array(state), np.array(inputs, float), dt, winds)


# --- GET twin's environment ------------------------------------------------------------------------
def test_the_twin_serves_its_environment_calm_water_until_it_has_estimated_one(api: Api):
    api.register("env")
    twin = api.get("/v1/vessels/env/twin").json()
    assert twin["environment"] == CALM
    EnvironmentOut.model_validate(twin["environment"])
    revision = with_environment(api, "env", AT_SEA)
    twin = api.get("/v1/vessels/env/twin").json()
    assert twin["revision"] == revision and twin["environment"] == {
        "current": {"north_mps": 0.3, "east_mps": -0.2, "std_mps": 0.05},
        "wind": {"speed_mps": 8.0, "from_rad": 2.5},
        "wind_coefficients": {**CALM["wind_coefficients"], "c_x": 0.6, "c_y": 0.9, "c_n": 0.12},
        "bias_force": [40.0, -25.0, 10.0],
        "wave_drift": [-30.0, 12.0, 45.0, -60.0, 8.0, -20.0],
    }
    history = api.get("/v1/vessels/env/twin/history").json()["items"]
    assert [h["environment"] for h in history] == [CALM, twin["environment"]]


def test_the_environment_is_documented_in_the_openapi_document(api: Api):
    doc = api.get("/openapi.json").json()
    schemas = doc["components"]["schemas"]
    assert schemas["TwinOut"]["properties"]["environment"]["$ref"].endswith("/EnvironmentOut")
    assert set(schemas["EnvironmentOut"]["required"]) == {
        "current",
        "wind",
        "wind_coefficients",
        "bias_force",
        "wave_drift",
    }
    assert "TO" in schemas["CurrentOut"]["description"] and "FROM" in schemas["WindOut"]["description"]
    assert "clockwise from north" in schemas["WindOut"]["properties"]["from_rad"]["description"]
    assert "body-frame" in schemas["EnvironmentOut"]["properties"]["bias_force"]["description"]
    assert "cos 2psi" in schemas["EnvironmentOut"]["properties"]["wave_drift"]["description"]
    op = doc["paths"]["/v1/vessels/{vessel_id}/simulate"]["post"]
    assert op["security"] == [{"bearer": []}] and "200" in op["responses"] and "409" in op["responses"]


def test_a_stored_revision_without_an_environment_shows_calm_water(api: Api):
    api.register("old")
    body = {k: v for k, v in api.services.store.revisions.latest("old").body.items() if k != "environment"}
    body["params"] = {**body["params"], "m11": -1.0}  # no valid twin: shown as stored
    api.services.store.revisions.add("old", body, None)
    api.services.directory.set_twin("old", api.services.store.revisions.latest("old"))
    assert api.get("/v1/vessels/old/twin").json()["environment"] == CALM
    r = refused(api.post("/v1/vessels/old/simulate", {"state": REST, "inputs": [[0, 0]]}), 409, "twin")
    assert "m11 must be positive" in r["message"]


def test_a_replay_that_does_not_stay_finite_is_refused_naming_the_twin(api: Api):
    api.register("blows", params={"m22": 1.0})  # 1 kg in sway against 2000 N s2/m2 of damping
    body = {"state": {**REST, "u": 5.0, "v": 15.0}, "inputs": [[0.0, 0.0]] * 20}
    r = refused(api.post("/v1/vessels/blows/simulate", body), 409, "twin")
    assert "does not stay finite" in r["message"]


# --- the replay against twin_core ------------------------------------------------------------------
def test_the_replay_is_twin_core_s_with_the_twin_s_model_and_environment(api: Api):
    api.register("w")
    revision = with_environment(api, "w", AT_SEA)
    state = {"x": 10.0, "y": -5.0, "psi": 0.4, "u": 3.0, "v": 0.2, "r": 0.01}
    inputs = [[5000.0, 300.0], [20000.0, -5000.0], [-1000.0, 0.0]]  # the second beyond the limits
    out = post(api, "w", {"state": state, "inputs": inputs, "dt": 0.7})
    want = direct(api, "w", list(state.values()), inputs, 0.7)
    assert out["revision"] == revision and out["vessel_id"] == "w" and out["dt_s"] == 0.7
    assert out["sample_t"] is None and out["geodetic"] is None and out["winds"] is None
    assert out["t"] == want.t_s.tolist() and out["states"] == want.states.tolist()  # to the last digit
    assert len(out["states"]) == len(inputs) + 1 and out["states"][0] == list(state.values())
    assert out["environment"] == AT_SEA.to_dict()  # the twin's, held
    # a wind and a current in the twin's place
    given = {"wind": {"speed_mps": 12.0, "from_rad": -1.0}, "current": {"north_mps": -0.5, "east_mps": 0.25}}
    out = post(api, "w", {"state": state, "inputs": inputs, **given})
    want = direct(
        api, "w", list(state.values()), inputs, 1.0, wind_speed_mps=12.0, wind_from_rad=-1.0,
        current_ne_mps=(-0.5, 0.25), current_std_mps=0.0,
    )  # fmt: skip
    assert out["states"] == want.states.tolist() and out["environment"] == want.environment.to_dict()
    assert out["environment"]["current"] == {"north_mps": -0.5, "east_mps": 0.25, "std_mps": 0.0}


def test_a_wind_per_input(api: Api):
    api.register("gusts")
    with_environment(api, "gusts", AT_SEA)
    winds = [[0.0, 0.0], [10.0, 0.0], [20.0, math.pi / 2], [5.0, -3.0]]
    body = {
        "state": {**REST, "u": 2.0},
        "inputs": [[2000.0, 0.0]] * 4,
        "wind": [{"speed_mps": s, "from_rad": f} for s, f in winds],
    }
    out = post(api, "gusts", body)
    want = direct(api, "gusts", [0, 0, 0, 2.0, 0, 0], body["inputs"], 1.0, winds=np.array(winds))
    assert out["states"] == want.states.tolist()
    assert out["winds"] == body["wind"]
    assert out["environment"]["wind"] == {"speed_mps": 0.0, "from_rad": 0.0}  # the first row's
    held = post(api, "gusts", {**body, "wind": body["wind"][1]})  # 10 m/s from north throughout
    assert held["states"] != out["states"] and held["winds"] is None


def test_the_default_state_is_the_latest_sample(api: Api):
    gw = api.register("s")
    refused(api.post("/v1/vessels/s/simulate", {"inputs": [[0.0, 0.0]]}), 409, "state")
    api.telemetry("s", samples(50), token=gw)  # the last at t = 4.9: x = 24.5 m, 5 m/s north
    out = post(api, "s", {"inputs": [[STEADY_5_MPS_N, 0.0]] * 4}, token=gw)
    assert out["sample_t"] == 4.9 and out["states"][0] == [24.5, 0.0, 0.0, 5.0, 0.0, 0.0]
    want = direct(api, "s", [24.5, 0.0, 0.0, 5.0, 0.0, 0.0], [[STEADY_5_MPS_N, 0.0]] * 4, 1.0)
    assert out["states"] == want.states.tolist()
    assert [s[0] for s in out["states"]] == pytest.approx([24.5, 29.5, 34.5, 39.5, 44.5], abs=1e-9)


def test_a_lat_lon_state_and_lat_lon_out_for_a_vessel_with_an_origin(api: Api):
    origin = {"lat": 63.44, "lon": 10.38}
    api.register("geo", origin=origin)
    lat, lon = 63.44 + 200.0 / 111_400.0, 10.381
    x, y = (float(c) for c in geodetic_to_ned(lat, lon, Origin(63.44, 10.38)))
    motion = {"psi": 1.0, "u": 4.0, "v": 0.0, "r": 0.0}
    inputs = [[3000.0, 100.0]] * 5
    out = post(api, "geo", {"state": {"lat": lat, "lon": lon, **motion}, "inputs": inputs})
    assert out["states"][0][:2] == [x, y]
    assert out["states"] == post(api, "geo", {"state": {"x": x, "y": y, **motion}, "inputs": inputs})["states"]
    assert len(out["geodetic"]) == 6 and out["geodetic"][0] == pytest.approx([lat, lon], abs=1e-9)
    # 5 s at about 4 m/s on a heading of 1 rad: north-east, some 20 m
    moved_n = (out["geodetic"][-1][0] - lat) * 111_400.0
    assert 5.0 < moved_n < 20.0 and out["geodetic"][-1][1] > lon


# --- by hand ----------------------------------------------------------------------------------------
def _hand_states(api: Api, vessel_id: str, **body: Any) -> np.ndarray:
    return np.array(post(api, vessel_id, body)["states"])


def test_states_by_hand_in_calm_water_in_a_current_and_in_a_wind(api: Api):
    api.register("h")
    # at rest in calm water with no input: at rest, exactly
    assert post(api, "h", {"state": REST, "inputs": [[0.0, 0.0]] * 10})["states"] == [[0.0] * 6] * 11
    # 3625 N holds 5 m/s through the water: 5 m/s over ground in calm water ...
    steady = _hand_states(api, "h", state={**REST, "u": 5.0}, inputs=[[STEADY_5_MPS_N, 0.0]] * 10)
    np.testing.assert_allclose(steady, [[5.0 * k, 0, 0, 5.0, 0, 0] for k in range(11)], atol=1e-9)
    # ... 6 m/s over ground with 1 m/s of current toward north (the damping sees the water's 5)
    with_current = _hand_states(
        api, "h", state={**REST, "u": 6.0}, inputs=[[STEADY_5_MPS_N, 0.0]] * 10,
        current={"north_mps": 1.0, "east_mps": 0.0},
    )  # fmt: skip
    np.testing.assert_allclose(with_current, [[6.0 * k, 0, 0, 6.0, 0, 0] for k in range(11)], atol=1e-9)
    # ... and set 0.5 m/s east by a current toward east (sway over ground = the current's)
    set_east = _hand_states(
        api, "h", state={**REST, "u": 5.0, "v": 0.5}, inputs=[[STEADY_5_MPS_N, 0.0]] * 10,
        current={"north_mps": 0.0, "east_mps": 0.5},
    )  # fmt: skip
    np.testing.assert_allclose(set_east, [[5.0 * k, 0.5 * k, 0, 5.0, 0.5, 0] for k in range(11)], atol=1e-9)


def test_from_rest_in_a_current_the_hull_takes_up_the_current_s_velocity(api: Api):
    """The damping acts on the velocity through the water: from rest over ground the hull
    accelerates toward the current's velocity, never past it. Through the water it moves at
    w = 1 - u (m/s, astern) with m11 dw/dt = -(d_l_u w + d_q_u w^2): w(t) = a / ((a + b) e^(a t) - b)
    from w(0) = 1, with a = d_l_u / m11 and b = d_q_u / m11."""
    api.register("drift")
    s = _hand_states(api, "drift", state=REST, inputs=[[0.0, 0.0]] * 600, current={"north_mps": 1.0, "east_mps": 0.0})
    a, b = 50.0 / 3980.0, 135.0 / 3980.0
    t = np.arange(601.0)
    np.testing.assert_allclose(s[:, 3], 1.0 - a / ((a + b) * np.exp(a * t) - b), atol=1e-8)
    u = s[:, 3]
    assert np.all(np.diff(u) > 0.0) and np.all(u < 1.0)
    assert u[1] == pytest.approx(0.0447, abs=1e-4) and u[-1] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(s[:, 0]) > 0.0)
    np.testing.assert_allclose(s[:, [1, 2, 4, 5]], 0.0, atol=1e-12)  # straight north, no turn


def test_a_wind_pushes_the_hull_downwind(api: Api):
    api.register("wind")
    head = {"speed_mps": 10.0, "from_rad": 0.0}  # from the north, on the bow
    # at rest, 171.5 N ahead just holds a 10 m/s head wind (the wind has no yaw moment on the bow)
    held = _hand_states(api, "wind", state=REST, inputs=[[HEAD_WIND_10_MPS_N, 0.0]] * 10, wind=head)
    np.testing.assert_allclose(held, 0.0, atol=1e-9)
    drifting = _hand_states(api, "wind", state=REST, inputs=[[0.0, 0.0]] * 10, wind=head)
    assert np.all(np.diff(drifting[:, 0]) < 0.0)  # pushed south
    assert drifting[1, 3] == pytest.approx(-HEAD_WIND_10_MPS_N / 3980.0, rel=0.05)  # a = X / m11, the first s
    abeam = _hand_states(api, "wind", state=REST, inputs=[[0.0, 0.0]] * 10, wind={"speed_mps": 10.0, "from_rad": 1.5})
    assert abeam[-1, 1] < -0.5  # from the east: pushed west


# --- refusals and access ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"inputs": []}, "inputs"),
        ({"inputs": [[0.0, 0.0]] * 601}, "inputs"),
        ({"inputs": [[0.0, 0.0, 0.0]]}, "inputs[0]"),
        ({"inputs": [[0.0, 0.0], [1.0]]}, "inputs[1]"),
        ({"inputs": [[0.0, "1"]]}, "inputs[0][1]"),
        ({"inputs": [[True, 0.0]]}, "inputs[0][0]"),
        ({"inputs": [[2.0e6, 0.0]]}, "inputs[0][0]"),
        ({"inputs": [[0.0, 0.0]], "dt": 0.01}, "dt"),
        ({"inputs": [[0.0, 0.0]], "dt": 5.5}, "dt"),
        ({"inputs": [[0.0, 0.0]], "wind": {"speed_mps": -1.0, "from_rad": 0.0}}, "wind.speed_mps"),
        ({"inputs": [[0.0, 0.0]], "wind": {"speed_mps": 1.0}}, "wind.from_rad"),
        ({"inputs": [[0.0, 0.0]], "wind": {"speed_mps": 1.0, "from_rad": 7.0}}, "wind.from_rad"),
        ({"inputs": [[0.0, 0.0]] * 2, "wind": [{"speed_mps": 1.0, "from_rad": 0.0}]}, "wind"),
        ({"inputs": [[0.0, 0.0]] * 2, "wind": [{"speed_mps": 1, "from_rad": 0}, {"speed_mps": -2, "from_rad": 0}]},
         "wind[1].speed_mps"),
        ({"inputs": [[0.0, 0.0]], "wind": 3.0}, "wind"),
        ({"inputs": [[0.0, 0.0]], "current": {"north_mps": 0.0}}, "current.east_mps"),
        ({"inputs": [[0.0, 0.0]], "current": {"north_mps": 11.0, "east_mps": 0.0}}, "current.north_mps"),
        ({"inputs": [[0.0, 0.0]], "state": {k: v for k, v in REST.items() if k != "psi"}}, "state.psi"),
        ({"inputs": [[0.0, 0.0]], "state": {**REST, "u": 31.0}}, "state.u"),
        ({"inputs": [[0.0, 0.0]], "state": {**REST, "q": 1.0}}, "state.q"),
        ({"inputs": [[0.0, 0.0]], "state": {k: v for k, v in REST.items() if k != "y"}}, "state.y"),
        ({"inputs": [[0.0, 0.0]], "state": {**REST, "lat": 63.0, "lon": 10.0}}, "state.lat"),
        ({"inputs": [[0.0, 0.0]], "state": {**{k: v for k, v in REST.items() if k not in "xy"}, "lat": 0.0}},
         "state.lon"),
        ({"inputs": [[0.0, 0.0]], "state": {**{k: v for k, v in REST.items() if k not in "xy"}, "lat": 0.0,
                                            "lon": 0.0}}, "state.lat"),  # no origin
        ({"inputs": [[0.0, 0.0]], "extra": 1}, "extra"),
    ],
)  # fmt: skip
def test_refusals_name_the_field(api: Api, body: dict[str, Any], field: str):
    api.register("r")
    refused(api.post("/v1/vessels/r/simulate", body), 422, field)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('{"inputs": [[NaN, 0]]}', "inputs[0][0]"),
        ('{"inputs": [[0, Infinity]]}', "inputs[0][1]"),
        ('{"inputs": [[0, 0]], "dt": NaN}', "dt"),
        ('{"inputs": [[0, 0]], "state": {"x": -Infinity, "y": 0, "psi": 0, "u": 0, "v": 0, "r": 0}}', "state.x"),
        ('{"inputs": [[0, 0]], "wind": {"speed_mps": NaN, "from_rad": 0}}', "wind.speed_mps"),
    ],
)
def test_numbers_that_are_not_finite_are_refused(api: Api, text: str, field: str):
    api.register("nan")
    r = api.client.post(
        "/v1/vessels/nan/simulate", content=text, headers={**api.auth(), "Content-Type": "application/json"}
    )
    body = refused(r, 422, field)
    assert "finite" in body["message"]


def test_who_may_ask(api: Api):
    gw = api.register("a")
    api.register("b")
    body = {"state": REST, "inputs": [[0.0, 0.0]]}
    for token in (gw, api.read_token("a"), api.read_token(None)):  # its gateway, its reader, the fleet's
        assert post(api, "a", body, token=token)["revision"] == 1
    refused(api.post("/v1/vessels/a/simulate", body, token=None), 401, "authorization")
    refused(api.post("/v1/vessels/a/simulate", body, token="wrong"), 401, "authorization")
    refused(api.post("/v1/vessels/b/simulate", body, token=gw), 403, "authorization")
    refused(api.post("/v1/vessels/b/simulate", body, token=api.read_token("a")), 403, "authorization")
    refused(api.post("/v1/vessels/zz/simulate", body), 404, "vessel_id")
    refused(api.post("/v1/vessels/-z/simulate", body), 422, "vessel_id")
    assert json.loads(api.post("/v1/vessels/a/simulate", body).text)["revision"] == 1  # admin


# --- the cap on a replay's cost and the request slots -------------------------------------------------
def test_a_replay_longer_than_the_cap_is_refused_naming_inputs_and_the_cap(api: Api):
    api.register("cap")
    body = {"state": REST, "inputs": [[0.0, 0.0]] * 121, "dt": 5.0}  # 605 s of vessel time: over 600
    r = refused(api.post("/v1/vessels/cap/simulate", body), 422, "inputs")
    assert "121 inputs x dt 5 s = 605 s of vessel time" in r["message"] and "cap of 600 s" in r["message"]
    assert "ASV_TWIN_MAX_SIMULATE_S" in r["message"]
    # at the cap it runs: 120 x 5 s and 600 x 1 s
    assert len(post(api, "cap", {**body, "inputs": [[0.0, 0.0]] * 120})["t"]) == 121
    assert post(api, "cap", {**body, "inputs": [[0.0, 0.0]] * 600, "dt": 1.0})["t"][-1] == 600.0


def test_the_cap_is_a_setting(make_api: Any):
    api = make_api(max_simulate_s=30.0)
    api.register("c30")
    assert len(post(api, "c30", {"state": REST, "inputs": [[0.0, 0.0]] * 30})["t"]) == 31
    r = refused(api.post("/v1/vessels/c30/simulate", {"state": REST, "inputs": [[0.0, 0.0]] * 31}), 422, "inputs")
    assert "cap of 30 s" in r["message"]


def test_beyond_the_request_slots_a_replay_is_refused_at_once_with_retry_after(make_api: Any):
    api = make_api(request_slots=1)
    api.telemetry("busy", samples(20), token=api.register("busy"))
    slots = api.services.request_slots
    assert slots.size == 1 and slots.in_use == 0
    assert slots.try_acquire()  # (the one slot taken, as by a request running now)
    try:
        r = api.post("/v1/vessels/busy/simulate", {"state": REST, "inputs": [[0.0, 0.0]]})
        body = refused(r, 503, "simulate")
        assert r.headers["retry-after"] == "1" and "ASV_TWIN_REQUEST_SLOTS" in body["message"]
        refused(api.get("/v1/vessels/busy/prediction"), 503, "prediction")  # (the same slots)
        # shed before anything is done for it: its body is not parsed, its token not checked
        refused(api.post("/v1/vessels/busy/simulate", {"inputs": "not a list"}), 503, "simulate")
        refused(api.post("/v1/vessels/busy/simulate", {"inputs": [[0.0, 0.0]]}, token="wrong"), 503, "simulate")
        assert api.get("/v1/vessels/busy/twin").status_code == 200  # (the rest of the API is not refused)
    finally:
        slots.release()
    assert len(post(api, "busy", {"state": REST, "inputs": [[0.0, 0.0]]})["t"]) == 2
    assert slots.in_use == 0  # (given back when the replay ended)
    metrics = api.get("/metrics").text.splitlines()
    assert 'asv_twin_requests_refused_busy_total{kind="simulate"} 3' in metrics
    assert 'asv_twin_requests_refused_busy_total{kind="prediction"} 1' in metrics
