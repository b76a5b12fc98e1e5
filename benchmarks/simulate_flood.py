"""Telemetry ingestion while what-if requests flood the service: the request slots at work.

One service (SQLite, a temp data dir, the rate limit off: the slots alone stand between the flood
and the cores), one vessel whose gateway posts 500-sample batches on one connection as fast as
they are acknowledged, and another vessel that ``--flood-clients`` clients
(a read-only token each) ask for worst-case what-ifs: 600 inputs at dt 1 s, 600 s of vessel time
(the cap, ASV_TWIN_MAX_SIMULATE_S; 2,400 RK4 sub-steps each). Three phases of ``--seconds``: quiet,
flooded, quiet again. Reported: acknowledged samples/s per phase, the flooded rate over the mean
quiet rate, the what-ifs answered (200) and refused (503, Retry-After) and their latency, and a
check that every acknowledged sample is stored (``telemetry_count`` == the sum of ``accepted``).

A flood client waits what Retry-After says after a 503 (as a client should); with
``--ignore-retry-after`` it asks again at once (a hostile client: what protects the service then is
the per-token rate limit, which this run switches off).

    .venv/bin/python benchmarks/simulate_flood.py [--seconds 15] [--flood-clients 20] [--ignore-retry-after]

Target (issue 24): the flooded rate >= 80% of the quiet one, 0 samples lost.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _server import Service, markdown_table, parse_env, percentile, running_service, write_json

from clients.synthetic_track import Track

#: the worst what-if at the default cap: 600 inputs held 1 s each (600 s), from rest, full ahead
WORST_WHATIF = {
    "state": {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 0.0, "v": 0.0, "r": 0.0},
    "inputs": [[13_000.0, 500.0]] * 600,
    "dt": 1.0,
}


class Ingest:
    """One connection posting a vessel's 500-sample batches back to back (``t`` increasing across
    them), counting what is acknowledged."""

    def __init__(self, svc: Service, vessel_id: str, batch: int) -> None:
        self.url = f"{svc.url}/v1/vessels/{vessel_id}/telemetry"
        self.headers = svc.headers(vessel_id)
        self.track = Track(seed=3)
        self.batch = batch
        self.accepted = 0
        self.errors = 0

    def run(self, seconds: float) -> float:
        """Post for ``seconds``; the samples acknowledged per second."""
        before = self.accepted
        started = time.monotonic()
        with httpx.Client(timeout=60.0) as c:
            while time.monotonic() < started + seconds:
                r = c.post(self.url, content=self.track.next_body(self.batch), headers=self.headers)
                if r.status_code == 202:
                    self.accepted += int(r.json()["accepted"])
                else:
                    self.errors += 1
        return (self.accepted - before) / (time.monotonic() - started)


class Flood:
    """``clients`` clients asking worst-case what-ifs of ``vessel_id``, each with a read token."""

    def __init__(self, svc: Service, vessel_id: str, clients: int, honor_retry_after: bool) -> None:
        self.url = f"{svc.url}/v1/vessels/{vessel_id}/simulate"
        self.body = json.dumps(WORST_WHATIF).encode()
        self.tokens = []
        with httpx.Client(base_url=svc.url, timeout=30.0) as c:
            for i in range(clients):
                r = c.post("/v1/tokens", json={"vessel_id": vessel_id, "label": f"flood-{i}"}, headers=svc.headers())
                r.raise_for_status()
                self.tokens.append(r.json()["token"])
        self.honor = honor_retry_after
        self.answered: list[float] = []
        self.refused = 0
        self.other: dict[int, int] = {}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _client(self, token: str) -> None:
        headers = {"content-type": "application/json", "authorization": f"Bearer {token}"}
        with httpx.Client(timeout=120.0) as c:
            while not self._stop.is_set():
                t0 = time.monotonic()
                r = c.post(self.url, content=self.body, headers=headers)
                if r.status_code == 200:
                    self.answered.append(time.monotonic() - t0)
                elif r.status_code == 503:
                    self.refused += 1
                    if self.honor:
                        self._stop.wait(float(r.headers.get("retry-after", "1")))
                else:
                    self.other[r.status_code] = self.other.get(r.status_code, 0) + 1

    def __enter__(self) -> Flood:
        self._threads = [threading.Thread(target=self._client, args=(t,), daemon=True) for t in self.tokens]
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=180)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="each phase: quiet, flooded, quiet")
    ap.add_argument("--flood-clients", type=int, default=20)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--ignore-retry-after", action="store_true", help="flood clients ask again at once after a 503")
    ap.add_argument("--env", nargs="*", default=[], metavar="KEY=VALUE", help="service settings (ASV_TWIN_*)")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    args = ap.parse_args(argv)
    with running_service(["ingest-0", "whatif-0"], env=parse_env(args.env)) as svc:
        ingest = Ingest(svc, "ingest-0", args.batch)
        ingest.run(2.0)  # (warm-up: connections, the first pages of the store)
        quiet_1 = ingest.run(args.seconds)
        flood = Flood(svc, "whatif-0", args.flood_clients, not args.ignore_retry_after)
        cpu_before = svc.cpu_seconds()
        with flood:
            time.sleep(1.0)  # (the flood under way)
            flooded = ingest.run(args.seconds)
        cpu_after = svc.cpu_seconds()
        quiet_2 = ingest.run(args.seconds)
        stored = svc.telemetry_count("ingest-0")
        metrics = svc.metrics()
    quiet = statistics.mean([quiet_1, quiet_2])
    lat = sorted(flood.answered)
    result = {
        "quiet_samples_per_s": [quiet_1, quiet_2],
        "flooded_samples_per_s": flooded,
        "ratio": flooded / quiet,
        "acknowledged": ingest.accepted,
        "stored": stored,
        "lost": ingest.accepted - stored,
        "ingest_errors": ingest.errors,
        "whatifs_answered": len(lat),
        "whatifs_refused_503": flood.refused,
        "whatifs_other": flood.other,
        "whatif_latency_s_median": statistics.median(lat) if lat else None,
        "whatif_latency_s_p99": percentile(lat, 99) if lat else None,
        "api_cpu_s_flooded": cpu_after.get("api", 0.0) - cpu_before.get("api", 0.0),
        "workers_cpu_s_flooded": cpu_after.get("workers", 0.0) - cpu_before.get("workers", 0.0),
        "refused_busy_metric": metrics.get("asv_twin_requests_refused_busy_total", 0.0),
        "flood_clients": args.flood_clients,
        "honor_retry_after": not args.ignore_retry_after,
        "seconds": args.seconds,
    }
    print(
        markdown_table(
            [
                "flood clients",
                "Retry-After",
                "quiet samples/s (before, after)",
                "flooded samples/s",
                "ratio",
                "lost",
                "what-ifs 200 / 503",
                "what-if latency median / p99 [s]",
                "CPU s flooded: API / workers",
            ],
            [
                [
                    args.flood_clients,
                    "honoured" if not args.ignore_retry_after else "ignored",
                    f"{quiet_1:.0f}, {quiet_2:.0f}",
                    f"{flooded:.0f}",
                    f"{result['ratio']:.2f}",
                    result["lost"],
                    f"{len(lat)} / {flood.refused}",
                    "-"
                    if not lat
                    else f"{result['whatif_latency_s_median']:.2f} / {result['whatif_latency_s_p99']:.2f}",
                    f"{result['api_cpu_s_flooded']:.1f} / {result['workers_cpu_s_flooded']:.1f}",
                ]
            ],
        )
    )
    write_json(args.out, result)
    return 0 if result["lost"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
