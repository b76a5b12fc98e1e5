"""Backlogs and late data through the in-process app (the real worker on a thread, the real
twin): a backlog posted at once is caught up one update interval of vessel time per revision, in
increasing t, each window bounded; late data make no pass and are read by the next window; a
live stream's revisions are at its newest sample, as before; and a simulated vessel's log posted
at once makes the revisions that the same log streamed chunk by chunk makes.

Every wait is for an event (a revision at a given t), never for a rate. Phases with the default
10 s interval (``zlib.crc32(id) % 1000 / 1000 * 10``): ``bk-1`` 8.48 s (passes at 1.52 + 10 k s),
``late`` 5.73 s (at 4.27 + 10 k s), ``live-1`` 3.68 s (at 6.32 + 10 k s)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from service.compute.scheduler import FIRST_WINDOW_S
from tests.service.conftest import STORES, Api, samples
from tests.support import wait_until

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)


def twin(api: Api, vessel_id: str) -> dict[str, Any]:
    body: dict[str, Any] = api.get(f"/v1/vessels/{vessel_id}/twin").json()
    return body


def at(api: Api, vessel_id: str, t_s: float, timeout_s: float = 120.0) -> dict[str, Any]:
    """The twin once a revision has seen up to ``t_s``."""
    return wait_until(
        lambda: (tw := twin(api, vessel_id))["t_s"] is not None and tw["t_s"] >= t_s - 1e-9 and tw,
        timeout_s,
        f"a revision of {vessel_id} at t = {t_s}",
        step_s=0.05,
    )


def history_t(api: Api, vessel_id: str) -> list[float]:
    """The vessel's revisions' t_s, oldest first (the registered model's None left out)."""
    items = api.get(f"/v1/vessels/{vessel_id}/twin/history", params={"limit": 1000}).json()["items"]
    return [r["t_s"] for r in items if r["t_s"] is not None]


def spy_windows(api: Api, monkeypatch: pytest.MonkeyPatch) -> list[tuple[float | None, np.ndarray]]:
    """Every window the worker reads from now on: (its until, its sample times)."""
    seen: list[tuple[float | None, np.ndarray]] = []
    repo = api.services.worker.store
    read = repo.telemetry.window

    def spy(vessel_id: str, since: float, until: float | None = None) -> np.ndarray:
        rows = read(vessel_id, since, until)
        seen.append((until, rows[:, 0].copy()))
        return rows

    monkeypatch.setattr(repo.telemetry, "window", spy)
    return seen


def test_a_backlog_posted_at_once_makes_one_revision_per_interval_in_order(
    make_api: Callable[..., Api], monkeypatch: pytest.MonkeyPatch
):
    # a 60 s window (the windows are bounded by it) and a 30 s gap between live passes (catch-up
    # passes are not held by it: the backlog is caught up without waiting 30 s per interval)
    # (and the one estimation a twin that never estimated wants: this is not about the model)
    api = make_api(window_s=60.0, min_pass_gap_s=30.0, estimation_interval_s=1e9)
    api.register("bk-1")
    windows = spy_windows(api, monkeypatch)
    assert api.telemetry("bk-1", samples(1501)).status_code == 202  # 150 s at 10 Hz, in one request
    caught_up = [round(1.6 + 10.0 * k, 6) for k in range(14)]  # the first samples at or after 1.52 + 10 k
    at(api, "bk-1", caught_up[-1])
    assert history_t(api, "bk-1") == pytest.approx(caught_up)
    # each window ends at its revision's sample and spans at most window_s (and the second before)
    ends = [(until, t) for until, t in windows if until is not None]
    assert [float(t[-1]) for _u, t in ends] == pytest.approx(caught_up)
    assert all(until == t[-1] and t[-1] - t[0] <= 61.0 + 1e-9 for until, t in ends)
    worker = api.services.worker
    status = worker.status("bk-1")
    assert status is not None and status.lag_s == pytest.approx(150.0 - 131.6) and not status.in_flight
    # the rest (within an interval of the newest sample) is live: it waits for the live gap (asked
    # at the wall time of the last pass, not at the clock's now: a slow machine may be past the gap)
    with worker._lock:
        assert worker.scheduler.catch_up_until("bk-1") is None
        assert not worker.scheduler.due("bk-1", worker.scheduler.work["bk-1"].last_pass_wall)


def test_late_data_make_no_pass_and_the_next_window_reads_them(
    make_api: Callable[..., Api], monkeypatch: pytest.MonkeyPatch
):
    api = make_api()
    api.register("late")
    windows = spy_windows(api, monkeypatch)
    log = samples(300)  # 30 s; the gateway holds 5.0-6.9 s back and sends it later
    held = [s for s in log if 5.0 <= s["t"] < 7.0]
    first = [s for s in log if s["t"] < 10.0 and not 5.0 <= s["t"] < 7.0]
    api.telemetry("late", first)
    at(api, "late", 9.9)  # the first data: at once
    api.telemetry("late", [s for s in log if 10.0 <= s["t"] < 20.0])
    at(api, "late", 19.9)  # across 14.27
    revisions = twin(api, "late")["revision"]
    api.telemetry("late", held)  # older than what the revision has seen: stored, no pass
    worker = api.services.worker
    with worker._lock:
        assert not worker.scheduler.due("late", time.monotonic() + 1000.0)
    assert twin(api, "late")["revision"] == revisions
    assert worker.status("late").lag_s == 0.0
    api.telemetry("late", [s for s in log if s["t"] >= 20.0])
    at(api, "late", 29.9)  # across 24.27: the window now holds what came late
    assert history_t(api, "late") == pytest.approx([9.9, 19.9, 29.9])  # never back
    last = windows[-1][1]
    assert np.all(np.diff(last) > 0) and np.sum((last >= 5.0) & (last < 7.0)) == len(held)


def test_a_live_stream_is_processed_up_to_its_newest_sample_as_before(api: Api):
    api.register("live-1")
    scheduler = api.services.worker.scheduler
    log = samples(400)  # 40 s, posted in 1 s batches
    ends = []
    last_revision_t = None
    for k in range(40):
        batch = log[10 * k : 10 * k + 10]
        end = batch[-1]["t"]
        ends.append(end)
        api.telemetry("live-1", batch)
        if last_revision_t is None or end >= scheduler.next_pass_t("live-1", last_revision_t):
            at(api, "live-1", end)  # the pass falls due with this batch and takes all of it
            last_revision_t = end
    revisions = history_t(api, "live-1")
    # the first data at once, then each crossing of 6.32 + 10 k at the batch that crossed it
    assert {0.9, 6.9, 16.9, 26.9, 36.9} <= set(np.round(revisions, 6))
    assert set(np.round(revisions, 6)) <= set(np.round(ends, 6))  # never cut short of the newest sample


def simulated_log(duration_s: float) -> list[dict[str, float]]:
    """A simulated Telemetron's 10 Hz log in calm water, its damping stepping up 30% at 20 s,
    sailed with the clean-hull model (as a vessel that was offline had no twin to follow)."""
    from clients.simulated_vessel import FoulingSchedule, SimulatedVessel, SimulatedVesselConfig

    sim = SimulatedVessel(
        SimulatedVesselConfig(seed=11, disturbances="off", fouling=FoulingSchedule(steps=((20.0, 0.3),)))
    )
    log: list[dict[str, float]] = []
    while sim.t_s < duration_s - 1e-9:
        log.extend(sim.step())
    return log


@pytest.mark.slow
def test_a_backlog_makes_the_revisions_the_same_data_streamed_make(make_api: Callable[..., Api]):
    """The same log posted at once, and streamed: a chunk at a time up to the first sample at or
    after each pass time, the next chunk once its revision is out (a stream driven by events, not
    by the wall clock). A share of 1 (no pause after an estimation) so that no estimation of the
    stream is put off for want of time; the twin's defaults otherwise (10 s passes, 60 s
    estimations, 300 s windows)."""
    log = simulated_log(320.0)
    t = np.array([s["t"] for s in log])
    backlog, stream = make_api(estimation_share=1.0), make_api(estimation_share=1.0)
    vid = "offline-1"  # the same id in both services: the same pass times
    scheduler = stream.services.worker.scheduler
    ends = [float(t[np.searchsorted(t, scheduler.next_pass_t(vid, float(t[0]) + FIRST_WINDOW_S))])]
    while (nxt := scheduler.next_pass_t(vid, ends[-1])) <= t[-1]:
        ends.append(float(t[np.searchsorted(t, nxt)]))
    log = [s for s in log if s["t"] <= ends[-1]]  # (the log ends with a revision in both)

    backlog.register(vid)
    assert backlog.telemetry(vid, log).status_code == 202
    at(backlog, vid, ends[-1], timeout_s=900.0)  # (then the stream: the two do not share the CPU)
    stream.register(vid)
    start = 0
    for end in ends:
        stop = int(np.searchsorted(t, end, side="right"))
        assert stream.telemetry(vid, log[start:stop]).status_code == 202
        at(stream, vid, end, timeout_s=300.0)
        start = stop

    assert history_t(backlog, vid) == history_t(stream, vid) == pytest.approx(ends)
    a, b = twin(backlog, vid), twin(stream, vid)
    assert a["last_estimation_t_s"] == b["last_estimation_t_s"] and a["estimator"] == b["estimator"]
    assert a["estimator"] != "nominal"  # (the fouled hull's data did change the model)
    for group in ("m11", "m22", "m33", "d_l", "d_q", "d_c"):
        assert np.allclose(a["params"][group], b["params"][group], rtol=1e-6, atol=1e-9), group
