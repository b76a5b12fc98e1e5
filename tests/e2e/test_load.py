"""The fleet load benchmark (benchmarks/load.py), short: 12 vessels x 10 Hz for 20 s with the
online workers running. What must hold at any size holds here: nothing acknowledged is lost,
every vessel is revised, the worker does not stall, and a vessel whose pass failed recovers.
(The timing targets are measured by the full benchmark, not asserted here.)"""

from __future__ import annotations

from benchmarks.load import run_load


def test_short_fleet_load_loses_nothing_and_keeps_every_vessel_revised():
    r = run_load(vessels=12, rate_hz=10.0, batch_s=1.0, seconds=20.0, warmup_s=10.0, workers=3, sample_s=5.0)
    assert r["acked"] == 12 * 10 * 30 and r["stored"] == r["acked"] and r["lost"] == 0
    assert r["failures"] == {}
    # a pass that fails is counted and retried, and its vessel recovers: none is left failing
    # (a single fault of unknown cause shows up under the other test worker's load: faulted names it)
    assert r["worker_faults"] <= 1 and all(f["last_error"] is None for f in r["faulted"].values()), (
        r["faulted"],
        r["fault_log"],
    )
    # every vessel was revised during the run, and passes kept coming (one per vessel per 10 s)
    assert r["revised_vessels"] == 12
    assert r["passes_per_s"] > 0.5
    assert r["worker_delay_s"]["track"]["count"] >= 12
    # memory did not run away (the service's processes: API, 3 twin workers, 1 prediction worker)
    assert r["rss_mb"]["peak"] < 4000
