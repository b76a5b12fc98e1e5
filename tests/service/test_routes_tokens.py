"""The tokens router in process: gateway token rotation, read-only tokens issued, listed (no
secrets) and revoked, and what each kind of token may do (README: the admin everything, a gateway
its own vessel, a reader one vessel or the fleet and /metrics)."""

from __future__ import annotations

import pytest

from tests.service.conftest import STORES, Api, refused, samples

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)


def test_read_tokens_are_shown_once_listed_without_secrets_and_revoked(api: Api):
    api.register("a")
    r = api.post("/v1/tokens", {"vessel_id": "a", "label": "dashboard"})
    assert r.status_code == 201
    created = r.json()
    assert created["token"].startswith("ro_") and len(created["token"]) == 3 + 43
    assert len(created["token_id"]) == 32 and int(created["token_id"], 16) >= 0
    assert created["vessel_id"] == "a" and created["label"] == "dashboard"
    fleet = api.post("/v1/tokens", {}).json()
    listed = api.get("/v1/tokens").json()
    assert [t["token_id"] for t in listed] == [created["token_id"], fleet["token_id"]]  # oldest first
    assert listed[0] == {k: created[k] for k in ("token_id", "vessel_id", "label", "created_at")}
    assert listed[1]["vessel_id"] is None and listed[1]["label"] is None
    assert api.get("/v1/vessels/a", token=created["token"]).status_code == 200
    assert api.delete(f"/v1/tokens/{created['token_id']}").status_code == 204
    refused(api.get("/v1/vessels/a", token=created["token"]), 401, "authorization")  # at once
    refused(api.delete(f"/v1/tokens/{created['token_id']}"), 404, "token_id")
    refused(api.delete("/v1/tokens/not-hex"), 422, "token_id")
    assert [t["token_id"] for t in api.get("/v1/tokens").json()] == [fleet["token_id"]]


def test_read_token_refusals(api: Api):
    gw = api.register("a")
    refused(api.post("/v1/tokens", {"vessel_id": "nope"}), 404, "vessel_id")
    refused(api.post("/v1/tokens", {"vessel_id": "a b"}), 422, "vessel_id")
    refused(api.post("/v1/tokens", {"vessel_id": "a"}, token=gw), 403, "authorization")
    refused(api.get("/v1/tokens", token=gw), 403, "authorization")
    assert api.get("/v1/tokens").json() == []


def test_a_vessel_reader_reads_its_vessel_only_and_writes_nothing(api: Api):
    api.register("a")
    api.register("b")
    reader = api.read_token("a")
    for path in ("/v1/vessels/a", "/v1/vessels/a/twin", "/v1/vessels/a/telemetry", "/v1/vessels/a/targets"):
        assert api.get(path, token=reader).status_code == 200, path
    refused(api.get("/v1/vessels/b", token=reader), 403, "authorization")
    refused(api.telemetry("a", samples(2), token=reader), 403, "authorization")
    route = {"waypoints": [[0, 0], [10, 0]], "speeds": [1.0]}
    refused(api.put("/v1/vessels/a/route", route, token=reader), 403, "authorization")
    refused(api.post("/v1/vessels/a/token", token=reader), 403, "authorization")
    refused(api.get("/metrics", token=reader), 403, "authorization")


def test_a_fleet_reader_reads_every_vessel_and_the_metrics(api: Api):
    api.register("a")
    api.register("b")
    fleet = api.read_token()
    assert api.get("/v1/vessels/b/twin", token=fleet).status_code == 200
    assert api.get("/metrics", token=fleet).status_code == 200
    refused(api.telemetry("b", samples(2), token=fleet), 403, "authorization")


def test_rotating_the_gateway_token_ends_the_old_one_at_once(api: Api):
    old = api.register("g")
    reader = api.read_token("g")
    r = api.post("/v1/vessels/g/token", token=old)
    assert r.status_code == 200 and set(r.json()) == {"vessel_id", "gateway_token"}
    new = r.json()["gateway_token"]
    assert new.startswith("gw_") and new != old
    refused(api.telemetry("g", samples(2), token=old), 401, "authorization")
    assert api.telemetry("g", samples(2), token=new).status_code == 202
    assert api.get("/v1/vessels/g", token=reader).status_code == 200  # readers are not affected
    by_admin = api.post("/v1/vessels/g/token").json()["gateway_token"]
    refused(api.get("/v1/vessels/g", token=new), 401, "authorization")
    assert api.get("/v1/vessels/g", token=by_admin).status_code == 200
    refused(api.post("/v1/vessels/other/token", token=by_admin), 403, "authorization")
    refused(api.post("/v1/vessels/other/token"), 404, "vessel_id")
