"""Two API replicas on one PostgreSQL database: the figures tests/e2e/test_replicas.py prints but must
not assert (a test's outcome never depends on the machine's speed), measured against issue 15's
targets.

Two replicas (A and B) on a fresh database of a throwaway PostgreSQL cluster
(benchmarks/_server.running_replicas: ``uvicorn service.app:app`` child processes, one admin
token, replica ids bench-1 and bench-2, their worker processes warmed up first), the lease TTL and
the update interval set explicitly (``--ttl``, ``--interval``: the service's defaults, 5 s and 10 s).

1. **propagation** (target: a change made on one replica seen by the other within 1 s), ``--repeat``
   times each: a vessel registered on A (B's first 200 from GET /v1/vessels/{id}); a route put on A
   (B's GET shows it); the gateway token rotated on A after B served it (B's first 401 to the old
   one); a read-only token made on A and revoked there after B served it (B's first 401); the vessel
   deleted on A (B's first 404). From the arrival of A's 2xx answer to the END of B's first request
   that shows the change (B polled in a tight loop over one keep-alive connection; the start of that
   request is kept too: the change became visible between the start of the request before it and
   that end).
2. **stream across replicas**: a WebSocket stream client on the replica that runs a vessel (GET
   .../twin ``worker.replica``) and one on the other; telemetry posted (11 s of 10 Hz samples at a
   time, to the replicas in turn) to drive ``--revisions`` revisions; per revision the delay between
   the two clients' receipt (other minus runner), and whether each revision the store holds was
   received once on both (missing, duplicates).
3. **kill -9 takeover** (targets: taken over within one update interval + 5 s; 0 acknowledged
   samples lost), ``--kills`` times: ``--vessels`` vessels shared by the two, a gateway thread
   posting each vessel's telemetry (10 Hz, 1 s batches, ``--speedup`` x real time) to the replicas
   in turn, a failed batch resent to the other; SIGKILL of one replica (A, then B, ...) once every
   vessel has a pass; from the kill to (a) the survivor running each of the dead one's vessels (its
   GET .../twin ``worker.replica`` is the survivor) and (b) the survivor's first new revision of it;
   then every acknowledged (202) sample must be stored (paged through GET .../telemetry on the
   survivor): lost = acknowledged - stored. The killed replica is started again on the same database
   (same id, port and data dir) and waited for until the fleet is shared again, before the next.

Prints the conditions (code version, TTL, interval, workers, cores, load average before and after),
a Markdown table per section and a line per target (met / missed, with the numbers); ``--out``
writes every figure as JSON. Every process started here is stopped on exit (Ctrl-C included).

    .venv/bin/python benchmarks/replicas.py [--repeat 20] [--revisions 10] [--kills 3] [--vessels 4]
        [--ttl 5] [--interval 10] [--workers 1] [--speedup 1] [--env KEY=VALUE] [--out runs/bench/replicas.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import signal
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import httpx
from websockets.typing import Subprotocol

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _server import (
    Replicas,
    Service,
    code_version,
    markdown_table,
    parse_env,
    percentile,
    running_replicas,
    write_json,
)

from clients.failover_gateway import FailoverGateway
from clients.local_service import LocalService
from clients.synthetic_track import Track

#: the issue's target: a change on one replica seen by the others within this [s]
PROPAGATION_TARGET_S = 1.0
#: a wait that only bounds a hang [s] (a change not seen by then counts as missed)
HANG_S = 30.0
ROUTE = {"waypoints": [[0.0, 0.0], [2000.0, 0.0], [2000.0, 2000.0]], "speeds": [5.0, 4.0]}
KINDS = ("registered", "route", "token rotated", "read token revoked", "deleted")


def head(token: str) -> dict[str, str]:
    """The Authorization header of ``token``."""
    return {"authorization": f"Bearer {token}"}


def summary(values: Sequence[float]) -> dict[str, float]:
    """n, median, p90, max (nan for none)."""
    return {
        "n": len(values),
        "median": statistics.median(values) if values else float("nan"),
        "p90": percentile(values, 90),
        "max": max(values) if values else float("nan"),
    }


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# --- 1. propagation ---------------------------------------------------------------------------------
def first_seen(
    client: httpx.Client,
    method: str,
    path: str,
    token: str,
    seen: Callable[[httpx.Response], bool],
    since: float,
    timeout_s: float = HANG_S,
) -> dict[str, Any]:
    """Poll ``method path`` on ``client`` (one keep-alive connection) with no pause until ``seen``
    of its answer; the start and end of that request in s after ``since`` (perf_counter) and the
    requests made; ``end`` None if not seen within ``timeout_s``."""
    looks = 0
    while True:
        start = time.perf_counter()
        r = client.request(method, path, headers=head(token))
        end = time.perf_counter()
        looks += 1
        if seen(r):
            return {"start": start - since, "end": end - since, "looks": looks}
        if end - since > timeout_s:
            return {"start": None, "end": None, "looks": looks, "last_status": r.status_code}


def ok(r: httpx.Response, *expected: int) -> httpx.Response:
    if r.status_code not in expected:
        raise RuntimeError(f"{r.request.method} {r.request.url.path}: {r.status_code} {r.text[:300]}")
    return r


def propagation_round(a: Service, b: Service, k: int) -> dict[str, dict[str, Any]]:
    """One of each change on A, how soon B shows it (:func:`first_seen`)."""
    admin = a.admin_token
    vid = f"prop-{k}"
    path = f"/v1/vessels/{vid}"
    out: dict[str, dict[str, Any]] = {}
    with httpx.Client(base_url=a.url, timeout=30.0) as ca, httpx.Client(base_url=b.url, timeout=30.0) as cb:
        ok(cb.get(path, headers=head(admin)), 404)  # (B has been asked, and said no)

        r = ok(ca.post("/v1/vessels", json={"vessel_id": vid, "model": "telemetron"}, headers=head(admin)), 201)
        t = time.perf_counter()
        gateway = r.json()["gateway_token"]
        out["registered"] = first_seen(cb, "GET", path, admin, lambda r: r.status_code == 200, t)

        r = ok(ca.put(f"{path}/route", json=ROUTE, headers=head(admin)), 200)
        t = time.perf_counter()
        route = r.json()["route"]
        out["route"] = first_seen(
            cb, "GET", path, admin, lambda r: r.status_code == 200 and r.json().get("route") == route, t
        )

        ok(cb.get(path, headers=head(gateway)), 200)  # B served the old gateway token (cached there)
        ok(ca.post(f"{path}/token", headers=head(admin)), 200)
        t = time.perf_counter()
        out["token rotated"] = first_seen(cb, "GET", path, gateway, lambda r: r.status_code == 401, t)

        r = ok(ca.post("/v1/tokens", json={"vessel_id": vid, "label": "bench"}, headers=head(admin)), 201)
        read, token_id = r.json()["token"], r.json()["token_id"]
        served = first_seen(cb, "GET", f"{path}/twin", read, lambda r: r.status_code == 200, time.perf_counter())
        if served["end"] is None:
            raise RuntimeError(f"B did not accept the read-only token made on A within {HANG_S} s")
        ok(ca.delete(f"/v1/tokens/{token_id}", headers=head(admin)), 204)
        t = time.perf_counter()
        out["read token revoked"] = first_seen(cb, "GET", f"{path}/twin", read, lambda r: r.status_code == 401, t)

        ok(ca.delete(path, headers=head(admin)), 204)
        t = time.perf_counter()
        out["deleted"] = first_seen(cb, "GET", path, admin, lambda r: r.status_code == 404, t)
    return out


def measure_propagation(reps: Replicas, repeat: int) -> dict[str, Any]:
    a, b = reps.services[0], reps.services[1]
    rounds = []
    for k in range(1, repeat + 1):
        rounds.append(propagation_round(a, b, k))
    per_kind: dict[str, Any] = {}
    for kind in KINDS:
        looks = [r[kind] for r in rounds]
        ends = [x["end"] for x in looks if x["end"] is not None]
        starts = [x["start"] for x in looks if x["start"] is not None]
        per_kind[kind] = {
            "end_s": summary(ends),
            "start_s": summary(starts),
            "not_seen": sum(x["end"] is None for x in looks),
            "over_target": sum(x["end"] is None or x["end"] > PROPAGATION_TARGET_S for x in looks),
            "looks_median": statistics.median(x["looks"] for x in looks),
            "raw": looks,
        }
    return {"repeat": repeat, "kinds": per_kind}


def print_propagation(res: dict[str, Any]) -> None:
    n = res["repeat"]
    print(f"\n## 1. Propagation: a change on A seen by B ({n} of each; s from A's answer)\n")
    rows = []
    for kind, d in res["kinds"].items():
        e, s = d["end_s"], d["start_s"]
        rows.append(
            [
                kind,
                e["median"] * 1e3,
                e["p90"] * 1e3,
                e["max"] * 1e3,
                s["median"] * 1e3,
                s["max"] * 1e3,
                f"{d['looks_median']:g}",
                f"{d['over_target']} / {n}" + (f" ({d['not_seen']} not in {HANG_S:g} s)" if d["not_seen"] else ""),
            ]
        )
    print(
        markdown_table(
            [
                "change on A",
                "seen by B [ms]: median",
                "p90",
                "max",
                "start of that look [ms]: median",
                "max",
                "looks (median)",
                f"> {PROPAGATION_TARGET_S:g} s",
            ],
            rows,
        )
    )


# --- 2. the stream across replicas ------------------------------------------------------------------
class TimedStream:
    """A vessel's WebSocket stream at ``url`` with ``token``: each message (JSON) with the
    perf_counter time it was received, appended by a thread; a context manager."""

    def __init__(self, url: str, vessel_id: str, token: str) -> None:
        self.address = f"{url.replace('http://', 'ws://', 1)}/v1/vessels/{vessel_id}/stream"
        # the token in a subprotocol, not in the URL (service.api.routes.stream)
        self.subprotocols = [Subprotocol("asv-twin"), Subprotocol(f"bearer.{token}")]
        self.messages: list[tuple[float, dict[str, Any]]] = []
        self.error: BaseException | None = None
        self._ws: Any = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> TimedStream:
        from websockets.sync.client import connect

        # (closed by __exit__)
        self._ws = connect(self.address, subprotocols=self.subprotocols, open_timeout=30).__enter__()
        self._thread = threading.Thread(target=self._listen, name="stream", daemon=True)
        self._thread.start()
        return self

    def _listen(self) -> None:
        from websockets.exceptions import ConnectionClosedOK

        try:
            while True:
                text = self._ws.recv(timeout=600)
                self.messages.append((time.perf_counter(), json.loads(text)))
        except ConnectionClosedOK:
            return
        except Exception as exc:  # noqa: BLE001 - reported with the figures
            self.error = exc

    def revisions(self) -> list[tuple[float, int]]:
        """(received at, revision) of each ``twin`` message so far, in order."""
        return [(t, int(m["revision"])) for t, m in list(self.messages) if m.get("type") == "twin"]

    def newest(self) -> int:
        """The newest revision received so far (0: none)."""
        return max((r for _, r in self.revisions()), default=0)

    def newer_than(self, revision: int) -> bool:
        return self.newest() > revision

    def __exit__(self, *exc: object) -> None:
        if self._ws is not None:
            self._ws.__exit__(None, None, None)
        if self._thread is not None:
            self._thread.join(timeout=10)


def runner_of(reps: Replicas, client: httpx.Client, vessel_id: str) -> int | None:
    """The replica (index) that runs the vessel, as its GET .../twin on ``client`` says."""
    r = client.get(f"/v1/vessels/{vessel_id}/twin", headers=head(reps.admin_token))
    worker = r.json().get("worker") if r.status_code == 200 else None
    rid = worker.get("replica") if worker else None
    ids = [s.replica_id for s in reps.services]
    return ids.index(rid) if rid in ids else None


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str, step_s: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        got = predicate()
        if got:
            return got
        if time.monotonic() > deadline:
            raise TimeoutError(f"not within {timeout_s:g} s: {what}")
        time.sleep(step_s)


def measure_stream(reps: Replicas, revisions: int, interval_s: float) -> dict[str, Any]:
    vid = "stream-1"
    admin = reps.admin_token
    reps.register([vid])
    token = reps.tokens[vid]
    clients = [httpx.Client(base_url=u, timeout=30.0) for u in reps.urls]
    try:
        c0 = clients[0]
        ok(c0.put(f"/v1/vessels/{vid}/route", json=ROUTE, headers=head(admin)), 200)
        wait_for(
            lambda: all(c.get(f"/v1/vessels/{vid}", headers=head(admin)).status_code == 200 for c in clients),
            30,
            "both serve it",
        )
        runner: int = wait_for(lambda: (i := runner_of(reps, c0, vid)) is not None and (i,), 60, "a replica runs it")[0]
        other = 1 - runner
        first = int(c0.get(f"/v1/vessels/{vid}/twin", headers=head(admin)).json()["revision"])
        track = Track(seed=4)
        per_post = max(1, round(1.1 * interval_s * 10.0))  # 1.1 update intervals of 10 Hz samples
        with TimedStream(reps.urls[runner], vid, admin) as near, TimedStream(reps.urls[other], vid, admin) as far:
            time.sleep(0.5)  # (both subscribed)
            seen = first
            for k in range(revisions):
                ok(
                    clients[k % 2].post(
                        f"/v1/vessels/{vid}/telemetry",
                        content=track.next_body(per_post),
                        headers={**head(token), "content-type": "application/json"},
                    ),
                    202,
                )
                try:
                    wait_for(functools.partial(near.newer_than, seen), 120, "a new revision on the runner's stream")
                except TimeoutError:
                    pass
                seen = max(seen, near.newest())
            latest = int(clients[runner].get(f"/v1/vessels/{vid}/twin", headers=head(admin)).json()["revision"])
            try:
                wait_for(
                    lambda: all(latest in {r for _, r in s.revisions()} for s in (near, far)),
                    HANG_S,
                    "the latest revision on both streams",
                )
            except TimeoutError:
                pass
            time.sleep(1.0)  # (a late duplicate would show)
        runner_after = runner_of(reps, c0, vid)
        hist = c0.get(f"/v1/vessels/{vid}/twin/history", params={"limit": 1000}, headers=head(admin)).json()["items"]
        expected = sorted(int(h["revision"]) for h in hist if int(h["revision"]) > first)
        got = {"runner": near.revisions(), "other": far.revisions()}
        counts = {
            side: {
                "received": len(revs),
                "missing": len(set(expected) - {r for _, r in revs}),
                "duplicates": len(revs) - len({r for _, r in revs}),
                "unexpected": len({r for _, r in revs} - set(expected)),
            }
            for side, revs in got.items()
        }
        first_at: dict[str, dict[int, float]] = {side: {} for side in got}
        for side, revs in got.items():
            for t, r in revs:
                first_at[side].setdefault(r, t)
        delays = [
            first_at["other"][r] - first_at["runner"][r]
            for r in expected
            if r in first_at["other"] and r in first_at["runner"]
        ]
        ok(c0.delete(f"/v1/vessels/{vid}", headers=head(admin)), 204)
        reps.tokens.pop(vid, None)
        return {
            "vessel": vid,
            "runner": reps.services[runner].replica_id,
            "runner_after": reps.services[runner_after].replica_id if runner_after is not None else None,
            "samples_per_post": per_post,
            "posts": revisions,
            "revisions_expected": expected,
            "counts": counts,
            "delay_other_minus_runner_s": {**summary(delays), "min": min(delays) if delays else float("nan")},
            "delays_s": delays,
            "errors": {
                "runner": repr(near.error) if near.error else None,
                "other": repr(far.error) if far.error else None,
            },
        }
    finally:
        for c in clients:
            c.close()


def print_stream(res: dict[str, Any]) -> None:
    d = res["delay_other_minus_runner_s"]
    print(
        f"\n## 2. Stream across replicas: {res['vessel']} run by {res['runner']} (after: {res['runner_after']}), "
        f"{res['posts']} posts of {res['samples_per_post']} samples, "
        f"{len(res['revisions_expected'])} revisions stored\n"
    )
    rows = [
        [
            side,
            c["received"],
            c["missing"],
            c["duplicates"],
            c["unexpected"],
            "0 (reference)"
            if side == "runner"
            else f"{d['median'] * 1e3:.1f} / {d['max'] * 1e3:.1f} (min {d['min'] * 1e3:.1f})",
        ]
        for side, c in res["counts"].items()
    ]
    print(
        markdown_table(
            [
                "stream client on",
                "revisions received",
                "missing",
                "duplicates",
                "not in the store",
                "receipt after the runner's client: median / max [ms]",
            ],
            rows,
        )
    )
    if any(res["errors"].values()):
        print(f"stream errors: {res['errors']}")


# --- 3. kill -9 takeover -----------------------------------------------------------------------------
def stored_t(url: str, admin: str, vessel_id: str) -> list[float]:
    """Every stored sample's t, oldest first (paged through)."""
    out: list[float] = []
    since = None
    with httpx.Client(base_url=url, headers=head(admin), timeout=60.0) as c:
        while True:
            params: dict[str, Any] = {"limit": 10_000, **({"since": since} if since is not None else {})}
            page = ok(c.get(f"/v1/vessels/{vessel_id}/telemetry", params=params), 200).json()
            out += [s["t"] for s in page["items"]]
            if page["next_since"] is None:
                return out
            since = page["next_since"]


def shared(reps: Replicas, ids: Sequence[str]) -> dict[int, list[str]] | None:
    """Replica (index) -> its vessels, if each vessel is run by one replica and each replica runs
    some, no more than its fair share; else None."""
    held = reps.leases(ids)
    if not all(len(v) == 1 for v in held.values()):
        return None
    share = -(-len(ids) // len(reps.services))
    by = {i: [vid for vid, v in held.items() if v == [i]] for i in range(len(reps.services))}
    return by if all(0 < len(v) <= share for v in by.values()) else None


@contextmanager
def restartable(reps: Replicas, env: dict[str, str]) -> Iterator[Callable[[int], float]]:
    """A function that starts replica ``i`` again (same id, port, data dir, admin token and
    database; its log appended) after it was killed and returns the seconds it took; every
    process it started is stopped on exit."""
    with ExitStack() as stack:

        def restart(i: int) -> float:
            svc = reps.services[i]
            port = int(svc.url.rsplit(":", 1)[1])
            loc = LocalService(
                svc.data_dir,
                env={
                    "ASV_TWIN_RATE_LIMIT_PER_S": "0",
                    **env,
                    "ASV_TWIN_DATABASE_URL": str(reps.database_url),
                    "ASV_TWIN_REPLICA_ID": str(svc.replica_id),
                },
                port=port,
                admin_token=svc.admin_token,
                log_level="warning",
            )
            stack.callback(loc.stop)
            t0 = time.perf_counter()
            try:
                loc.start(180.0)
            except (RuntimeError, TimeoutError):
                print(loc.log_tail(), file=sys.stderr)
                raise
            assert loc.proc is not None
            svc.proc = loc.proc
            return time.perf_counter() - t0

        yield restart


def kill_round(
    reps: Replicas, k: int, n_vessels: int, speedup: float, restart: Callable[[int], float]
) -> dict[str, Any]:
    """One kill -9 (of replica ``k % 2``) during ingestion; see the module docstring."""
    admin = reps.admin_token
    ids = [f"kill{k + 1}-{i + 1}" for i in range(n_vessels)]
    for i, vid in enumerate(ids):  # registered on either
        reps.services[i % 2].register([vid])
    tokens = {vid: reps.tokens[vid] for vid in ids}
    wait_for(lambda: shared(reps, ids), 120, "each vessel run by one replica, the fleet shared", 0.3)
    # each vessel's next 1 s of 10 Hz samples every 1 / speedup s
    gateway = FailoverGateway(reps.urls, tokens, 10, 1.0 / speedup, seed=100 * (k + 1)).start()
    victim_i = k % 2
    survivor_i = 1 - victim_i
    victim, survivor = reps.services[victim_i], reps.services[survivor_i]
    try:
        with httpx.Client(base_url=survivor.url, timeout=30.0, headers=head(admin)) as cs:

            def twin(vid: str) -> dict[str, Any]:
                body: dict[str, Any] = ok(cs.get(f"/v1/vessels/{vid}/twin"), 200).json()
                return body

            wait_for(lambda: all(twin(vid)["revision"] >= 2 for vid in ids), 180, "a pass of every vessel", 0.3)
            by = wait_for(lambda: shared(reps, ids), 120, "the fleet shared", 0.3)
            victims = by[victim_i]
            load_at_kill = load_average()
            os.kill(victim.proc.pid, signal.SIGKILL)
            killed = time.perf_counter()
            victim.proc.wait(timeout=30)
            taken: dict[str, tuple[float, int]] = {}
            revised: dict[str, float] = {}
            deadline = killed + 180.0
            while len(revised) < len(victims) and time.perf_counter() < deadline:
                for vid in victims:
                    if vid in revised:
                        continue
                    tw = twin(vid)
                    now = time.perf_counter() - killed
                    worker = tw.get("worker")
                    if vid not in taken:
                        if worker is not None and worker.get("replica") == survivor.replica_id:
                            taken[vid] = (now, int(tw["revision"]))
                    elif int(tw["revision"]) > taken[vid][1]:
                        revised[vid] = now
                time.sleep(0.02)
            after_take = {vid: len(gateway.acked[vid]) for vid in ids}
            try:  # a little more telemetry after the takeover (the survivor runs them all now)
                wait_for(lambda: all(len(gateway.acked[v]) >= after_take[v] + 30 for v in ids), 60, "ingestion", 0.2)
            except TimeoutError:
                pass
    finally:
        gateway.stop()
    lost: dict[str, int] = {}
    stored_twice = 0
    for vid in ids:
        stored = stored_t(survivor.url, admin, vid)
        stored_twice += len(stored) - len(set(stored))
        lost[vid] = len(set(gateway.acked[vid]) - set(stored))
    restart_s = restart(victim_i)
    t0 = time.perf_counter()
    try:
        wait_for(lambda: shared(reps, ids), 180, "the fleet shared again after the restart", 0.2)
        reshared: float | None = time.perf_counter() - t0
    except TimeoutError:
        reshared = None
    for vid in ids:
        ok(httpx.delete(f"{survivor.url}/v1/vessels/{vid}", headers=head(admin), timeout=30.0), 204)
        reps.tokens.pop(vid, None)
    return {
        "killed": victim.replica_id,
        "survivor": survivor.replica_id,
        "vessels": ids,
        "victims": victims,
        "load_at_kill": load_at_kill,
        "taken_s": {vid: taken[vid][0] if vid in taken else None for vid in victims},
        "first_new_revision_s": {vid: revised.get(vid) for vid in victims},
        "acknowledged": sum(len(v) for v in gateway.acked.values()),
        "acknowledged_as_duplicates": gateway.duplicates,
        "lost": lost,
        "stored_twice": stored_twice,
        "failed_requests": gateway.failed,
        "batches_resent": gateway.resent,
        "refusals": gateway.refusals[:5],
        "restart_s": restart_s,
        "shared_again_s": reshared,
    }


def print_kills(rounds: list[dict[str, Any]], ttl_s: float, interval_s: float, speedup: float) -> None:
    print(
        f"\n## 3. kill -9 during ingestion: takeover by the survivor (TTL {ttl_s:g} s, update interval "
        f"{interval_s:g} s, telemetry at {speedup:g} x real time; s from the kill)\n"
    )

    def fmt(values: dict[str, float | None]) -> str:
        return ", ".join("-" if v is None else f"{v:.2f}" for v in values.values())

    rows = [
        [
            i + 1,
            f"{r['killed']} -> {r['survivor']}",
            len(r["victims"]),
            fmt(r["taken_s"]),
            fmt(r["first_new_revision_s"]),
            r["acknowledged"],
            sum(r["lost"].values()),
            r["stored_twice"],
            f"{r['failed_requests']} / {r['batches_resent']}",
            "-" if r["shared_again_s"] is None else f"{r['restart_s']:.1f} + {r['shared_again_s']:.1f}",
        ]
        for i, r in enumerate(rounds)
    ]
    print(
        markdown_table(
            [
                "kill",
                "killed -> survivor",
                "its vessels",
                "(a) survivor runs each [s]",
                "(b) its first new revision [s]",
                "samples acknowledged",
                "lost",
                "stored twice",
                "failed requests / batches resent",
                "restart + shared again [s]",
            ],
            rows,
        )
    )


# --- the run ---------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=20, help="repetitions of each propagation kind")
    ap.add_argument("--revisions", type=int, default=10, help="revisions driven for the stream section")
    ap.add_argument("--kills", type=int, default=3, help="kill -9 repetitions")
    ap.add_argument("--vessels", type=int, default=4, help="vessels of each kill repetition (>= 4)")
    ap.add_argument("--ttl", type=float, default=5.0, help="ASV_TWIN_LEASE_TTL_S [s] (the service's default)")
    ap.add_argument("--interval", type=float, default=10.0, help="ASV_TWIN_UPDATE_INTERVAL_S [s of vessel time]")
    ap.add_argument("--workers", type=int, default=1, help="ASV_TWIN_WORKERS per replica (the machine has few cores)")
    ap.add_argument("--speedup", type=float, default=1.0, help="the kill section's telemetry, x real time")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="more replica environment")
    ap.add_argument("--keep-data", action="store_true", help="keep the replicas' data dirs and logs")
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args(argv)
    if args.vessels < 2 or args.repeat < 1 or args.kills < 0 or args.revisions < 1 or args.speedup <= 0:
        ap.error("--vessels >= 2, --repeat >= 1, --kills >= 0, --revisions >= 1, --speedup > 0")
    env = {
        **parse_env(args.env),
        "ASV_TWIN_LEASE_TTL_S": f"{args.ttl:g}",
        "ASV_TWIN_UPDATE_INTERVAL_S": f"{args.interval:g}",
        "ASV_TWIN_WORKERS": str(args.workers),
    }
    # a SIGTERM ends the run as Ctrl-C does: through the context managers that stop the processes
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    takeover_target_s = args.interval + 5.0
    started = time.perf_counter()
    load_before = load_average()
    results: dict[str, Any] = {
        "code": code_version(),
        "python": platform.python_version(),
        "cores": os.cpu_count(),
        "env": env,
        "lease_ttl_s": args.ttl,
        "update_interval_s": args.interval,
        "loadavg_before": load_before,
    }
    print(
        f"starting 2 replicas on a fresh PostgreSQL (TTL {args.ttl:g} s, interval {args.interval:g} s) ...", flush=True
    )
    with running_replicas(database="postgres", replicas=2, env=env, keep_data=args.keep_data) as reps:
        results["durability"] = reps.durability_text()
        results["loadavg_started"] = load_average()
        print(f"up; measuring propagation ({args.repeat} x {len(KINDS)}) ...", flush=True)
        results["propagation"] = measure_propagation(reps, args.repeat)
        print(f"stream across replicas ({args.revisions} revisions) ...", flush=True)
        results["stream"] = measure_stream(reps, args.revisions, args.interval)
        kills = []
        with restartable(reps, env) as restart:
            for k in range(args.kills):
                print(f"kill -9 {k + 1} of {args.kills} ...", flush=True)
                kills.append(kill_round(reps, k, args.vessels, args.speedup, restart))
        results["kills"] = kills
    results["loadavg_after"] = load_average()
    results["wall_s"] = time.perf_counter() - started

    # --- the report
    print("\n## Conditions\n")
    print(
        markdown_table(
            [
                "code",
                "replicas",
                "store",
                "ASV_TWIN_LEASE_TTL_S",
                "ASV_TWIN_UPDATE_INTERVAL_S",
                "workers",
                "cores",
                "load average before / after (1, 5, 15 min)",
                "wall",
            ],
            [
                [
                    results["code"],
                    "2 (bench-1 = A, bench-2 = B)",
                    results["durability"],
                    f"{args.ttl:g} s",
                    f"{args.interval:g} s",
                    args.workers,
                    results["cores"],
                    f"{', '.join(map(str, load_before))} / {', '.join(map(str, results['loadavg_after']))}",
                    f"{results['wall_s']:.0f} s",
                ]
            ],
        )
    )
    print_propagation(results["propagation"])
    print_stream(results["stream"])
    if kills:
        print_kills(kills, args.ttl, args.interval, args.speedup)

    print("\n## Targets\n")
    prop = results["propagation"]["kinds"]
    over = sum(d["over_target"] for d in prop.values())
    total = sum(d["end_s"]["n"] + d["not_seen"] for d in prop.values())
    worst_kind = max(prop, key=lambda kind: prop[kind]["end_s"]["max"])
    print(
        f"- change seen by the other replica within {PROPAGATION_TARGET_S:g} s: {'met' if over == 0 else 'missed'}: "
        f"{over} of {total} over (" + ", ".join(f"{kind} {d['over_target']}" for kind, d in prop.items()) + "); "
        f"max {prop[worst_kind]['end_s']['max']:.3f} s ({worst_kind}); "
        + ", ".join(f"{kind} p90 {d['end_s']['p90']:.3f} s" for kind, d in prop.items())
    )
    st = results["stream"]
    bad = {side: c["missing"] + c["duplicates"] for side, c in st["counts"].items()}
    d = st["delay_other_minus_runner_s"]
    everyone = not any(bad.values()) and bool(st["revisions_expected"])
    print(
        f"- every revision received once on both streams: {'met' if everyone else 'missed'}: "
        f"{len(st['revisions_expected'])} revisions; "
        + ", ".join(f"{side}: {c['missing']} missing, {c['duplicates']} duplicates" for side, c in st["counts"].items())
        + f"; the other replica's client {d['median'] * 1e3:.0f} ms (median), {d['max'] * 1e3:.0f} ms (max) "
        "after the runner's"
    )
    if kills:
        taken = [v for r in kills for v in r["taken_s"].values()]
        revised = [v for r in kills for v in r["first_new_revision_s"].values()]
        for what, values in (
            ("(a) the survivor runs the dead replica's vessels", taken),
            ("(b) the survivor's first new revision of each", revised),
        ):
            got = [v for v in values if v is not None]
            late = sum(v is None or v > takeover_target_s for v in values)
            print(
                f"- takeover <= update interval + 5 s = {takeover_target_s:g} s, {what}: "
                f"{'met' if late == 0 else 'missed'}: "
                f"{late} of {len(values)} over; median {statistics.median(got) if got else float('nan'):.2f} s, "
                f"max {max(got) if got else float('nan'):.2f} s"
                + (f" ({len(values) - len(got)} not within 180 s)" if len(got) < len(values) else "")
            )
        lost = sum(sum(r["lost"].values()) for r in kills)
        acked = sum(r["acknowledged"] for r in kills)
        print(
            f"- 0 acknowledged samples lost: {'met' if lost == 0 else 'missed'}: {lost} of {acked} acknowledged "
            "lost over "
            f"{len(kills)} kills ({sum(r['batches_resent'] for r in kills)} batches resent to the survivor)"
        )
    write_json(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
