"""Latitude/longitude and AIS targets: twin_core.geodesy against hand-computed values, and the
service (a real uvicorn on loopback): origins, lat/lon telemetry in, lat/lon in every position
out, re-expression when the origin moves, and targets that the prediction keeps clear of."""

from __future__ import annotations

import json
import math
import sqlite3
import threading

import numpy as np
import pytest

from clients.service_client import ServiceClient, ServiceError
from tests.support import wait_until
from twin_core.geodesy import Origin, geodetic_to_ned, ned_to_geodetic, reexpress

TRONDHEIM = Origin(63.43, 10.39)


# --- twin_core.geodesy ------------------------------------------------------------------------
def test_degrees_at_the_equator_are_the_wgs84_arc_lengths():
    """WGS84 at the equator: a degree of latitude is 110,574.3 m (meridian arc, b^2/a), a degree
    of longitude 111,319.5 m (a * pi / 180)."""
    origin = Origin(0.0, 0.0)
    n, e = geodetic_to_ned(0.001, 0.0, origin)
    assert float(n) == pytest.approx(110.5743, abs=2e-3) and abs(float(e)) < 1e-9
    n, e = geodetic_to_ned(0.0, 0.001, origin)
    assert float(e) == pytest.approx(111.3195, abs=2e-3) and abs(float(n)) < 1e-3
    # and at 60 deg north a degree of longitude is half as long (cos 60), give or take the ellipsoid
    n, e = geodetic_to_ned(60.0, 10.001, Origin(60.0, 10.0))
    assert float(e) == pytest.approx(55.800, abs=0.01)  # N(60) cos(60) pi/180 / 1000 = 55.800 m


def test_ned_and_geodetic_round_trip_to_a_millimetre_at_tens_of_km():
    x = np.array([0.0, 1000.0, -5000.0, 20000.0, 40000.0])
    y = np.array([0.0, 500.0, 3000.0, -15000.0, 40000.0])
    lat, lon = ned_to_geodetic(x, y, TRONDHEIM)
    n, e = geodetic_to_ned(lat, lon, TRONDHEIM)
    assert np.max(np.abs(n - x)) < 1e-3 and np.max(np.abs(e - y)) < 1e-3
    # a point on the sea surface 1 km north is 1 km of arc north (not a point of the tangent plane)
    assert float(lat[1]) > TRONDHEIM.lat_deg and float(lon[0]) == pytest.approx(TRONDHEIM.lon_deg, abs=1e-12)


def test_reexpress_keeps_the_point_on_the_water():
    new = Origin(63.44, 10.40)
    x, y = reexpress(np.array([100.0]), np.array([-50.0]), TRONDHEIM, new)
    # 0.01 deg of latitude at 63.4 N is about 1,114.7 m; 0.01 deg of longitude about 499.3 m
    assert float(x[0]) == pytest.approx(100.0 - 1114.7, abs=1.0)
    assert float(y[0]) == pytest.approx(-50.0 - 499.3, abs=1.0)
    lat_a, lon_a = ned_to_geodetic(100.0, -50.0, TRONDHEIM)
    lat_b, lon_b = ned_to_geodetic(x, y, new)
    assert float(lat_b[0]) == pytest.approx(float(lat_a), abs=1e-10)
    assert float(lon_b[0]) == pytest.approx(float(lon_a), abs=1e-10)


@pytest.mark.parametrize("lat, lon", [(90.5, 0.0), (-91.0, 0.0), (0.0, 180.01), (math.nan, 0.0), (0.0, math.inf)])
def test_origin_outside_the_earth_is_refused(lat, lon):
    with pytest.raises(ValueError, match=r"lat|lon"):
        Origin(lat, lon)


# --- the service --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def service(module_service_factory, store_env):
    env = {"ASV_TWIN_UPDATE_INTERVAL_S": "1", "ASV_TWIN_TARGET_TTL_S": "60", "ASV_TWIN_RATE_LIMIT_PER_S": "0"}
    return module_service_factory(env={**env, **store_env}, name="geo")


def straight_samples(n: int, origin: Origin | None, t0: float = 1000.0, speed: float = 5.0) -> list[dict]:
    """A vessel heading north at ``speed`` from the origin, 1 Hz; lat/lon when an origin is given."""
    out = []
    for k in range(n):
        s = {"t": t0 + k, "psi": 0.0, "u": speed, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
        x, y = speed * k, 0.0
        if origin is None:
            s.update(x=x, y=y)
        else:
            lat, lon = ned_to_geodetic(x, y, origin)
            s.update(lat=float(lat), lon=float(lon))
        out.append(s)
    return out


def twin_at(gw: ServiceClient, vessel_id: str, t_s: float) -> dict:
    """The vessel's twin once a revision has seen the sample at ``t_s``."""
    return wait_until(
        lambda: (lambda tw: tw if tw["t_s"] == t_s else None)(gw.get_twin(vessel_id)),
        60,
        f"a revision of {vessel_id} that has seen t = {t_s}",
    )


def test_lat_lon_in_and_out(service, admin):
    created = admin.register("geo-1", origin=(TRONDHEIM.lat_deg, TRONDHEIM.lon_deg))
    assert created["origin"] == {"lat": 63.43, "lon": 10.39}
    gw = admin.with_token(created["gateway_token"])
    sent = straight_samples(40, TRONDHEIM)
    assert gw.post_telemetry("geo-1", sent)["accepted"] == 40
    items = gw.get_telemetry("geo-1", limit=100)["items"]
    assert len(items) == 40
    for k, (s, item) in enumerate(zip(sent, items, strict=True)):
        assert item["x"] == pytest.approx(5.0 * k, abs=1e-6) and item["y"] == pytest.approx(0.0, abs=1e-6)
        assert item["lat"] == pytest.approx(s["lat"], abs=1e-10) and item["lon"] == pytest.approx(s["lon"], abs=1e-10)
    # the twin's position and the prediction, in lat/lon too
    twin = twin_at(gw, "geo-1", sent[-1]["t"])
    pos = twin["position"]
    assert pos["t"] == sent[-1]["t"] and pos["x"] == pytest.approx(195.0, abs=1e-6)
    assert pos["lat"] == pytest.approx(sent[-1]["lat"], abs=1e-10) and pos["lon"] == pytest.approx(
        sent[-1]["lon"], abs=1e-10
    )
    pred = gw.get_prediction("geo-1", horizon=10)
    assert len(pred["geodetic"]) == len(pred["states"]) == 11
    for (lat, lon), state in zip(pred["geodetic"], pred["states"], strict=True):
        n, e = geodetic_to_ned(lat, lon, TRONDHEIM)
        assert float(n) == pytest.approx(state[0], abs=1e-6) and float(e) == pytest.approx(state[1], abs=1e-6)
    assert pred["geodetic"][-1][0] > pred["geodetic"][0][0]  # heading north


def test_stream_positions_carry_lat_lon(service, admin):
    from websockets.sync.client import connect

    created = admin.register("geo-ws", origin=(TRONDHEIM.lat_deg, TRONDHEIM.lon_deg))
    gw = admin.with_token(created["gateway_token"])
    url = service.url.replace("http://", "ws://") + f"/v1/vessels/geo-ws/stream?token={created['gateway_token']}"
    got: dict[str, dict] = {}
    with connect(url, open_timeout=10) as ws:

        def listen() -> None:
            try:
                while len(got) < 2:
                    m = json.loads(ws.recv(timeout=60))
                    got.setdefault(m["type"], m)
            except Exception:  # noqa: BLE001 - closed at the end of the test
                return

        threading.Thread(target=listen, daemon=True).start()
        gw.post_telemetry("geo-ws", straight_samples(30, TRONDHEIM))
        wait_until(lambda: {"twin", "prediction"} <= set(got), 60, "a twin and a prediction message")
    twin, prediction = got["twin"], got["prediction"]
    assert twin["position"]["lat"] == pytest.approx(ned_to_geodetic(twin["position"]["x"], 0.0, TRONDHEIM)[0], abs=1e-9)
    assert len(prediction["geodetic"]) == len(prediction["states"])


def test_lat_lon_needs_an_origin_and_an_origin_can_be_set_later(service, admin):
    created = admin.register("geo-2")
    assert created["origin"] is None
    gw = admin.with_token(created["gateway_token"])
    with pytest.raises(ServiceError) as exc:
        gw.post_telemetry("geo-2", straight_samples(3, TRONDHEIM))
    assert (
        exc.value.status == 422
        and exc.value.message.startswith("samples[0].lat: ")
        and "no origin" in exc.value.message
    )
    assert gw.get_vessel("geo-2")["telemetry_count"] == 0
    # x/y first, then an origin: x/y stay, lat/lon appear
    gw.post_telemetry("geo-2", straight_samples(5, None))
    gw.put_route("geo-2", [(0.0, 0.0), (1000.0, 0.0)], [5.0])
    assert gw.set_origin("geo-2", TRONDHEIM.lat_deg, TRONDHEIM.lon_deg)["origin"] == {"lat": 63.43, "lon": 10.39}
    items = gw.get_telemetry("geo-2")["items"]
    assert [i["x"] for i in items] == [0.0, 5.0, 10.0, 15.0, 20.0]
    lat, _ = ned_to_geodetic(20.0, 0.0, TRONDHEIM)
    assert items[-1]["lat"] == pytest.approx(float(lat), abs=1e-10)
    # now lat/lon go in as well, into the same frame
    more = straight_samples(10, TRONDHEIM)[5:]
    assert gw.post_telemetry("geo-2", more)["accepted"] == 5
    assert [round(i["x"], 6) for i in gw.get_telemetry("geo-2")["items"]] == [5.0 * k for k in range(10)]


def test_moving_the_origin_keeps_every_stored_point_on_the_water(service, admin):
    created = admin.register("geo-3", origin=(TRONDHEIM.lat_deg, TRONDHEIM.lon_deg))
    gw = admin.with_token(created["gateway_token"])
    gw.post_telemetry("geo-3", straight_samples(20, TRONDHEIM))
    gw.put_route("geo-3", [(0.0, 0.0), (2000.0, 500.0)], [5.0])
    gw.post_targets(
        "geo-3", [{"target_id": "257000003", "t": 1010.0, "x": 300.0, "y": 40.0, "sog_mps": 2.0, "cog_rad": math.pi}]
    )
    before = gw.get_telemetry("geo-3")["items"]
    target_before = gw.get_targets("geo-3")["targets"][0]
    twin_before = twin_at(gw, "geo-3", before[-1]["t"])
    new = Origin(63.44, 10.40)
    moved = gw.set_origin("geo-3", new.lat_deg, new.lon_deg)
    assert moved["origin"] == {"lat": 63.44, "lon": 10.40}
    after = gw.get_telemetry("geo-3")["items"]
    assert len(before) == len(after) == 20  # every stored sample, before and after the move
    assert [a["t"] for a in after] == [b["t"] for b in before]
    for a, b in zip(before, after, strict=True):
        assert b["lat"] == pytest.approx(a["lat"], abs=1e-10) and b["lon"] == pytest.approx(a["lon"], abs=1e-10)
        assert b["x"] == pytest.approx(a["x"] - 1114.7, abs=1.0)  # 0.01 deg of latitude further north
    x, y = reexpress(np.array([2000.0]), np.array([500.0]), TRONDHEIM, new)
    assert moved["route"]["waypoints"][1] == pytest.approx([float(x[0]), float(y[0])], abs=1e-6)
    # the twin's position was stored about the old origin: served in the new frame, same lat/lon
    pos_before, pos_after = twin_before["position"], gw.get_twin("geo-3")["position"]
    assert pos_after["lat"] == pytest.approx(pos_before["lat"], abs=1e-10)
    assert pos_after["lon"] == pytest.approx(pos_before["lon"], abs=1e-10)
    assert pos_after["x"] == pytest.approx(after[-1]["x"], abs=1e-6) and pos_after["y"] == pytest.approx(
        after[-1]["y"], abs=1e-6
    )
    target_after = gw.get_targets("geo-3")["targets"][0]
    assert target_after["lat"] == pytest.approx(target_before["lat"], abs=1e-10)
    assert target_after["x"] == pytest.approx(target_before["x"] - 1114.7, abs=1.0)


def test_origin_refusals(service, admin):
    created = admin.register("geo-4")
    gw = admin.with_token(created["gateway_token"])
    for body, field in (
        ({"lat": 95.0, "lon": 0.0}, "lat"),
        ({"lat": 0.0}, "lon"),
        ({"lat": 0.0, "lon": "10"}, "lon"),
        ({"lat": 0.0, "lon": 0.0, "h": 1.0}, "h"),
    ):
        r = gw._http.put("/v1/vessels/geo-4/origin", json=body)
        assert r.status_code == 422 and r.json()["field"] == field, r.text
    with pytest.raises(ServiceError) as exc:
        admin.register("geo-5", origin=(0.0, 181.0))
    assert exc.value.status == 422 and exc.value.message.startswith("origin.lon: ")
    reader = admin.create_read_token("geo-4")["token"]
    with pytest.raises(ServiceError) as exc:
        admin.with_token(reader).set_origin("geo-4", 1.0, 1.0)
    assert exc.value.status == 403
    with pytest.raises(ServiceError) as exc:
        admin.with_token(created["gateway_token"]).set_origin("geo-1", 1.0, 1.0)  # another vessel's
    assert exc.value.status == 403


# --- AIS targets ----------------------------------------------------------------------------------
def test_targets_newest_report_expiry_and_refusals(service, admin):
    created = admin.register("ais-1", origin=(TRONDHEIM.lat_deg, TRONDHEIM.lon_deg))
    gw = admin.with_token(created["gateway_token"])
    gw.post_telemetry("ais-1", straight_samples(10, TRONDHEIM))  # vessel time 1000..1009
    lat, lon = ned_to_geodetic(400.0, 100.0, TRONDHEIM)
    ack = gw.post_targets(
        "ais-1",
        [
            {
                "target_id": "257000001",
                "t": 1008.0,
                "lat": float(lat),
                "lon": float(lon),
                "sog_mps": 3.0,
                "cog_rad": math.pi / 2,
                "length_m": 25.0,
                "name": "FERRY",
            },
            {"target_id": "257000002", "t": 1005.0, "x": -200.0, "y": 0.0, "sog_mps": 0.0, "cog_rad": 0.0},
            {"target_id": "257000002", "t": 1004.0, "x": -210.0, "y": 0.0, "sog_mps": 0.0, "cog_rad": 0.0},  # older
        ],
    )
    assert ack == {"accepted": 2, "stale": 1, "active": 2}
    assert gw.post_targets(
        "ais-1", [{"target_id": "257000001", "t": 1008.0, "x": 0.0, "y": 0.0, "sog_mps": 0.0, "cog_rad": 0.0}]
    ) == {"accepted": 0, "stale": 1, "active": 2}
    listed = {t["target_id"]: t for t in gw.get_targets("ais-1")["targets"]}
    ferry = listed["257000001"]
    assert (ferry["x"], ferry["y"]) == pytest.approx((400.0, 100.0), abs=1e-6)
    assert (
        ferry["lat"] == pytest.approx(float(lat), abs=1e-10) and ferry["name"] == "FERRY" and ferry["length_m"] == 25.0
    )
    assert ferry["age_s"] == pytest.approx(1.0) and ferry["active"]
    assert listed["257000002"]["x"] == -200.0 and listed["257000002"]["length_m"] == 10.0
    # in the prediction: moved at its course and speed to the first t (1 s east at 3 m/s)
    pred = gw.get_prediction("ais-1", horizon=5)
    ships = {s["name"]: s for s in pred["targets"]}
    assert ships["257000001"]["position"] == pytest.approx([400.0, 103.0], abs=1e-9)
    assert ships["257000001"]["velocity"] == pytest.approx([0.0, 3.0], abs=1e-9)
    # 57 s of vessel time later (t = 1066, TTL 60 s): the second (1005) is no longer an obstacle
    gw.post_telemetry("ais-1", [{**s, "t": s["t"] + 57.0} for s in straight_samples(10, TRONDHEIM)][-1:])
    listed = {t["target_id"]: t for t in gw.get_targets("ais-1")["targets"]}
    assert listed["257000001"]["active"] and not listed["257000002"]["active"]
    assert [s["name"] for s in gw.get_prediction("ais-1", horizon=2)["targets"]] == ["257000001"]
    # a report posted after a while forgets those older than the TTL
    gw.post_targets(
        "ais-1", [{"target_id": "257000009", "t": 1065.0, "x": 0.0, "y": 900.0, "sog_mps": 1.0, "cog_rad": 0.0}]
    )
    assert sorted(t["target_id"] for t in gw.get_targets("ais-1")["targets"]) == ["257000001", "257000009"]

    for bad, field in (
        ({"sog_mps": -1.0}, "targets[0].sog_mps"),
        ({"cog_rad": 7.0}, "targets[0].cog_rad"),
        ({"target_id": "a/b"}, "targets[0].target_id"),
        ({"x": 1e8}, "targets[0].x"),
        ({"lat": 1.0}, "targets[0].lat"),
        ({"length_m": 0.0}, "targets[0].length_m"),
        ({"speed": 1.0}, "targets[0].speed"),
    ):
        report = {"target_id": "1", "t": 1.0, "x": 0.0, "y": 0.0, "sog_mps": 1.0, "cog_rad": 0.0, **bad}
        r = gw._http.post("/v1/vessels/ais-1/targets", json={"targets": [report]})
        assert r.status_code == 422 and r.json()["field"] == field, (bad, r.text)
    r = gw._http.post("/v1/vessels/ais-1/targets", json={"targets": []})
    assert r.status_code == 422 and r.json()["field"] == "targets"
    no_origin = admin.register("ais-2")
    r = admin.with_token(no_origin["gateway_token"])._http.post(
        "/v1/vessels/ais-2/targets",
        json={"targets": [{"target_id": "1", "t": 1.0, "lat": 63.0, "lon": 10.0, "sog_mps": 1.0, "cog_rad": 0.0}]},
    )
    assert r.status_code == 422 and r.json()["field"] == "targets[0].lat" and "no origin" in r.json()["message"]
    with pytest.raises(ServiceError) as exc:
        admin.with_token(no_origin["gateway_token"]).post_targets(
            "ais-1", [{"target_id": "1", "t": 1.0, "x": 0.0, "y": 0.0, "sog_mps": 0.0, "cog_rad": 0.0}]
        )
    assert exc.value.status == 403


def test_the_prediction_keeps_clear_of_a_target(service, admin):
    """A stationary ship 10 m east of the straight route, 150 m ahead: the 60 s prediction with
    it passes wider than the one without (which would pass at 10 m)."""
    created = admin.register("ais-3")
    gw = admin.with_token(created["gateway_token"])
    gw.put_route("ais-3", [(0.0, 0.0), (2000.0, 0.0)], [5.0])
    gw.post_telemetry("ais-3", straight_samples(20, None))  # at x = 95 m, t = 1019
    ship = np.array([245.0, 10.0])

    def closest(pred) -> float:
        return float(np.min(np.hypot(*(np.asarray(pred["states"])[:, :2] - ship).T)))

    free = gw.get_prediction("ais-3", horizon=60)
    assert closest(free) < 11.0 and free["targets"] == []
    gw.post_targets(
        "ais-3",
        [
            {
                "target_id": "257000004",
                "t": 1019.0,
                "x": 245.0,
                "y": 10.0,
                "sog_mps": 0.0,
                "cog_rad": 0.0,
                "length_m": 20.0,
            }
        ],
    )
    avoiding = gw.get_prediction("ais-3", horizon=60)
    assert [s["name"] for s in avoiding["targets"]] == ["257000004"]
    assert closest(avoiding) > closest(free) + 10.0, (closest(avoiding), closest(free))
    assert np.asarray(avoiding["states"])[-1, 0] > 245.0  # and it got past


def test_a_store_of_the_previous_version_gains_the_origin_column(tmp_path):
    """Upgrading keeps every vessel: make_engine adds the nullable columns an older store lacks."""
    from service.store.tables import make_engine

    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.execute(
        "CREATE TABLE vessels (vessel_id VARCHAR(64) PRIMARY KEY, name VARCHAR(200), model VARCHAR(32) NOT NULL, "
        "params JSON NOT NULL, token_hash VARCHAR(64) NOT NULL UNIQUE, route JSON, created_at FLOAT NOT NULL)"
    )
    db.execute("INSERT INTO vessels VALUES ('old-1', NULL, 'telemetron', '{}', 'h', NULL, 1.0)")
    db.commit()
    db.close()
    make_engine(f"sqlite:///{path}").dispose()
    db = sqlite3.connect(path)
    assert db.execute("SELECT vessel_id, origin FROM vessels").fetchall() == [("old-1", None)]
    assert {r[1] for r in db.execute("PRAGMA table_info(targets)")} >= {"target_id", "t", "x", "y", "sog_mps"}


def test_a_route_in_lat_lon_and_out_in_both(service, admin):
    created = admin.register("geo-route", origin=(TRONDHEIM.lat_deg, TRONDHEIM.lon_deg))
    gw = admin.with_token(created["gateway_token"])
    ne = [(0.0, 0.0), (800.0, 100.0), (1200.0, -300.0)]
    latlon = [
        [float(a), float(b)]
        for a, b in zip(*ned_to_geodetic([p[0] for p in ne], [p[1] for p in ne], TRONDHEIM), strict=True)
    ]
    r = gw._http.put("/v1/vessels/geo-route/route", json={"waypoints_latlon": latlon, "speeds": [5.0, 4.0]})
    assert r.status_code == 200, r.text
    route = r.json()["route"]
    assert np.allclose(route["waypoints"], ne, atol=1e-6)  # stored in the vessel's frame
    assert np.allclose(route["waypoints_latlon"], latlon, atol=1e-10)  # and served in both
    assert np.allclose(gw.get_vessel("geo-route")["route"]["waypoints_latlon"], latlon, atol=1e-10)
    for body, field in (
        ({"waypoints_latlon": latlon, "waypoints": ne, "speeds": [5.0, 4.0]}, "waypoints"),
        ({"speeds": [5.0]}, "waypoints"),
        ({"waypoints_latlon": latlon, "speeds": [5.0]}, "speeds"),
        ({"waypoints_latlon": [[63.0, 10.0], [91.0, 10.0]], "speeds": [5.0]}, "waypoints_latlon[1]"),
        ({"waypoints": [[0.0, 0.0], [2e7, 0.0]], "speeds": [5.0]}, "waypoints[1]"),
    ):
        r = gw._http.put("/v1/vessels/geo-route/route", json=body)
        assert r.status_code == 422 and r.json()["field"] == field, (body, r.text)
    no_origin = admin.register("geo-route-2")
    r = admin.with_token(no_origin["gateway_token"])._http.put(
        "/v1/vessels/geo-route-2/route", json={"waypoints_latlon": latlon, "speeds": [5.0, 4.0]}
    )
    assert r.status_code == 422 and r.json()["field"] == "waypoints_latlon" and "no origin" in r.json()["message"]
    assert (
        "waypoints_latlon"
        not in (admin.with_token(no_origin["gateway_token"]).put_route("geo-route-2", ne, [5.0, 4.0])["route"])
    )  # x/y only without an origin
