"""Shared pieces of the service benchmarks (benchmarks/ingest.py, benchmarks/twin_latency.py,
benchmarks/load.py).

* :func:`running_service`: the service (``uvicorn service.app:app``) as a subprocess on 127.0.0.1
  with its own temporary data dir and admin token, K vessels registered; stopped (and the data
  dir removed) on exit. Its store is SQLite unless ``env`` names another.
* :func:`running_replicas`: the same on either store: SQLite (one replica, :func:`running_service`)
  or N replicas on a fresh database of a throwaway PostgreSQL cluster
  (:class:`clients.local_postgres.PostgresCluster`, started here unless one is given): same admin
  token, distinct replica ids, a data dir each; the vessels registered on the first, and every
  vessel leased by exactly one replica before it yields. :class:`Replicas` spreads the clients
  over them (:meth:`Replicas.url_for`: round robin, as a load balancer would) and sums their
  metrics and CPU (and PostgreSQL's).
* small helpers: Prometheus scraping, CPU accounting of the service's process tree, percentiles,
  a Markdown table.
"""

from __future__ import annotations

import json
import math
import secrets
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from clients.local_postgres import PostgresCluster
from clients.local_service import LocalService

JSON_HEADERS = {"content-type": "application/json"}


# --- the service ------------------------------------------------------------------------------
@dataclass
class Service:
    url: str
    admin_token: str
    proc: subprocess.Popen
    data_dir: Path
    log_path: Path
    tokens: dict[str, str] = field(default_factory=dict)  # vessel_id -> gateway token
    replica_id: str | None = None  # ASV_TWIN_REPLICA_ID, where the benchmark set it

    def headers(self, vessel_id: str | None = None) -> dict[str, str]:
        token = self.tokens[vessel_id] if vessel_id is not None else self.admin_token
        return {**JSON_HEADERS, "authorization": f"Bearer {token}"}

    def register(self, vessel_ids: Sequence[str], origin: tuple[float, float] | None = None) -> None:
        body: dict[str, Any] = {"model": "telemetron"}
        if origin is not None:
            body["origin"] = {"lat": origin[0], "lon": origin[1]}
        with httpx.Client(base_url=self.url, timeout=30.0) as c:
            for vid in vessel_ids:
                r = c.post("/v1/vessels", json={"vessel_id": vid, **body}, headers=self.headers())
                while r.status_code == 429:  # (a thousand registrations go over the token's rate limit)
                    time.sleep(float(r.headers.get("retry-after", "1")))
                    r = c.post("/v1/vessels", json={"vessel_id": vid, **body}, headers=self.headers())
                if r.status_code != 201:
                    raise RuntimeError(f"registering {vid}: {r.status_code} {r.text}")
                self.tokens[vid] = r.json()["gateway_token"]

    def telemetry_count(self, vessel_id: str) -> int:
        r = httpx.get(f"{self.url}/v1/vessels/{vessel_id}", headers=self.headers(), timeout=60.0)
        r.raise_for_status()
        return int(r.json()["telemetry_count"])

    def metrics(self) -> dict[str, float]:
        """Prometheus text -> {name: value summed over its label sets}."""
        text = httpx.get(f"{self.url}/metrics", headers=self.headers(), timeout=30.0).text
        out: dict[str, float] = {}
        for line in text.splitlines():
            if not line or line.startswith("#"):
                continue
            name_labels, _, value = line.rpartition(" ")
            name = name_labels.split("{", 1)[0]
            try:
                out[name] = out.get(name, 0.0) + float(value)
            except ValueError:
                pass
        return out

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) of the API process and of its children (the twin workers)."""
        try:
            import psutil
        except ImportError:
            return {}
        try:
            p = psutil.Process(self.proc.pid)
            t = p.cpu_times()
            api = t.user + t.system
            workers = 0.0
            for child in p.children(recursive=True):
                try:
                    ct = child.cpu_times()
                    workers += ct.user + ct.system
                except psutil.Error:
                    pass
            return {"api": api, "workers": workers}
        except psutil.Error:
            return {}

    def worker_processes(self) -> int:
        """The worker processes (multiprocessing's spawned children) running now."""
        try:
            import psutil
        except ImportError:
            return 0
        try:
            kids = psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.Error:
            return 0
        n = 0
        for k in kids:
            try:
                n += any("spawn_main" in a for a in k.cmdline())
            except psutil.Error:
                pass
        return n

    def wait_workers_idle(self, timeout_s: float = 180.0, busy_below: float = 0.15) -> float:
        """Wait until the service's processes use under ``busy_below`` of a core over a second (the
        worker processes load torch, the policies and the NMPC solver after /healthz is already
        up); returns the seconds waited."""
        t0 = time.perf_counter()
        last = sum(self.cpu_seconds().values())
        while time.perf_counter() - t0 < timeout_s:
            time.sleep(1.0)
            now = sum(self.cpu_seconds().values())
            if now - last < busy_below:
                break
            last = now
        return time.perf_counter() - t0

    def log_tail(self, n: int = 40) -> str:
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:]) if self.log_path.exists() else ""


@contextmanager
def running_service(
    vessels: Sequence[str] = (),
    *,
    synchronous: str = "FULL",
    env: dict[str, str] | None = None,
    startup_timeout_s: float = 180.0,
    keep_data: bool = False,
    app: str = "service.app:app",
    origin: tuple[float, float] | None = None,
) -> Iterator[Service]:
    """The service (``app``, an ASGI import string for uvicorn) on a free 127.0.0.1 port, in a fresh
    temporary data dir, ``vessels`` registered (with ``origin``, lat/lon deg, if given), its worker
    processes warmed up. The per-token rate
    limit is off unless ``env`` sets it (the benchmarks measure capacity, not the limit)."""
    data_dir = Path(tempfile.mkdtemp(prefix="asv-twin-bench-"))
    local = LocalService(
        data_dir,
        env={"ASV_TWIN_SQLITE_SYNCHRONOUS": synchronous.upper(), "ASV_TWIN_RATE_LIMIT_PER_S": "0", **(env or {})},
        app=app,
        log_level="warning",
    )
    try:
        try:
            local.start(startup_timeout_s)
        except (RuntimeError, TimeoutError):
            print(local.log_tail(), file=sys.stderr)
            raise
        svc = Service(local.url, local.admin_token, local.proc, data_dir, local.log_path)
        svc.register(vessels, origin)
        svc.wait_workers_idle()
        yield svc
    finally:
        local.stop()
        if keep_data:
            print(f"service data and log kept in {data_dir}", file=sys.stderr)
        else:
            shutil.rmtree(data_dir, ignore_errors=True)


# --- several replicas (PostgreSQL) or one (SQLite) ----------------------------------------------
#: the stores the benchmarks compare (``--database``)
DATABASES = ("sqlite", "postgres")


def parse_list(value: str, kind: type = str) -> list:
    """``a,b,c`` -> [kind(a), kind(b), kind(c)] (an argparse ``type``)."""
    return [kind(v.strip()) for v in value.split(",") if v.strip()]


def configurations(databases: Sequence[str], replica_counts: Sequence[int]) -> list[tuple[str, int]]:
    """The (store, replicas) pairs to run, in order: SQLite always with one replica (it refuses a
    second), PostgreSQL with each count."""
    out: list[tuple[str, int]] = []
    for db in databases:
        if db not in DATABASES:
            raise ValueError(f"--database takes {', '.join(DATABASES)}, got {db!r}")
        for n in [1] if db == "sqlite" else replica_counts:
            if n < 1:
                raise ValueError(f"--replicas >= 1, got {n}")
            if (db, n) not in out:
                out.append((db, n))
    return out


def process_tree_cpu_s(pid: int, reaped: bool = False) -> float:
    """CPU seconds (user + system) of a process and its live descendants; ``reaped``: also those
    of its children that have exited (PostgreSQL's backends of closed connections); nan without
    psutil or the process."""
    try:
        import psutil
    except ImportError:
        return float("nan")
    try:
        p = psutil.Process(pid)
        t = p.cpu_times()
        total = t.user + t.system + ((t.children_user + t.children_system) if reaped else 0.0)
        for child in p.children(recursive=True):
            try:
                ct = child.cpu_times()
                total += ct.user + ct.system
            except psutil.Error:
                pass
        return total
    except psutil.Error:
        return float("nan")


def postmaster_pid(pg: PostgresCluster) -> int | None:
    """The cluster's server process (the first line of ``postmaster.pid``)."""
    try:
        return int((pg.data / "postmaster.pid").read_text().split("\n", 1)[0])
    except (OSError, ValueError):
        return None


def libpq_dsn(url: str) -> str:
    """A SQLAlchemy PostgreSQL URL (``postgresql+psycopg://``) as psycopg.connect takes it."""
    return url.replace("postgresql+psycopg://", "postgresql://", 1)


def pg_settings(url: str, names: Sequence[str] = ("synchronous_commit", "fsync", "wal_sync_method")) -> dict[str, str]:
    """``SHOW name`` for each of ``names`` on the database at ``url`` (a new session, as the
    replicas' are: they set none of these themselves)."""
    import psycopg

    with psycopg.connect(libpq_dsn(url), autocommit=True) as c:
        return {n: str(c.execute(f"SHOW {n}").fetchone()[0]) for n in names}  # type: ignore[index]


@dataclass
class Replicas:
    """The replicas of one benchmark configuration (:func:`running_replicas`), one
    :class:`Service` each, sharing the admin token and the vessels' tokens; ``pg`` the cluster
    (PostgreSQL) and the settings that make a commit durable there."""

    database: str
    services: list[Service]
    pg: PostgresCluster | None = None
    database_url: str | None = None
    durability: dict[str, str] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.database} x{len(self.services)}"

    @property
    def first(self) -> Service:
        return self.services[0]

    @property
    def url(self) -> str:
        return self.first.url

    @property
    def urls(self) -> list[str]:
        return [s.url for s in self.services]

    @property
    def admin_token(self) -> str:
        return self.first.admin_token

    @property
    def tokens(self) -> dict[str, str]:
        return self.first.tokens

    def url_for(self, k: int) -> str:
        """The replica of client ``k`` (a connection, a vessel): round robin."""
        return self.services[k % len(self.services)].url

    def headers(self, vessel_id: str | None = None) -> dict[str, str]:
        return self.first.headers(vessel_id)

    def register(self, vessel_ids: Sequence[str], origin: tuple[float, float] | None = None) -> None:
        """On the first replica (the others learn of them from the store)."""
        self.first.register(vessel_ids, origin)

    def telemetry_count(self, vessel_id: str) -> int:
        return self.first.telemetry_count(vessel_id)

    def metrics(self) -> dict[str, float]:
        """Every replica's /metrics, summed by name."""
        out: dict[str, float] = {}
        for s in self.services:
            for k, v in s.metrics().items():
                out[k] = out.get(k, 0.0) + v
        return out

    def durability_text(self) -> str:
        """How durable an acknowledgement is here, in words."""
        if self.database == "sqlite":
            return f"SQLite synchronous={self.durability.get('synchronous', '?')}"
        return "PostgreSQL " + ", ".join(f"{k}={v}" for k, v in self.durability.items())

    def cpu_seconds(self) -> dict[str, float]:
        """CPU seconds so far of the API processes, their workers (summed over the replicas) and
        of the PostgreSQL server (every backend, exited ones included); 0 for SQLite's db."""
        out = {"api": 0.0, "workers": 0.0, "db": 0.0}
        for s in self.services:
            for k, v in s.cpu_seconds().items():
                out[k] += v
        if self.pg is not None:
            pid = postmaster_pid(self.pg)
            out["db"] = process_tree_cpu_s(pid, reaped=True) if pid is not None else float("nan")
        return out

    def pids(self) -> list[int]:
        """The API processes (one per replica)."""
        return [s.proc.pid for s in self.services]

    def wait_workers_idle(self, timeout_s: float = 180.0, busy_below: float = 0.15) -> float:
        """:meth:`Service.wait_workers_idle` over every replica at once (``busy_below`` cores each)."""
        t0 = time.perf_counter()
        last = sum(sum(s.cpu_seconds().values()) for s in self.services)
        while time.perf_counter() - t0 < timeout_s:
            time.sleep(1.0)
            now = sum(sum(s.cpu_seconds().values()) for s in self.services)
            if now - last < busy_below * len(self.services):
                break
            last = now
        return time.perf_counter() - t0

    def warm_workers(self, processes: int, timeout_s: float = 180.0) -> float:
        """Start every replica's worker processes before the measurement: a pool starts one and
        spawns the others (seconds of CPU each: torch, the solver) only when passes overlap, which
        would otherwise happen during the measurement. Registers a few vessels of its own, streams
        telemetry to them until each replica runs ``processes`` worker processes (or
        ``timeout_s``), deletes them and waits until the workers are idle; the seconds it took."""
        from clients.synthetic_track import Track

        t0 = time.perf_counter()
        if all(s.worker_processes() >= processes for s in self.services):
            return 0.0
        warm = [f"warm-up-{i + 1}" for i in range(2 * processes * len(self.services))]
        self.register(warm)
        tracks = {vid: Track(seed=1000 + i) for i, vid in enumerate(warm)}
        clients = [httpx.Client(base_url=u, timeout=30.0) for u in self.urls]
        try:
            while time.perf_counter() - t0 < timeout_s:
                if all(s.worker_processes() >= processes for s in self.services):
                    break
                for i, vid in enumerate(warm):  # 20 s of vessel time each: every vessel due at once
                    r = clients[i % len(clients)].post(
                        f"/v1/vessels/{vid}/telemetry", content=tracks[vid].next_body(200), headers=self.headers(vid)
                    )
                    r.raise_for_status()
                time.sleep(1.0)
            else:
                counts = [s.worker_processes() for s in self.services]
                print(f"warm-up: worker processes {counts} after {timeout_s:.0f} s, not {processes}", file=sys.stderr)
            for vid in warm:
                clients[0].delete(f"/v1/vessels/{vid}", headers=self.headers()).raise_for_status()
                self.tokens.pop(vid, None)
        finally:
            for c in clients:
                c.close()
        self.wait_workers_idle()
        return time.perf_counter() - t0

    def leases(self, vessel_ids: Sequence[str]) -> dict[str, list[int]]:
        """Vessel -> the replicas (indices) that run its passes by their own GET .../twin: its
        ``worker`` is non-null and (where the service names it) its ``replica`` is that replica
        itself (a replica shows the status of a vessel another one runs as the store has it); a
        replica that does not know the vessel yet counts as not."""
        out: dict[str, list[int]] = {vid: [] for vid in vessel_ids}
        for i, s in enumerate(self.services):
            with httpx.Client(base_url=s.url, timeout=30.0) as c:
                for vid in vessel_ids:
                    r = c.get(f"/v1/vessels/{vid}/twin", headers=s.headers(vid))
                    worker = r.json().get("worker") if r.status_code == 200 else None
                    if worker is not None and worker.get("replica", s.replica_id) == s.replica_id:
                        out[vid].append(i)
        return out

    def wait_leased(self, vessel_ids: Sequence[str], timeout_s: float = 60.0) -> dict[str, int]:
        """Wait until every vessel is run by exactly one replica; vessel -> its replica (index).
        TimeoutError naming the vessels that are not."""
        deadline = time.monotonic() + timeout_s
        while True:
            held = self.leases(vessel_ids)
            bad = {vid: rs for vid, rs in held.items() if len(rs) != 1}
            if not bad:
                return {vid: rs[0] for vid, rs in held.items()}
            if time.monotonic() > deadline:
                raise TimeoutError(f"vessels not run by exactly one replica after {timeout_s:.0f} s: {bad}")
            time.sleep(0.5)

    def log_tail(self, n: int = 40) -> str:
        return "\n".join(f"--- replica {i + 1}:\n{s.log_tail(n)}" for i, s in enumerate(self.services))


def _worker_processes(env: dict[str, str] | None) -> int:
    """The worker processes a replica runs: ASV_TWIN_WORKERS (default 3) for the passes, one for
    predictions."""
    return int((env or {}).get("ASV_TWIN_WORKERS", "3")) + 1


@contextmanager
def running_replicas(
    vessels: Sequence[str] = (),
    *,
    database: str = "sqlite",
    replicas: int = 1,
    cluster: PostgresCluster | None = None,
    synchronous: str = "FULL",
    env: dict[str, str] | None = None,
    startup_timeout_s: float = 180.0,
    keep_data: bool = False,
    app: str = "service.app:app",
    origin: tuple[float, float] | None = None,
    lease_timeout_s: float = 60.0,
    pg_set: dict[str, str] | None = None,
    warm: bool = True,
) -> Iterator[Replicas]:
    """``database`` ``sqlite``: :func:`running_service` (one replica; ``replicas`` must be 1).
    ``postgres``: ``replicas`` services on a fresh database of ``cluster`` (one started here and
    stopped after, if None), each with its own data dir and ``ASV_TWIN_REPLICA_ID`` (bench-1,
    bench-2, ...), one admin token; ``vessels`` registered on the first once all are up, and
    waited for until each is run by exactly one replica and the workers are idle. The rate limit
    is off unless ``env`` sets it. ``pg_set``: settings of the database (``ALTER DATABASE ... SET``,
    before the replicas connect), to diagnose (``synchronous_commit=off`` is not durable).
    ``warm``: every replica's worker processes started first (:meth:`Replicas.warm_workers`: all
    ``ASV_TWIN_WORKERS`` + 1 for predictions, before ``vessels`` are registered)."""
    if database == "sqlite":
        if replicas != 1:
            raise ValueError("SQLite serves one replica")
        with running_service(
            (),
            synchronous=synchronous,
            env=env,
            startup_timeout_s=startup_timeout_s,
            keep_data=keep_data,
            app=app,
        ) as svc:
            reps = Replicas("sqlite", [svc], durability={"synchronous": synchronous.upper()})
            if warm:
                reps.warm_workers(_worker_processes(env))
            reps.register(vessels, origin)
            reps.wait_workers_idle()
            yield reps
        return
    if database != "postgres":
        raise ValueError(f"database is one of {DATABASES}, got {database!r}")
    with ExitStack() as stack:
        if cluster is None:
            cluster = PostgresCluster().start()
            stack.callback(cluster.stop)
        url = cluster.database()
        if pg_set:
            import psycopg

            name = url.rsplit("/", 1)[1]
            with psycopg.connect(libpq_dsn(url), autocommit=True) as c:
                for k, v in pg_set.items():
                    c.execute(f'ALTER DATABASE "{name}" SET {k} = {v}')
        root = Path(tempfile.mkdtemp(prefix="asv-twin-bench-"))
        if keep_data:
            stack.callback(print, f"replicas' data dirs and logs kept in {root}", file=sys.stderr)
        else:
            stack.callback(shutil.rmtree, root, True)
        admin = "adm_" + secrets.token_urlsafe(24)  # one token for all
        locals_ = [
            LocalService(
                root / f"r{i + 1}",
                env={
                    "ASV_TWIN_RATE_LIMIT_PER_S": "0",
                    **(env or {}),
                    "ASV_TWIN_DATABASE_URL": url,
                    "ASV_TWIN_REPLICA_ID": f"bench-{i + 1}",
                },
                admin_token=admin,
                app=app,
                log_level="warning",
            )
            for i in range(replicas)
        ]
        for loc in reversed(locals_):
            stack.callback(loc.stop)
        errors: list[BaseException] = []

        def start(loc: LocalService) -> None:
            try:
                loc.start(startup_timeout_s)
            except BaseException as exc:  # noqa: BLE001 - re-raised below
                errors.append(exc)

        threads = [threading.Thread(target=start, args=(loc,)) for loc in locals_]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if errors:
            for i, loc in enumerate(locals_):
                print(f"--- replica {i + 1}:\n{loc.log_tail()}", file=sys.stderr)
            raise errors[0]
        services = []
        for loc in locals_:
            assert loc.proc is not None
            rid = loc.env["ASV_TWIN_REPLICA_ID"]
            services.append(Service(loc.url, loc.admin_token, loc.proc, loc.data_dir, loc.log_path, replica_id=rid))
        for s in services[1:]:
            s.tokens = services[0].tokens  # one dict: registered once, valid on every replica
        reps = Replicas("postgres", services, cluster, url, pg_settings(url))
        if warm:
            reps.warm_workers(_worker_processes(env))
        reps.register(vessels, origin)
        try:
            reps.wait_leased(vessels, lease_timeout_s)
        except TimeoutError:
            print(reps.log_tail(), file=sys.stderr)
            raise
        reps.wait_workers_idle()
        yield reps


def machine_cpu_busy_s() -> float:
    """CPU seconds all cores of this machine have spent busy so far (to tell how much of a run's
    CPU went to processes other than the service and the client); nan without psutil."""
    try:
        import psutil
    except ImportError:
        return float("nan")
    t = psutil.cpu_times()
    return t.user + t.system + getattr(t, "nice", 0.0) + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)


def code_version() -> str:
    """``git describe`` of the tree under test (``-dirty`` with uncommitted changes)."""
    try:
        return (
            subprocess.run(
                ["git", "describe", "--always", "--dirty"],
                cwd=REPO,
                capture_output=True,
                text=True,
                check=False,
                timeout=10,
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def parse_env(pairs: Sequence[str]) -> dict[str, str]:
    out = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--env takes KEY=VALUE, got {item!r}")
        out[key] = value
    return out


# --- numbers ----------------------------------------------------------------------------------
def percentile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated percentile (q in [0, 100]); nan for no values."""
    if not values:
        return float("nan")
    s = sorted(values)
    pos = (len(s) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            if math.isnan(v):
                return "n/a"
            return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.2f}"
        if isinstance(v, int) and not isinstance(v, bool):
            return f"{v:,}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_json(path: str | None, data: Any) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {path}")
