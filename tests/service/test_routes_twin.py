"""The twin router in process: the registered model as revision 1 (ETag, 304), a pass of the real
twin publishing revision 2 (position, the disturbance it sees), history, weights, predictions."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from tests.service.conftest import STORES, Api, refused, samples
from tests.support import wait_until

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)

GROUPED_TELEMETRON = {
    "m11": 3980.0,
    "m22": 3980.0,
    "m23": 0.0,
    "m32": 0.0,
    "m33": 19703.0,
    "d_l": [50.0, 200.0, 1281.0],
    "d_q": [135.0, 2000.0, 0.0],
    "d_c": [0.0, 0.0, 3224.0],
}
IDLE_WORKER = {
    "in_flight": False,
    "passes": 0,
    "faults": 0,
    "last_error": None,
    "lag_s": None,
    "last_pass_s": None,
    "prediction_error": None,
    "estimations_deferred": 0,
    # (the in-process service runs its passes on one thread: one "process" per pool, none pending)
    "compute": {"executor": "local", "passes": {"up": 1, "pending": 0}, "predictions": {"up": 1, "pending": 0}},
}
#: the environment of a twin that has estimated none: calm water, no wind known, the default hull
CALM_WATER = {
    "current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0},
    "wind": None,
    "wind_coefficients": {"c_x": 0.7, "c_y": 0.8, "c_n": 0.1, "frontal_area_m2": 4.0, "lateral_area_m2": 12.0,
                          "length_m": 8.45},
    "bias_force": [0.0, 0.0, 0.0],
    "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
}  # fmt: skip
#: the Telemetron at a steady 5 m/s needs d_l_u u + d_q_u u |u| = 50 * 5 + 135 * 25 = 3625 N of
#: surge force; the samples apply 3000 N, so the observer must see the rest as a disturbance
SURGE_DISTURBANCE_N = 3625.0 - 3000.0
M_PER_DEG_LAT = 110_574.3


def revised(api: Api, vessel_id: str, revision: int) -> dict:
    """The twin once it has reached ``revision`` (a pass of the worker's thread)."""
    return wait_until(
        lambda: (t := api.get(f"/v1/vessels/{vessel_id}/twin").json())["revision"] >= revision and t,
        60,
        f"revision {revision} of {vessel_id}",
    )


def test_a_new_vessel_s_twin_is_its_registered_model(api: Api):
    api.register("n")
    r = api.get("/v1/vessels/n/twin")
    assert r.status_code == 200 and r.headers["etag"] == '"1"'
    body = r.json()
    assert isinstance(body.pop("updated_at"), float)
    assert body == {
        "vessel_id": "n",
        "revision": 1,
        "t_s": None,
        "position": None,
        "last_estimation_t_s": None,
        "params": GROUPED_TELEMETRON,
        "estimator": "nominal",
        "uncertainty": None,
        "disturbance_estimate": [0.0, 0.0, 0.0],
        "prediction_error": {},
        "drift_detected": False,
        "estimator_errors": {},
        "environment": CALM_WATER,
        "knowledge": None,  # (no pass yet)
        "worker": {**IDLE_WORKER, "replica": api.services.replica_id},
    }


def test_if_none_match_gets_a_304_while_the_revision_stays(api: Api):
    api.register("e")
    for tag in ('"1"', '"7", "1"', "*"):
        r = api.get("/v1/vessels/e/twin", headers={"If-None-Match": tag})
        assert r.status_code == 304 and r.headers["etag"] == '"1"' and r.content == b"", tag
    assert api.get("/v1/vessels/e/twin", headers={"If-None-Match": '"2"'}).status_code == 200


def test_weights_are_the_baseline_before_any_pass(api: Api):
    api.register("w")
    assert api.get("/v1/vessels/w/weights").json() == {
        "vessel_id": "w",
        "revision": 1,
        "Q": [0.0, 0.0, 8.0, 1.0, 0.0, 40.0],
        "R": [0.05, 0.5],
        "W": [0.0, 0.0, 2.0, 0.5, 0.0, 10.0],
    }


def test_twin_refusals(api: Api):
    gw = api.register("a")
    refused(api.get("/v1/vessels/a/twin", token=None), 401, "authorization")
    refused(api.get("/v1/vessels/b/twin", token=gw), 403, "authorization")
    refused(api.get("/v1/vessels/b/twin"), 404, "vessel_id")
    refused(api.get("/v1/vessels/-b/twin"), 422, "vessel_id")
    refused(api.get("/v1/vessels/a/twin/history", params={"limit": 1001}), 422, "limit")
    refused(api.get("/v1/vessels/a/prediction", params={"horizon": 0}), 422, "horizon")
    body = refused(api.get("/v1/vessels/a/prediction", params={"horizon": 601}), 422, "horizon")
    assert "over the cap of 600" in body["message"] and "ASV_TWIN_MAX_PREDICTION_HORIZON_S" in body["message"]


def test_the_prediction_horizon_cap_is_a_setting(make_api: Callable[..., Api]):
    api = make_api(max_prediction_horizon_s=20)
    api.telemetry("h", samples(20), token=api.register("h"))
    assert len(api.get("/v1/vessels/h/prediction", params={"horizon": 20}).json()["states"]) == 21
    body = refused(api.get("/v1/vessels/h/prediction", params={"horizon": 21}), 422, "horizon")
    assert "21 steps of 1 s is over the cap of 20" in body["message"]


def test_a_pass_publishes_the_next_revision(make_api: Callable[..., Api]):
    api = make_api(update_interval_s=60.0)  # 30 s posted at once within one interval: one pass, no backlog
    gw = api.register("p")
    assert api.telemetry("p", samples(300), token=gw).status_code == 202  # 30 s at 10 Hz, x = 5 t
    twin = revised(api, "p", 2)
    assert twin["revision"] == 2 and twin["t_s"] == pytest.approx(29.9)
    assert twin["position"] == {"t": pytest.approx(29.9), "x": pytest.approx(149.5), "y": 0.0, "psi": 0.0}
    assert twin["disturbance_estimate"][0] == pytest.approx(SURGE_DISTURBANCE_N, rel=0.02)
    assert twin["disturbance_estimate"][1:] == pytest.approx([0.0, 0.0], abs=1.0)
    assert twin["worker"]["passes"] == 1 and twin["worker"]["faults"] == 0 and twin["worker"]["lag_s"] == 0.0
    assert twin["params"] == GROUPED_TELEMETRON  # 30 s: too little for an estimation (min 60 s)
    history = api.get("/v1/vessels/p/twin/history").json()
    assert [r["revision"] for r in history["items"]] == [1, 2] and history["next_since"] is None
    assert history["items"][1] == {k: v for k, v in twin.items() if k not in ("vessel_id", "worker")}
    page = api.get("/v1/vessels/p/twin/history", params={"limit": 1}).json()
    assert [r["revision"] for r in page["items"]] == [1] and page["next_since"] == 1
    rest = api.get("/v1/vessels/p/twin/history", params={"since": 1}).json()
    assert [r["revision"] for r in rest["items"]] == [2]


def test_the_position_follows_the_origin(make_api: Callable[..., Api]):
    api = make_api(update_interval_s=60.0)  # 30 s posted at once within one interval: one pass, no backlog
    api.register("g", origin={"lat": 0.0, "lon": 0.0})
    api.telemetry("g", samples(300))
    twin = revised(api, "g", 2)
    assert twin["position"]["x"] == pytest.approx(149.5)
    assert twin["position"]["lat"] == pytest.approx(149.5 / M_PER_DEG_LAT, rel=1e-4)
    assert api.put("/v1/vessels/g/origin", {"lat": 0.001, "lon": 0.0}).status_code == 200
    moved = api.get("/v1/vessels/g/twin").json()
    assert moved["revision"] == 2  # the same revision, in the new frame
    assert moved["position"]["x"] == pytest.approx(149.5 - 0.001 * M_PER_DEG_LAT, rel=1e-4)
    assert (moved["position"]["lat"], moved["position"]["lon"]) == pytest.approx(
        (twin["position"]["lat"], twin["position"]["lon"]), abs=1e-9
    )


def test_a_prediction_starts_at_the_latest_sample(api: Api):
    api.register("x")
    refused(api.get("/v1/vessels/x/prediction"), 409, "telemetry")
    api.telemetry("x", samples(50))  # the last at t = 4.9, x = 24.5 m
    r = api.get("/v1/vessels/x/prediction", params={"horizon": 5})
    assert r.status_code == 200, r.text
    p = r.json()
    assert p["vessel_id"] == "x" and p["horizon"] == 5 and p["dt_s"] == 1.0
    assert p["t"] == pytest.approx([4.9, 5.9, 6.9, 7.9, 8.9, 9.9])
    assert len(p["states"]) == 6 and all(len(s) == 6 for s in p["states"])
    assert len(p["inputs"]) == 5 and all(len(u) == 2 for u in p["inputs"])
    assert p["states"][0] == pytest.approx([24.5, 0.0, 0.0, 5.0, 0.0, 0.0])
    assert p["states"][-1][0] > 24.5 + 5 * 3.0  # still heading north at some metres a second
    assert p["geodetic"] is None and p["targets"] == []
    assert p["solver_failures"] == 0 and isinstance(p["solver_status"], str)


def test_a_prediction_keeps_its_targets_and_lat_lon(api: Api):
    api.register("y", origin={"lat": 0.0, "lon": 0.0})
    api.telemetry("y", samples(50, t0=10.0))  # the last at t = 14.9, x = 74.5 m
    # a ship reported at x = 300 m 10 s before the latest sample, 1 m/s north: at 310 m at t = 14.9
    target = {"target_id": "257", "t": 4.9, "x": 300.0, "y": 0.0, "sog_mps": 1.0, "cog_rad": 0.0}
    assert api.post("/v1/vessels/y/targets", {"targets": [target]}).json() == {"accepted": 1, "stale": 0, "active": 1}
    p = api.get("/v1/vessels/y/prediction", params={"horizon": 3}).json()
    assert p["targets"] == [{"name": "257", "position": [310.0, 0.0], "velocity": [1.0, 0.0], "length_m": 10.0}]
    assert len(p["geodetic"]) == 4
    assert p["geodetic"][0] == pytest.approx([74.5 / M_PER_DEG_LAT, 0.0], abs=1e-9)


def test_a_stored_revision_that_is_no_valid_twin_is_shown_as_stored_and_fails_its_passes(api: Api):
    """A body written behind the service's back (a negative mass): GET shows it as stored; the
    prediction is refused naming the twin; a pass from it fails, counted in the worker's status."""
    gw = api.register("bad")
    body = api.services.store.revisions.latest("bad").body
    corrupt = {**body, "params": {**body["params"], "m11": -1.0}}
    assert api.services.store.revisions.add("bad", corrupt, None) is not None  # revision 2, not in the directory
    api.services.directory.remove("bad")
    api.services.directory.put_vessel(api.services.store.vessels.get("bad"))
    twin = api.get("/v1/vessels/bad/twin").json()
    assert twin["revision"] == 2 and twin["params"] == {**GROUPED_TELEMETRON, "m11": -1.0}
    assert twin["disturbance_estimate"] == [0.0, 0.0, 0.0] and twin["prediction_error"] == {}
    assert api.get("/v1/vessels/bad/weights").json()["Q"] == [0.0, 0.0, 8.0, 1.0, 0.0, 40.0]
    assert api.get("/v1/vessels/bad/twin/history").json()["items"][1]["params"]["m11"] == -1.0
    api.telemetry("bad", samples(50), token=gw)
    r = refused(api.get("/v1/vessels/bad/prediction"), 409, "twin")
    assert "m11 must be positive" in r["message"]
    worker = wait_until(
        lambda: (w := api.get("/v1/vessels/bad/twin").json()["worker"])["faults"] >= 1 and w, 60, "the pass fails"
    )
    assert worker["last_error"].startswith("ValueError: m11 must be positive") and worker["passes"] == 0
    assert api.get("/v1/vessels/bad/twin").json()["revision"] == 2  # nothing replaces it
