"""The targets router in process: each target keeps its newest report (older or equal ones are
stale), ages count to the vessel's latest sample, reports older than the expiry stop being
obstacles and are forgotten at the next post; lat/lon about the origin; the refusals."""

from __future__ import annotations

import pytest

from tests.service.conftest import STORES, Api, refused, samples

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)

M_PER_DEG_LAT = 110_574.3


def report(target_id: str, t: float, **over) -> dict:
    return {"target_id": target_id, "t": t, "x": 100.0, "y": -50.0, "sog_mps": 2.0, "cog_rad": 0.5, **over}


def test_each_target_keeps_its_newest_report(api: Api):
    gw = api.register("v")
    ack = api.post("/v1/vessels/v/targets", {"targets": [report("a", 5.0), report("b", 5.0)]}, token=gw)
    assert ack.status_code == 202 and ack.json() == {"accepted": 2, "stale": 0, "active": 2}
    # a: older (stale), then newer twice in one request (the first superseded); b: the same t (stale)
    again = api.post(
        "/v1/vessels/v/targets",
        {"targets": [report("a", 4.0), report("a", 6.0), report("a", 7.0, x=1.0), report("b", 5.0)]},
        token=gw,
    )
    assert again.json() == {"accepted": 1, "stale": 3, "active": 2}
    listed = api.get("/v1/vessels/v/targets", token=gw).json()
    assert listed["t_s"] is None and listed["ttl_s"] == 180.0  # no telemetry: ages count to the newest report
    assert listed["targets"] == [
        {
            "target_id": "a",
            "t": 7.0,
            "x": 1.0,
            "y": -50.0,
            "lat": None,
            "lon": None,
            "sog_mps": 2.0,
            "cog_rad": 0.5,
            "length_m": 10.0,
            "name": None,
            "age_s": 0.0,
            "active": True,
        },
        {
            "target_id": "b",
            "t": 5.0,
            "x": 100.0,
            "y": -50.0,
            "lat": None,
            "lon": None,
            "sog_mps": 2.0,
            "cog_rad": 0.5,
            "length_m": 10.0,
            "name": None,
            "age_s": 2.0,
            "active": True,
        },
    ]


def test_expired_reports_stop_counting_and_are_forgotten_at_the_next_post(make_api):
    api = make_api(target_ttl_s=60.0)
    api.register("v")
    api.post("/v1/vessels/v/targets", {"targets": [report("old", 10.0)]})
    api.telemetry("v", samples(11, t0=0.0, dt=10.0))  # up to t = 100
    listed = api.get("/v1/vessels/v/targets").json()
    assert listed["t_s"] == 100.0
    assert [(t["target_id"], t["age_s"], t["active"]) for t in listed["targets"]] == [("old", 90.0, False)]
    # at the next post the expired one goes: new reports 50 s old (active) and 70 s old (expired)
    ack = api.post("/v1/vessels/v/targets", {"targets": [report("new", 50.0), report("late", 30.0)]}).json()
    assert ack == {"accepted": 2, "stale": 0, "active": 1}
    listed = api.get("/v1/vessels/v/targets").json()
    assert [(t["target_id"], t["age_s"], t["active"]) for t in listed["targets"]] == [("new", 50.0, True)]
    assert [r.target_id for r in api.services.store.targets.list("v")] == ["new"]


def test_targets_in_lat_lon_about_the_origin(api: Api):
    api.register("g", origin={"lat": 0.0, "lon": 0.0})
    geo = {k: v for k, v in report("a", 1.0).items() if k not in ("x", "y")} | {"lat": 0.001, "lon": 0.0}
    assert api.post("/v1/vessels/g/targets", {"targets": [geo]}).json()["accepted"] == 1
    (t,) = api.get("/v1/vessels/g/targets").json()["targets"]
    assert (t["x"], t["y"]) == pytest.approx((0.001 * M_PER_DEG_LAT, 0.0), abs=0.01)
    assert (t["lat"], t["lon"]) == pytest.approx((0.001, 0.0), abs=1e-9)


@pytest.mark.parametrize(
    ("targets", "field"),
    [
        (
            [{k: v for k, v in report("a", 1.0).items() if k not in ("x", "y")} | {"lat": 0.0, "lon": 0.0}],
            "targets[0].lat",
        ),
        ([report("a", 1.0, sog_mps=61.0)], "targets[0].sog_mps"),
        ([report("a b", 1.0)], "targets[0].target_id"),
        ([report("a", 1.0, length_m=0.0)], "targets[0].length_m"),
        ([], "targets"),
    ],
)
def test_target_refusals_name_the_field(api: Api, targets: list, field: str):
    api.register("xy")
    refused(api.post("/v1/vessels/xy/targets", {"targets": targets}), 422, field)
    assert api.get("/v1/vessels/xy/targets").json()["targets"] == []


def test_who_may_post_targets(api: Api):
    gw = api.register("a")
    api.register("b")
    body = {"targets": [report("t", 1.0)]}
    refused(api.post("/v1/vessels/b/targets", body, token=gw), 403, "authorization")
    refused(api.post("/v1/vessels/a/targets", body, token=api.read_token("a")), 403, "authorization")
    refused(api.post("/v1/vessels/c/targets", body), 404, "vessel_id")
