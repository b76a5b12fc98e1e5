"""service.compute.scheduler.Scheduler on backlogs and late data (no threads, no processes; the wall time
is an argument): where a pass's window ends, catch-up passes one update interval at a time in
vessel-time order, never back, live streams as before, and a catch-up's estimation waiting for
its slot. The worker's part (the window read up to the first sample at or after the pass time)
is played here by :func:`window_end`; tests/service/test_backlog.py runs the real worker.

Phases (``zlib.crc32(id) % 1000 / 1000 * interval``) with a 10 s interval: ``ship-1`` 3.80 s
(passes at 6.2 + 10 k s), ``ship-2`` 5.34 s (at 4.66 + 10 k s)."""

from __future__ import annotations

import numpy as np
import pytest

from service.compute.scheduler import FIRST_WINDOW_S, STALL_S, Dispatch, Scheduler


def scheduler(workers: int = 3, share: float = 0.5, gap: float = 1.0, interval: float = 10.0) -> Scheduler:
    return Scheduler(update_interval_s=interval, min_pass_gap_s=gap, workers=workers, estimation_share=share)


def never(_vid: str, _t: float) -> bool:
    return False


def always(_vid: str, _t: float) -> bool:
    return True


def grid(t0: float, t1: float, rate_hz: float = 10.0) -> np.ndarray:
    """Sample times from t0 to t1 (inclusive) at ``rate_hz``, rounded like the gateways' (us)."""
    n = int(round((t1 - t0) * rate_hz))
    return np.round(t0 + np.arange(n + 1) / rate_hz, 6)


def window_end(s: Scheduler, vid: str, t: np.ndarray) -> float:
    """What the worker's pass of ``vid`` sees up to, of stored sample times ``t`` (the worker's
    rule: the newest sample live, the first one at or after the pass time in a catch-up); the
    scheduler is told, as the worker tells it."""
    first_t = float(t[0]) if s.work[vid].processed_t is None else None
    until = s.catch_up_until(vid, first_t)
    end = None if until is None else float(t[np.searchsorted(t, until)])
    s.started(vid, end)
    return end if end is not None else float(t[-1])


def test_pass_times_follow_the_phase_strictly():
    s = scheduler()
    assert s.next_pass_t("ship-1", 0.0) == pytest.approx(6.2)
    assert s.next_pass_t("ship-1", 6.1) == pytest.approx(6.2)
    p = s.next_pass_t("ship-1", 0.0)
    assert s.next_pass_t("ship-1", p) == pytest.approx(16.2)  # a pass time is never the one after itself
    assert s.next_pass_t("ship-1", -5.0) == pytest.approx(-3.8)
    assert s.next_pass_t("ship-2", 100.0) == pytest.approx(104.66)


def test_a_window_ends_at_the_newest_sample_within_an_interval_after_the_next_pass_time():
    s = scheduler()
    s.add("ship-1")
    s.notify("ship-1", 3.0, 100.0)
    assert s.catch_up_until("ship-1") is None  # no revision has seen data, no first sample given: live
    assert s.catch_up_until("ship-1", first_t=0.0) is None  # 3 s of data: live
    s.notify("ship-1", 16.1, 100.0)
    assert s.catch_up_until("ship-1", first_t=0.0) is None  # before the pass time after next (16.2)
    s.notify("ship-1", 16.2, 100.0)
    assert s.catch_up_until("ship-1", first_t=0.0) == pytest.approx(6.2)  # a backlog: one interval
    w = s.work["ship-1"]
    w.processed_t = 6.25
    assert s.catch_up_until("ship-1") is None  # 16.2 is the next pass time: live again
    s.notify("ship-1", 400.0, 100.0)
    assert s.catch_up_until("ship-1") == pytest.approx(16.2)
    assert s.estimation_t("ship-1") == pytest.approx(26.2)  # what that pass sees up to at most


def test_a_backlog_posted_at_once_is_caught_up_one_interval_at_a_time_without_the_gap():
    s = scheduler(gap=5.0)
    t = grid(0.0, 100.0)
    s.add("ship-1")
    now = 1000.0
    s.notify("ship-1", float(t[-1]), now)  # 100 s arrived at once
    ends = []
    for _ in range(20):
        plan = s.plan(now, never)
        if not plan.dispatches:
            break
        assert [d.vessel_id for d in plan.dispatches] == ["ship-1"]
        end = window_end(s, "ship-1", t)
        s.finished("ship-1", now + 0.05, end, 0.05, estimated=False, prediction_error=None)
        ends.append(end)
        now += 0.1  # within the 5 s gap: catch-up passes follow each other as fast as they run
    # one revision per interval of vessel time, in increasing t, each ending at the first sample
    # at or after its pass time; the last one within an interval of the newest sample is live
    assert ends == pytest.approx([6.2 + 10.0 * k for k in range(9)])
    assert s.status("ship-1").lag_s == pytest.approx(100.0 - 86.2)
    assert not s.due("ship-1", now)  # the last part is within an interval and the gap holds it
    assert not s.due("ship-1", 1000.0 + 0.8 + 5.0)  # not across 96.2, the stream not stalled yet...
    s.notify("ship-1", 100.0, now)
    later = now + max(5.0, STALL_S) + 0.1
    plan = s.plan(later, never)  # ... then it is: whatever is left, up to the newest sample
    assert [d.vessel_id for d in plan.dispatches] == ["ship-1"]
    assert window_end(s, "ship-1", t) == 100.0 and s.work["ship-1"].until_t is None


def test_a_live_stream_takes_everything_up_to_the_newest_sample_as_before():
    s = scheduler(gap=1.0)
    s.add("ship-2")
    t = grid(0.0, 60.0)
    now = 1000.0
    revisions = []
    for k in range(1, 61):  # 1 s batches in real time
        now += 1.0
        batch_end = float(t[10 * k])
        s.notify("ship-2", batch_end, now)
        plan = s.plan(now, never)
        if plan.dispatches:
            end = window_end(s, "ship-2", t[: 10 * k + 1])
            assert end == batch_end and s.work["ship-2"].until_t is None  # never cut short
            s.finished("ship-2", now + 0.05, end, 0.05, estimated=False, prediction_error=None)
            revisions.append(end)
    # at once with the first data, then each time the clock crosses 4.66 + 10 k
    assert revisions == [1.0, 5.0, 15.0, 25.0, 35.0, 45.0, 55.0]


def test_late_data_make_no_pass_and_a_revision_never_goes_back():
    s = scheduler(gap=0.0)
    s.add("ship-1")
    s.notify("ship-1", 30.0, 100.0)
    s.plan(100.0, never)
    s.finished("ship-1", 100.1, 30.0, 0.1, estimated=False, prediction_error=None)
    s.notify("ship-1", 12.0, 200.0)  # a late batch, older than what the revision has seen
    w = s.work["ship-1"]
    assert w.last_t == 30.0 and w.processed_t == 30.0
    assert not s.due("ship-1", 200.0) and not s.due("ship-1", 200.0 + 10 * STALL_S)
    assert s.status("ship-1").lag_s == 0.0
    # a pass that reports less than the vessel's revisions have seen moves nothing back
    s.notify("ship-1", 37.0, 300.0)
    s.plan(300.0, never)
    s.finished("ship-1", 300.1, 29.0, 0.1, estimated=False, prediction_error=None)
    assert w.processed_t == 30.0


def test_a_catch_up_pass_that_ends_without_a_revision_moves_on():
    s = scheduler(gap=0.0)
    t = np.concatenate([grid(0.0, 20.0), grid(500.0, 520.0)])  # a gap in the vessel's data
    s.add("ship-1")
    s.notify("ship-1", 20.0, 100.0)
    s.plan(100.0, never)
    s.finished("ship-1", 100.1, 20.0, 0.1, estimated=False, prediction_error=None)
    s.notify("ship-1", 520.0, 200.0)
    s.plan(200.0, never)
    assert window_end(s, "ship-1", t) == 500.0  # the first sample at or after 26.2
    s.release("ship-1")  # (say the pass found too little: the worker's window had one sample)
    assert s.work["ship-1"].processed_t == 500.0 and s.work["ship-1"].until_t is None
    s.plan(200.0, never)
    assert window_end(s, "ship-1", t) == pytest.approx(506.2)


def test_a_catch_up_pass_waits_for_its_estimation_slot_a_live_one_tracks():
    s = scheduler(workers=3, share=0.5)  # one slot; after an estimation of e s a pause of e s
    now = 1000.0
    for vid in ("ship-1", "ship-2"):
        s.add(vid)
        s.notify(vid, 0.5, now)
    s.plan(now, never)
    for vid in ("ship-1", "ship-2"):
        s.finished(vid, now + 1.0, 0.5, 1.0, estimated=vid == "ship-1", prediction_error=None)
    assert s.next_estimation_at == pytest.approx(now + 2.0)
    s.notify("ship-1", 300.0, now + 1.5)  # a backlog
    s.notify("ship-2", 5.0, now + 1.5)  # live, across 4.66
    plan = s.plan(now + 1.5, always)
    # the live pass tracks (its estimation deferred, caught up later); the catch-up waits
    assert plan.dispatches == (Dispatch("ship-2", False, False),)
    assert s.work["ship-1"].held_since == now + 1.5 and s.work["ship-1"].deferred == 1 and plan.deferred == 2
    assert s.plan(now + 1.6, always).dispatches == ()  # still the share's pause: counted once
    assert s.work["ship-1"].deferred == 1
    s.finished("ship-2", now + 1.7, 5.0, 0.05, estimated=False, prediction_error=None)
    plan = s.plan(now + 2.0, always)
    # the slot: ship-1's estimation waited as long as ship-2's (a tie keeps the fleet's order)
    assert plan.dispatches[0] == Dispatch("ship-1", True, False)
    assert s.work["ship-1"].held_since is None and s.work["ship-1"].deferred == 0


def test_a_waiting_catch_up_is_put_off_again_each_time_another_gets_the_slot():
    s = scheduler(workers=3, share=1.0)  # one slot, no pause
    now = 1000.0
    for vid in ("ship-1", "ship-2"):
        s.add(vid)
        s.notify(vid, 0.5, now)
    s.plan(now, never)
    for vid in ("ship-1", "ship-2"):
        s.finished(vid, now + 0.1, 0.5, 0.1, estimated=False, prediction_error=None)
        s.notify(vid, 500.0, now + 0.2)  # both have a backlog
    plan = s.plan(now + 0.2, always)
    assert plan.dispatches == (Dispatch("ship-1", True, False),)
    assert s.work["ship-2"].held_since is not None and s.work["ship-2"].deferred == 1
    s.finished("ship-1", now + 1.0, 6.2, 0.8, estimated=True, prediction_error=None)
    plan = s.plan(now + 1.0, always)
    assert plan.dispatches == (Dispatch("ship-2", True, False),)  # it waited longer: it goes first
    assert s.work["ship-1"].held_since is not None and s.work["ship-1"].deferred == 1


def test_a_catch_up_waits_half_an_interval_at_most_then_tracks():
    s = scheduler(workers=3, share=0.1)  # one slot; after an estimation of e s a pause of 9 e
    now = 1000.0
    s.add("ship-1")
    s.notify("ship-1", 0.5, now)
    s.plan(now, never)
    s.finished("ship-1", now + 2.0, 0.5, 2.0, estimated=True, prediction_error=None)  # no estimation before 1020
    s.notify("ship-1", 300.0, now + 2.0)
    assert s.plan(now + 2.0, always).dispatches == ()  # it waits...
    assert s.plan(now + 6.9, always).dispatches == ()
    plan = s.plan(now + 7.0, always)  # ... 5 s (half the 10 s interval), then goes on tracking
    assert plan.dispatches == (Dispatch("ship-1", False, False),) and plan.deferred == 1
    assert s.work["ship-1"].deferred == 2 and s.work["ship-1"].held_since is None


def test_a_backlog_s_first_window_is_not_a_sample_or_two():
    s = scheduler()
    s.add("ship-1")
    s.notify("ship-1", 100.0, 10.0)
    assert FIRST_WINDOW_S == 1.0
    assert s.catch_up_until("ship-1", first_t=6.0) == pytest.approx(16.2)  # 6.2 is within 1 s of 6.0
    assert s.catch_up_until("ship-1", first_t=5.1) == pytest.approx(6.2)


def test_a_failed_catch_up_pass_skips_its_window_only_and_the_next_waits_for_the_gap():
    s = scheduler(gap=1.0)
    t = grid(0.0, 100.0)
    s.add("ship-1")
    s.notify("ship-1", 100.0, 1000.0)
    s.plan(1000.0, never)
    assert window_end(s, "ship-1", t) == pytest.approx(6.2)
    s.fault("ship-1", "FloatingPointError: not finite")
    assert s.work["ship-1"].processed_t == pytest.approx(6.2)  # not the newest sample
    assert not s.due("ship-1", 1000.5)  # no tight loop of failures: the gap
    s.plan(1001.0, never)
    assert window_end(s, "ship-1", t) == pytest.approx(16.2)
    s.finished("ship-1", 1001.1, 16.2, 0.1, estimated=False, prediction_error=None)
    assert s.due("ship-1", 1001.2)  # a pass went through: catch-up passes follow each other again


def test_during_the_share_s_pause_a_catch_up_waits_so_that_it_may_estimate_on_drift():
    s = scheduler(workers=3, share=0.5)  # one slot; after an estimation of e s a pause of e s
    now = 1000.0
    s.add("ship-1")
    s.notify("ship-1", 0.5, now)
    s.plan(now, never)
    s.finished("ship-1", now + 1.0, 0.5, 1.0, estimated=True, prediction_error=None)  # a pause until 1002
    s.notify("ship-1", 300.0, now + 1.0)  # a backlog; its next pass wants no estimation (never)
    assert s.plan(now + 1.5, never).dispatches == ()  # it might find drift: it waits for the slot
    assert s.work["ship-1"].deferred == 0  # (nothing was put off)
    plan = s.plan(now + 2.0, never)
    assert plan.dispatches == (Dispatch("ship-1", True, False),) and plan.deferred == 0
