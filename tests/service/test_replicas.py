"""Several replicas on one store, in process: two apps on one PostgreSQL database (each its own
directory, token cache, worker and stream hub, as two hosts would have) answer alike for every
vessel; the leases share the vessels' passes; SQLite refuses a second replica. (The same with
real processes, kill -9 and nginx: tests/e2e/test_replicas.py.)"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import delete, select, update

from service.store.changes import Change, ChangeKind
from service.store.errors import OriginMoved
from service.store.leases import LeaseLost, LeaseStore, StoreInUse, StoreLock
from service.store.records import IngestBatch, IngestResult
from service.store.repositories import Store
from service.store.tables import leases, make_engine
from tests.service.conftest import Api, samples
from tests.support import wait_until
from twin_core.geodesy import Origin
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

#: how long a test waits for another replica to see a change (a bound on a hang, not the figure:
#: benchmarks/replicas.py measures how soon they do)
SEEN_S = 15.0


@pytest.fixture()
def pair(make_api: Callable[..., Api], postgres: Any) -> tuple[Api, Api]:
    """Two replicas, ``r1`` and ``r2``, on one fresh PostgreSQL database (leases of 1 s)."""
    url = postgres.database()
    return (
        make_api(database_url=url, replica_id="r1", lease_ttl_s=1.0),
        make_api(database_url=url, replica_id="r2", lease_ttl_s=1.0),
    )


def runner(pair: tuple[Api, Api], vessel_id: str) -> list[str]:
    """The replicas whose worker runs the vessel now."""
    return [api.services.replica_id for api in pair if api.services.worker.runs(vessel_id)]


#: the tests of two replicas (PostgreSQL) are in ``make test``, not the fast tier
slow = pytest.mark.slow


@slow
def test_a_vessel_registered_routed_or_deleted_on_one_replica_is_seen_by_the_other(pair: tuple[Api, Api]) -> None:
    a, b = pair
    a.register("v1")
    wait_until(lambda: b.get("/v1/vessels/v1").status_code == 200, SEEN_S, "r2 serves the vessel r1 registered")
    route = {"waypoints": [[0.0, 0.0], [100.0, 0.0]], "speeds": [3.0]}
    assert a.put("/v1/vessels/v1/route", route).status_code == 200
    wait_until(lambda: b.services.directory.vessel("v1").route is not None, SEEN_S, "r2's directory has r1's route")
    assert b.get("/v1/vessels/v1").json()["route"]["waypoints"] == [[0.0, 0.0], [100.0, 0.0]]
    assert a.put("/v1/vessels/v1/origin", {"lat": 63.4, "lon": 10.4}).status_code == 200
    wait_until(lambda: b.services.directory.vessel("v1").origin is not None, SEEN_S, "r2 has the origin")
    assert a.delete("/v1/vessels/v1").status_code == 204
    wait_until(lambda: b.get("/v1/vessels/v1").status_code == 404, SEEN_S, "r2 forgets the deleted vessel")
    assert b.get("/v1/vessels/v1/twin").json()["field"] == "vessel_id"


@slow
def test_a_token_rotated_or_revoked_on_one_replica_is_refused_by_the_other(pair: tuple[Api, Api]) -> None:
    a, b = pair
    old = a.register("v1")
    wait_until(lambda: b.get("/v1/vessels/v1", token=old).status_code == 200, SEEN_S, "r2 takes the token")
    reader = a.read_token("v1")
    assert b.get("/v1/vessels/v1", token=reader).status_code == 200  # (both now cached on r2)
    new = a.post("/v1/vessels/v1/token").json()["gateway_token"]
    wait_until(lambda: b.get("/v1/vessels/v1", token=old).status_code == 401, SEEN_S, "r2 refuses the old token")
    assert b.get("/v1/vessels/v1", token=new).status_code == 200
    assert b.telemetry("v1", samples(3), token=old).status_code == 401
    assert b.telemetry("v1", samples(3), token=new).status_code == 202
    token_id = a.get("/v1/tokens").json()[0]["token_id"]
    assert a.delete(f"/v1/tokens/{token_id}").status_code == 204
    wait_until(lambda: b.get("/v1/vessels/v1", token=reader).status_code == 401, SEEN_S, "r2 refuses the revoked")


@slow
def test_telemetry_posted_to_both_replicas_is_stored_once(pair: tuple[Api, Api]) -> None:
    a, b = pair
    a.register("v1")
    wait_until(lambda: b.get("/v1/vessels/v1").status_code == 200, SEEN_S, "r2 serves the vessel")
    batch = samples(50)
    accepted = duplicates = 0
    for k in range(0, 50, 10):  # each batch to both, and overlapping batches
        for api, part in ((a, batch[k : k + 10]), (b, batch[k : k + 10]), (b, batch[max(k - 5, 0) : k + 5])):
            r = api.telemetry("v1", part)
            assert r.status_code == 202, r.text
            accepted += r.json()["accepted"]
            duplicates += r.json()["duplicates"]
    assert accepted == 50 and duplicates == 50 + 45
    for api in pair:
        assert api.get("/v1/vessels/v1").json()["telemetry_count"] == 50
    assert [s.t for s in a.services.store.telemetry.page("v1", None, None, 100)] == [s["t"] for s in batch]


@slow
def test_lat_lon_converted_about_an_origin_another_replica_just_moved_is_converted_again(pair: tuple[Api, Api]) -> None:
    a, b = pair
    a.register("g", origin={"lat": 0.0, "lon": 0.0})
    wait_until(lambda: b.services.directory.vessel("g") is not None, SEEN_S, "r2 serves g")
    stale = b.services.directory.vessel("g")
    assert a.put("/v1/vessels/g/origin", {"lat": 0.001, "lon": 0.0}).status_code == 200
    wait_until(lambda: b.services.directory.vessel("g").origin == Origin(0.001, 0.0), SEEN_S, "r2 has the move")
    b.services.directory.put_vessel(stale)  # as if r2 had not heard of the move yet
    point = {"t": 1.0, "lat": 0.001, "lon": 0.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0, "tau_u": 0.0, "tau_r": 0.0}
    r = b.telemetry("g", [point])
    assert r.status_code == 202 and r.json()["accepted"] == 1, r.text
    stored = a.services.store.telemetry.page("g", None, None, 10)
    assert [(s.x, s.y) for s in stored] == [pytest.approx((0.0, 0.0), abs=1e-6)]  # on the new origin itself
    assert b.services.directory.vessel("g").origin == Origin(0.001, 0.0)  # (read again)
    # the store's own check: a batch converted about the replaced origin is refused, alone
    rows = [(2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)]
    moved, ok = a.services.store.telemetry.insert_many(
        [IngestBatch("g", rows, Origin(0.0, 0.0)), IngestBatch("g", rows, Origin(0.001, 0.0))]
    )
    assert isinstance(moved, OriginMoved) and isinstance(ok, IngestResult) and ok.accepted == 1


@slow
def test_the_replicas_share_the_vessels_and_each_vessel_runs_on_one(pair: tuple[Api, Api]) -> None:
    a, b = pair
    ids = [f"v{k}" for k in range(6)]
    for vid in ids:
        a.register(vid)

    def shared() -> bool:
        counts = [len(api.services.leases.held) for api in pair]
        return all(len(runner(pair, vid)) == 1 for vid in ids) and counts == [3, 3]

    wait_until(shared, SEEN_S, "three vessels on each replica, each vessel on one")
    for vid in ids:  # every vessel's passes on its runner: revisions numbered once each
        api = a if runner(pair, vid) == ["r1"] else b
        assert api.telemetry(vid, samples(40)).status_code == 202
    for vid in ids:
        wait_until(lambda vid=vid: a.get(f"/v1/vessels/{vid}").json()["revision"] >= 2, 60, f"{vid}'s first pass")
    owners = a.services.leases.store.owners()
    assert sorted(owners) == ids and {owners[vid] for vid in ids} == {"r1", "r2"}
    for vid in ids:
        numbers = [r.revision for r in a.services.store.revisions.history(vid, None, 100)]
        assert numbers == list(range(1, len(numbers) + 1))
        # GET twin on either replica: the same revision; the worker's status on its runner only
        wait_until(
            lambda vid=vid: len({api.get(f"/v1/vessels/{vid}/twin").json()["revision"] for api in pair}) == 1,
            SEEN_S,
            "both replicas serve the latest revision",
        )
        # the worker's status on both: the runner's own, and as the runner last wrote it
        wait_until(
            lambda vid=vid: len({api.get(f"/v1/vessels/{vid}/twin").json()["worker"]["passes"] for api in pair}) == 1,
            SEEN_S,
            "both replicas show the runner's status",
        )
        assert {api.get(f"/v1/vessels/{vid}/twin").json()["worker"]["replica"] for api in pair} == set(
            runner(pair, vid)
        )


@slow
def test_a_stream_on_one_replica_gets_every_revision_the_other_makes(pair: tuple[Api, Api]) -> None:
    a, b = pair
    a.register("v1")
    wait_until(lambda: runner(pair, "v1"), SEEN_S, "a replica runs v1")
    maker, watcher = (a, b) if runner(pair, "v1") == ["r1"] else (b, a)
    wait_until(lambda: watcher.get("/v1/vessels/v1").status_code == 200, SEEN_S, "the watcher serves v1")
    with watcher.client.websocket_connect("/v1/vessels/v1/stream", headers=watcher.auth()) as ws:
        wait_until(lambda: watcher.services.hub.watched("v1"), SEEN_S, "the stream subscribed")
        for k in range(3):  # three passes on the maker (its update interval: 10 s of vessel time)
            assert maker.telemetry("v1", samples(110, t0=11.0 * k)).status_code == 202
            wait_until(
                lambda k=k: maker.services.store.revisions.latest_number("v1") >= k + 2, 60, f"pass {k + 1} stored"
            )
        last = maker.services.store.revisions.latest_number("v1")
        got: list[dict[str, Any]] = []
        while not any(m["type"] == "twin" and m["revision"] == last for m in got):
            got.append(ws.receive_json())
    twins = [m["revision"] for m in got if m["type"] == "twin"]
    assert twins == list(range(2, last + 1))  # every revision, once, in order
    predictions = [m for m in got if m["type"] == "prediction"]
    assert predictions and all(m["revision"] in twins and len(m["states"]) > 1 for m in predictions)
    stored = maker.services.store.revisions.latest_prediction("v1")
    assert stored is not None and stored[0] == last


@slow
def test_a_replica_that_stops_hands_its_vessels_to_the_other(make_api: Callable[..., Api], postgres: Any) -> None:
    url = postgres.database()
    a = make_api(database_url=url, replica_id="r1", lease_ttl_s=1.0)
    for vid in ("v1", "v2"):
        a.register(vid)
    b = make_api(database_url=url, replica_id="r2", lease_ttl_s=1.0)
    wait_until(lambda: len(b.services.leases.held) == 1, SEEN_S, "r2 takes its share")
    a.client.__exit__(None, None, None)  # r1 stops cleanly: its leases are given back at once
    wait_until(lambda: b.services.leases.held == {"v1", "v2"}, SEEN_S, "r2 runs both")
    assert b.services.worker.runs("v1") and b.services.worker.runs("v2")


@slow
def test_an_expired_lease_is_claimed_and_the_old_holder_cannot_store(postgres: Any, tmp_path: Path) -> None:
    for url in (postgres.database(), f"sqlite:///{tmp_path / 'store.db'}"):
        engine = make_engine(url)
        try:
            repo = {name: Store(engine, name) for name in ("r1", "r2")}
            repo["r1"].vessels.create(
                "v", None, "telemetron", {}, "h" * 64, TwinRevision.initial(VesselParams.telemetron())
            )
            s1, s2 = LeaseStore(engine, "r1", 60.0), LeaseStore(engine, "r2", 60.0)
            assert s1.vessel_count() == 1
            with engine.begin() as conn:  # a vessel registered before the leases existed
                conn.execute(delete(leases))
            assert s1.vessel_count() == 0 and s1.claim(5) == []
            s1.add_missing()
            assert s1.vessel_count() == 1 and s1.owners() == {"v": None}
            assert s1.claim(5) == ["v"] and s2.claim(5) == []  # held: not claimable
            assert s1.renew() == {"v"} and s2.renew() == set()
            assert repo["r1"].revisions.add("v", {"x": 1}, 1.0, fenced=True) is not None
            with engine.begin() as conn:  # r1's lease runs out (it stopped renewing)
                conn.execute(update(leases).values(expires_at=0.0))
            assert s2.claim(5) == ["v"]
            with pytest.raises(LeaseLost):
                repo["r1"].revisions.add("v", {"x": 2}, 2.0, fenced=True)
            stored = repo["r2"].revisions.add("v", {"x": 2}, 2.0, fenced=True)
            assert stored is not None and stored[0] == 3
            assert s1.renew() == set() and s2.owners() == {"v": "r2"}
            s2.release(["v"])
            assert s2.owners() == {"v": None} and s1.claim(1, "v") == ["v"]
            assert repo["r1"].vessels.delete("v")
            with engine.connect() as conn:
                assert conn.execute(select(leases)).all() == []
            s1.retire()
        finally:
            engine.dispose()


def test_sqlite_refuses_a_second_replica(make_api: Callable[..., Api], tmp_path: Path) -> None:
    make_api()  # (its store: tmp_path/svc0/asv-twin.db)
    lock = StoreLock(tmp_path / "svc0" / "asv-twin.db")
    with pytest.raises(StoreInUse, match="ASV_TWIN_DATABASE_URL"):
        lock.acquire()


def test_a_change_survives_its_notification() -> None:
    change = Change(ChangeKind.TELEMETRY, "v1", "r1", {"last_t": 12.5})
    assert Change.parse(change.payload()) == change
    with pytest.raises(ValueError):
        Change.parse('{"v": "x"}')


def test_on_sqlite_a_restarted_replica_takes_the_leases_a_killed_one_left_at_once(
    make_api: Callable[..., Api], tmp_path: Path
) -> None:
    url = f"sqlite:///{tmp_path / 'store.db'}"
    first = make_api(database_url=url, replica_id="first")
    first.register("v1")
    first.client.__exit__(None, None, None)
    engine = make_engine(url)
    try:  # as a kill -9 leaves it: the lease still held, for a long while yet
        with engine.begin() as conn:
            conn.execute(update(leases).values(owner="first", expires_at=time.time() + 3600.0))
    finally:
        engine.dispose()
    again = make_api(database_url=url, replica_id="again")
    assert again.services.worker.runs("v1")  # (started: the only replica there can be on the file)
    assert again.services.leases.store.owners() == {"v1": "again"}
