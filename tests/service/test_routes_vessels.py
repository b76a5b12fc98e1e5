"""The vessels router in process: registration, listing, deletion, route and origin, and the auth
refusals of README's contract (401 no token, 403 another vessel's or a reader's, 404 unknown,
422 invalid, each naming its field)."""

from __future__ import annotations

import pytest

from tests.service.conftest import STORES, Api, refused, samples
from twin_core.geodesy import Origin

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)

TELEMETRON = {
    "m11": 3980.0,
    "m22": 3980.0,
    "m23": 0.0,
    "m32": 0.0,
    "m33": 19703.0,
    "d_l_u": 50.0,
    "d_l_v": 200.0,
    "d_l_r": 1281.0,
    "d_q_u": 135.0,
    "d_q_v": 2000.0,
    "d_q_r": 0.0,
    "d_c_u": 0.0,
    "d_c_v": 0.0,
    "d_c_r": 3224.0,
}
#: metres per degree of latitude at the equator on WGS84 (the meridian's radius of curvature there)
M_PER_DEG_LAT_EQUATOR = 110_574.3


def test_register_answers_the_vessel_with_its_token_once(api: Api):
    r = api.post("/v1/vessels", {"vessel_id": "v-1", "name": "One", "params": {"m11": 4500.0}})
    assert r.status_code == 201
    body = r.json()
    assert body["gateway_token"].startswith("gw_") and len(body["gateway_token"]) == 3 + 43
    assert {k: v for k, v in body.items() if k not in ("gateway_token", "created_at")} == {
        "vessel_id": "v-1",
        "name": "One",
        "model": "telemetron",
        "params": {**TELEMETRON, "m11": 4500.0},
        "route": None,
        "origin": None,
        "telemetry_count": 0,
        "last_t": None,
        "revision": 1,
    }
    again = api.get("/v1/vessels/v-1").json()
    assert "gateway_token" not in again and again["created_at"] == body["created_at"]
    refused(api.post("/v1/vessels", {"vessel_id": "v-1"}), 409, "vessel_id")


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"vessel_id": "-starts-with-a-dash"}, "vessel_id"),
        ({"vessel_id": "x" * 65}, "vessel_id"),
        ({"vessel_id": "ok", "params": {"m99": 1.0}}, "params"),
        ({"vessel_id": "ok", "params": {"m11": -1.0}}, "params"),  # no valid model: a mass must be > 0
        ({"vessel_id": "ok", "model": "other"}, "model"),
        ({"vessel_id": "ok", "origin": {"lat": 91.0, "lon": 0.0}}, "origin.lat"),
        ({"vessel_id": "ok", "extra": 1}, "extra"),
    ],
)
def test_register_refusals_name_the_field(api: Api, body: dict, field: str):
    refused(api.post("/v1/vessels", body), 422, field)
    assert api.get("/v1/vessels").json() == []


def test_only_the_admin_registers_and_deletes(api: Api):
    gw = api.register("own")
    refused(api.post("/v1/vessels", {"vessel_id": "x"}, token=gw), 403, "authorization")
    refused(api.delete("/v1/vessels/own", token=gw), 403, "authorization")
    r = api.post("/v1/vessels", {"vessel_id": "x"}, token=None)
    refused(r, 401, "authorization")
    assert r.headers["www-authenticate"] == "Bearer"
    refused(api.post("/v1/vessels", {"vessel_id": "x"}, token="gw_wrong"), 401, "authorization")


def test_list_shows_what_the_token_may_read(api: Api):
    a, _b = api.register("a"), api.register("b")
    assert [v["vessel_id"] for v in api.get("/v1/vessels").json()] == ["a", "b"]
    assert [v["vessel_id"] for v in api.get("/v1/vessels", token=a).json()] == ["a"]
    assert [v["vessel_id"] for v in api.get("/v1/vessels", token=api.read_token("b")).json()] == ["b"]
    assert [v["vessel_id"] for v in api.get("/v1/vessels", token=api.read_token()).json()] == ["a", "b"]


def test_get_refusals_401_403_404_422(api: Api):
    a = api.register("a")
    refused(api.get("/v1/vessels/a", token=None), 401, "authorization")
    refused(api.get("/v1/vessels/b", token=a), 403, "authorization")  # another vessel, registered or not:
    refused(api.get("/v1/vessels/never", token=a), 403, "authorization")  # no existence oracle
    refused(api.get("/v1/vessels/never"), 404, "vessel_id")
    refused(api.get("/v1/vessels/-bad"), 422, "vessel_id")


def test_telemetry_count_and_last_t_follow_the_store(api: Api):
    gw = api.register("v")
    assert api.telemetry("v", samples(25), token=gw).status_code == 202
    v = api.get("/v1/vessels/v", token=gw).json()
    assert v["telemetry_count"] == 25 and v["last_t"] == pytest.approx(2.4)


def test_delete_removes_the_vessel_and_its_tokens(api: Api):
    gw = api.register("gone")
    reader = api.read_token("gone")
    api.telemetry("gone", samples(5), token=gw)
    assert api.delete("/v1/vessels/gone").status_code == 204
    refused(api.get("/v1/vessels/gone"), 404, "vessel_id")
    refused(api.get("/v1/vessels/gone", token=gw), 401, "authorization")
    refused(api.get("/v1/vessels/gone", token=reader), 401, "authorization")
    refused(api.delete("/v1/vessels/gone"), 404, "vessel_id")
    assert api.services.store.telemetry.stats("gone") == (0, None)
    api.register("gone")  # the id is free again, with revision 1 and no telemetry
    assert api.get("/v1/vessels/gone").json()["telemetry_count"] == 0


def test_route_in_metres_is_stored_and_served(api: Api):
    gw = api.register("r")
    route = {"waypoints": [[0, 0], [100, 0], [100, 50]], "speeds": [3.0, 2.0]}
    r = api.put("/v1/vessels/r/route", route, token=gw)
    assert r.status_code == 200
    assert r.json()["route"] == {"waypoints": [[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]], "speeds": [3.0, 2.0]}
    assert api.get("/v1/vessels/r").json()["route"] == r.json()["route"]
    assert api.services.directory.vessel("r").route == r.json()["route"]


@pytest.mark.parametrize(
    ("route", "field"),
    [
        ({"waypoints": [[0, 0], [100, 0]], "speeds": [3.0, 2.0]}, "speeds"),
        ({"waypoints": [[0, 0], [100, 0]], "speeds": [0.0]}, "speeds[0]"),
        ({"waypoints": [[0, 0], [1e8, 0]], "speeds": [1.0]}, "waypoints[1]"),
        ({"speeds": [1.0]}, "waypoints"),
        ({"waypoints": [[0, 0]], "speeds": []}, "waypoints"),
        ({"waypoints_latlon": [[0, 0], [0.001, 0]], "speeds": [1.0]}, "waypoints_latlon"),  # no origin
    ],
)
def test_route_refusals_name_the_field(api: Api, route: dict, field: str):
    api.register("r")
    refused(api.put("/v1/vessels/r/route", route), 422, field)
    assert api.get("/v1/vessels/r").json()["route"] is None


def test_route_in_lat_lon_about_the_origin(api: Api):
    api.register("geo", origin={"lat": 0.0, "lon": 0.0})
    r = api.put("/v1/vessels/geo/route", {"waypoints_latlon": [[0.0, 0.0], [0.001, 0.0]], "speeds": [2.0]})
    assert r.status_code == 200
    (x0, y0), (x1, y1) = r.json()["route"]["waypoints"]
    assert (x0, y0) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert x1 == pytest.approx(0.001 * M_PER_DEG_LAT_EQUATOR, rel=1e-4) and y1 == pytest.approx(0.0, abs=1e-6)
    latlon = r.json()["route"]["waypoints_latlon"]
    assert [c for p in latlon for c in p] == pytest.approx([0.0, 0.0, 0.001, 0.0], abs=1e-12)


def test_origin_moves_the_stored_positions_with_it(api: Api):
    gw = api.register("m", origin={"lat": 0.0, "lon": 0.0})
    api.telemetry("m", samples(3), token=gw)  # x = 0, 0.5, 1.0 m north of the first origin
    before = api.get("/v1/vessels/m/telemetry").json()["items"]
    r = api.put("/v1/vessels/m/origin", {"lat": 0.001, "lon": 0.0}, token=gw)
    assert r.status_code == 200 and r.json()["origin"] == {"lat": 0.001, "lon": 0.0}
    after = api.get("/v1/vessels/m/telemetry").json()["items"]
    assert len(after) == len(before) == 3
    for a, b in zip(before, after, strict=True):
        assert b["x"] == pytest.approx(a["x"] - 0.001 * M_PER_DEG_LAT_EQUATOR, rel=1e-4)  # ~110.6 m south now
        assert (b["lat"], b["lon"]) == pytest.approx((a["lat"], a["lon"]), abs=1e-9)  # the same points on the water


def test_origin_refusals(api: Api):
    api.register("o")
    refused(
        api.put("/v1/vessels/o/origin", {"lat": 63.4, "lon": 10.4}, token=api.read_token("o")), 403, "authorization"
    )
    refused(api.put("/v1/vessels/o/origin", {"lat": 63.4}), 422, "lon")
    refused(api.put("/v1/vessels/o/origin", {"lat": "63.4", "lon": 10.4}), 422, "lat")  # strict: no strings
    refused(api.put("/v1/vessels/nope/origin", {"lat": 63.4, "lon": 10.4}), 404, "vessel_id")
    assert api.get("/v1/vessels/o").json()["origin"] is None
    r = api.put("/v1/vessels/o/origin", {"lat": 63.4, "lon": 10.4})
    assert r.status_code == 200 and r.json()["origin"] == {"lat": 63.4, "lon": 10.4}
    assert api.services.directory.vessel("o").origin == Origin(63.4, 10.4)  # the hot paths see it at once
