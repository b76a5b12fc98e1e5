"""A fleet under load, short: 12 vessels streaming 10 Hz telemetry in real time (a batch of 1 s
per vessel every second, the vessels' phases spread over the second) for 30 s into one service
with its online workers running (3 worker processes, the default settings). What must hold at
any size holds here, whatever the machine's speed: every sample sent is acknowledged in the end
(a refusal that says "try again" is retried and counted, any other fails the test), every
acknowledged sample is stored once, every twin is revised and catches up with its vessel's newest
sample, the workers' queue drains, no vessel is left failing (a pass that failed was retried
and its vessel recovered), and the service's processes end under 4000 MB. The waits only bound
a hang; how fast (requests, passes per second, delays, memory over time) is benchmarks/load.py's
to measure, not asserted here."""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import pytest

from clients.local_service import LocalService
from clients.synthetic_track import Track
from tests.e2e.helpers import head, history, metric, register, stored_t, twin
from tests.support import wait_until

pytestmark = pytest.mark.slow

VESSELS = 12
RATE_HZ = 10.0
BATCHES = 30  # of 1 s each: 30 s of vessel time per vessel
#: what bounds a hang (s): a batch not acknowledged, the twins not caught up
HANG_S = 300.0
#: refusals a client retries (after the Retry-After it is given)
RETRYABLE = {429, 503}


def straight_route(seed: int) -> dict[str, Any]:
    """A straight route from the start of the track of ``seed`` along its mean heading."""
    first = Track(seed=seed, rate_hz=RATE_HZ).next_samples(1)[0]
    mean_psi = first["psi"] + Track.R_AMP / (2.0 * math.pi / Track.PERIOD_S)
    x0, y0 = first["x"], first["y"]
    return {
        "waypoints": [[x0, y0], [x0 + 20_000.0 * math.cos(mean_psi), y0 + 20_000.0 * math.sin(mean_psi)]],
        "speeds": [Track.U],
    }


@dataclass
class Streamed:
    """What the fleet sent: each vessel's sample times, those acknowledged (accepted or
    duplicates), and the retried refusals (status or exception name -> count)."""

    sent: dict[str, list[float]] = field(default_factory=dict)
    acked: dict[str, list[float]] = field(default_factory=dict)
    retried: dict[str, int] = field(default_factory=dict)


async def stream_fleet(url: str, tokens: dict[str, str], tracks: dict[str, Track]) -> Streamed:
    """Every vessel's BATCHES batches of 1 s, each posted when its second is due (late on a slow
    machine: then at once), until acknowledged."""
    out = Streamed(sent={vid: [] for vid in tokens}, acked={vid: [] for vid in tokens})
    per_batch = round(RATE_HZ)
    start = time.monotonic() + 1.0
    limits = httpx.Limits(max_connections=len(tokens), max_keepalive_connections=len(tokens))

    async def vessel(client: httpx.AsyncClient, i: int, vid: str) -> None:
        headers = {**head(tokens[vid]), "Content-Type": "application/json"}
        for k in range(BATCHES):
            await asyncio.sleep(max(start + (i / len(tokens) + k) - time.monotonic(), 0.0))
            body = tracks[vid].next_body(per_batch)
            times = [s["t"] for s in json.loads(body)["samples"]]
            out.sent[vid] += times
            deadline = time.monotonic() + HANG_S
            while True:
                assert time.monotonic() < deadline, f"{vid}: batch {k} not acknowledged within {HANG_S} s"
                try:
                    r = await client.post(f"/v1/vessels/{vid}/telemetry", content=body, headers=headers)
                except httpx.TransportError as exc:
                    out.retried[type(exc).__name__] = out.retried.get(type(exc).__name__, 0) + 1
                    await asyncio.sleep(0.2)
                    continue
                if r.status_code == 202:
                    ack = r.json()
                    assert ack["accepted"] + ack["duplicates"] == len(times), (vid, k, ack)
                    out.acked[vid] += times
                    break
                assert r.status_code in RETRYABLE, (vid, k, r.status_code, r.text)
                out.retried[str(r.status_code)] = out.retried.get(str(r.status_code), 0) + 1
                await asyncio.sleep(float(r.headers.get("retry-after", "0.2")))

    async with httpx.AsyncClient(base_url=url, timeout=60.0, limits=limits) as client:
        await asyncio.gather(*(vessel(client, i, vid) for i, vid in enumerate(tokens)))
    return out


def tree_rss_mb(pid: int) -> float:
    """Resident memory (MB) of a process and its descendants."""
    import psutil

    root = psutil.Process(pid)
    total = 0.0
    for p in [root, *root.children(recursive=True)]:
        try:
            total += p.memory_info().rss / 2**20
        except psutil.Error:
            pass
    return total


def settled(svc: LocalService, last_t: dict[str, float]) -> dict[str, dict[str, Any]] | None:
    """Every twin once each has seen its vessel's newest sample, no pass is in flight or queued
    and none is failing; None until then."""
    twins = {vid: twin(svc, vid) for vid in last_t}
    for vid, tw in twins.items():
        worker = tw["worker"]
        if tw["t_s"] is None or tw["t_s"] < last_t[vid] - 1e-6:
            return None
        if worker is None or worker["in_flight"] or worker["last_error"] is not None:
            return None
    return twins if metric(svc, "asv_twin_worker_queue") == 0 else None


def test_a_fleet_streaming_in_real_time_has_every_sample_stored_and_every_twin_caught_up(service_factory):
    svc = service_factory(env={"ASV_TWIN_WORKERS": "3"}, name="load")
    ids = [f"load-{i:03d}" for i in range(VESSELS)]
    tokens = {vid: register(svc, vid) for vid in ids}
    for i, vid in enumerate(ids):
        r = httpx.put(
            f"{svc.url}/v1/vessels/{vid}/route", json=straight_route(i + 1), headers=head(tokens[vid]), timeout=60.0
        )
        assert r.status_code == 200, r.text
    tracks = {vid: Track(seed=i + 1, rate_hz=RATE_HZ) for i, vid in enumerate(ids)}

    streamed = asyncio.run(stream_fleet(svc.url, tokens, tracks))
    print(f"\n{VESSELS} vessels x {BATCHES} batches acknowledged; refusals retried: {streamed.retried or 'none'}")
    # every sample sent was acknowledged, and every acknowledged one is stored, once, in t order
    assert sum(len(t) for t in streamed.acked.values()) == VESSELS * BATCHES * round(RATE_HZ)
    for vid in ids:
        assert streamed.acked[vid] == streamed.sent[vid], vid
        assert stored_t(svc, vid) == streamed.acked[vid], vid

    # every twin catches up with its newest sample, the workers' queue drains, none is left failing
    last_t = {vid: streamed.sent[vid][-1] for vid in ids}
    twins = wait_until(
        lambda: settled(svc, last_t), HANG_S, "every twin caught up, no pass in flight or failing", step_s=1.0
    )
    faulted = {vid: tw["worker"]["faults"] for vid, tw in twins.items() if tw["worker"]["faults"]}
    print(f"passes per vessel: {sorted(tw['worker']['passes'] for tw in twins.values())}; faults: {faulted or 'none'}")
    for vid, tw in twins.items():
        # revised by its passes (revision 1 is the registration's), numbered without a gap, in vessel time
        assert tw["worker"]["passes"] >= 1 and tw["revision"] >= 2, (vid, tw["revision"], tw["worker"])
        hist = history(svc, vid)
        assert [h["revision"] for h in hist] == list(range(1, tw["revision"] + 1)), vid
        ts = [h["t_s"] for h in hist if h["t_s"] is not None]
        assert ts == sorted(ts) and ts[-1] >= last_t[vid] - 1e-6, (vid, ts)
    # memory did not run away (the service's processes: API, 3 twin workers, 1 prediction worker)
    assert svc.proc is not None
    assert tree_rss_mb(svc.proc.pid) < 4000
