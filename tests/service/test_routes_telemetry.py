"""The telemetry router in process: a batch in (202 with its counts, idempotent on t; 4xx naming
the sample's field, nothing stored), pages out (since < t <= until, next_since), lat/lon, the
optional sensor fields (a speed log, an anemometer) in and out, null where a sample had none."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.service.conftest import STORES, Api, refused, sample, samples

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)

#: WGS84 at the equator: metres per degree of latitude (meridian) and of longitude (equator)
M_PER_DEG_LAT = 110_574.3
M_PER_DEG_LON = 111_319.5


def stored(api: Api, vessel_id: str) -> int:
    return api.services.store.telemetry.stats(vessel_id)[0]


def test_a_batch_is_acknowledged_with_its_counts_and_resent_as_duplicates(api: Api):
    gw = api.register("t")
    r = api.telemetry("t", samples(10), token=gw)
    assert r.status_code == 202 and r.json() == {"accepted": 10, "duplicates": 0, "last_t": 0.9}
    r = api.telemetry("t", samples(10, t0=0.5), token=gw)  # t = 0.5 .. 1.4: 5 resent, 5 new
    assert r.status_code == 202 and r.json() == {"accepted": 5, "duplicates": 5, "last_t": 1.4}
    assert stored(api, "t") == 15


@pytest.mark.parametrize(
    ("batch", "field"),
    [
        ([sample(0.0), sample(1.0, u=31.0)], "samples[1].u"),
        ([sample(0.0), sample(0.0)], "samples[1].t"),  # t strictly increasing
        ([sample(1.0), sample(0.5)], "samples[1].t"),
        ([sample(-1.0)], "samples[0].t"),
        ([sample(0.0, psi=7.0)], "samples[0].psi"),  # beyond 2 pi
        ([sample(0.0, tau_r=None)], "samples[0].tau_r"),  # null: leave it out when not reported
        ([sample(0.0, tau_u=2.0e6)], "samples[0].tau_u"),
        ([sample(0.0, heading_from_cog=1)], "samples[0].heading_from_cog"),  # a bool, strictly
        ([{**sample(0.0), "depth": 3.0}], "samples[0].depth"),
        ([{k: v for k, v in sample(0.0).items() if k != "y"}], "samples[0].y"),  # x without y
        ([sample(1.0e10 + 1.0)], "samples[0].t"),
        ([], "samples"),
    ],
)
def test_a_bad_batch_is_refused_whole_naming_the_field(api: Api, batch: list, field: str):
    api.register("t")
    refused(api.telemetry("t", batch), 422, field)
    assert stored(api, "t") == 0


def test_nan_and_strings_are_refused(api: Api):
    api.register("t")
    body = json.dumps({"samples": [sample(0.0)]}).replace('"u": 5.0', '"u": NaN').encode()
    r = api.client.post(
        "/v1/vessels/t/telemetry", content=body, headers={**api.auth(), "Content-Type": "application/json"}
    )
    refused(r, 422, "samples[0].u")
    r = api.telemetry("t", [{**sample(0.0), "v": "0.0"}])
    refused(r, 422, "samples[0].v")
    assert stored(api, "t") == 0


def test_content_type_size_and_count_limits(make_api):
    api = make_api(max_batch_samples=5, max_body_bytes=2048)
    api.register("t")
    r = api.client.post(
        "/v1/vessels/t/telemetry",
        content=json.dumps({"samples": samples(2)}),
        headers={**api.auth(), "Content-Type": "text/plain"},
    )
    refused(r, 415, "content-type")
    refused(api.telemetry("t", samples(6)), 413, "samples")
    big = json.dumps({"samples": samples(5), "pad": "x" * 3000})
    r = api.client.post(
        "/v1/vessels/t/telemetry", content=big, headers={**api.auth(), "Content-Type": "application/json"}
    )
    refused(r, 413, "body")
    assert r.json()["detail"] == "request body over 2048 bytes"
    assert stored(api, "t") == 0
    assert api.telemetry("t", samples(5)).status_code == 202


def test_who_may_write_telemetry(api: Api):
    gw_a, _gw_b = api.register("a"), api.register("b")
    refused(api.telemetry("b", samples(2), token=gw_a), 403, "authorization")
    refused(api.telemetry("a", samples(2), token=api.read_token("a")), 403, "authorization")
    refused(api.telemetry("a", samples(2), token=None), 401, "authorization")
    refused(api.telemetry("zz", samples(2)), 404, "vessel_id")
    assert api.telemetry("a", samples(2)).status_code == 202  # the admin may
    assert stored(api, "a") == 2 and stored(api, "b") == 0


def test_lat_lon_needs_an_origin(api: Api):
    api.register("xy")
    geo = {k: v for k, v in sample(0.0).items() if k not in ("x", "y")} | {"lat": 0.0, "lon": 0.0}
    refused(api.telemetry("xy", [sample(0.0), geo | {"t": 1.0}]), 422, "samples[1].lat")
    assert stored(api, "xy") == 0


def test_lat_lon_samples_are_stored_in_the_origin_s_frame(api: Api):
    api.register("geo", origin={"lat": 0.0, "lon": 0.0})
    base = {k: v for k, v in sample(0.0).items() if k not in ("x", "y")}
    batch = [base | {"t": 0.0, "lat": 0.001, "lon": 0.0}, base | {"t": 1.0, "lat": 0.0, "lon": 0.001}, sample(2.0)]
    assert api.telemetry("geo", batch).status_code == 202
    items = api.get("/v1/vessels/geo/telemetry").json()["items"]
    assert [s["t"] for s in items] == [0.0, 1.0, 2.0]
    assert (items[0]["x"], items[0]["y"]) == pytest.approx((0.001 * M_PER_DEG_LAT, 0.0), abs=0.01)
    assert (items[1]["x"], items[1]["y"]) == pytest.approx((0.0, 0.001 * M_PER_DEG_LON), abs=0.01)
    assert (items[0]["lat"], items[0]["lon"]) == pytest.approx((0.001, 0.0), abs=1e-9)
    assert (items[2]["x"], items[2]["y"]) == (10.0, 0.0)  # an x/y sample of the same batch, as sent
    assert items[2]["lat"] == pytest.approx(10.0 / M_PER_DEG_LAT, rel=1e-4)


def test_pages_since_until_limit_and_the_heading_wrapped(api: Api):
    api.register("p")
    api.telemetry("p", samples(25))  # t = 0.0 .. 2.4
    api.telemetry("p", [sample(3.0, psi=4.0)])
    page = api.get("/v1/vessels/p/telemetry", params={"limit": 10}).json()
    assert [s["t"] for s in page["items"]] == pytest.approx([0.1 * k for k in range(10)])
    assert page["next_since"] == pytest.approx(0.9)
    rest = api.get("/v1/vessels/p/telemetry", params={"since": page["next_since"], "limit": 1000}).json()
    assert len(rest["items"]) == 16 and rest["next_since"] is None
    window = api.get("/v1/vessels/p/telemetry", params={"since": 1.0, "until": 1.5}).json()["items"]
    assert [round(s["t"], 1) for s in window] == [1.1, 1.2, 1.3, 1.4, 1.5]
    last = rest["items"][-1]
    assert last == {
        "t": 3.0,
        "x": 15.0,
        "y": 0.0,
        "psi": pytest.approx(4.0 - 2.0 * math.pi),
        "lat": None,
        "lon": None,
        "u": 5.0,
        "v": 0.0,
        "r": 0.0,
        "tau_u": 3000.0,
        "tau_r": 0.0,
        "heading_from_cog": False,
        "u_w": None,
        "v_w": None,
        "wind_speed_mps": None,
        "wind_angle_rad": None,
    }
    refused(api.get("/v1/vessels/p/telemetry", params={"limit": 0}), 422, "limit")
    refused(api.get("/v1/vessels/p/telemetry", params={"since": "inf"}), 422, "since")


#: a two-axis log and an anemometer: 4.8 m/s through the water, 0.2 m/s of it to port, 7.5 m/s of
#: apparent wind from 0.5 rad (28.6 deg) to port of the bow
LOG_AND_WIND = {"u_w": 4.8, "v_w": -0.2, "wind_speed_mps": 7.5, "wind_angle_rad": -0.5}
NO_SENSORS = {"u_w": None, "v_w": None, "wind_speed_mps": None, "wind_angle_rad": None}


def sensors_of(item: dict) -> dict:
    return {k: item[k] for k in NO_SENSORS}


def test_sensor_fields_are_stored_and_served_back_null_where_absent(api: Api):
    gw = api.register("s", origin={"lat": 0.0, "lon": 0.0})
    base = {k: v for k, v in sample(2.0).items() if k not in ("x", "y")}
    batch = [
        sample(0.0, **LOG_AND_WIND),
        sample(1.0, u_w=4.9),  # a single-axis log (VHW)
        base | {"lat": 0.0, "lon": 0.0001, "wind_speed_mps": 0.0, "wind_angle_rad": 4.0},  # lat/lon, wind only
        sample(3.0),  # nothing but the required fields
    ]
    r = api.telemetry("s", batch, token=gw)
    assert r.status_code == 202 and r.json() == {"accepted": 4, "duplicates": 0, "last_t": 3.0}
    items = api.get("/v1/vessels/s/telemetry", token=gw).json()["items"]
    assert [sensors_of(s) for s in items] == [
        LOG_AND_WIND,
        NO_SENSORS | {"u_w": 4.9},
        NO_SENSORS | {"wind_speed_mps": 0.0, "wind_angle_rad": pytest.approx(4.0 - 2.0 * math.pi)},  # wrapped
        NO_SENSORS,
    ]
    assert items[0]["u"] == 5.0 and items[2]["y"] == pytest.approx(0.0001 * M_PER_DEG_LON, abs=0.01)
    # idempotent on t: a resent sample with other readings keeps what was stored first
    r = api.telemetry("s", [sample(0.0, u_w=1.0), sample(4.0, u_w=1.0, v_w=0.5)], token=gw)
    assert r.json() == {"accepted": 1, "duplicates": 1, "last_t": 4.0}
    items = api.get("/v1/vessels/s/telemetry", params={"until": 0.0}, token=gw).json()["items"]
    assert sensors_of(items[0]) == LOG_AND_WIND
    window = api.services.store.telemetry.window("s", since=0.0)  # what the worker's pass reads
    assert window.shape == (5, 14) and window[0, 9:13].tolist() == [4.8, -0.2, 7.5, -0.5]
    assert window[4, 9:11].tolist() == [1.0, 0.5] and math.isnan(window[4, 11])


def test_samples_without_inputs_are_stored_as_absent_and_the_flag_as_sent(api: Api):
    gw = api.register("n")
    batch = [
        {k: v for k, v in sample(0.0).items() if k not in ("tau_u", "tau_r")},  # no actuator data
        {k: v for k, v in sample(1.0).items() if k != "tau_r"},  # an engine, no rudder sensor
        {k: v for k, v in sample(2.0).items() if k not in ("tau_u", "tau_r")} | {"heading_from_cog": True},
        sample(3.0, heading_from_cog=False),
    ]
    r = api.telemetry("n", batch, token=gw)
    assert r.status_code == 202 and r.json()["accepted"] == 4
    items = api.get("/v1/vessels/n/telemetry", token=gw).json()["items"]
    assert [(s["tau_u"], s["tau_r"], s["heading_from_cog"]) for s in items] == [
        (None, None, False),
        (3000.0, None, False),
        (None, None, True),
        (3000.0, 0.0, False),
    ]
    window = api.services.store.telemetry.window("n", since=0.0)  # absent, never 0: NaN to the twin
    assert np.isnan(window[0, 7:9]).all() and window[1, 7] == 3000.0 and np.isnan(window[1, 8])
    assert window[:, 13].tolist()[2] == 1.0 and np.isnan(window[[0, 1, 3], 13]).all()


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"u_w": 30.5}, "samples[1].u_w"),
        ({"u_w": -10.5}, "samples[1].u_w"),
        ({"u_w": 1.0, "v_w": 15.5}, "samples[1].v_w"),
        ({"wind_speed_mps": -0.1, "wind_angle_rad": 0.0}, "samples[1].wind_speed_mps"),
        ({"wind_speed_mps": 80.5, "wind_angle_rad": 0.0}, "samples[1].wind_speed_mps"),
        ({"wind_speed_mps": 5.0, "wind_angle_rad": 6.3}, "samples[1].wind_angle_rad"),  # beyond 2 pi
        ({"wind_speed_mps": 5.0}, "samples[1].wind_angle_rad"),  # the speed without the angle
        ({"wind_angle_rad": 1.0}, "samples[1].wind_speed_mps"),  # the angle without the speed
        ({"v_w": 0.1}, "samples[1].u_w"),  # a transverse speed without the longitudinal one
        ({"u_w": None}, "samples[1].u_w"),  # null: leave it out instead
        ({"u_w": 1.0, "v_w": None}, "samples[1].v_w"),
        ({"wind_speed_mps": None, "wind_angle_rad": None}, "samples[1].wind_speed_mps"),
        ({"u_w": "4.0"}, "samples[1].u_w"),
        ({"u_w": True}, "samples[1].u_w"),
    ],
)
def test_bad_sensor_fields_are_refused_naming_the_field(api: Api, over: dict, field: str):
    api.register("t")
    body = refused(api.telemetry("t", [sample(0.0, **LOG_AND_WIND), {**sample(1.0), **over}]), 422, field)
    assert body["detail"][0]["field"] == field
    assert stored(api, "t") == 0


@pytest.mark.parametrize("name", ["u_w", "v_w", "wind_speed_mps", "wind_angle_rad"])
@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_sensor_fields_are_refused(api: Api, name: str, value: str):
    api.register("t")
    text = json.dumps({"samples": [sample(0.0, **LOG_AND_WIND)]}).replace(
        f'"{name}": {LOG_AND_WIND[name]}', f'"{name}": {value}'
    )
    assert value in text
    r = api.client.post(
        "/v1/vessels/t/telemetry", content=text.encode(), headers={**api.auth(), "Content-Type": "application/json"}
    )
    body = refused(r, 422, f"samples[0].{name}")
    assert body["message"] == f"samples[0].{name}: Input should be a finite number"
    assert stored(api, "t") == 0


def test_the_messages_of_a_missing_pair(api: Api):
    api.register("t")
    body = refused(api.telemetry("t", [sample(0.0, v_w=0.1)]), 422, "samples[0].u_w")
    assert body["message"] == "samples[0].u_w: Field required (v_w comes with u_w: a two-axis log gives both)"
    body = refused(api.telemetry("t", [sample(0.0, wind_speed_mps=3.0)]), 422, "samples[0].wind_angle_rad")
    assert body["message"] == (
        "samples[0].wind_angle_rad: Field required (wind_speed_mps and wind_angle_rad come together)"
    )


def test_the_nmea_gateway_s_samples_with_sensor_fields_are_taken_as_they_come(api: Api):
    """What clients.nmea makes of a speed log and an anemometer is what this service takes."""
    from clients.nmea import NmeaParser
    from tests.clients.nmea_lines import LAT0, LON0, hdt, hms, mwd, mwv, rmc, vbw, vhw

    parser = NmeaParser()
    lines = [rmc(hms(0)), hdt(90.0), vbw(), mwv("315.0", "20.0", "N"), rmc(hms(1)), hdt(90.0)]
    lines += [rmc(hms(7)), hdt(90.0), vhw(), mwd("0.0", knots="20.0"), rmc(hms(14)), hdt(90.0)]
    batch = [s for line in lines for s in parser.feed(line)] + parser.finish()
    assert len(batch) == 4
    api.register("n", origin={"lat": LAT0, "lon": LON0})
    assert api.telemetry("n", batch).json()["accepted"] == 4
    items = api.get("/v1/vessels/n/telemetry").json()["items"]
    assert [sensors_of(s) for s in items] == [
        {k: pytest.approx(batch[i].get(k)) if k in batch[i] else None for k in NO_SENSORS} for i in range(4)
    ]
    assert items[0]["v_w"] == pytest.approx(-0.205778, abs=1e-6)  # VBW: 0.4 kn to port
    assert items[0]["wind_angle_rad"] == pytest.approx(-math.pi / 4)  # MWV R 315 deg: 45 deg to port
    assert items[2]["u_w"] == pytest.approx(4.887222, abs=1e-6) and items[2]["v_w"] is None  # VHW 9.5 kn
    assert sensors_of(items[3]) == NO_SENSORS  # 7 s after the last readings: none attached
