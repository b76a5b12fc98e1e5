"""GET /v1/vessels/{id}/twin latency under concurrent readers while telemetry streams in, on
SQLite and on PostgreSQL with several replicas.

Per configuration (``--database`` and ``--replicas`` take comma lists, every configuration runs
in turn, one table row each): starts the service (SQLite: one process; PostgreSQL: N replicas on
a fresh database of a throwaway cluster, durable: synchronous_commit on, see
benchmarks/_server.running_replicas), registers a few vessels, posts some telemetry and waits
until every vessel has a twin revision from the online worker, then for a fixed time runs R
concurrent readers (threads, one keep-alive ``httpx.Client`` each, spread round robin over the
replicas as a load balancer would) doing GET /twin in a loop (``--think-ms`` between requests;
0 = closed loop, as fast as the service answers) while a background ingester (its own process,
so that it does not share this process's GIL with the readers; its connections round robin
over the replicas too) posts batches at a steady rate. Reports GET latency p50/p95/p99/max,
GETs/s, the ingestion rate achieved and CPU of the API processes, their workers and PostgreSQL.

    .venv/bin/python benchmarks/twin_latency.py [--database sqlite[,postgres]] [--replicas 2[,1,...]]
        [--clients 50] [--vessels 4] [--seconds 20] [--ingest-rate 10000] [--batch 100] [--think-ms 0]
        [--synchronous FULL] [--out FILE]

    # the issue-15 target: GET twin p99 <= 20 ms under 10,000 samples/s on PostgreSQL (2 replicas), SQLite beside it
    .venv/bin/python benchmarks/twin_latency.py --database sqlite,postgres --replicas 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _server import (
    Replicas,
    code_version,
    configurations,
    machine_cpu_busy_s,
    markdown_table,
    parse_env,
    parse_list,
    percentile,
    running_replicas,
    write_json,
)

from clients.local_postgres import PostgresCluster
from clients.synthetic_track import Track

SEED_SAMPLES = 600  # 60 s of vessel time per vessel before the measurement


def ingester(
    urls: list[str],
    tokens: dict[str, str],
    rate: float,
    batch: int,
    conns: int,
    start_at: float,
    measure_from: float,
    stop_at: float,
    rate_hz: float,
    results,
) -> None:
    """Posts ``rate`` samples/s in batches of ``batch`` from ``conns`` connections (connection c to
    ``urls[c % len(urls)]``), round robin over the vessels, on a fixed schedule (late requests go
    at once; the rate achieved is reported). Times are ``time.time()`` (shared by the processes)."""
    vids = sorted(tokens)
    tracks = {vid: Track(seed=i + 1, rate_hz=rate_hz) for i, vid in enumerate(vids)}
    for tr in tracks.values():
        tr.k = SEED_SAMPLES  # go on from the seed telemetry
    locks = {vid: threading.Lock() for vid in vids}
    interval = batch / rate * conns  # per connection
    out: list[list[tuple[float, float, int]]] = [[] for _ in range(conns)]
    errors: list[str] = []

    def conn(c: int) -> None:
        with httpx.Client(base_url=urls[c % len(urls)], timeout=30.0) as http:
            k = 0
            while True:
                due = start_at + (c / conns + k) * interval
                if due >= stop_at:
                    break
                delay = due - time.time()
                if delay > 0:
                    time.sleep(delay)
                vid = vids[(k * conns + c) % len(vids)]
                k += 1
                with locks[vid]:
                    body = tracks[vid].next_body(batch)
                sent = time.time()
                try:
                    r = http.post(
                        f"/v1/vessels/{vid}/telemetry",
                        content=body,
                        headers={"content-type": "application/json", "authorization": f"Bearer {tokens[vid]}"},
                    )
                except httpx.HTTPError as exc:
                    errors.append(f"{type(exc).__name__}: {exc}")
                    continue
                if r.status_code != 202:
                    errors.append(f"HTTP {r.status_code}: {r.text[:200]}")
                    continue
                out[c].append((sent, time.time(), json.loads(r.content)["accepted"]))

    threads = [threading.Thread(target=conn, args=(c,)) for c in range(conns)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    window = [r for rec in out for r in rec if measure_from <= r[1] < stop_at]
    lat = [(a - s) * 1e3 for s, a, _ in window]
    results.put(
        {
            "samples_per_s": sum(r[2] for r in window) / (stop_at - measure_from),
            "requests": len(window),
            "latency_ms_p50": percentile(lat, 50),
            "latency_ms_p99": percentile(lat, 99),
            "errors": len(errors),
            "cpu_s": time.process_time(),  # this process's, from its start
            "error_examples": errors[:5],
        }
    )


def seed(svc: Replicas, vessel_ids: list[str], rate_hz: float, wait_s: float) -> float:
    """SEED_SAMPLES per vessel, then wait until the worker has made a revision for each (>= 2)."""
    t0 = time.perf_counter()
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        for i, vid in enumerate(vessel_ids):
            tr = Track(seed=i + 1, rate_hz=rate_hz)
            for _ in range(SEED_SAMPLES // 100):
                r = http.post(f"/v1/vessels/{vid}/telemetry", content=tr.next_body(100), headers=svc.headers(vid))
                r.raise_for_status()
        pending = set(vessel_ids)
        while pending and time.perf_counter() - t0 < wait_s:
            for vid in sorted(pending):
                # (on every replica: a revision made on one is seen by the others)
                if all(
                    httpx.get(f"{u}/v1/vessels/{vid}/twin", headers=svc.headers(vid), timeout=30.0)
                    .json()
                    .get("revision", 0)
                    >= 2
                    for u in svc.urls
                ):
                    pending.discard(vid)
            time.sleep(0.5)
    if pending:
        print(f"no worker revision yet for {sorted(pending)} after {wait_s:.0f} s; measuring anyway", file=sys.stderr)
    return time.perf_counter() - t0


def run(database: str, replicas: int, args: argparse.Namespace, cluster: PostgresCluster | None) -> dict:
    vessel_ids = [f"twin-{i + 1}" for i in range(args.vessels)]
    with running_replicas(
        vessel_ids,
        database=database,
        replicas=replicas,
        cluster=cluster,
        synchronous=args.synchronous,
        env=parse_env(args.env),
        keep_data=args.keep_data,
        app=args.app,
    ) as svc:
        label = svc.label
        waited = seed(svc, vessel_ids, args.rate_hz, args.seed_wait)
        print(
            f"[{label}] {svc.durability_text()}; seeded {SEED_SAMPLES} samples per vessel, "
            f"twins revised after {waited:.1f} s",
            flush=True,
        )

        m0, cpu0, machine0, load0 = svc.metrics(), svc.cpu_seconds(), machine_cpu_busy_s(), os.getloadavg()[0]
        wall0 = time.perf_counter()
        start_at = time.time() + 1.0
        measure_from = start_at + args.warmup
        stop_at = measure_from + args.seconds
        results: multiprocessing.Queue = multiprocessing.get_context("spawn").Queue()
        ing = None
        if args.ingest_rate > 0:
            ing = multiprocessing.get_context("spawn").Process(
                target=ingester,
                name="ingester",
                args=(
                    svc.urls,
                    dict(svc.tokens),
                    args.ingest_rate,
                    args.batch,
                    args.ingest_conns,
                    start_at,
                    measure_from,
                    stop_at,
                    args.rate_hz,
                    results,
                ),
            )
            ing.start()

        records: list[list[tuple[float, float]]] = [[] for _ in range(args.clients)]
        statuses: dict[int, int] = {}
        errors: list[str] = []
        lock = threading.Lock()
        think = args.think_ms / 1e3
        client_cpu0 = time.process_time()

        def reader(i: int) -> None:
            vid = vessel_ids[i % len(vessel_ids)]
            headers = {"authorization": f"Bearer {svc.tokens[vid]}"}
            path = f"/v1/vessels/{vid}/twin"
            rec = records[i]
            with httpx.Client(base_url=svc.url_for(i), timeout=30.0) as http:
                delay = start_at + (i / args.clients) * max(think, 0.01) - time.time()
                if delay > 0:
                    time.sleep(delay)  # spread the first requests a little
                while True:
                    sent = time.time()
                    if sent >= stop_at:
                        break
                    try:
                        r = http.get(path, headers=headers)
                        r.content  # noqa: B018 - read the body
                    except httpx.HTTPError as exc:
                        with lock:
                            errors.append(f"{type(exc).__name__}: {exc}")
                        continue
                    done = time.time()
                    if r.status_code == 200:
                        rec.append((sent, done))
                    else:
                        with lock:
                            statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                            if len(errors) < 20:
                                errors.append(f"HTTP {r.status_code}: {r.text[:200]}")
                    if think:
                        time.sleep(think)

        threads = [threading.Thread(target=reader, args=(i,), name=f"reader-{i}") for i in range(args.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        client_cpu = time.process_time() - client_cpu0
        ing_res = results.get(timeout=60) if ing is not None else None
        if ing is not None:
            ing.join(timeout=10)
        m1, cpu1 = svc.metrics(), svc.cpu_seconds()
        machine_busy = machine_cpu_busy_s() - machine0
        wall_s = time.perf_counter() - wall0
        durability, durability_text = svc.durability, svc.durability_text()

    window = [r for rec in records for r in rec if measure_from <= r[1] < stop_at]
    lat = [(d - s) * 1e3 for s, d in window]
    passes = m1.get("asv_twin_worker_passes_total", 0) - m0.get("asv_twin_worker_passes_total", 0)
    cpu = {k: cpu1[k] - cpu0[k] for k in ("api", "workers", "db")} | {"readers": client_cpu}
    cpu["ingester"] = (ing_res or {}).get("cpu_s", 0.0)
    cpu["other_processes"] = max(machine_busy - sum(cpu.values()), 0.0)
    return {
        "configuration": label,
        "database": database,
        "replicas": replicas,
        "durability": durability,
        "durability_text": durability_text,
        "clients": args.clients,
        "vessels": args.vessels,
        "think_ms": args.think_ms,
        "seconds": args.seconds,
        "synchronous": args.synchronous,
        "gets": len(window),
        "gets_per_s": len(window) / args.seconds,
        "latency_ms_p50": percentile(lat, 50),
        "latency_ms_p95": percentile(lat, 95),
        "latency_ms_p99": percentile(lat, 99),
        "latency_ms_max": max(lat) if lat else float("nan"),
        "get_errors": len(errors) + sum(statuses.values()),
        "get_statuses": statuses,
        "get_error_examples": errors[:5],
        "ingest_target_samples_per_s": args.ingest_rate,
        "ingest": ing_res,
        "worker_passes": passes,
        "revisions": m1.get("asv_twin_revisions_total", 0) - m0.get("asv_twin_revisions_total", 0),
        "loadavg_1m_before": load0,
        "wall_s": wall_s,
        "cpu_s": cpu,
        "env": args.env,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--database",
        type=parse_list,
        default=["sqlite"],
        help="stores to run, comma separated: sqlite, postgres (one configuration each, in this order)",
    )
    p.add_argument(
        "--replicas",
        type=lambda v: parse_list(v, int),
        default=[2],
        help="API replicas on PostgreSQL, comma separated for several configurations (SQLite: always 1)",
    )
    p.add_argument("--clients", type=int, default=50, help="concurrent GET /twin readers")
    p.add_argument("--vessels", type=int, default=4)
    p.add_argument("--seconds", type=float, default=20.0, help="measured time")
    p.add_argument("--warmup", type=float, default=2.0)
    p.add_argument("--think-ms", type=float, default=0.0, help="pause of each reader between GETs (0 = closed loop)")
    p.add_argument("--ingest-rate", type=float, default=10_000.0, help="background telemetry, samples/s (0 = none)")
    p.add_argument("--batch", type=int, default=100, help="samples per telemetry post")
    p.add_argument("--ingest-conns", type=int, default=2, help="connections of the background ingester")
    p.add_argument("--rate-hz", type=float, default=10.0, help="sample rate of the synthetic vessels")
    p.add_argument("--synchronous", default="FULL", type=str.upper, choices=["FULL", "NORMAL"])
    p.add_argument("--seed-wait", type=float, default=90.0, help="longest wait for the first worker revisions [s]")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="extra service environment")
    p.add_argument(
        "--app",
        default="service.app:app",
        help="ASGI app to run (import string for uvicorn), to compare a variant of the service",
    )
    p.add_argument("--keep-data", action="store_true")
    p.add_argument("--target-p99-ms", type=float, default=20.0)
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args(argv)

    try:
        configs = configurations(args.database, args.replicas)
    except ValueError as exc:
        p.error(str(exc))
    cluster = PostgresCluster().start() if any(db == "postgres" for db, _n in configs) else None
    try:
        results = [run(db, n, args, cluster) for db, n in configs]
    finally:
        if cluster is not None:
            cluster.stop()
    headers = [
        "store x replicas",
        "durability",
        "readers",
        "think ms",
        "GET/s",
        "p50 ms",
        "p95 ms",
        "p99 ms",
        "max ms",
        "GET errors",
        "ingest samples/s (target)",
        "ingest p50 / p99 ms",
        "worker passes",
        "CPU s api / workers / db / readers / ingester / other procs",
    ]
    rows = []
    for r in results:
        ing = r["ingest"] or {}
        rows.append(
            [
                r["configuration"],
                r["durability_text"].replace("PostgreSQL ", "").replace("SQLite ", ""),
                r["clients"],
                r["think_ms"],
                r["gets_per_s"],
                r["latency_ms_p50"],
                r["latency_ms_p95"],
                r["latency_ms_p99"],
                r["latency_ms_max"],
                r["get_errors"],
                f"{ing.get('samples_per_s', 0):,.0f} ({r['ingest_target_samples_per_s']:,.0f})",
                f"{ing.get('latency_ms_p50', float('nan')):.1f} / {ing.get('latency_ms_p99', float('nan')):.1f}",
                int(r["worker_passes"]),
                "{api:.1f} / {workers:.1f} / {db:.1f} / {readers:.1f} / {ingester:.1f} / {other_processes:.1f}".format(
                    **r["cpu_s"]
                ),
            ]
        )
    print()
    print(markdown_table(headers, rows))
    print(
        f"\n{args.seconds:g} s measured per row; CPU seconds from the ingester's start to the end "
        "(" + ", ".join(f"{r['wall_s']:.0f}" for r in results) + f" s wall x {os.cpu_count()} cores), summed over the "
        "replicas (db = the PostgreSQL server; other procs = the rest of this machine); "
        "load average (1 min) before: " + ", ".join(f"{r['loadavg_1m_before']:.2f}" for r in results) + "."
    )
    for r in results:
        ing = r["ingest"] or {}
        verdict = "met" if r["latency_ms_p99"] <= args.target_p99_ms else "NOT MET"
        print(
            f"{verdict}: [{r['configuration']}] GET twin p99 {r['latency_ms_p99']:.1f} ms <= {args.target_p99_ms:g} ms "
            f"under {ing.get('samples_per_s', 0):,.0f} samples/s ingest ({r['durability_text']}); "
            f"ingest errors: {ing.get('errors', 0)}"
        )
        if r["get_error_examples"] or ing.get("error_examples"):
            print("errors:", r["get_error_examples"][:3], ing.get("error_examples", [])[:3], file=sys.stderr)
    write_json(args.out, {"results": results, "args": vars(args), "code": code_version()})
    bad = any(r["get_errors"] or (r["ingest"] or {}).get("errors") for r in results)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
