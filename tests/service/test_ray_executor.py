"""service.compute.ray_executor on a real local Ray (the ``ray_local`` fixture, two CPUs): a pass on an
actor is the pass in this process, a call's own exception is the future's, the calls wait for a
free actor and run oldest first, a call whose actor is killed -9 during it runs again (counted)
on the restarted actor, and on a cluster smaller than the actors ask for the calls go to those
that are up (auto sizing: a share of the free CPUs each, so that all start)."""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Iterator

import numpy as np
import psutil
import pytest

from service.compute import passes
from service.compute.ray_executor import RayExecutor, cpus_per_actor
from tests.service.test_passes import job
from tests.support import wait_until

pytestmark = pytest.mark.slow


@pytest.fixture()
def executor(ray_local: None) -> Iterator[tuple[RayExecutor, list[int]]]:
    """Two actors without policies (the twin's own estimators; one CPU each), and its retry count."""
    retries: list[int] = []
    ex = RayExecutor(2, passes.ProcessSetup(nice=0), on_retry=lambda: retries.append(1))
    yield ex, retries
    ex.shutdown(cancel_futures=True)


def test_a_pass_on_an_actor_is_the_pass_here(executor: tuple[RayExecutor, list[int]]):
    ex, retries = executor
    remote = ex.submit(passes.twin_pass, job()).result(timeout=120)
    here = passes.twin_pass(job())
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


def busy_actor_pids() -> list[int]:
    """This process's Ray actors in a call (Ray titles such a process ``ray::ComputeActor.call``)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if " ".join(p.cmdline()).startswith("ray::ComputeActor.call"):
                out.append(p.pid)
        except psutil.Error:
            pass
    return out


def test_a_call_whose_actor_is_killed_runs_again_on_the_restarted_actor(executor: tuple[RayExecutor, list[int]]):
    ex, retries = executor
    pids = ex.pids()
    fut = ex.submit(time.sleep, 30.0)
    busy = wait_until(busy_actor_pids, 120, "the call running on an actor", step_s=0.05)
    killed = pids.index(busy[0])
    os.kill(busy[0], signal.SIGKILL)
    assert fut.result(timeout=180) is None  # ran again (on the other actor, free at once)
    assert retries == [1]
    # the killed actor came back (Ray restarts it) and answers again
    restarted = ex.pids()
    assert restarted[killed] != pids[killed] and restarted[1 - killed] == pids[1 - killed]
    assert [ex.submit(math.sqrt, 9.0).result(timeout=120) for _ in range(3)] == [3.0] * 3


def free_cpus(cpus: float) -> None:
    """Wait until the local Ray has ``cpus`` free (the actors an earlier test killed give theirs back)."""
    import ray

    wait_until(lambda: ray.available_resources().get("CPU") == cpus, 60, f"{cpus:g} free CPUs on the local Ray")


def test_on_a_cluster_short_of_cpus_the_calls_go_to_the_actors_that_are_up(ray_local: None):
    free_cpus(2.0)
    ex = RayExecutor(3, passes.ProcessSetup(nice=0), cpus_per_actor=1.0)  # three of one CPU on two: one waits
    try:
        assert ex.submit(math.sqrt, 16.0).result(timeout=120) == 4.0
        wait_until(lambda: ex.counts() == (2, 1), 120, "two actors up, one waiting for a CPU")
        # more calls than the actors up: every one runs, none waits for the third actor
        assert [f.result(timeout=120) for f in [ex.submit(math.sqrt, float(i * i)) for i in range(8)]] == list(
            map(float, range(8))
        )
        assert ex.counts() == (2, 1)
    finally:
        ex.shutdown(cancel_futures=True)


def test_auto_sizing_shares_the_free_cpus_among_the_actors(ray_local: None):
    free_cpus(2.0)
    assert cpus_per_actor(None, 1) == 1.0 and cpus_per_actor(None, 2) == 1.0
    assert cpus_per_actor(None, 4) == 0.5 and cpus_per_actor(None, 3) == 0.66
    assert cpus_per_actor(None, 500) == 0.0  # (under a hundredth each: none, they share the cores)
    assert cpus_per_actor(0.25, 4) == 0.25 and cpus_per_actor(2.0, 4) == 2.0  # a setting is taken as it is
    ex = RayExecutor(4, passes.ProcessSetup(nice=0), cpus_per_actor=cpus_per_actor(None, 4))
    try:
        wait_until(lambda: ex.counts() == (4, 0), 120, "all four actors up on two CPUs")
        assert ex.cpus_per_actor == 0.5
    finally:
        ex.shutdown(cancel_futures=True)
