"""service.compute.ray_executor on a real local Ray (the ``ray_local`` fixture, two CPUs): a pass on an
actor is the pass in this process, a call's own exception is the future's, the calls wait here for a
free actor and the actor freed first takes the oldest (calls that finish when the test lets them:
tests.support.gated), a call whose actor is killed -9 during it runs again (counted) on the other
actor and the killed one is restarted, and on a cluster smaller than the actors ask for the calls go to those
that are up (auto sizing: a share of the free CPUs each, so that all start)."""

from __future__ import annotations

import math
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from service.compute import passes
from service.compute.ray_executor import RayExecutor, cpus_per_actor
from tests.service.test_passes import job
from tests.support import Gates, gated, wait_until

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


@pytest.fixture()
def gates(tmp_path: Path) -> Iterator[Gates]:
    """Calls that say when they start and finish when the test lets them (tests.support.gated),
    sent to the actors by value; any still waiting are let go at the end."""
    with Gates.by_value():
        gates = Gates(tmp_path)
        yield gates
        gates.release()


def test_more_calls_than_actors_wait_here_and_the_actor_freed_first_takes_the_oldest(
    executor: tuple[RayExecutor, list[int]], gates: Gates
):
    """Six calls on two actors: two run, the other four wait in the executor (their futures not
    running: not handed to an actor), and each time an actor is freed it takes the oldest waiting
    call. The calls are let finish one at a time, call 1 first: had the calls been queued on the
    actors in turn, call 3 would start next (on call 1's actor), not call 2."""
    ex, _ = executor
    ex.pids()  # both made
    futures = [ex.submit(gated, str(gates.folder), str(i)) for i in range(6)]
    wait_until(lambda: len(gates.started()) >= 2, 120, "two calls running")
    finished: list[int] = []
    running, waiting = [0, 1], [2, 3, 4, 5]
    for released in (1, 0, 2, 3, 4, 5):
        assert sorted(gates.started(), key=int) == [str(i) for i in sorted(finished + running)]
        assert [f.running() for f in futures] == [i in running for i in range(6)]
        (pid,) = gates.started()[str(released)]
        gates.release(str(released))
        assert futures[released].result(timeout=120) == str(released)
        running.remove(released)
        finished.append(released)
        if waiting:
            oldest = waiting.pop(0)
            wait_until(lambda key=str(oldest): key in gates.started(), 120, f"call {oldest} running")
            assert gates.started()[str(oldest)] == [pid]  # on the actor just freed
            running.append(oldest)
    assert finished == [1, 0, 2, 3, 4, 5] and running == []


def test_a_call_whose_actor_is_killed_runs_again_on_the_other_actor_and_the_killed_one_restarts(
    executor: tuple[RayExecutor, list[int]], gates: Gates
):
    ex, retries = executor
    pids = ex.pids()
    fut = ex.submit(gated, str(gates.folder), "long")
    (busy,) = wait_until(lambda: gates.started().get("long"), 120, "the call running on an actor", step_s=0.05)
    killed = pids.index(busy)
    os.kill(busy, signal.SIGKILL)
    wait_until(lambda: len(gates.started()["long"]) == 2, 180, "the call started again")
    # ran again, on the other actor (free at once)
    assert set(gates.started()["long"]) == {pids[killed], pids[1 - killed]}
    assert retries == [1] and not fut.done()
    gates.release("long")
    assert fut.result(timeout=180) == "long"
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
