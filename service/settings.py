"""Service settings from the environment (``ASV_TWIN_*``); every one has a default that works."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy.engine import make_url

REPO_MODELS = Path(__file__).resolve().parent.parent / "models"


class Settings(BaseSettings):
    """Every setting of the service, from ``ASV_TWIN_<NAME>`` (e.g. ``ASV_TWIN_UPDATE_INTERVAL_S``);
    a value out of its range refuses to start (pydantic's ValidationError naming it)."""

    model_config = SettingsConfigDict(env_prefix="ASV_TWIN_", extra="ignore")

    data_dir: Path = Path("data")
    #: SQLAlchemy URL; default: SQLite file ``<data_dir>/asv-twin.db`` in WAL mode
    database_url: str | None = None
    #: SQLite ``synchronous``: FULL fsyncs every commit (acknowledged = on disk, even on power loss)
    sqlite_synchronous: str = "FULL"
    #: how long a write waits for a database another process has locked, before the request gets a 503
    sqlite_busy_timeout_s: float = Field(default=5.0, ge=0)
    #: a quota on the SQLite file (bytes; 0: none): beyond it writes fail as on a full disk (503)
    sqlite_max_bytes: int = Field(default=0, ge=0)
    #: this replica's name among the replicas on one store (default ``<host>-<pid>``)
    replica_id: str | None = Field(default=None, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:-]*$")
    #: how long a replica's leases (the vessels whose passes it runs) outlive its last heartbeat
    #: (it beats every fifth of this): the others take a dead replica's vessels over this much later
    lease_ttl_s: float = Field(default=5.0, gt=0, le=300)
    #: admin token; when unset one is generated at start and written to ``<data_dir>/admin_token``
    admin_token: str | None = None
    #: off | save (the fleet's recording, data_dir/rerun/fleet.rrd) | serve (gRPC server) | a gRPC URL to connect to
    rerun: str = "off"
    rerun_grpc_port: int = 9876
    host: str = "127.0.0.1"
    port: int = 8000
    #: processes that run the online twin (estimators, policies); prediction requests get one more
    #: (with the Ray executor: the actors this replica keeps on the cluster, ``ray_cpus_per_actor`` each)
    workers: int = Field(default=3, ge=1, le=256)
    #: where the passes run: ``local`` (a process pool of this host's) or ``ray`` (actors on the
    #: Ray cluster at ``ray_address``; replicas on one store may share one cluster)
    executor: Literal["local", "ray"] = "local"
    #: the Ray cluster (``HOST:PORT`` of ``ray start --head``), or ``local`` (a Ray of this process's own);
    #: its token comes from Ray's own ``RAY_AUTH_TOKEN`` (or ``RAY_AUTH_TOKEN_PATH``)
    ray_address: str = Field(default="local", min_length=1)
    #: CPUs each compute actor asks of the Ray cluster; unset (auto): one each where the cluster's
    #: free CPUs allow it, else those free CPUs shared among this replica's actors (all of them start)
    ray_cpus_per_actor: float | None = Field(default=None, ge=0, le=64)
    weights_policy: Path | None = REPO_MODELS / "weights-disturbances.zip"
    model_policy: Path | None = REPO_MODELS / "model-drift.zip"
    #: a worker pass per vessel every this many seconds of vessel time (each vessel at its own phase)
    update_interval_s: float = Field(default=10.0, gt=0)
    #: the NMPC's solver for predictions: the real-time iteration (default) or the SQP iterated to
    #: convergence (``sqp``)
    nmpc_solver: Literal["rti", "sqp"] = "rti"
    #: where the compiled solvers are cached (built once, then loaded: keyed by their generated
    #: code); default ``~/.cache/asv-twin``
    cache_dir: Path | None = None
    #: niceness of the worker processes (the API's requests go first)
    worker_nice: int = Field(default=10, ge=0, le=19)
    #: the share of the worker processes' time that estimations may take when many vessels are
    #: due (the rest keeps every vessel's light passes, its drift check and weights, on time)
    estimation_share: float = Field(default=0.5, gt=0, le=1)
    #: wall time between two passes of one vessel (a fast stream does not monopolise the workers)
    min_pass_gap_s: float = Field(default=1.0, ge=0)
    #: the online twin (twin_core.twin.TwinConfig)
    window_s: float = Field(default=300.0, gt=0)
    estimation_interval_s: float = Field(default=60.0, gt=0)
    #: > 0: a proposed model must also predict this much newer telemetry better before it is published
    validation_s: float = Field(default=0.0, ge=0)
    #: requests per second (on average) per token, and at once; 0 switches the limit off
    rate_limit_per_s: float = Field(default=100.0, ge=0)
    rate_limit_burst: int = Field(default=200, ge=1)
    #: requests with a missing or wrong token, per second and at once, per client address
    auth_failures_per_s: float = Field(default=2.0, ge=0)
    auth_failures_burst: int = Field(default=60, ge=1)
    #: how far ahead of the service's clock a sample's t may be (t is on the vessel's clock, counted
    #: from an epoch no later than the unix epoch: seconds since the gateway started, or unix time)
    max_clock_skew_s: float = Field(default=3600.0, gt=0)
    max_batch_samples: int = Field(default=10_000, ge=1)
    max_body_bytes: int = Field(default=8 * 1024 * 1024, ge=1024)
    #: an AIS target not reported for this long (vessel time, s) is no longer an obstacle
    target_ttl_s: float = Field(default=180.0, gt=0)
    #: messages queued per WebSocket client before the oldest is dropped
    stream_queue_size: int = Field(default=256, ge=1)
    #: what-if replays and on-demand predictions that may run at once on this replica (in the
    #: prediction process); one more is refused at once with 503 and Retry-After
    request_slots: int = Field(default=2, ge=1, le=64)
    #: the most vessel time one what-if may replay (its inputs x dt, s): 422 naming ``inputs`` beyond
    max_simulate_s: float = Field(default=600.0, gt=0, le=86_400)
    #: the longest on-demand prediction (steps of 1 s): 422 naming ``horizon`` beyond
    max_prediction_horizon_s: int = Field(default=600, ge=1, le=3600)
    #: faults injected for tests and drills, ``kind:vessel_id,...`` (service.compute.faults: the
    #: worker refuses to start on an item that is no fault); empty: none
    faults: str = ""

    @field_validator("rerun")
    @classmethod
    def _rerun_mode(cls, v: str) -> str:
        if v in ("off", "save", "serve") or v.startswith(("rerun+http://", "rerun://", "http://", "https://")):
            return v
        raise ValueError("ASV_TWIN_RERUN must be off, save, serve or a gRPC URL (rerun+http://HOST:PORT/proxy)")

    def sqlite_path(self) -> Path | None:
        """The SQLite file of the store, or None (PostgreSQL, or SQLite in memory)."""
        url = make_url(self.sqlalchemy_url())
        if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
            return None
        return Path(url.database)

    def sqlalchemy_url(self) -> str:
        """The store's SQLAlchemy URL: ``database_url``, else ``sqlite:///<data_dir>/asv-twin.db``."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'asv-twin.db').as_posix()}"
