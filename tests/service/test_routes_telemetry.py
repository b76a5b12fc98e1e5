"""The telemetry router in process: a batch in (202 with its counts, idempotent on t; 4xx naming
the sample's field, nothing stored), pages out (since < t <= until, next_since), lat/lon."""

from __future__ import annotations

import json
import math

import pytest

from tests.service.conftest import Api, refused, sample, samples

#: WGS84 at the equator: metres per degree of latitude (meridian) and of longitude (equator)
M_PER_DEG_LAT = 110_574.3
M_PER_DEG_LON = 111_319.5


def stored(api: Api, vessel_id: str) -> int:
    return api.services.repo.telemetry_stats(vessel_id)[0]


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
        ([{k: v for k, v in sample(0.0).items() if k != "tau_r"}], "samples[0].tau_r"),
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
    }
    refused(api.get("/v1/vessels/p/telemetry", params={"limit": 0}), 422, "limit")
    refused(api.get("/v1/vessels/p/telemetry", params={"since": "inf"}), 422, "since")
