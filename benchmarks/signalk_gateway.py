"""gateway-signalk on signalk-server's own recording (aava: 10 minutes of a motor vessel's NMEA 2000
bus, no rudder or engine data, 51+ AIS vessels): what reaches the twin, against what the server
reports, and how fast the twin's estimate comes back to the server.

A real signalk-server 2.23.0 (:mod:`clients.local_signalk`, loopback, security on) plays
``--sample-n2k-data``; a real service (SQLite, passes every ``--interval-s``) takes
``asv-twin gateway-signalk --publish`` for ``--duration-s``; the benchmark's own client of the
server records its position updates, headings, AIS positions and the values the gateway writes
back. It prints:

* the share of the server's position updates (while the gateway ran) that became samples, at the
  fix rate, and the worst position [m] and heading [deg] difference to the server's;
* the AIS vessels with a position (heard while it ran, and reported within the service's target
  TTL of the latest sample: older ones the service forgets) that are targets of the service;
* the write-back delay: from each revision that states a current (``updated_at``, the service's
  clock) to the arrival of the current it wrote at the benchmark's client of the server (median,
  worst);
* what the twin says it knows (GET twin's knowledge).

    .venv/bin/python benchmarks/signalk_gateway.py --duration-s 300
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from clients.constants import TARGET_TTL_S
from clients.local_service import LocalService
from clients.local_signalk import SignalKServer, StreamRecorder
from clients.service_client import ServiceClient

USERS = {"twin": ("twin-pw", "readwrite"), "bench": ("bench-pw", "readonly")}
M_PER_DEG_LAT = 111_320.0


def _revisions(url: str, vessel_id: str, token: str, stop: threading.Event, out: list[tuple[int, float]]) -> None:
    """(revision, updated_at) of every revision that states a current (one the gateway writes
    back), as the service's history lists them (polled)."""
    seen: set[int] = set()
    with ServiceClient(url, token, retry=None) as gw:
        while not stop.wait(0.5):
            try:
                items = gw.twin_history(vessel_id, limit=1000)["items"]
            except Exception:  # noqa: BLE001 (a busy service: ask again)
                continue
            for item in items:
                if item["revision"] not in seen:
                    seen.add(item["revision"])
                    if ((item.get("knowledge") or {}).get("current") or {}).get("known"):  # one to write back
                        out.append((item["revision"], item["updated_at"]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=300.0)
    ap.add_argument("--interval-s", type=float, default=10.0, help="the service's update interval")
    args = ap.parse_args()
    sk = SignalKServer(USERS, sample_n2k=True).start()
    data = Path(tempfile.mkdtemp(prefix="asv-bench-sk-"))
    svc = LocalService(data, env={"ASV_TWIN_UPDATE_INTERVAL_S": str(args.interval_s)}).start()
    try:
        with ServiceClient(svc.url, svc.admin_token, retry=None) as admin:
            token = str(admin.register("aava")["gateway_token"])
        recorder = StreamRecorder(
            sk,
            [
                {
                    "context": "vessels.self",
                    "subscribe": [
                        {"path": "navigation.position"},
                        {"path": "navigation.headingTrue"},
                        {"path": "environment.current"},
                    ],
                },
                {"context": "vessels.*", "subscribe": [{"path": "navigation.position"}]},
            ],
            "bench",
        )
        revisions: list[tuple[int, float]] = []
        stop = threading.Event()
        poller = threading.Thread(target=_revisions, args=(svc.url, "aava", token, stop, revisions), daemon=True)
        poller.start()
        cmd = [sys.executable, "-m", "twin_core.cli.main", "gateway-signalk", "--url", sk.url, "--user", "twin"]
        cmd += ["--vessel", "aava", "--token", token, "--twin-url", svc.url, "--publish"]
        gateway = subprocess.Popen(
            cmd,
            env={**os.environ, "SIGNALK_PASSWORD": "twin-pw"},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(args.duration_s)
        stopped_at = time.time()
        gateway.send_signal(signal.SIGTERM)
        out, err = gateway.communicate(timeout=60)
        stop.set()
        poller.join(5)
        values = recorder.stop()
        with ServiceClient(svc.url, token, retry=None) as gw:
            samples = gw.get_telemetry("aava", limit=10_000)["items"]
            targets = {t["target_id"] for t in gw.get_targets("aava")["targets"]}
            knowledge = gw.get_twin("aava").get("knowledge")
    finally:
        svc.stop()
        sk.remove()
    own = [(p, t, v, at) for c, p, t, v, at, _src in values if c == recorder.self_context]
    by_t = {round(s["t"], 3): s for s in samples}
    # (each update once: the two subscriptions both match the own vessel's position)
    fixes = sorted(
        {
            round(t, 3): (t, v)
            for p, t, v, _at in own
            if p == "navigation.position" and samples[0]["t"] <= t <= samples[-1]["t"]
        }.values(),
        key=lambda f: f[0],
    )
    matched = [(by_t[round(t, 3)], v) for t, v in fixes if round(t, 3) in by_t]
    worst_m = max(
        math.hypot(
            (s["lat"] - v["latitude"]) * M_PER_DEG_LAT,
            (s["lon"] - v["longitude"]) * M_PER_DEG_LAT * math.cos(math.radians(v["latitude"])),
        )
        for s, v in matched
    )
    heading, heads = None, {}
    for p, t, v, _at in own:
        if p == "navigation.headingTrue":
            heading = v
        elif p == "navigation.position" and heading is not None:
            heads[round(t, 3)] = heading
    times = sorted(by_t)
    worst_deg = max(
        abs(math.degrees(math.remainder(by_t[a]["psi"] - float(heads[b]), 2 * math.pi)))
        for a, b in itertools.pairwise(times)
        if b in heads
    )
    span = samples[-1]["t"] - samples[0]["t"]
    # heard while the gateway ran (at least two of its batch intervals before it stopped), and of
    # them those the service still holds: reported within its target TTL of the latest sample
    heard = {
        c.rsplit(":", 1)[-1]: t
        for c, p, t, _v, at, _src in values
        if c != recorder.self_context and p == "navigation.position" and at < stopped_at - 2.0
    }
    ais = {mmsi for mmsi, t in heard.items() if t >= samples[-1]["t"] - TARGET_TTL_S}
    ours = [at for c, p, _t, _v, at, src in values if p == "environment.current" and src == "asv-twin"]
    delays = []
    for _rev, updated_at in revisions:
        later = [at for at in ours if at >= updated_at]
        if later:
            delays.append(min(later) - updated_at)
    print(f"# gateway-signalk on aava, {args.duration_s:g} s, passes every {args.interval_s:g} s")
    print(f"samples: {len(samples)} over {span:.0f} s ({len(samples) / span:.2f} Hz)")
    print(
        f"server position updates while it ran: {len(fixes)}; samples of them {len(matched)} "
        f"({len(matched) / len(fixes):.1%})"
    )
    print(f"worst position difference {worst_m:.3f} m; worst heading difference {worst_deg:.4f} deg")
    print(
        f"AIS vessels with a position: {len(heard)}, {len(ais)} of them within the target TTL "
        f"({TARGET_TTL_S:g} s) of the latest sample; targets of the service: {len(ais & targets)} "
        f"(missing {sorted(ais - targets)})"
    )
    if delays:
        print(
            f"write-back (revision -> its current at a client of the server): {len(delays)} revisions, median "
            f"{statistics.median(delays):.2f} s, worst {max(delays):.2f} s; in order: "
            + " ".join(f"{d:.2f}" for d in delays)
        )
    print(f"currents written back {len(ours)}; knowledge {knowledge}")
    print("gateway summary:\n" + out + (f"\nstderr: {err[-2000:]}" if gateway.returncode else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
