"""The twin's passes and predictions on a Ray cluster (``ASV_TWIN_EXECUTOR=ray``).

:class:`RayExecutor` is a :class:`concurrent.futures.Executor` over a pool of Ray actors
(:class:`ComputeActor`), each one a warm :mod:`service.compute.passes` process: its NMPC solver and
policies loaded once, as in a worker process of the local pool. The worker
(:mod:`service.compute.worker`) keeps every rule of its own (each vessel at its phase, one pass per
vessel at a time, the estimation slots, longest-waiting first): the executor only runs what it is
handed, in the order it is handed, one call per actor at a time (the calls wait here, not in an
actor's queue, so that the next free actor takes the next one, as the process pool's workers do).

A call goes only to an actor that is up (it has answered since it was made or restarted): an actor
still waiting for CPUs (a cluster smaller than the actors ask for) takes no call, and the calls run
on the actors that are up meanwhile. :func:`cpus_per_actor` sizes the actors to the cluster
(``ASV_TWIN_RAY_CPUS_PER_ACTOR``, default ``auto``: one CPU each where the cluster's free CPUs
allow, a fraction of one where they do not, so that all of them start). :meth:`RayExecutor.counts`
tells how many are up and how many wait.

An actor that dies with a call (its process killed, its node lost) is restarted by Ray
(``max_restarts=-1``); the call is run again, on the next free actor, up to ``max_attempts`` times
in all, and each retry is counted (``on_retry``). A pass is a pure function of its job (the store
is written by the worker only after it returns), so running it twice loses and duplicates nothing.
An exception that the call itself raised is the future's exception, as in the local pool.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from typing import Any

from service.compute import passes

log = logging.getLogger("asv_twin.ray")

#: how often a call is tried in all before its future fails (the first try and two retries)
MAX_ATTEMPTS = 3
#: how often (s) an actor being restarted is asked whether it is back
PROBE_S = 0.5
#: the smallest share of a CPU an actor asks for (``auto``); below it, none (they share the cores)
MIN_CPUS_PER_ACTOR = 0.01


def cpus_per_actor(setting: float | None, actors: int) -> float:
    """What each of ``actors`` actors asks of the cluster: ``setting`` when given, else (auto) one
    CPU, or the cluster's free CPUs shared among them where it has fewer free (rounded down to
    hundredths; none below :data:`MIN_CPUS_PER_ACTOR`: the actors then share the cores with
    whatever else runs there)."""
    if setting is not None:
        return float(setting)
    import ray

    free = float(ray.available_resources().get("CPU", 0.0))
    share = min(1.0, int(100.0 * free / max(actors, 1)) / 100.0)
    if share < MIN_CPUS_PER_ACTOR:
        share = 0.0
    if share < 1.0:
        log.warning(
            "%d compute actors on a Ray cluster with %g free CPUs: each asks for %g CPU "
            "(ASV_TWIN_RAY_CPUS_PER_ACTOR sets it)",
            actors,
            free,
            share,
        )
    return share


class ComputeActor:
    """One warm compute process on the cluster (made into a Ray actor by :func:`_actor_class`)."""

    def __init__(self, setup: passes.ProcessSetup) -> None:
        passes.init_process(setup, die_with_parent=False)
        passes.warm_up()  # (before its first call: the calls wait for the actor to be made)

    def pid(self) -> int:
        """The actor's process id (warm: it loaded everything when it was made)."""
        import os

        return os.getpid()

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``: one of :mod:`service.compute.passes`'s functions."""
        return fn(*args)


_ACTOR: list[Any] = []


def _actor_class() -> Any:
    """:class:`ComputeActor` as a Ray actor class (made once: Ray is imported only on this path)."""
    if not _ACTOR:
        import ray

        _ACTOR.append(ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(ComputeActor))
    return _ACTOR[0]


@dataclass
class _Call:
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    future: Future[Any]
    attempts: int = 0


class RayExecutor(Executor):
    """``actors`` warm compute actors on the Ray cluster this process joined
    (:func:`twin_core.ray_cluster.connect`); ``setup`` is what each is told
    (:class:`service.compute.passes.ProcessSetup`); ``on_retry()`` is called for each call run again after its
    actor died; ``cpus_per_actor`` is what each actor asks of the cluster."""

    def __init__(
        self,
        actors: int,
        setup: passes.ProcessSetup,
        on_retry: Callable[[], None] = lambda: None,
        cpus_per_actor: float = 1.0,
        max_attempts: int = MAX_ATTEMPTS,
    ) -> None:
        if actors < 1:
            raise ValueError(f"actors must be >= 1, got {actors}")
        import ray

        cpus = ray.available_resources().get("CPU", 0.0)
        if cpus < actors * cpus_per_actor:  # (the others wait for CPUs; the calls go to those up)
            log.warning(
                "%d compute actors of %g CPU each on a Ray cluster with %g free CPUs: the calls go to the "
                "actors that are up, the others start when the cluster has room",
                actors,
                cpus_per_actor,
                cpus,
            )
        self.cpus_per_actor = cpus_per_actor
        self._new_actor = lambda: _actor_class().options(num_cpus=cpus_per_actor).remote(setup)
        self._actors = [self._new_actor() for _ in range(actors)]
        #: the actors up and free, in the order they became so
        self._idle: collections.deque[int] = collections.deque()
        #: the actors up (answered since they were made or restarted), free or busy
        self._up: set[int] = set()
        self._pending: collections.deque[_Call] = collections.deque()
        self._lock = threading.Lock()
        self._closed = False
        self._on_retry = on_retry
        self._max_attempts = max_attempts
        for index in range(actors):
            self._probe(index)  # (free once it answers: made, warm, and with its CPUs)

    def counts(self) -> tuple[int, int]:
        """The actors up (made and answering) and those not (waiting for CPUs, or being restarted)."""
        with self._lock:
            return len(self._up), len(self._actors) - len(self._up)

    # --- concurrent.futures.Executor -----------------------------------------------------------
    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        """Run ``fn(*args)`` on the next free actor (``fn`` one of :mod:`service.compute.passes`'s)."""
        if kwargs:
            raise TypeError("RayExecutor.submit(fn, *args): positional arguments only")
        future: Future[Any] = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit to a RayExecutor that was shut down")
            self._pending.append(_Call(fn, args, future))
        self._dispatch()
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """End the actors: a call in progress fails with its actor's error, the waiting ones are
        cancelled with ``cancel_futures`` (else they never run)."""
        import ray

        with self._lock:
            self._closed = True
            pending = list(self._pending) if cancel_futures else []
            if cancel_futures:
                self._pending.clear()
            actors, self._actors = self._actors, []
        for call in pending:
            call.future.cancel()
        for actor in actors:
            try:
                ray.kill(actor)
            except Exception as exc:  # noqa: BLE001 - already gone, or the cluster is
                log.debug("ray.kill: %s", exc)

    # --- the actors ------------------------------------------------------------------------------
    def pids(self, timeout_s: float = 300.0) -> list[int]:
        """Every actor's process id, once each is made and warm (waits for one being restarted)."""
        import ray
        import ray.exceptions as rex

        deadline = time.monotonic() + timeout_s
        out = []
        for index in range(len(self._actors)):
            while True:
                try:
                    out.append(int(ray.get(self._actors[index].pid.remote(), timeout=timeout_s)))
                    break
                except rex.ActorUnavailableError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
        return out

    def _dispatch(self) -> None:
        """Hand the waiting calls to the free actors, oldest first."""
        while True:
            with self._lock:
                if self._closed or not self._pending or not self._idle:
                    return
                call, index = self._pending.popleft(), self._idle.popleft()
                actor = self._actors[index]
            if call.attempts == 0 and not call.future.set_running_or_notify_cancel():
                with self._lock:  # (cancelled while it waited)
                    self._idle.appendleft(index)
                continue
            call.attempts += 1
            ref = actor.call.remote(call.fn, *call.args)
            ref.future().add_done_callback(lambda f, c=call, i=index: self._done(c, i, f))

    def _done(self, call: _Call, index: int, result: Future[Any]) -> None:
        """A call's actor answered: its result, its own exception, or (the actor died) a retry."""
        import ray.exceptions as rex

        try:
            value = result.result()
        except (rex.RayActorError, rex.WorkerCrashedError) as exc:
            with self._lock:
                self._up.discard(index)
            self._probe(index)  # (free again once it is back)
            if call.attempts < self._max_attempts and not self._closed:
                log.warning("a Ray actor died during a call (attempt %d): %s; running it again", call.attempts, exc)
                self._on_retry()
                with self._lock:
                    self._pending.appendleft(call)  # (it keeps its place: it was the oldest)
            else:
                call.future.set_exception(exc)
        except rex.RayTaskError as exc:  # the call raised: its own exception, as a local pool's
            self._free(index)
            cause = exc.cause if isinstance(exc.cause, BaseException) else exc
            call.future.set_exception(cause)
        except BaseException as exc:  # noqa: BLE001
            self._free(index)
            call.future.set_exception(exc)
        else:
            self._free(index)
            call.future.set_result(value)
        self._dispatch()

    def _free(self, index: int) -> None:
        with self._lock:
            self._idle.append(index)

    def _probe(self, index: int) -> None:
        """Up and free once the actor answers: a new one once Ray has made it (it waits for its
        CPUs meanwhile), one that died with a call once Ray has restarted it (while it does, it is
        "unavailable", and it is asked again every ``PROBE_S``); one that is gone for good (its
        restarts spent) is replaced by a new one."""
        import ray.exceptions as rex

        with self._lock:
            if self._closed:
                return
            actor = self._actors[index]

        def answered(f: Future[Any]) -> None:
            try:
                f.result()
            except rex.ActorDiedError:
                with self._lock:
                    if self._closed:
                        return
                    self._actors[index] = self._new_actor()
                threading.Timer(PROBE_S, self._probe, (index,)).start()
            except (rex.RayActorError, rex.WorkerCrashedError):
                threading.Timer(PROBE_S, self._probe, (index,)).start()
            else:
                with self._lock:
                    if self._closed or index in self._up:
                        return
                    self._up.add(index)
                    self._idle.append(index)
                self._dispatch()

        actor.pid.remote().future().add_done_callback(answered)
