"""Fleet load: N vessels streaming telemetry in real time, with the online workers running, on
SQLite and on PostgreSQL with several replicas.

Per configuration (``--database`` and ``--replicas`` take comma lists, every configuration runs
in turn, one table row each): starts the service (SQLite: one process, its own temp data dir;
PostgreSQL: N replicas on a fresh database of a throwaway cluster, durable, see
benchmarks/_server.running_replicas; default settings: rate limits on, 3 worker processes per
replica), registers N vessels with a route each and streams synthetic Telemetron telemetry for
each at ``--rate-hz``, posted as one batch every ``--batch-s`` seconds per vessel (a gateway's
batching), the vessels' phases spread over the period, all from one asyncio client (vessel i on
replica i mod N, as a load balancer would spread the gateways). Every ``--sample-s`` it reads
the memory (RSS of the replicas' process trees, summed) and every replica's /metrics (the
histograms and counters summed over the replicas: each replica observes the vessels it runs).
Reports:

* ingestion: samples/s and requests/s acknowledged, p50/p99/max request latency, lost samples
  (acknowledged minus stored, per vessel, after the run);
* the workers: delay from a vessel's pass falling due to its revision (asv_twin_worker_delay_seconds,
  the "worker lag"), p50/p99 over the run after warm-up; the vessel time of telemetry not yet in
  a revision (asv_twin_worker_lag_seconds: up to the update interval by design); passes/s; how
  stale each vessel's latest estimation is at the end, and the estimations put off;
* memory: RSS after warm-up, peak, at the end, and its growth over the second half of the run.

    .venv/bin/python benchmarks/load.py [--database sqlite[,postgres]] [--replicas 2[,1,...]]
        [--vessels 100] [--rate-hz 10] [--batch-s 1] [--seconds 300] [--warmup 30] [--workers 3]
        [--env KEY=VALUE] [--app service.app:app] [--out runs/bench/load.json]

    # issue 15: 100 vessels x 10 Hz x 5 min on 2 replicas + PostgreSQL, SQLite beside it (about 12 min)
    .venv/bin/python benchmarks/load.py --database sqlite,postgres --replicas 2

Targets: zero lost, p99 ingest latency < 50 ms, worker lag (delay) p99 < 2 s (track passes), memory
flat; on PostgreSQL (issue 15) zero lost and the light (track) passes' delay p99 <= 1 s.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _server import (
    Replicas,
    code_version,
    configurations,
    markdown_table,
    parse_env,
    parse_list,
    percentile,
    running_replicas,
)

from clients.local_postgres import PostgresCluster
from clients.synthetic_track import Track


def tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and all its descendants (MB), from /proc."""
    parents: dict[int, int] = {}
    rss: dict[int, float] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            parents[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
            for line in (d / "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    rss[int(d.name)] = float(line.split()[1]) / 1024.0
        except (OSError, ValueError, IndexError):
            continue
    tree, frontier = {pid}, [pid]
    while frontier:
        p = frontier.pop()
        for child, parent in parents.items():
            if parent == p and child not in tree:
                tree.add(child)
                frontier.append(child)
    return sum(rss.get(p, 0.0) for p in tree)


def scrape(text: str) -> dict[str, Any]:
    """The parts of /metrics the report needs."""
    out: dict[str, Any] = {"lag": [], "buckets": {}, "counters": {}}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        name_labels, _, value = line.rpartition(" ")
        v = float(value)
        name = name_labels.split("{", 1)[0]
        if name == "asv_twin_worker_lag_seconds":
            out["lag"].append(v)
        elif name == "asv_twin_worker_delay_seconds_bucket":
            if 'kind="' not in name_labels:
                continue  # the empty histogram before the first pass
            le = name_labels.split('le="', 1)[1].split('"', 1)[0]
            kind = name_labels.split('kind="', 1)[1].split('"', 1)[0]
            out["buckets"].setdefault(kind, {})[math.inf if le == "+Inf" else float(le)] = v
        else:
            out["counters"][name] = out["counters"].get(name, 0.0) + v
    return out


def merge_scrapes(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The scrapes of several replicas as one: lags listed together, buckets and counters summed."""
    out: dict[str, Any] = {"lag": [], "buckets": {}, "counters": {}}
    for part in parts:
        out["lag"].extend(part["lag"])
        for kind, buckets in part["buckets"].items():
            mine = out["buckets"].setdefault(kind, {})
            for le, v in buckets.items():
                mine[le] = mine.get(le, 0.0) + v
        for name, v in part["counters"].items():
            out["counters"][name] = out["counters"].get(name, 0.0) + v
    return out


def histogram_quantile(before: dict[float, float], after: dict[float, float], q: float) -> float:
    """Upper bound of the bucket holding the q-quantile of the observations between two scrapes."""
    les = sorted(after)
    counts = [after[le] - before.get(le, 0.0) for le in les]
    total = counts[-1] if counts else 0.0
    if total <= 0:
        return float("nan")
    for le, c in zip(les, counts, strict=True):
        if c >= q * total:
            return le
    return math.inf


def delay_summary(before: dict[float, float], after: dict[float, float]) -> dict[str, Any]:
    return {
        "p50": histogram_quantile(before, after, 0.50),
        "p99": histogram_quantile(before, after, 0.99),
        "max_bucket": histogram_quantile(before, after, 1.0),
        "count": after.get(math.inf, 0.0) - before.get(math.inf, 0.0),
        "histogram": {
            ("+Inf" if le == math.inf else f"{le:g}"): after[le] - before.get(le, 0.0) for le in sorted(after)
        },
    }


def fleet_rss_mb(svc: Replicas) -> float:
    """Resident memory of every replica's process tree (MB; the PostgreSQL server not counted)."""
    return sum(tree_rss_mb(pid) for pid in svc.pids())


def route_for(track: Track) -> dict[str, Any]:
    """A straight route along the track's mean heading, from its start."""
    first = track.next_samples(1)[0]
    track.k = 0
    mean_psi = first["psi"] + Track.R_AMP / (2.0 * math.pi / Track.PERIOD_S)
    x0, y0 = first["x"], first["y"]
    return {
        "waypoints": [[x0, y0], [x0 + 20_000.0 * math.cos(mean_psi), y0 + 20_000.0 * math.sin(mean_psi)]],
        "speeds": [Track.U],
    }


async def stream_fleet(
    urls: list[str],
    tokens: dict[str, str],
    rate_hz: float,
    batch_s: float,
    seconds: float,
    warmup_s: float,
    on_sample,
    sample_s: float = 5.0,
) -> dict[str, Any]:
    vids = list(tokens)
    n_batch = max(int(round(rate_hz * batch_s)), 1)
    tracks = {vid: Track(seed=i + 1, rate_hz=rate_hz) for i, vid in enumerate(vids)}
    acked = {vid: 0 for vid in vids}
    latencies: list[tuple[float, float]] = []  # (time since start, s)
    send_lag: list[tuple[float, float]] = []  # (time since start, how late this client sent it, s)
    failures: dict[str, int] = {}
    start = time.monotonic() + 1.0
    end = start + warmup_s + seconds
    limits = httpx.Limits(max_connections=len(vids), max_keepalive_connections=len(vids))
    async with contextlib.AsyncExitStack() as stack:
        clients = [
            await stack.enter_async_context(httpx.AsyncClient(base_url=u, timeout=30.0, limits=limits)) for u in urls
        ]

        async def vessel(i: int, vid: str) -> None:
            client = clients[i % len(clients)]  # the replica a load balancer would give this gateway
            headers = {"authorization": f"Bearer {tokens[vid]}", "content-type": "application/json"}
            k = 0
            while True:
                due = start + (i / len(vids)) * batch_s + k * batch_s
                if due >= end:
                    return
                await asyncio.sleep(max(due - time.monotonic(), 0.0))
                body = tracks[vid].next_body(n_batch)
                sent = time.monotonic()
                send_lag.append((sent - start, sent - due))
                for _attempt in range(5):
                    try:
                        r = await client.post(f"/v1/vessels/{vid}/telemetry", content=body, headers=headers)
                    except httpx.TransportError as exc:
                        failures[type(exc).__name__] = failures.get(type(exc).__name__, 0) + 1
                        await asyncio.sleep(0.2)
                        continue
                    if r.status_code == 202:
                        acked[vid] += r.json()["accepted"] + r.json()["duplicates"]
                        break
                    failures[str(r.status_code)] = failures.get(str(r.status_code), 0) + 1
                    await asyncio.sleep(float(r.headers.get("retry-after", "0.2")))
                latencies.append((sent - start, time.monotonic() - sent))
                k += 1

        async def monitor() -> None:
            while time.monotonic() < end:
                await on_sample(clients, time.monotonic() - start)
                await asyncio.sleep(min(sample_s, max(end - time.monotonic(), 0.0)) or 0.01)

        await asyncio.gather(monitor(), *(vessel(i, vid) for i, vid in enumerate(vids)))
    return {
        "acked": acked,
        "latencies": latencies,
        "send_lag": send_lag,
        "failures": failures,
        "n_batch": n_batch,
        "start": start,
    }


def _get_json(client: httpx.Client, path: str) -> Any:
    """GET ``path``'s JSON, waiting out the service's rate limit (429, Retry-After): a thousand
    vessels' twins read one after another go over the admin token's requests per second."""
    while True:
        r = client.get(path)
        if r.status_code != 429:
            r.raise_for_status()
            return r.json()
        time.sleep(float(r.headers.get("retry-after", "1")))


def fault_lines(services: list, most: int = 5) -> list[str]:
    """The first ``most`` failed-pass lines of the replicas' service logs, each with the line that
    follows (the exception's first traceback line): what a worker fault was."""
    out: list[str] = []
    for service in services:
        lines = service.log_path.read_text(errors="replace").splitlines() if service.log_path.exists() else []
        for i, line in enumerate(lines):
            if "twin pass for vessel" in line and "failed" in line:
                out.append(" | ".join(lines[i : i + 2])[:400])
    return out[:most]


def run_load(
    vessels: int = 100,
    rate_hz: float = 10.0,
    batch_s: float = 1.0,
    seconds: float = 300.0,
    warmup_s: float = 30.0,
    workers: int = 3,
    sample_s: float = 5.0,
    env: dict[str, str] | None = None,
    database: str = "sqlite",
    replicas: int = 1,
    cluster: PostgresCluster | None = None,
    app: str = "service.app:app",
) -> dict[str, Any]:
    """One configuration (module docstring): ``database`` sqlite (``replicas`` 1) or postgres
    (``replicas`` on a fresh database of ``cluster``, one started for it if None); the report."""
    vids = [f"load-{i:03d}" for i in range(vessels)]
    service_env = {"ASV_TWIN_WORKERS": str(workers), "ASV_TWIN_RATE_LIMIT_PER_S": "100", **(env or {})}
    with running_replicas(vids, database=database, replicas=replicas, cluster=cluster, env=service_env, app=app) as svc:
        admin = {"authorization": f"Bearer {svc.admin_token}"}
        for i, vid in enumerate(vids):
            r = httpx.put(
                f"{svc.url_for(i)}/v1/vessels/{vid}/route",
                json=route_for(Track(seed=i + 1, rate_hz=rate_hz)),
                headers={"authorization": f"Bearer {svc.tokens[vid]}"},
                timeout=60.0,
            )
            r.raise_for_status()
        samples: list[dict[str, Any]] = []

        async def on_sample(clients: list[httpx.AsyncClient], t: float) -> None:
            texts = await asyncio.gather(*(c.get("/metrics", headers=admin) for c in clients))
            samples.append({"t": t, "rss_mb": fleet_rss_mb(svc), **merge_scrapes([scrape(r.text) for r in texts])})

        started, load0 = time.time(), os.getloadavg()[0]
        cpu0, own0 = svc.cpu_seconds(), time.process_time()
        result = asyncio.run(
            stream_fleet(svc.urls, svc.tokens, rate_hz, batch_s, seconds, warmup_s, on_sample, sample_s)
        )
        wall = time.time() - started
        cpu1, own1 = svc.cpu_seconds(), time.process_time()
        cpu = {k: (cpu1[k] - cpu0[k]) / wall for k in cpu1} | {"client": (own1 - own0) / wall}
        with httpx.Client(base_url=svc.url, timeout=300.0, headers=admin) as c:
            stored = {v["vessel_id"]: v["telemetry_count"] for v in c.get("/v1/vessels").json()}
            twins = {vid: _get_json(c, f"/v1/vessels/{vid}/twin") for vid in vids}
        final = merge_scrapes([scrape(httpx.get(f"{u}/metrics", headers=admin, timeout=300.0).text) for u in svc.urls])
        final["rss_mb"] = fleet_rss_mb(svc)
        final["t"] = time.monotonic() - result["start"]
        durability, durability_text = svc.durability, svc.durability_text()
    lat = [x for t, x in result["latencies"] if t >= warmup_s]
    measured = [s for s in samples if s["t"] >= warmup_s]
    first = measured[0] if measured else samples[0]
    half = [s for s in measured if s["t"] >= warmup_s + seconds / 2.0]
    lags = [v for s in measured for v in s["lag"]]
    lost = {vid: result["acked"][vid] - stored.get(vid, 0) for vid in vids}
    staleness = [
        tw["t_s"] - tw["last_estimation_t_s"]
        for tw in twins.values()
        if tw.get("t_s") is not None and tw.get("last_estimation_t_s") is not None
    ]
    never = sum(1 for tw in twins.values() if tw.get("last_estimation_t_s") is None)
    passes = final["counters"].get("asv_twin_worker_passes_total", 0.0) - first["counters"].get(
        "asv_twin_worker_passes_total", 0.0
    )
    span = max(final["t"] - first["t"], 1e-9)  # (the passes are counted from the first sample to the final scrape)
    rss = [s["rss_mb"] for s in measured] + [final["rss_mb"]]
    report = {
        "code": code_version(),
        "configuration": f"{database} x{replicas}",
        "database": database,
        "replicas": replicas,
        "durability": durability,
        "durability_text": durability_text,
        "vessels": vessels,
        "rate_hz": rate_hz,
        "batch_s": batch_s,
        "seconds": seconds,
        "warmup_s": warmup_s,
        "workers": workers,
        "wall_s": wall,
        "loadavg_1m_before": load0,
        "samples_per_s": sum(result["acked"].values()) / (seconds + warmup_s),
        "requests_per_s": len(result["latencies"]) / (seconds + warmup_s),
        "latency_ms": {
            "p50": 1e3 * percentile(lat, 50),
            "p99": 1e3 * percentile(lat, 99),
            "max": 1e3 * max(lat, default=math.nan),
        },
        # the client's own lateness (its event loop starved of CPU shows here, not in the service)
        "client_send_lag_ms": {
            "p50": 1e3 * percentile([x for t, x in result["send_lag"] if t >= warmup_s], 50),
            "p99": 1e3 * percentile([x for t, x in result["send_lag"] if t >= warmup_s], 99),
        },
        # the service's own time per request (every route, from its middleware), after warm-up
        "server_request_ms_mean": 1e3
        * (
            final["counters"].get("asv_twin_http_request_seconds_sum", 0.0)
            - first["counters"].get("asv_twin_http_request_seconds_sum", 0.0)
        )
        / max(
            final["counters"].get("asv_twin_http_request_seconds_count", 0.0)
            - first["counters"].get("asv_twin_http_request_seconds_count", 0.0),
            1.0,
        ),
        "acked": sum(result["acked"].values()),
        "stored": sum(stored.get(v, 0) for v in vids),
        "lost": sum(max(x, 0) for x in lost.values()),
        "failures": result["failures"],
        "worker_delay_s": {
            kind: delay_summary(first["buckets"].get(kind, {}), final["buckets"][kind])
            for kind in sorted(final["buckets"])
        },
        "unprocessed_vessel_time_s": {
            "p50": percentile(lags, 50),
            "p99": percentile(lags, 99),
            "max": max(lags, default=math.nan),
        },
        "passes_per_s": passes / span,
        "pass_compute_s_mean": (
            (
                final["counters"].get("asv_twin_worker_pass_seconds_sum", 0.0)
                - first["counters"].get("asv_twin_worker_pass_seconds_sum", 0.0)
            )
            / passes
        )
        if passes
        else math.nan,
        "cpu_cores": cpu,
        "estimation_staleness_s": {
            "p50": percentile(staleness, 50),
            "max": max(staleness, default=math.nan),
            "never_estimated": never,
        },
        "estimations_deferred": final["counters"].get("asv_twin_worker_estimations_deferred_total", 0.0),
        "worker_faults": final["counters"].get("asv_twin_worker_faults_total", 0.0),
        "fault_log": fault_lines(svc.services),
        # per vessel that faulted: its faults, passes and the fault it is still in (None: recovered)
        "faulted": {
            vid: {k: tw["worker"][k] for k in ("faults", "passes", "last_error")}
            for vid, tw in twins.items()
            if tw["worker"]["faults"]
        },
        "revised_vessels": sum(1 for tw in twins.values() if tw["revision"] > 1),
        "rss_mb": {
            "after_warmup": first["rss_mb"],
            "peak": max(rss),
            "end": final["rss_mb"],
            "growth_second_half": (final["rss_mb"] - half[0]["rss_mb"]) if half else math.nan,
        },
        "timeline": [
            {"t": round(s["t"], 1), "rss_mb": round(s["rss_mb"], 1), "lag_max_s": round(max(s["lag"], default=0.0), 2)}
            for s in samples
        ],
    }
    report["targets"] = {
        "zero lost": report["lost"] == 0,
        "p99 ingest < 50 ms": report["latency_ms"]["p99"] < 50.0,
        "worker lag p99 < 2 s (track passes)": report["worker_delay_s"].get("track", {}).get("p99", math.inf) <= 2.0,
        "memory flat (< 10% growth over the second half)": report["rss_mb"]["growth_second_half"]
        < 0.1 * first["rss_mb"],
        "light-pass (track) delay p99 <= 1 s (issue 15)": report["worker_delay_s"].get("track", {}).get("p99", math.inf)
        <= 1.0,
    }
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--database",
        type=parse_list,
        default=["sqlite"],
        help="stores to run, comma separated: sqlite, postgres (one configuration each, in this order)",
    )
    ap.add_argument(
        "--replicas",
        type=lambda v: parse_list(v, int),
        default=[2],
        help="API replicas on PostgreSQL, comma separated for several configurations (SQLite: always 1)",
    )
    ap.add_argument("--vessels", type=int, default=100)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--batch-s", type=float, default=1.0)
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--warmup", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=3, help="worker processes per replica")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="extra service environment")
    ap.add_argument(
        "--app",
        default="service.app:app",
        help="ASGI app to run (import string for uvicorn), to compare a variant of the service",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/bench/load.json"))
    args = ap.parse_args(argv)
    try:
        configs = configurations(args.database, args.replicas)
    except ValueError as exc:
        ap.error(str(exc))
    cluster = PostgresCluster().start() if any(db == "postgres" for db, _n in configs) else None
    reports = []
    try:
        for db, n in configs:
            print(f"[{db} x{n}] {args.vessels} vessels x {args.rate_hz:g} Hz for {args.warmup:g} + {args.seconds:g} s")
            reports.append(
                run_load(
                    args.vessels,
                    args.rate_hz,
                    args.batch_s,
                    args.seconds,
                    args.warmup,
                    args.workers,
                    env=parse_env(args.env),
                    database=db,
                    replicas=n,
                    cluster=cluster,
                    app=args.app,
                )
            )
    finally:
        if cluster is not None:
            cluster.stop()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(reports[0] if len(reports) == 1 else {"results": reports}, indent=2) + "\n")
    print(
        markdown_table(
            [
                "store x replicas",
                "vessels x Hz",
                "samples/s",
                "req/s",
                "p50 / p99 / max ms",
                "server mean ms",
                "client send lag p99 ms",
                "lost",
                "worker lag p50 / p99 [s]: track / estimate passes",
                "unprocessed vessel time p99 / max [s]",
                "passes/s",
                "estimation staleness p50 / max [s]",
                "RSS warm / peak / end [MB]",
                "CPU cores api / workers / db / client",
            ],
            [
                [
                    r["configuration"],
                    f"{args.vessels} x {args.rate_hz:g}",
                    r["samples_per_s"],
                    r["requests_per_s"],
                    f"{r['latency_ms']['p50']:.1f} / {r['latency_ms']['p99']:.1f} / {r['latency_ms']['max']:.0f}",
                    f"{r['server_request_ms_mean']:.1f}",
                    f"{r['client_send_lag_ms']['p99']:.0f}",
                    r["lost"],
                    " / ".join(
                        f"<= {d.get('p50', math.nan):g} / <= {d.get('p99', math.nan):g}"
                        for d in (r["worker_delay_s"].get("track", {}), r["worker_delay_s"].get("estimate", {}))
                    ),
                    f"{r['unprocessed_vessel_time_s']['p99']:.1f} / {r['unprocessed_vessel_time_s']['max']:.1f}",
                    f"{r['passes_per_s']:.1f}",
                    f"{r['estimation_staleness_s']['p50']:.0f} / {r['estimation_staleness_s']['max']:.0f}",
                    f"{r['rss_mb']['after_warmup']:.0f} / {r['rss_mb']['peak']:.0f} / {r['rss_mb']['end']:.0f}",
                    "{api:.2f} / {workers:.2f} / {db:.2f} / {client:.2f}".format(**r["cpu_cores"]),
                ]
                for r in reports
            ],
        )
    )
    for r in reports:
        print(
            f"[{r['configuration']}] {r['durability_text']}; load average (1 min) before {r['loadavg_1m_before']:.2f}; "
            f"mean pass compute {r['pass_compute_s_mean'] * 1e3:.0f} ms; "
            f"failures: {r['failures'] or 'none'}; estimations put off: {r['estimations_deferred']:.0f}; "
            f"worker faults: {r['worker_faults']:.0f}; "
            f"RSS growth over the second half: {r['rss_mb']['growth_second_half']:.0f} MB"
        )
        for name, ok in r["targets"].items():
            print(f"  {'met' if ok else 'NOT MET'}: {name}")
    print(f"(report in {args.out}; code {reports[0]['code']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
