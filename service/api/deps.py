"""The service container and the FastAPI dependencies of the routes.

:class:`Services` is everything a request may use (store, directory, writer, tokens, rate limits,
metrics, stream hub, worker, Rerun sink), built when the app starts (:meth:`Services.start`) and
closed when it stops; the app keeps it in ``app.state.services``. The dependencies: who the bearer
token is (:func:`principal`, :func:`admin`), whether it may read or write a vessel
(:func:`authorize`, ``Vessel``, ``WritableVessel``), and the helpers the routes share (the 503 of
a store refusal, a vessel's current origin and its lock, its latest revision).
"""

from __future__ import annotations

import asyncio
import logging
import re
import secrets
import time
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import Depends, Header, Path, Request, WebSocket
from sqlalchemy.engine import Engine

from service.api.auth import Principal, TokenBook
from service.api.errors import FieldError
from service.api.ratelimit import RateLimiter
from service.api.replication import Replication
from service.api.request_slots import RequestSlots
from service.api.schemas.common import VESSEL_ID_PATTERN
from service.compute.worker import TwinWorker
from service.settings import Settings
from service.store.changes import ChangeListener
from service.store.directory import VesselDirectory
from service.store.errors import store_error_reason
from service.store.leases import LeaseKeeper, LeaseStore, StoreLock, default_replica_id
from service.store.records import RevisionRecord, VesselRecord
from service.store.repositories import Store
from service.store.tables import make_engine
from service.store.writer import TelemetryWriter
from service.views.fanout import StreamHub
from service.views.prometheus import Metrics
from service.views.rerun import RerunSink
from twin_core.geodesy import Origin

log = logging.getLogger("asv_twin")

_VESSEL_ID = re.compile(VESSEL_ID_PATTERN)

#: a vessel id in a path (422 naming ``vessel_id`` when it cannot be one)
VesselId = Annotated[
    str, Path(pattern=VESSEL_ID_PATTERN, description="1-64 of A-Z a-z 0-9 _ . - (a letter or digit first)")
]


# --- the container ---------------------------------------------------------------------------
@dataclass
class Services:
    """Everything the routes use, one per app (built by :meth:`start`, ended by :meth:`close`)."""

    settings: Settings
    engine: Engine
    store: Store
    directory: VesselDirectory
    writer: TelemetryWriter
    tokens: TokenBook
    rate_limit: RateLimiter
    auth_failures: RateLimiter
    metrics: Metrics
    hub: StreamHub
    worker: TwinWorker
    rerun: RerunSink
    #: this replica's name (``settings.replica_id``, else ``<host>-<pid>``)
    replica_id: str
    #: the vessels whose passes this replica runs
    leases: LeaseKeeper
    #: the other replicas' changes (PostgreSQL; None on SQLite, where this is the only replica)
    listener: ChangeListener | None
    #: SQLite: this process's hold on the file (a second replica refuses to start)
    store_lock: StoreLock | None
    #: what-if replays and on-demand predictions at once (``settings.request_slots``)
    request_slots: RequestSlots
    #: per vessel, held while lat/lon is converted with its origin and stored, or the origin changes
    origin_locks: dict[str, asyncio.Lock] = dataclass_field(default_factory=dict)

    @classmethod
    def start(cls, settings: Settings, loop: asyncio.AbstractEventLoop, worker_processes: bool = True) -> Services:
        """Open the store (creating ``data_dir`` and the tables; SQLite: refused with
        :class:`service.store.leases.StoreInUse` if another replica has it), start the writer, the Rerun
        sink, the worker (its processes, or with ``worker_processes=False`` one thread of this
        process), the other replicas' changes (PostgreSQL) and the leases, which resume the
        vessels this replica runs. ``loop``: the event loop the stream runs on."""
        FilePath(settings.data_dir).mkdir(parents=True, exist_ok=True)
        sqlite_path = settings.sqlite_path()
        store_lock = StoreLock(sqlite_path) if sqlite_path is not None else None
        if store_lock is not None:
            store_lock.acquire()
        replica_id = settings.replica_id or default_replica_id()
        engine = make_engine(
            settings.sqlalchemy_url(),
            settings.sqlite_synchronous,
            settings.sqlite_busy_timeout_s,
            settings.sqlite_max_bytes,
        )
        store = Store(engine, replica_id)
        metrics = Metrics()
        hub = StreamHub(loop, metrics, settings.stream_queue_size)
        rerun = RerunSink(settings.rerun, settings.data_dir, metrics, settings.rerun_grpc_port)
        directory = VesselDirectory(store)
        writer = TelemetryWriter(store)
        worker = TwinWorker(settings, store, metrics, hub, rerun, directory, writer, processes=worker_processes)
        tokens = TokenBook(admin_token(settings), store.tokens.owner)
        ttl_s = settings.lease_ttl_s
        # (SQLite: this is the only replica, under the store's lock)
        lease_store = LeaseStore(engine, replica_id, ttl_s, exclusive=store_lock is not None)
        keeper = LeaseKeeper(lease_store, worker.take, worker.drop, ttl_s / 5.0, time.time(), worker.statuses)
        listener = None
        if engine.dialect.name == "postgresql":
            replication = Replication(store, directory, tokens, worker, hub)
            listener = ChangeListener(engine.url, replica_id, replication.apply, replication.resync)
        services = cls(
            settings,
            engine,
            store,
            directory,
            writer,
            tokens,
            RateLimiter(settings.rate_limit_per_s, settings.rate_limit_burst),
            RateLimiter(settings.auth_failures_per_s, settings.auth_failures_burst),
            metrics,
            hub,
            worker,
            rerun,
            replica_id,
            keeper,
            listener,
            store_lock,
            RequestSlots(settings.request_slots, metrics),
        )
        for v in store.vessels.list():
            if v.route:
                rerun.submit(v.vessel_id, "route", {**v.route, "origin": v.origin_dict})
        worker.start()
        if listener is not None:  # listening before the leases resume the vessels: no sample is missed
            listener.start()
        keeper.start()
        log.info(
            "asv-twin replica %s up: store %s, %d vessels run here, rerun %s",
            replica_id,
            engine.url.render_as_string(hide_password=True),
            len(keeper.held),
            settings.rerun,
        )
        return services

    def close(self) -> None:
        """Stop listening, give the leases back, stop the worker, the writer (after what it was
        handed) and the Rerun sink; close the store."""
        if self.listener is not None:
            self.listener.close()
        self.leases.close()
        self.worker.close()
        self.writer.close()
        self.rerun.close()
        self.engine.dispose()
        if self.store_lock is not None:
            self.store_lock.release()


def admin_token(settings: Settings) -> str:
    """``ASV_TWIN_ADMIN_TOKEN``, else the one in ``<data_dir>/admin_token`` (generated there, mode
    0600, on the first start without one)."""
    if settings.admin_token:
        return settings.admin_token
    path = FilePath(settings.data_dir) / "admin_token"
    if path.exists():
        return path.read_text().strip()
    token = "adm_" + secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.touch(mode=0o600)
    path.write_text(token + "\n")
    log.warning("no ASV_TWIN_ADMIN_TOKEN set: generated one in %s", path)
    return token


async def services(request: Request) -> Services:
    """The app's container (a dependency)."""
    svc: Services = request.app.state.services
    return svc


Svc = Annotated[Services, Depends(services)]


# --- who is asking ---------------------------------------------------------------------------
def bearer(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header value, or None."""
    if authorization and authorization[:7].lower() == "bearer ":
        return authorization[7:].strip()
    return None


def client_host(connection: Request | WebSocket) -> str | None:
    """The client's address (what the failed-authentication limit counts by), or None."""
    return connection.client.host if connection.client else None


def identify(svc: Services, token: str | None, client: str | None) -> Principal:
    """The token's principal, within its rate limit: 401 naming ``authorization`` for a missing or
    wrong token (429 once a client address sends too many of those), 429 over the token's own
    limit (both with Retry-After, whole seconds)."""
    who = svc.tokens.identify(token)
    if who is None:
        wait = svc.auth_failures.acquire(client or "?")
        if wait > 0.0:
            raise _rate_limited(svc, "auth_failures", f"too many requests without a valid token from {client}", wait)
        svc.metrics.inc("asv_twin_auth_failures_total")
        raise FieldError(
            401, "authorization", "missing or invalid bearer token", headers={"WWW-Authenticate": "Bearer"}
        )
    wait = svc.rate_limit.acquire(who.key)
    if wait > 0.0:
        raise _rate_limited(
            svc, "token", f"rate limit of this token ({svc.rate_limit.rate:g} requests/s) exceeded", wait
        )
    return who


def _rate_limited(svc: Services, kind: str, reason: str, wait_s: float) -> FieldError:
    """The 429 of a request over a limit (counted by ``kind``), with Retry-After."""
    svc.metrics.inc("asv_twin_rate_limited_total", kind=kind)
    return FieldError(
        429,
        "authorization",
        f"{reason}; retry in {wait_s:.1f} s",
        headers={"Retry-After": RateLimiter.retry_after(wait_s)},
    )


async def principal(request: Request, authorization: Annotated[str | None, Header()] = None) -> Principal:
    """Who the request's bearer token is (a dependency; refusals as :func:`identify`)."""
    return identify(request.app.state.services, bearer(authorization), client_host(request))


async def admin(who: Annotated[Principal, Depends(principal)]) -> Principal:
    """The admin (a dependency): 403 naming ``authorization`` for any other valid token."""
    if who.role != "admin":
        raise FieldError(403, "authorization", "this needs the admin token")
    return who


Admin = Annotated[Principal, Depends(admin)]
Who = Annotated[Principal, Depends(principal)]


def authorize(
    svc: Services, token: str | None, client: str | None, vessel_id: str, write: bool = False
) -> tuple[Principal, VesselRecord]:
    """The principal and the vessel, if this token may read (or ``write``) it: 401 without a
    valid token, 422 naming ``vessel_id`` for an id that cannot be one, 403 naming
    ``authorization`` for another vessel's token or a read-only token writing (whether or not
    that vessel exists), 404 naming ``vessel_id`` if it is not registered."""
    who = identify(svc, token, client)
    if not _VESSEL_ID.match(vessel_id):
        raise FieldError(
            422,
            "vessel_id",
            f"{vessel_id[:80]!r} is not a vessel id (1-64 of A-Z a-z 0-9 _ . -, a letter or digit first)",
        )
    if not who.may_read(vessel_id):
        raise FieldError(403, "authorization", f"this token is not for vessel {vessel_id!r}")
    if write and not who.may_write(vessel_id):
        raise FieldError(403, "authorization", f"this token may read vessel {vessel_id!r} but not write to it")
    vessel = svc.directory.vessel(vessel_id)
    if vessel is None:
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} is not registered")
    return who, vessel


def authorize_request(request: Request, vessel_id: str, write: bool = False) -> tuple[Principal, VesselRecord]:
    """:func:`authorize` with the request's bearer token and client address."""
    return authorize(
        request.app.state.services,
        bearer(request.headers.get("authorization")),
        client_host(request),
        vessel_id,
        write,
    )


async def vessel_access(vessel_id: VesselId, request: Request) -> VesselRecord:
    """The vessel of the path, if the token may read it (a dependency; refusals as :func:`authorize`)."""
    return authorize_request(request, vessel_id)[1]


async def vessel_write(vessel_id: VesselId, request: Request) -> tuple[Principal, VesselRecord]:
    """The principal and the vessel of the path, if the token may write it (a dependency)."""
    return authorize_request(request, vessel_id, write=True)


Vessel = Annotated[VesselRecord, Depends(vessel_access)]
WritableVessel = Annotated[tuple[Principal, VesselRecord], Depends(vessel_write)]


# --- what the routes share -------------------------------------------------------------------
def store_refusal(svc: Services, exc: BaseException, what: str) -> FieldError:
    """The 503 naming ``store`` (with Retry-After: 1) for a write the store could not take now
    (locked, full, I/O): nothing of it was stored. Counted by reason."""
    reason = store_error_reason(exc)
    svc.metrics.inc("asv_twin_store_errors_total", reason=reason)
    return FieldError(
        503,
        "store",
        f"the store could not take {what} ({reason}: {str(exc)[:200]}); nothing was stored, send it again",
        headers={"Retry-After": "1"},
    )


def current_origin(svc: Services, vessel_id: str, known: VesselRecord | None = None) -> Origin | None:
    """The vessel's origin now: the directory's (updated by PUT .../origin), else ``known``'s."""
    vessel = svc.directory.vessel(vessel_id) or known
    return vessel.origin if vessel is not None else None


def origin_lock(svc: Services, vessel_id: str) -> asyncio.Lock:
    """Held from reading a vessel's origin to storing what was converted with it, and while the
    origin changes: a lat/lon batch is never stored in a frame that was just replaced."""
    return svc.origin_locks.setdefault(vessel_id, asyncio.Lock())


async def worker_status(svc: Services, vessel_id: str) -> dict[str, Any] | None:
    """The worker's status of the vessel (``WorkerStatus.to_dict()``, ``compute``: where that
    replica's passes run, and ``replica``, the replica that runs it): this replica's own, else as
    the one that runs it last wrote it to the store (up to a heartbeat, a fifth of
    ``lease_ttl_s``, old); None while no replica runs it."""
    status = svc.worker.status(vessel_id)
    if status is not None:
        return {**status.to_dict(), "compute": svc.worker.compute_status(), "replica": svc.replica_id}
    return await asyncio.to_thread(svc.leases.store.worker_status, vessel_id)


def latest_revision(svc: Services, vessel_id: str) -> RevisionRecord:
    """The vessel's latest revision: 404 naming ``vessel_id`` if it has none (not registered)."""
    rev = svc.directory.twin(vessel_id)
    if rev is None:
        raise FieldError(404, "vessel_id", f"vessel {vessel_id!r} has no twin revision")
    return rev
