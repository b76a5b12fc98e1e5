"""Several API replicas on one PostgreSQL database, as real processes: two ``uvicorn
service.app:app`` replicas (clients.local_service.LocalService, each with its own data dir and
replica id, one admin token) on a fresh database of the session's throwaway cluster (the
``postgres`` fixture), then the docker-compose topology as processes (PostgreSQL, two replicas,
nginx rendered from deploy/nginx.conf, the gateway simulator). Run with ``pytest -s`` to see the
measured figures (how soon a change is seen by the other replica, takeover times)."""

from __future__ import annotations

import functools
import itertools
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest
import yaml

from clients.failover_gateway import FailoverGateway
from clients.local_postgres import PostgresCluster
from clients.local_ray import RayCluster
from clients.local_service import LocalService, free_port
from clients.synthetic_track import Track
from tests.e2e.helpers import (
    StreamRecorder,
    head,
    history,
    post,
    register,
    seconds_until,
    status,
    stored_t,
    twin,
)
from tests.support import wait_until
from tests.test_compose import interpolate
from tests.topology import COMPOSE_FILE, nginx_in_front

pytestmark = pytest.mark.slow

#: the replicas' lease TTL (s), the default: a dead replica's vessels are free this long after its
#: last heartbeat (shorter ones lapse on a loaded machine, and the vessels move for no reason)
TTL_S = 5.0
#: the worker's update interval (s of vessel time), the default
UPDATE_S = 10.0
#: the issue's targets: a change on one replica seen by the others within 1 s; a dead replica's
#: vessels taken over within one update interval + 5 s
TAKEOVER_TARGET_S = UPDATE_S + 5.0
#: every replica of this module (one worker process each: the machine has few cores; estimations
#: rare: they cost CPU and are not what is tested here)
REPLICA_ENV = {
    "ASV_TWIN_WORKERS": "1",
    "ASV_TWIN_LEASE_TTL_S": str(TTL_S),
    "ASV_TWIN_UPDATE_INTERVAL_S": str(UPDATE_S),
    "ASV_TWIN_ESTIMATION_INTERVAL_S": "600",
}
ASV_TWIN = str(Path(sys.executable).with_name("asv-twin"))
ROUTE = {"waypoints": [[0.0, 0.0], [2000.0, 0.0], [2000.0, 2000.0]], "speeds": [5.0, 4.0]}


# --- the replicas ---------------------------------------------------------------------------------
def replica_id(svc: LocalService) -> str:
    return svc.env["ASV_TWIN_REPLICA_ID"]


def start_replicas(services: Sequence[LocalService]) -> None:
    """Start them all at once, as docker compose does (on a fresh database the first migrates it
    and the others wait for its lock); if one fails, stop every one and fail naming it."""
    errors: dict[str, BaseException] = {}

    def start(svc: LocalService) -> None:
        try:
            svc.start()
        except Exception as exc:  # noqa: BLE001 - reported below, with the log
            errors[replica_id(svc)] = exc

    threads = [threading.Thread(target=start, args=(svc,)) for svc in services]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        logs = "\n".join(f"--- {replica_id(s)}:\n{s.log_tail(30)}" for s in services)
        for svc in services:
            svc.stop()
        raise RuntimeError(f"replicas did not start: {errors}\n{logs}")


def make_replicas(database_url: str, root: Path, names: Sequence[str], admin_token: str) -> list[LocalService]:
    """One LocalService per name (its replica id, and its data dir under ``root``), with REPLICA_ENV."""
    env = {**REPLICA_ENV, "ASV_TWIN_DATABASE_URL": database_url}
    return [
        LocalService(root / name, env={**env, "ASV_TWIN_REPLICA_ID": name}, admin_token=admin_token) for name in names
    ]


@pytest.fixture(scope="module")
def module_replicas(
    postgres: PostgresCluster, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[LocalService, LocalService]]:
    """Replicas A and B on one fresh database, one admin token; stopped after the module."""
    services = make_replicas(
        postgres.database(),
        tmp_path_factory.mktemp("replicas"),
        ["replica-a", "replica-b"],
        "adm_" + secrets.token_urlsafe(24),
    )
    start_replicas(services)
    try:
        yield services[0], services[1]
    finally:
        for svc in services:
            svc.stop()


@pytest.fixture()
def replicas(module_replicas: tuple[LocalService, LocalService]) -> Iterator[tuple[LocalService, LocalService]]:
    """The module's replicas A and B, both running (one that a test killed is started again),
    and no vessel left after the test (the fleet's shares count every vessel: one a failed test
    left would unbalance the next test's)."""
    for svc in module_replicas:
        if svc.proc is None or svc.proc.poll() is not None:
            svc.stop()
            svc.start()
    yield module_replicas
    live = next(s for s in module_replicas if s.proc is not None and s.proc.poll() is None)
    with httpx.Client(base_url=live.url, headers=head(live.admin_token), timeout=30.0) as admin:
        for v in admin.get("/v1/vessels").json():
            assert admin.delete(f"/v1/vessels/{v['vessel_id']}").status_code in (204, 404)


def vessel(svc: LocalService, vessel_id: str) -> dict[str, Any]:
    r = httpx.get(f"{svc.url}/v1/vessels/{vessel_id}", headers=head(svc.admin_token), timeout=30.0)
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


def runs(svc: LocalService, vessel_id: str) -> bool:
    """Does this replica say it runs the vessel's passes? (GET .../twin: its ``worker`` is
    non-null, and names this replica where it names one.)"""
    worker = twin(svc, vessel_id)["worker"]
    return worker is not None and worker.get("replica", replica_id(svc)) == replica_id(svc)


def runners(services: Sequence[LocalService], vessel_id: str) -> list[str]:
    """The replicas that say they run the vessel."""
    return [replica_id(s) for s in services if runs(s, vessel_id)]


class Fleet:
    """Who runs which of ``ids`` (:func:`runners`), the last look kept for a failure's message."""

    def __init__(self, services: Sequence[LocalService], ids: Sequence[str]) -> None:
        self.services = list(services)
        self.ids = list(ids)
        self.share = -(-len(self.ids) // len(self.services))  # (the fair share, rounded up)
        self.last: dict[str, list[str]] = {}

    def shared(self) -> dict[str, list[str]] | None:
        """The vessels of each replica if each vessel is run by one replica and each replica runs
        some, no more than its fair share; else None."""
        self.last = {vid: runners(self.services, vid) for vid in self.ids}
        if not all(len(o) == 1 for o in self.last.values()):
            return None
        by = {replica_id(s): [vid for vid, o in self.last.items() if o == [replica_id(s)]] for s in self.services}
        return by if all(0 < len(v) <= self.share for v in by.values()) else None

    def wait_shared(self, timeout_s: float, what: str, step_s: float = 0.3) -> dict[str, list[str]]:
        try:
            found = wait_until(self.shared, timeout_s, what, step_s)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; who runs which vessel, last seen: {self.last}") from None
        assert found is not None
        return found


def report(what: str, figures: dict[str, tuple[float, float]]) -> None:
    """Print how soon each change was seen (:func:`tests.e2e.helpers.seconds_until`: between the
    start and the end of the look that first saw it). The issue's target (1 s) is measured by
    benchmarks/replicas.py; a test's outcome never depends on the machine's speed (the waits
    only bound a hang)."""
    print(f"\n{what} after (s, the look that first saw it: start-end):")
    for name, (start, end) in figures.items():
        print(f"  {name}: {start:.3f}-{end:.3f}")


def has_revision(rec: StreamRecorder, kind: str, revision: int) -> bool:
    return revision in rec.revisions(kind)


def revised(url: str, token: str, vessel_id: str, at_least: int = 3) -> list[dict[str, Any]] | None:
    """The vessel's history once it has ``at_least`` revisions (the first 100), else None."""
    r = httpx.get(f"{url}/v1/vessels/{vessel_id}/twin/history", headers=head(token), timeout=30.0)
    assert r.status_code == 200, r.text
    items: list[dict[str, Any]] = r.json()["items"]
    return items if len(items) >= at_least else None


def caught_up(svc: LocalService, vessel_id: str, last_t: float) -> bool:
    """Has the vessel's latest revision seen its newest sample?"""
    t_s = twin(svc, vessel_id)["t_s"]
    return t_s is not None and t_s >= last_t - 1e-6


def assert_revisions_in_order(hist: list[dict[str, Any]], vessel_id: str) -> None:
    """Numbered 1, 2, 3 ... (no gap, no duplicate), and no pass's revision older in vessel time
    than the one before. (Not strictly newer: one replica alone may store two at the same t_s, a
    put-off estimation's forced pass that found the window too short to estimate on.)"""
    revs = [h["revision"] for h in hist]
    assert revs == list(range(1, len(revs) + 1)), (vessel_id, revs)
    ts = [h["t_s"] for h in hist if h["t_s"] is not None]
    assert all(after >= before for before, after in itertools.pairwise(ts)), (vessel_id, ts)


def samples_of(body: bytes) -> list[dict[str, Any]]:
    samples: list[dict[str, Any]] = json.loads(body)["samples"]
    return samples


# --- 1a. the directory ----------------------------------------------------------------------------
def test_registration_route_origin_and_deletion_on_one_are_seen_by_the_other(replicas):
    """Each change made on A is seen on B (and one made on B on A), however long that takes (the
    waits only bound a hang); how soon is printed, not asserted (the 1 s target is
    benchmarks/replicas.py's to measure)."""
    a, b = replicas
    admin = a.admin_token
    vid = "dir-1"
    path = f"/v1/vessels/{vid}"
    assert status(b.url, path, admin) == 404

    old_token = register(a, vid)
    seen = seconds_until(lambda: status(b.url, path, admin) == 200, 30, "B serves the vessel registered on A")
    assert vid in [v["vessel_id"] for v in httpx.get(f"{b.url}/v1/vessels", headers=head(admin)).json()]
    assert twin(b, vid)["revision"] == 1
    assert status(b.url, path, old_token) == 200

    r = httpx.put(f"{a.url}{path}/route", json=ROUTE, headers=head(admin))
    assert r.status_code == 200, r.text
    route = r.json()["route"]
    assert route is not None
    routed = seconds_until(lambda: vessel(b, vid)["route"] == route, 30, "B has the route put on A")

    r = httpx.put(f"{a.url}{path}/origin", json={"lat": 63.44, "lon": 10.38}, headers=head(admin))
    assert r.status_code == 200, r.text
    origin = r.json()["origin"]
    placed = seconds_until(lambda: vessel(b, vid)["origin"] == origin, 30, "B has the origin put on A")
    assert vessel(b, vid)["route"] == vessel(a, vid)["route"]

    assert status(a.url, path, admin, "DELETE") == 204
    gone = seconds_until(lambda: status(b.url, path, admin) == 404, 30, "B forgets the vessel deleted on A")
    assert status(b.url, f"{path}/twin", admin) == 404

    # registered again, on B this time: A serves the new one, and the old gateway token is refused on both
    new_token = register(b, vid)
    again = seconds_until(lambda: status(a.url, path, admin) == 200, 30, "A serves the vessel registered again on B")
    assert vessel(a, vid)["route"] is None and vessel(a, vid)["origin"] is None
    assert status(a.url, path, new_token) == 200
    assert status(a.url, path, old_token) == 401 and status(b.url, path, old_token) == 401

    figures = {"registered": seen, "route": routed, "origin": placed, "deleted": gone, "registered again": again}
    report("seen by the other replica", figures)


# --- 1b. telemetry to both ------------------------------------------------------------------------
def test_one_vessels_telemetry_posted_to_both_is_stored_once(replicas):
    a, b = replicas
    vid = "dup-1"
    token = register(a, vid)
    wait_until(lambda: status(b.url, f"/v1/vessels/{vid}", token) == 200, 30, "B serves the vessel")
    track = Track(seed=3)
    batches = [track.next_body(50) for _ in range(16)]  # t 0.0 .. 79.9
    samples = [samples_of(body) for body in batches]
    # each batch to both replicas at once (which one first alternates), and after every second
    # batch one that overlaps it and the one before (half resent, to one replica or the other)
    rounds: list[list[tuple[LocalService, bytes]]] = []
    for k, body in enumerate(batches):
        rounds.append([(a, body), (b, body)] if k % 2 == 0 else [(b, body), (a, body)])
        if k % 2 == 1:
            overlap = json.dumps({"samples": samples[k - 1][25:] + samples[k][:25]}).encode()
            rounds.append([((a, b)[(k // 2) % 2], overlap)])

    acks: list[dict[str, Any]] = []
    with ThreadPoolExecutor(2) as pool:
        for group in rounds:
            for r in pool.map(lambda sent: post(sent[0], vid, token, sent[1]), group):
                assert r.status_code == 202, r.text
                acks.append(r.json())

    expected = sorted({s["t"] for batch in samples for s in batch})
    sent = sum(len(samples_of(body)) for group in rounds for _, body in group)
    accepted = sum(x["accepted"] for x in acks)
    duplicates = sum(x["duplicates"] for x in acks)
    print(f"\n{sent} samples sent to two replicas: {accepted} accepted, {duplicates} duplicates")
    assert accepted == len(expected) == 800
    assert accepted + duplicates == sent
    from_a, from_b = stored_t(a, vid), stored_t(b, vid)
    assert from_a == expected
    assert from_b == expected
    assert vessel(a, vid)["telemetry_count"] == vessel(b, vid)["telemetry_count"] == len(expected)
    assert vessel(b, vid)["last_t"] == pytest.approx(expected[-1])


# --- 1c. the stream -------------------------------------------------------------------------------
def test_a_stream_on_one_replica_gets_every_revision_and_prediction_the_other_makes(replicas):
    a, b = replicas
    vid = "stream-1"
    token = register(a, vid)
    assert httpx.put(f"{a.url}/v1/vessels/{vid}/route", json=ROUTE, headers=head(token)).status_code == 200
    owner_id = wait_until(lambda: (r := runners(replicas, vid)) and len(r) == 1 and r[0], 30, "one replica runs it")
    owner, viewer = (a, b) if owner_id == replica_id(a) else (b, a)
    track = Track(seed=4)
    last_t = 0.0
    with StreamRecorder(viewer.url, vid, token) as far, StreamRecorder(owner.url, vid, token) as near:
        for k in range(8):  # 60 s of vessel time, to either replica: several passes
            body = track.next_body(75)
            last_t = samples_of(body)[-1]["t"]
            r = post((owner, viewer)[k % 2], vid, token, body)
            assert r.status_code == 202, r.text
            time.sleep(0.3)
        wait_until(lambda: caught_up(owner, vid, last_t), 120, "the twin caught up with the telemetry", step_s=0.5)
        latest = twin(owner, vid)["revision"]
        for rec, where in ((far, "the other replica"), (near, "the replica that runs it")):
            for kind in ("twin", "prediction"):
                wait_until(
                    functools.partial(has_revision, rec, kind, latest), 30, f"{kind} {latest} on the stream of {where}"
                )
        moved = runners(replicas, vid) != [owner_id]

    assert far.error is None and near.error is None, (far.error, near.error)
    got = far.revisions()
    print(f"\nstream on {replica_id(viewer)} (the vessel run by {owner_id}, moved since: {moved}): revisions {got}")
    assert len(got) >= 3, got
    assert got == list(range(got[0], latest + 1)), f"gaps or duplicates: {got}"
    assert near.revisions() == got, (near.revisions(), got)
    assert far.revisions("prediction") == got, far.revisions("prediction")
    # the messages are the stored revisions
    stored = {h["revision"]: h for h in history(viewer, vid)}
    for m in far.of_type("twin"):
        assert m["t_s"] == stored[m["revision"]]["t_s"] and m["params"] == stored[m["revision"]]["params"]
    for m in far.of_type("prediction"):
        assert len(m["states"]) == len(m["inputs"]) + 1 and len(m["states"][0]) == 6
    assert_revisions_in_order(list(stored.values()), vid)


def test_a_stream_on_a_replica_that_fell_behind_gets_each_revision_once(replicas):
    """The other replica's process paused (SIGSTOP, as a long GC pause or a starved CPU would) while
    the one that runs the vessel stores several revisions: once it goes on, its stream clients
    should get each of them, once, in order."""
    a, b = replicas
    vid = "stream-2"
    token = register(a, vid)
    owner_id = wait_until(lambda: (r := runners(replicas, vid)) and len(r) == 1 and r[0], 30, "one replica runs it")
    owner, viewer = (a, b) if owner_id == replica_id(a) else (b, a)
    assert viewer.proc is not None
    track = Track(seed=7)
    for _ in range(12):  # 90 s of vessel time at once: a backlog, caught up a pass at a time
        body = track.next_body(75)
        assert post(owner, vid, token, body).status_code == 202
    last_t = samples_of(body)[-1]["t"]
    with StreamRecorder(viewer.url, vid, token) as far:
        before = twin(owner, vid)["revision"]
        os.kill(viewer.proc.pid, signal.SIGSTOP)
        try:
            wait_until(lambda: twin(owner, vid)["revision"] >= before + 3, 60, "revisions while the other is paused")
        finally:
            os.kill(viewer.proc.pid, signal.SIGCONT)
        wait_until(lambda: caught_up(owner, vid, last_t), 120, "the twin caught up with the telemetry", step_s=0.5)
        latest = twin(owner, vid)["revision"]
        wait_until(lambda: latest in far.revisions(), 30, f"revision {latest} on the stream of the paused replica")
        got = far.revisions()
    print(f"\nstream on {replica_id(viewer)}, paused while {owner_id} stored revisions {before + 1}..: {got}")
    assert got[0] <= before + 1 and got == list(range(got[0], latest + 1)), f"gaps or duplicates: {got}"


# --- 1d. tokens -----------------------------------------------------------------------------------
def test_a_token_rotated_or_revoked_on_one_is_refused_by_the_other(replicas):
    """A gateway token rotated on either replica, and a read-only token revoked on A, are refused
    by the other, which had them cached, however long that takes (the waits only bound a hang);
    how soon is printed, not asserted (the 1 s target is benchmarks/replicas.py's to measure)."""
    a, b = replicas
    admin = a.admin_token
    vid = "tok-1"
    path = f"/v1/vessels/{vid}"
    old = register(a, vid)
    wait_until(lambda: status(b.url, path, old) == 200, 30, "B accepts the gateway token")
    assert status(b.url, path, old) == 200  # (B has it cached now)

    r = httpx.post(f"{a.url}{path}/token", headers=head(admin))
    assert r.status_code == 200, r.text
    new = r.json()["gateway_token"]
    assert status(a.url, path, old) == 401
    rotated = seconds_until(lambda: status(b.url, path, old) == 401, 30, "B refuses the token rotated on A")
    assert status(b.url, path, new) == 200
    assert post(b, vid, new, Track(seed=5).next_body(10)).status_code == 202

    # the gateway rotates its own token, on B: A refuses the one it had cached
    assert status(a.url, path, new) == 200
    r = httpx.post(f"{b.url}{path}/token", headers=head(new))
    assert r.status_code == 200, r.text
    newest = r.json()["gateway_token"]
    rotated_back = seconds_until(lambda: status(a.url, path, new) == 401, 30, "A refuses the token rotated on B")
    assert status(a.url, path, newest) == 200 and status(b.url, path, newest) == 200

    # a read-only token, used on B (cached there), revoked on A
    r = httpx.post(f"{a.url}/v1/tokens", json={"vessel_id": vid, "label": "viewer"}, headers=head(admin))
    assert r.status_code == 201, r.text
    read, token_id = r.json()["token"], r.json()["token_id"]
    wait_until(lambda: status(b.url, f"{path}/twin", read) == 200, 30, "B accepts the read-only token")
    assert status(b.url, f"{path}/twin", read) == 200
    assert status(b.url, f"{path}/telemetry", read, "POST", content=b"{}") == 403  # read-only
    assert status(a.url, f"/v1/tokens/{token_id}", admin, "DELETE") == 204
    revoked = seconds_until(lambda: status(b.url, f"{path}/twin", read) == 401, 30, "B refuses the revoked token")
    assert status(a.url, f"{path}/twin", read) == 401

    figures = {"rotated on A": rotated, "rotated on B": rotated_back, "revoked on A": revoked}
    report("refused by the other replica", figures)


# --- 1e. each vessel's passes run once ------------------------------------------------------------
def test_each_vessels_passes_run_on_one_replica_and_the_two_share_the_fleet(replicas):
    a, b = replicas
    ids = [f"share-{i}" for i in range(1, 7)]
    tokens = {vid: register((a, b)[i % 2], vid) for i, vid in enumerate(ids)}
    tracks = {vid: Track(seed=20 + i) for i, vid in enumerate(ids)}
    last_t: dict[str, float] = {}
    for r in range(8):  # 40 s of vessel time each, each batch to one replica or the other
        for i, vid in enumerate(ids):
            body = tracks[vid].next_body(50)
            last_t[vid] = samples_of(body)[-1]["t"]
            resp = post((a, b)[(r + i) % 2], vid, tokens[vid], body)
            assert resp.status_code == 202, resp.text
        time.sleep(0.2)

    fleet = Fleet(replicas, ids)
    owners = fleet.wait_shared(120, "each vessel run by one replica, the fleet shared between the two")
    wait_until(lambda: all(caught_up(a, vid, last_t[vid]) for vid in ids), 180, "every twin caught up", step_s=0.5)
    print("\nwho runs which vessel:", owners, "then", fleet.shared())
    for vid in ids:
        hist = history(b, vid)
        assert len(hist) >= 3, (vid, hist)
        assert_revisions_in_order(hist, vid)
    for svc in replicas:
        text = httpx.get(f"{svc.url}/metrics", headers=head(svc.admin_token)).text
        lost = [line for line in text.splitlines() if line.startswith("asv_twin_lease_lost_total")]
        assert all(float(line.rsplit(" ", 1)[1]) == 0 for line in lost), lost


# --- 1f. kill -9 of a replica during ingestion ----------------------------------------------------
def test_kill_9_of_a_replica_during_ingestion_loses_no_acknowledged_sample_and_the_other_takes_over(replicas):
    a, b = replicas
    ids = [f"kill-{i}" for i in range(1, 5)]
    tokens = {vid: register((a, b)[i % 2], vid) for i, vid in enumerate(ids)}

    fleet = Fleet(replicas, ids)
    fleet.wait_shared(120, "each vessel run by one replica, the fleet shared between the two")
    # batches of 20 samples (2 s of vessel time) every 0.2 s
    ingestion = FailoverGateway([s.url for s in replicas], tokens, 20, 0.2, seed=40, catch_up=False).start()
    try:
        wait_until(lambda: all(twin(b, vid)["revision"] >= 3 for vid in ids), 120, "passes of every vessel")
        by = fleet.wait_shared(120, "each vessel run by one replica, the fleet shared between the two")
        victims = by[replica_id(a)]
        a.stop(kill=True)
        killed = time.monotonic()

        taken: dict[str, tuple[float, int]] = {}  # vessel -> (s after the kill, the revision then)
        new_revision: dict[str, float] = {}

        def progress() -> bool:
            for vid in victims:
                if vid not in taken and runs(b, vid):
                    taken[vid] = (time.monotonic() - killed, twin(b, vid)["revision"])
                elif vid in taken and vid not in new_revision and twin(b, vid)["revision"] > taken[vid][1]:
                    new_revision[vid] = time.monotonic() - killed
            return len(new_revision) == len(victims)

        wait_until(progress, 180, "the survivor took the dead replica's vessels over and made new revisions", 0.05)
        takeover = {vid: round(taken[vid][0], 2) for vid in victims}
        first_revision = {vid: round(new_revision[vid], 2) for vid in victims}
        print(
            f"\nkill -9 of {replica_id(a)} (ran {victims}; ttl {TTL_S} s, update interval {UPDATE_S} s): "
            f"{replica_id(b)} runs them after {takeover} s, its first new revision after {first_revision} s "
            f"(the issue's target: {TAKEOVER_TARGET_S} s)"
        )
        # keep sending a little after the takeover (the survivor runs all four now)
        sent_before = {vid: len(ingestion.acked[vid]) for vid in ids}
        wait_until(lambda: all(len(ingestion.acked[vid]) > sent_before[vid] + 40 for vid in ids), 60, "ingestion")
    finally:
        ingestion.stop()

    assert ingestion.refusals == [], ingestion.refusals[:5]
    assert a.url in ingestion.dead
    lost = {}
    for vid in ids:
        stored = stored_t(b, vid)
        assert stored == sorted(set(stored)), "each t stored once"
        lost[vid] = len(set(ingestion.acked[vid]) - set(stored))
    acked = sum(len(v) for v in ingestion.acked.values())
    print(
        f"{acked} samples acknowledged, {ingestion.failed} failed requests "
        f"({ingestion.resent} batches resent to the survivor), lost: {lost}"
    )
    assert sum(lost.values()) == 0, lost
    # the survivor runs them once their leases expire (printed; the target, one update
    # interval + 5 s, is measured by benchmarks/replicas.py: a test's outcome never depends on the
    # machine's speed, and the wait for the takeover only bounds a hang)
    assert min(takeover.values()) >= TTL_S * 0.5, takeover  # (not before the dead one's leases ran out)
    for vid in ids:
        assert runners([b], vid) == [replica_id(b)]

    # the killed replica comes back (same id, port and data dir): the fleet is shared again
    a.start()
    restarted = time.monotonic()
    shared = fleet.wait_shared(120, "the fleet shared again after the replica came back", step_s=0.1)
    print(f"{replica_id(a)} restarted: the fleet shared again after {time.monotonic() - restarted:.2f} s: {shared}")
    for vid in ids:
        assert_revisions_in_order(history(a, vid), vid)


# --- 1g. SQLite: one replica --------------------------------------------------------------------
def test_a_second_replica_on_one_sqlite_store_refuses_to_start(service_factory, tmp_path):
    first = service_factory(env={"ASV_TWIN_WORKERS": "1"}, name="sqlite")
    token = register(first, "solo-1")
    env = {
        **os.environ,
        "ASV_TWIN_DATA_DIR": str(first.data_dir),
        "ASV_TWIN_ADMIN_TOKEN": first.admin_token,
        "ASV_TWIN_RERUN": "off",
        "ASV_TWIN_WORKERS": "1",
    }
    env.pop("ASV_TWIN_DATABASE_URL", None)
    proc = subprocess.run(
        [ASV_TWIN, "serve", "--port", str(free_port())], env=env, capture_output=True, text=True, timeout=120
    )
    print(f"\nasv-twin serve beside another on one SQLite store: exit {proc.returncode}: {proc.stderr.strip()}")
    assert proc.returncode == 2, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert "PostgreSQL" in proc.stderr and "ASV_TWIN_DATABASE_URL" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr

    # the app refuses too, as uvicorn runs it (the lock is the app's, not only the command's)
    second = LocalService(first.data_dir, env={"ASV_TWIN_WORKERS": "1"}, log_path=tmp_path / "second.log")
    try:
        with pytest.raises(RuntimeError, match="exited"):
            second.start(timeout_s=120)
    finally:
        second.stop()
    assert "PostgreSQL" in (tmp_path / "second.log").read_text()

    # the first one kept serving
    assert status(first.url, "/v1/vessels/solo-1", token) == 200
    assert post(first, "solo-1", token, Track(seed=6).next_body(20)).status_code == 202
    assert twin(first, "solo-1")["worker"] is not None


# --- 2. the docker-compose topology as processes ------------------------------------------------
def test_the_compose_topology_as_processes(postgres: PostgresCluster, ray_head: RayCluster, tmp_path: Path) -> None:
    """docker-compose.yml's services as processes: the session's PostgreSQL for ``postgres``, a
    ``ray start --head`` for ``ray-head`` (the session's, clients.local_ray), api-1 and api-2 with their environment
    from the file (the database URL and the Ray address pointing at those, the data dir and admin
    token LocalService's: both replicas' passes on the one Ray cluster), nginx on deploy/nginx.conf
    in front of them, and the gateway simulator with the file's command line pointed at nginx (a
    shorter voyage)."""
    compose = yaml.safe_load(COMPOSE_FILE.read_text())["services"]
    admin_token = "adm_" + secrets.token_urlsafe(24)
    outer = {"ASV_TWIN_ADMIN_TOKEN": admin_token, "RAY_AUTH_TOKEN": ray_head.token}
    url = postgres.database()
    names = ["api-1", "api-2"]
    services = []
    for name in names:
        env = {k: interpolate(str(v), outer) for k, v in compose[name]["environment"].items()}
        assert env.pop("ASV_TWIN_ADMIN_TOKEN") == admin_token
        env.pop("ASV_TWIN_DATA_DIR")
        assert env["ASV_TWIN_REPLICA_ID"] == name
        env["ASV_TWIN_DATABASE_URL"] = url  # the cluster, not the compose network's postgres
        assert env["ASV_TWIN_EXECUTOR"] == "ray"
        env["ASV_TWIN_RAY_ADDRESS"] = ray_head.address  # this host's head, not the compose network's
        assert env.pop("RAY_AUTH_TOKEN") == ray_head.token  # (the head's, as the file passes it)
        env.update(ray_head.env())
        env["ASV_TWIN_WORKERS"] = "1"  # (the machine has few cores)
        services.append(LocalService(tmp_path / name, env=env, admin_token=admin_token))
    try:
        start_replicas(services)
        with nginx_in_front([("127.0.0.1", s.port) for s in services], tmp_path / "nginx") as port:
            lb = f"http://127.0.0.1:{port}"
            command = list(compose["gateway"]["command"])
            assert command[:2] == ["asv-twin", "gateway-sim"]
            command[command.index("--url") + 1] = lb
            command[command.index("--duration") + 1] = "120"  # (600 in the file)
            n = int(command[command.index("--vessels") + 1])
            ids = [f"sim-{i}" for i in range(1, n + 1)]
            gateway_env = {
                **os.environ,
                **{k: interpolate(str(v), outer) for k, v in compose["gateway"]["environment"].items()},
            }
            out_path = tmp_path / "gateway.out"
            with open(out_path, "w") as out:
                gateway = subprocess.Popen(
                    [ASV_TWIN, *command[1:]], env=gateway_env, stdout=out, stderr=subprocess.STDOUT
                )
            try:
                wait_until(
                    lambda: status(lb, f"/v1/vessels/{ids[0]}", admin_token) == 200, 120, "the gateway registered"
                )
                with StreamRecorder(lb, ids[0], admin_token) as rec:  # the WebSocket upgrade through nginx
                    gateway.wait(timeout=300)
                    wait_until(lambda: len(rec.revisions()) >= 2, 60, "revisions on the stream through nginx")
                    wait_until(lambda: rec.revisions("prediction"), 60, "a prediction on the stream through nginx")
            finally:
                if gateway.poll() is None:
                    gateway.kill()
                    gateway.wait()
            output = out_path.read_text()
            print(
                f"\ngateway-sim through nginx ({' '.join(command[2:])}), exit {gateway.returncode}:\n{output[-1500:]}"
            )
            assert gateway.returncode == 0, output[-3000:]
            assert rec.error is None, rec.error
            got = rec.revisions()
            assert got == list(range(got[0], got[-1] + 1)), got

            # (the worker catches up after the voyage: the simulator's own NMPC took the CPU meanwhile)
            for vid in ids:
                hist = wait_until(functools.partial(revised, lb, admin_token, vid), 120, f"revisions of {vid}", 0.5)
                assert hist is not None
                assert_revisions_in_order(hist, vid)
            fleet = Fleet(services, ids)
            owners = fleet.wait_shared(30, "each vessel run by one replica")
            telemetry = (
                'asv_twin_http_requests_total{method="POST",route="/v1/vessels/{vessel_id}/telemetry",status="202"}'
            )
            posts = {replica_id(s): metric_value(s, telemetry) for s in services}
            print(f"who runs which vessel: {owners}; telemetry batches taken by each replica: {posts}")
            assert all(v > 0 for v in posts.values()), posts
            passes = {replica_id(s): metric_value(s, 'asv_twin_worker_passes_total{executor="ray"}') for s in services}
            assert sum(passes.values()) > 0, passes  # (on the Ray cluster)
    finally:
        for svc in services:
            svc.stop()


def metric_value(svc: LocalService, series: str) -> float:
    text = httpx.get(f"{svc.url}/metrics", headers=head(svc.admin_token), timeout=30.0).text
    return sum(float(line.rsplit(" ", 1)[1]) for line in text.splitlines() if line.startswith(series + " "))
