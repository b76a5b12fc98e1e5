"""service.compute.scheduler.Scheduler on its own (no threads, no processes; the wall time is an
argument): when a vessel is due, one pass in flight per vessel, the estimation slots and share,
the deferred estimations longest-waiting first and their catch-up passes. Expectations by hand.

Phases (``zlib.crc32(id) % 1000 / 1000 * interval``) of the ids used, with a 10 s interval:
``ship-1`` 380 -> 3.80 s (its passes fall when its clock crosses 6.2 + 10 k s), ``ship-2`` 534 ->
5.34 s (at 4.66 + 10 k s)."""

from __future__ import annotations

import pytest

from service.compute.scheduler import STALL_S, Dispatch, Scheduler


def scheduler(workers: int = 3, share: float = 0.5, gap: float = 1.0, interval: float = 10.0) -> Scheduler:
    return Scheduler(update_interval_s=interval, min_pass_gap_s=gap, workers=workers, estimation_share=share)


def never(_vid: str, _t: float) -> bool:
    return False


def always(_vid: str, _t: float) -> bool:
    return True


def processed(s: Scheduler, vid: str, t: float, now: float) -> None:
    """The vessel has data and a revision of it up to ``t``, its last pass long before ``now``."""
    s.add(vid)
    s.notify(vid, t, now)
    w = s.work[vid]
    w.processed_t = t
    w.last_pass_wall = now - 100.0


def test_the_phases_spread_the_fleet():
    s = scheduler()
    assert s.phase_s("ship-1") == pytest.approx(3.80)
    assert s.phase_s("ship-2") == pytest.approx(5.34)
    assert scheduler(interval=20.0).phase_s("ship-1") == pytest.approx(7.60)


def test_a_vessel_is_due_when_its_clock_crosses_its_pass_time():
    s = scheduler()
    now = 1000.0
    for vid in ("ship-1", "ship-2"):
        processed(s, vid, 0.0, now)
        s.notify(vid, 5.0, now)  # fresh data up to t = 5
    assert not s.due("ship-1", now)  # its pass time is 6.2
    assert s.due("ship-2", now)  # 4.66 was crossed
    s.notify("ship-1", 6.1, now)
    assert not s.due("ship-1", now)
    s.notify("ship-1", 6.3, now)
    assert s.due("ship-1", now)
    # the next one is 10 s of vessel time later
    s.work["ship-1"].processed_t = 6.3
    s.notify("ship-1", 16.1, now)
    assert not s.due("ship-1", now)
    s.notify("ship-1", 16.3, now)
    assert s.due("ship-1", now)


def test_a_paused_stream_is_processed_after_the_stall_time():
    s = scheduler()
    processed(s, "ship-1", 0.0, 1000.0)
    s.notify("ship-1", 1.0, 1000.0)  # not across 6.2
    assert not s.due("ship-1", 1000.0 + STALL_S)  # (strictly more than the stall time)
    assert s.due("ship-1", 1000.0 + STALL_S + 0.01)
    s.work["ship-1"].processed_t = 1.0
    assert not s.due("ship-1", 2000.0)  # nothing new


def test_no_data_no_pass_and_a_first_revision_at_once():
    s = scheduler(gap=0.0)
    s.add("v")
    assert not s.due("v", 10.0)
    s.notify("v", 0.5, 10.0)
    assert s.due("v", 10.0)  # no revision has seen data yet: at once
    s.notify("v", 0.2, 10.0)  # an older batch leaves the newest t
    assert s.work["v"].last_t == 0.5


def test_one_pass_in_flight_per_vessel_and_the_gap_between_passes():
    s = scheduler(gap=1.0)
    s.add("v")
    s.notify("v", 1.0, 100.0)
    plan = s.plan(100.0, never)
    assert plan.dispatches == (Dispatch("v", True, False),)  # the free slot: it may estimate if it finds drift
    assert plan.in_flight == 1 and s.work["v"].in_flight
    s.notify("v", 15.0, 100.1)  # live: across its next pass time (10.52), not the one after
    assert s.plan(100.1, never).dispatches == ()  # in flight
    assert s.finished("v", 100.5, 1.0, 0.3, estimated=False, prediction_error=None) == pytest.approx(0.5)
    assert s.plan(100.9, never).dispatches == ()  # 0.9 s after its last pass fell due: within the gap
    assert [d.vessel_id for d in s.plan(101.0, never).dispatches] == ["v"]


def test_estimation_slots_are_a_third_of_the_workers_at_least_one():
    assert [scheduler(workers=n).estimation_slots for n in (1, 2, 3, 5, 6, 16)] == [1, 1, 1, 1, 2, 5]


def test_a_due_estimation_without_a_slot_is_deferred_and_caught_up():
    s = scheduler(workers=3, share=0.5)  # one slot; after an estimation of e s, a pause of e s
    now = 1000.0
    for vid in ("a", "b"):
        s.add(vid)
        s.notify(vid, 70.0, now)
    plan = s.plan(now, always)
    assert plan.dispatches == (Dispatch("a", True, False), Dispatch("b", False, False))
    assert plan.deferred == 1 and s.work["b"].deferred == 1 and s.work["a"].deferred == 0
    assert s.status("b").estimations_deferred == 1
    s.finished("b", now + 0.05, 70.0, 0.05, estimated=False, prediction_error=None)
    assert s.plan(now + 0.5, always).dispatches == ()  # b waits: a's estimation holds the slot
    s.finished("a", now + 1.0, 70.0, 1.0, estimated=True, prediction_error=None)
    assert s.next_estimation_at == pytest.approx(now + 2.0)  # 1 s of estimation at a share of 0.5
    assert s.plan(now + 1.9, always).dispatches == ()  # the share's pause
    plan = s.plan(now + 2.0, always)
    assert plan.dispatches == (Dispatch("b", True, True),)  # an estimation-only pass, without new data
    assert s.work["b"].deferred == 0 and plan.deferred == 0


def test_a_share_of_one_has_no_pause():
    s = scheduler(share=1.0)
    s.add("a")
    s.notify("a", 70.0, 10.0)
    s.plan(10.0, always)
    s.finished("a", 12.0, 70.0, 2.0, estimated=True, prediction_error=None)
    assert s.next_estimation_at == 12.0


def test_the_longest_waiting_estimations_go_first():
    s = scheduler(workers=6)  # two slots
    now = 1000.0
    for vid, deferred in (("a", 1), ("b", 3), ("c", 2)):
        processed(s, vid, 70.0, now)
        s.work[vid].deferred = deferred  # put off that many times in a row, no new data since
    plan = s.plan(now, always)
    assert plan.dispatches == (Dispatch("b", True, True), Dispatch("c", True, True))
    assert [s.work[v].deferred for v in "abc"] == [1, 0, 0]
    # a due pass that wants an estimation competes with the waiting ones by the same count
    s.finished("b", now + 1.0, 70.0, 1.0, estimated=False, prediction_error=None)
    s.finished("c", now + 1.0, 70.0, 1.0, estimated=False, prediction_error=None)
    s.add("d")
    s.notify("d", 5.0, now + 1.0)
    s.work["d"].deferred = 5
    plan = s.plan(now + 101.0, always)
    assert plan.dispatches == (Dispatch("d", True, False), Dispatch("a", True, True))


def test_slots_left_over_go_to_the_other_due_passes():
    s = scheduler(workers=6)  # two slots
    now = 1000.0
    for vid in ("a", "b", "c"):
        s.add(vid)
        s.notify(vid, 1.0, now)
    wants = {"b"}
    plan = s.plan(now, lambda vid, _t: vid in wants)
    # b wants one and gets the first slot; the second goes to a (the first of the others); c tracks
    assert plan.dispatches == (Dispatch("a", True, False), Dispatch("b", True, False), Dispatch("c", False, False))
    assert plan.deferred == 0 and s.work["c"].deferred == 0  # c did not want one: nothing deferred


def test_a_fault_counts_and_waits_for_new_data():
    s = scheduler(gap=0.0)
    s.add("f")
    s.notify("f", 30.0, 100.0)
    s.plan(100.0, never)
    s.fault("f", "FloatingPointError: " + "x" * 600)
    w = s.work["f"]
    assert not w.in_flight and w.faults == 1 and len(w.last_error) == 500
    assert w.processed_t == 30.0 and not s.due("f", 1000.0)  # not again on the same data
    s.notify("f", 45.0, 1000.0)
    assert s.due("f", 1000.0)
    s.plan(1000.0, never)
    s.finished("f", 1000.2, 45.0, 0.2, estimated=False, prediction_error="nmpc failed")
    status = s.status("f")
    assert status.faults == 1 and status.last_error is None and status.passes == 1
    assert status.prediction_error == "nmpc failed" and status.last_pass_s == 0.2 and status.lag_s == 0.0


def test_release_resume_remove_and_the_lag():
    s = scheduler(gap=0.0)
    s.add("r")
    s.notify("r", 8.0, 5.0)
    assert s.status("r").lag_s == 0.0  # before any revision: nothing is counted as behind
    s.plan(5.0, never)
    s.release("r")  # too little data: no revision
    assert not s.work["r"].in_flight and s.work["r"].passes == 0
    s.resume("r", last_t=100.0, processed_t=95.0)  # at start: what is unprocessed is due at once
    assert s.status("r").lag_s == 5.0
    assert s.due("r", 10.0)  # (its data last came at wall time 0: stalled)
    s.remove("r")
    assert s.status("r") is None
    assert s.finished("r", 10.0, 100.0, 0.1, estimated=False, prediction_error=None) is None
    s.fault("r", "gone")  # a vessel removed meanwhile: nothing to count
    assert s.in_flight() == 0


@pytest.mark.parametrize(("interval", "share"), [(0.0, 0.5), (10.0, 0.0), (10.0, 1.5)])
def test_bad_settings_are_refused(interval: float, share: float):
    with pytest.raises(ValueError):
        scheduler(interval=interval, share=share)
