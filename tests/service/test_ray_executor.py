"""service.ray_executor on a real local Ray (the ``ray_local`` fixture, two CPUs): a pass on an
actor is the pass in this process, a call's own exception is the future's, the calls wait for a
free actor and run oldest first, and a call whose actor is killed -9 during it runs again (counted)
on the restarted actor."""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Iterator

import numpy as np
import pytest

from service import compute
from service.ray_executor import RayExecutor
from tests.service.test_compute import job

pytestmark = pytest.mark.slow


@pytest.fixture()
def executor(ray_local: None) -> Iterator[tuple[RayExecutor, list[int]]]:
    """Two actors without policies (the twin's own estimators; one CPU each), and its retry count."""
    retries: list[int] = []
    ex = RayExecutor(2, (None, None, 0), on_retry=lambda: retries.append(1))
    yield ex, retries
    ex.shutdown(cancel_futures=True)


def test_a_pass_on_an_actor_is_the_pass_here(executor: tuple[RayExecutor, list[int]]):
    ex, retries = executor
    remote = ex.submit(compute.twin_pass, job()).result(timeout=120)
    here = compute.twin_pass(job())
    assert remote.revision is not None and here.revision is not None
    assert remote.revision.to_dict() == here.revision.to_dict() and remote.position == here.position
    assert remote.prediction is not None and here.prediction is not None
    assert np.array_equal(remote.prediction.states, here.prediction.states) and remote.trail == here.trail
    assert retries == []


def test_the_calls_own_exception_is_the_futures(executor: tuple[RayExecutor, list[int]]):
    ex, retries = executor
    with pytest.raises(ValueError, match="math domain error"):
        ex.submit(math.sqrt, -1.0).result(timeout=120)
    assert ex.submit(math.sqrt, 4.0).result(timeout=120) == 2.0 and retries == []


def test_more_calls_than_actors_wait_and_all_finish_oldest_first(executor: tuple[RayExecutor, list[int]]):
    ex, _ = executor
    ex.pids()  # both made
    done: list[int] = []
    futures = []
    for i in range(6):
        fut = ex.submit(time.sleep, 0.2)
        fut.add_done_callback(lambda _f, i=i: done.append(i))
        futures.append(fut)
    for fut in futures:
        assert fut.result(timeout=120) is None
    # two at a time: each pair finishes before the next pair starts
    assert sorted(done[:2]) == [0, 1] and sorted(done[2:4]) == [2, 3] and sorted(done[4:]) == [4, 5]


def test_a_call_whose_actor_is_killed_runs_again_on_the_restarted_actor(executor: tuple[RayExecutor, list[int]]):
    ex, retries = executor
    pids = ex.pids()
    fut = ex.submit(time.sleep, 3.0)  # the first free actor: the first one
    time.sleep(0.5)
    os.kill(pids[0], signal.SIGKILL)
    assert fut.result(timeout=180) is None  # ran again (on the other actor, free at once)
    assert retries == [1]
    # the killed actor came back (Ray restarts it) and answers again
    restarted = ex.pids()
    assert restarted[0] != pids[0] and restarted[1] == pids[1]
    assert [ex.submit(math.sqrt, 9.0).result(timeout=120) for _ in range(3)] == [3.0] * 3
