"""A gateway for several vessels that fails over between replicas (the kill -9 test of
tests/e2e/test_replicas.py and the takeover benchmark of benchmarks/replicas.py).

On a thread of its own, every ``period_s`` a round: each vessel's next ``batch_samples`` samples
(:class:`clients.synthetic_track.Track`, seed ``seed + i`` for the i-th vessel), the round's batches
to the replicas in turn. A batch that fails (no answer, a connection refused, a 5xx) is sent again
to another replica, up to 20 tries in all, as a gateway behind a load balancer would; a replica
that did not answer is left out of the turns from then on (unless none is left). Every
acknowledged sample's t is kept, by vessel, with the duplicates the replicas counted.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Sequence

import httpx

from clients.synthetic_track import Track

#: tries of one batch, over the replicas in turn, before it is given up (a refusal)
TRIES = 20


class FailoverGateway:
    """``urls``: the replicas; ``tokens``: each vessel's gateway token. ``catch_up``: the rounds keep
    a fixed schedule (a round late after a stall goes at once, as samples buffered on board would),
    else each round starts ``period_s`` after the previous one's start, or at once if that one took
    longer."""

    def __init__(
        self,
        urls: Sequence[str],
        tokens: dict[str, str],
        batch_samples: int,
        period_s: float,
        seed: int,
        catch_up: bool = True,
    ) -> None:
        self.urls = list(urls)
        self.tokens = dict(tokens)
        self.batch_samples = batch_samples
        self.period_s = period_s
        self.catch_up = catch_up
        self.tracks = {vid: Track(seed=seed + i) for i, vid in enumerate(tokens)}
        self.acked: dict[str, list[float]] = {vid: [] for vid in tokens}
        self.duplicates = 0
        self.dead: set[str] = set()  # the URLs of the replicas that did not answer
        self.failed = 0  # requests that failed (each try)
        self.resent = 0  # batches that failed on their first replica
        self.refusals: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="failover-gateway", daemon=True)

    def start(self) -> FailoverGateway:
        """Start sending (returns self)."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop after the round in progress (waits for it)."""
        self._stop.set()
        self._thread.join(timeout=120)
        assert not self._thread.is_alive(), "the gateway's thread did not end"

    def _send(self, clients: dict[str, httpx.Client], first: int, vessel_id: str, body: bytes) -> None:
        headers = {"Authorization": f"Bearer {self.tokens[vessel_id]}", "Content-Type": "application/json"}
        for attempt in range(TRIES):
            live = [u for u in self.urls if u not in self.dead] or self.urls
            url = live[(first + attempt) % len(live)]
            try:
                r = clients[url].post(f"/v1/vessels/{vessel_id}/telemetry", content=body, headers=headers)
            except httpx.TransportError:
                self.dead.add(url)
                self.failed += 1
                self.resent += attempt == 0
                continue
            if r.status_code >= 500:
                self.failed += 1
                self.resent += attempt == 0
                time.sleep(0.2)
                continue
            if r.status_code != 202:
                self.refusals.append(f"{r.status_code} {r.text[:200]}")
                return
            self.acked[vessel_id] += [s["t"] for s in json.loads(body)["samples"]]
            self.duplicates += int(r.json().get("duplicates", 0))
            return
        self.refusals.append(f"a batch of {vessel_id} was not taken after {TRIES} tries")

    def _run(self) -> None:
        clients = {u: httpx.Client(base_url=u, timeout=30.0) for u in self.urls}
        try:
            k = 0
            next_at = time.monotonic()
            while not self._stop.is_set():
                started = time.monotonic()
                for i, vid in enumerate(self.tokens):
                    self._send(clients, k + i, vid, self.tracks[vid].next_body(self.batch_samples))
                k += 1
                next_at = (next_at if self.catch_up else started) + self.period_s
                self._stop.wait(max(0.0, next_at - time.monotonic()))
        finally:
            for c in clients.values():
                c.close()
