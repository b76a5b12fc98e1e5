"""Shared pieces of the service benchmarks (benchmarks/ingest.py, benchmarks/twin_latency.py).

* :func:`running_service`: the service (``uvicorn service.app:app``) as a subprocess on 127.0.0.1
  with its own temporary data dir and admin token, K vessels registered; stopped (and the data
  dir removed) on exit.
* small helpers: Prometheus scraping, CPU accounting of the service's process tree, percentiles,
  a Markdown table.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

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
