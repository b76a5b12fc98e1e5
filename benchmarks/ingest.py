"""Telemetry ingestion throughput of the service, and a durability check, on SQLite and on
PostgreSQL with several replicas.

Per configuration (a store, and for PostgreSQL a number of replicas; ``--database`` and
``--replicas`` take comma lists and every configuration runs in turn in the same run, one table
row each): starts the service (SQLite: one process, its own temp data dir; PostgreSQL: a fresh
database of a throwaway cluster started for the run, fsync and synchronous_commit on, and N
replicas, benchmarks/_server.running_replicas), registers K vessels and posts synthetic
Telemetron telemetry (5 m/s, a gentle weave, 10 Hz, ``t`` increasing across batches) in batches
from C concurrent connections (threads, one ``httpx.Client`` = one keep-alive connection each,
spread round robin over the replicas as a load balancer would; the bodies are serialised before
the clock starts and posted as ``content=``) for a fixed time after a warm-up. Reports
acknowledged samples/s (median over 1-s buckets and overall), requests/s, per-request latency,
the online-twin worker passes that ran meanwhile, CPU time of the API processes, the worker
processes, the PostgreSQL server and this client, and then checks that every acknowledged
sample is stored (``telemetry_count`` per vessel == the sum of ``accepted``). The durability of
an acknowledgement is printed per row: SQLite's ``synchronous``, PostgreSQL's ``SHOW
synchronous_commit`` / ``fsync`` (a PostgreSQL run that is not durable fails).

    .venv/bin/python benchmarks/ingest.py [--database sqlite[,postgres]] [--replicas 2[,1,...]]
        [--vessels 4] [--concurrency 4] [--batch 100] [--seconds 20] [--warmup 3]
        [--synchronous FULL [NORMAL]] [--latlon] [--pg-set KEY=VALUE] [--out runs/bench/ingest.json]

    # the issue-15 target: PostgreSQL, durable, 2 replicas >= 20,000 samples/s, 0 lost; SQLite beside it
    .venv/bin/python benchmarks/ingest.py --database sqlite,postgres --replicas 2 --concurrency 8 --vessels 8
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import threading
import time
from collections import defaultdict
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


class BodySource:
    """One vessel's batches in t order: pre-built ones first, then built on demand (counted)."""

    def __init__(self, track: Track, batch: int, prebuilt: int) -> None:
        self.track = track
        self.batch = batch
        self.bodies = [track.next_body(batch) for _ in range(prebuilt)]
        self.i = 0
        self.built_late = 0
        self.lock = threading.Lock()

    def next(self) -> bytes:
        with self.lock:
            if self.i < len(self.bodies):
                body = self.bodies[self.i]
                self.bodies[self.i] = b""  # let it go
                self.i += 1
                return body
            self.built_late += 1
            return self.track.next_body(self.batch)


#: --latlon: the vessels' origin (lat, lon deg); the samples carry lat/lon about it
LATLON_ORIGIN = (63.44, 10.38)


def run_once(
    database: str, replicas: int, sync: str, args: argparse.Namespace, cluster: PostgresCluster | None
) -> dict:
    vessel_ids = [f"bench-{i + 1}" for i in range(args.vessels)]
    with running_replicas(
        vessel_ids,
        database=database,
        replicas=replicas,
        cluster=cluster,
        synchronous=sync,
        env=parse_env(args.env),
        keep_data=args.keep_data,
        app=args.app,
        origin=LATLON_ORIGIN if args.latlon else None,
        pg_set=parse_env(args.pg_set),
    ) as svc:
        print(f"[{svc.label}] {svc.durability_text()}", flush=True)
        return _measure(svc, vessel_ids, args)


def _measure(svc: Replicas, vessel_ids: list[str], args: argparse.Namespace) -> dict:
    label = svc.label
    total_s = args.warmup + args.seconds
    per_vessel = math.ceil(total_s * args.max_rate / (len(vessel_ids) * args.batch)) + 1
    t_build = time.perf_counter()
    origin = LATLON_ORIGIN if args.latlon else None
    sources = {
        vid: BodySource(Track(seed=i + 1, rate_hz=args.rate_hz, origin=origin), args.batch, per_vessel)
        for i, vid in enumerate(vessel_ids)
    }
    print(
        f"[{label}] pre-built {per_vessel * len(vessel_ids)} bodies of {args.batch} samples "
        f"in {time.perf_counter() - t_build:.1f} s",
        flush=True,
    )

    # connection c posts for vessels c, c+C, ... (C <= K) or for vessel c mod K (C > K), to replica c mod N
    C, K = args.concurrency, len(vessel_ids)
    assignment = [[vessel_ids[v] for v in range(c, K, C)] if C <= K else [vessel_ids[c % K]] for c in range(C)]

    m0, cpu0 = svc.metrics(), svc.cpu_seconds()
    records: list[list[tuple[float, float, int, int]]] = [[] for _ in range(C)]  # (sent, acked, accepted, dup)
    accepted = defaultdict(int)
    errors: list[str] = []
    err_lock = threading.Lock()
    start = time.perf_counter() + 0.2
    measure_from = start + args.warmup
    stop_at = measure_from + args.seconds
    client_cpu0 = time.process_time()
    machine0 = machine_cpu_busy_s()
    load0 = os.getloadavg()[0]

    def connection(c: int) -> None:
        mine = assignment[c]
        heads = {vid: svc.headers(vid) for vid in mine}
        paths = {vid: f"/v1/vessels/{vid}/telemetry" for vid in mine}
        rec = records[c]
        got = defaultdict(int)
        with httpx.Client(base_url=svc.url_for(c), timeout=args.timeout) as http:
            while time.perf_counter() < start:
                time.sleep(0.01)
            n = 0
            while True:
                sent = time.perf_counter()
                if sent >= stop_at:
                    break
                vid = mine[n % len(mine)]
                n += 1
                body = sources[vid].next()
                try:
                    r = http.post(paths[vid], content=body, headers=heads[vid])
                except httpx.HTTPError as exc:
                    with err_lock:
                        errors.append(f"{vid}: {type(exc).__name__}: {exc}")
                    continue
                acked = time.perf_counter()
                if r.status_code != 202:
                    with err_lock:
                        errors.append(f"{vid}: HTTP {r.status_code}: {r.text[:200]}")
                    continue
                ack = json.loads(r.content)
                got[vid] += ack["accepted"]
                rec.append((sent, acked, ack["accepted"], ack["duplicates"]))
        with err_lock:
            for vid, n_acc in got.items():
                accepted[vid] += n_acc

    threads = [threading.Thread(target=connection, args=(c,), name=f"conn-{c}") for c in range(C)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ended = time.perf_counter()
    client_cpu = time.process_time() - client_cpu0
    m1, cpu1 = svc.metrics(), svc.cpu_seconds()
    machine_busy = machine_cpu_busy_s() - machine0

    # measured window: acknowledgements in [measure_from, stop_at)
    window = [r for rec in records for r in rec if measure_from <= r[1] < stop_at]
    n_buckets = int(args.seconds)
    buckets = [0] * n_buckets
    for _, acked, acc, _ in window:
        b = int(acked - measure_from)
        if b < n_buckets:
            buckets[b] += acc
    lat_ms = [(a - s) * 1e3 for s, a, _, _ in window]
    samples_window = sum(r[2] for r in window)

    # durability: every acknowledged sample is stored (and nothing unacknowledged was counted)
    stored = {vid: svc.telemetry_count(vid) for vid in vessel_ids}
    lost = {vid: accepted[vid] - stored[vid] for vid in vessel_ids}
    wall_s = ended - start
    passes = m1.get("asv_twin_worker_passes_total", 0) - m0.get("asv_twin_worker_passes_total", 0)
    pass_s = m1.get("asv_twin_worker_pass_seconds_sum", 0) - m0.get("asv_twin_worker_pass_seconds_sum", 0)
    cpu = {k: cpu1[k] - cpu0[k] for k in ("api", "workers", "db")} | {"client": client_cpu}
    cpu["other_processes"] = max(machine_busy - sum(cpu.values()), 0.0)
    cpu["machine_cores"] = os.cpu_count()
    res = {
        "configuration": label,
        "database": svc.database,
        "replicas": len(svc.services),
        "durability": svc.durability,
        "durability_text": svc.durability_text(),
        "durable": (
            svc.durability.get("synchronous") == "FULL"
            if svc.database == "sqlite"
            else svc.durability.get("synchronous_commit") == "on" and svc.durability.get("fsync") == "on"
        ),
        "vessels": K,
        "concurrency": C,
        "batch": args.batch,
        "seconds": args.seconds,
        "warmup_s": args.warmup,
        "samples_per_s_median_1s": statistics.median(buckets) if buckets else float("nan"),
        "samples_per_s_min_1s": min(buckets) if buckets else float("nan"),
        "samples_per_s_overall": samples_window / args.seconds,
        "requests_per_s": len(window) / args.seconds,
        "latency_ms_p50": percentile(lat_ms, 50),
        "latency_ms_p99": percentile(lat_ms, 99),
        "latency_ms_max": max(lat_ms) if lat_ms else float("nan"),
        "buckets_samples_per_s": buckets,
        "errors": len(errors),
        "error_examples": errors[:5],
        "duplicates": sum(r[3] for rec in records for r in rec),
        "acked_total": sum(accepted.values()),
        "stored_total": sum(stored.values()),
        "lost_total": sum(v for v in lost.values() if v > 0),
        "unacked_stored_total": sum(-v for v in lost.values() if v < 0),
        "lost_by_vessel": lost,
        "bodies_built_during_run": sum(s.built_late for s in sources.values()),
        "worker_passes": passes,
        "worker_pass_s_mean": pass_s / passes if passes else float("nan"),
        "worker_faults": m1.get("asv_twin_worker_faults_total", 0) - m0.get("asv_twin_worker_faults_total", 0),
        "wall_s": wall_s,
        "loadavg_1m_before": load0,
        "cpu_s": cpu,
        "env": args.env,
    }
    print(
        f"[{label}] {res['samples_per_s_median_1s']:,.0f} samples/s (median 1 s), "
        f"{res['requests_per_s']:.0f} req/s, p99 {res['latency_ms_p99']:.1f} ms, lost {res['lost_total']}, "
        f"errors {res['errors']}, worker passes {res['worker_passes']:.0f}",
        flush=True,
    )
    if errors:
        print("  first errors:\n  " + "\n  ".join(errors[:5]), file=sys.stderr)
    return res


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
    p.add_argument("--vessels", type=int, default=4)
    p.add_argument("--concurrency", type=int, default=4, help="concurrent client connections")
    p.add_argument("--batch", type=int, default=100, help="samples per request")
    p.add_argument("--seconds", type=float, default=20.0, help="measured time")
    p.add_argument("--warmup", type=float, default=3.0, help="posting before the measurement starts")
    p.add_argument(
        "--synchronous",
        nargs="+",
        default=["FULL"],
        type=str.upper,
        choices=["FULL", "NORMAL"],
        help="SQLite synchronous (ASV_TWIN_SQLITE_SYNCHRONOUS); several = one fresh service each",
    )
    p.add_argument(
        "--pg-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a PostgreSQL setting of the benchmark's database, to diagnose (synchronous_commit=off: not durable, "
        "the run then fails)",
    )
    p.add_argument("--rate-hz", type=float, default=10.0, help="sample rate of the synthetic vessels")
    p.add_argument("--latlon", action="store_true", help="vessels with an origin, samples with lat/lon instead of x/y")
    p.add_argument(
        "--max-rate",
        type=float,
        default=40_000.0,
        help="samples/s to pre-build bodies for (beyond that they are built during the run)",
    )
    p.add_argument("--timeout", type=float, default=30.0, help="per-request timeout [s]")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra service environment, e.g. ASV_TWIN_UPDATE_INTERVAL_S=1e9 (repeatable)",
    )
    p.add_argument(
        "--app",
        default="service.app:app",
        help="ASGI app to run (import string for uvicorn), to compare a variant of the service",
    )
    p.add_argument("--keep-data", action="store_true", help="keep the service's temp data dir and log")
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args(argv)
    if args.seconds < 1 or args.vessels < 1 or args.concurrency < 1 or args.batch < 1:
        p.error("--seconds >= 1, --vessels, --concurrency and --batch >= 1")

    try:
        configs = configurations(args.database, args.replicas)
    except ValueError as exc:
        p.error(str(exc))
    runs = [(db, n, sync) for db, n in configs for sync in (args.synchronous if db == "sqlite" else ["-"])]
    cluster = PostgresCluster().start() if any(db == "postgres" for db, _n in configs) else None
    try:
        results = [run_once(db, n, sync, args, cluster) for db, n, sync in runs]
    finally:
        if cluster is not None:
            cluster.stop()
    headers = [
        "store x replicas",
        "durability",
        "vessels",
        "conns",
        "batch",
        "samples/s (median 1 s)",
        "samples/s (min 1 s)",
        "samples/s (overall)",
        "req/s",
        "p50 ms",
        "p99 ms",
        "errors",
        "lost",
        "worker passes (mean s)",
        "CPU s api / workers / db / client / other procs",
    ]
    rows = [
        [
            r["configuration"],
            r["durability_text"].replace("PostgreSQL ", "").replace("SQLite ", "")
            + ("" if r["durable"] else " (NOT durable)"),
            r["vessels"],
            r["concurrency"],
            r["batch"],
            r["samples_per_s_median_1s"],
            r["samples_per_s_min_1s"],
            r["samples_per_s_overall"],
            r["requests_per_s"],
            r["latency_ms_p50"],
            r["latency_ms_p99"],
            r["errors"],
            r["lost_total"],
            f"{int(r['worker_passes'])} ({r['worker_pass_s_mean']:.1f})",
            "{api:.1f} / {workers:.1f} / {db:.1f} / {client:.1f} / {other_processes:.1f}".format(**r["cpu_s"]),
        ]
        for r in results
    ]
    print()
    print(markdown_table(headers, rows))
    print(
        f"\n{args.seconds:g} s measured after {args.warmup:g} s warm-up; lost = acknowledged - stored "
        "(telemetry_count); CPU seconds over the whole run incl. warm-up, summed over the replicas "
        f"({results[0]['wall_s']:.0f} s wall x {os.cpu_count()} cores; db = the PostgreSQL server; "
        f"'other procs' = the rest of this machine); load average (1 min) before: "
        + ", ".join(f"{r['loadavg_1m_before']:.2f}" for r in results)
        + "."
    )
    for r in results:
        if r["database"] == "postgres" and 2 in args.replicas and r["replicas"] == 2:
            ok = r["durable"] and r["lost_total"] == 0 and r["samples_per_s_median_1s"] >= 20_000
            print(
                f"{'met' if ok else 'NOT MET'}: PostgreSQL, durable, 2 replicas >= 20,000 samples/s and 0 lost "
                f"({r['samples_per_s_median_1s']:,.0f} samples/s, lost {r['lost_total']}, {r['durability_text']})"
            )
    write_json(args.out, {"results": results, "args": vars(args), "code": code_version()})
    bad = any(r["lost_total"] or r["errors"] or (r["database"] == "postgres" and not r["durable"]) for r in results)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
