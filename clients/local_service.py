"""Run the service as a child process on loopback (for the demo, tests and benchmarks)."""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from clients.constants import ADMIN_TOKEN_ENV, LOOPBACK_HOST


def free_port() -> int:
    """A TCP port free on loopback now (the OS's pick; another process may take it before you do)."""
    with socket.socket() as s:
        s.bind((LOOPBACK_HOST, 0))
        return int(s.getsockname()[1])


def wait_healthy(url: str, timeout_s: float = 120.0, proc: subprocess.Popen | None = None) -> None:
    """Poll ``url``/healthz until it answers 200; TimeoutError after ``timeout_s`` [s], and
    RuntimeError (with its exit code) as soon as ``proc``, the service's process, has exited."""
    _wait_for(url, "/healthz", timeout_s, proc)


def wait_ready(url: str, timeout_s: float = 900.0, proc: subprocess.Popen | None = None) -> None:
    """Poll ``url``/readyz until it answers 200 (the solvers built or loaded: no request waits
    for a compile); RuntimeError when it says its warm-up failed, or when ``proc`` has exited;
    TimeoutError after ``timeout_s`` [s] (a first build on a slow machine takes minutes)."""
    _wait_for(url, "/readyz", timeout_s, proc)


def _wait_for(url: str, path: str, timeout_s: float, proc: subprocess.Popen | None) -> None:
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the service exited with code {proc.returncode}")
        try:
            r = httpx.get(f"{url}{path}", timeout=2.0)
            if r.status_code == 200:
                return
            if r.status_code == 503 and r.json().get("status") == "failed":
                raise RuntimeError(f"the service is not ready: {r.json().get('detail')}")
        except (httpx.TransportError, ValueError):
            pass
        time.sleep(0.2)
    raise TimeoutError(f"no answer 200 from {url}{path} within {timeout_s} s")


class LocalService:
    """``uvicorn service.app:app`` on 127.0.0.1 with its store in ``data_dir``; ``env`` adds
    ``ASV_TWIN_*`` settings (Rerun is off unless it names it). ``port`` None: a free one;
    ``admin_token`` None: a random one; the service's output goes to ``log_path`` (default
    ``data_dir/service.log``, appended). Restartable on the same port and store; a context manager
    (started on entry, stopped on exit)."""

    def __init__(
        self,
        data_dir: str | Path,
        env: dict[str, str] | None = None,
        port: int | None = None,
        admin_token: str | None = None,
        log_path: str | Path | None = None,
        app: str = "service.app:app",
        log_level: str = "info",
    ) -> None:
        self.data_dir = Path(data_dir).resolve()
        self.app = app
        self.log_level = log_level
        self.port = port or free_port()
        self.url = f"http://{LOOPBACK_HOST}:{self.port}"
        self.admin_token = admin_token or "adm_" + secrets.token_urlsafe(24)
        self.env = {"ASV_TWIN_RERUN": "off", **(env or {})}
        self.log_path = Path(log_path) if log_path else self.data_dir / "service.log"
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 180.0, ready: bool = True) -> LocalService:
        """Start the process and wait until it is healthy (``wait_healthy``: RuntimeError if it
        exits first, TimeoutError after ``timeout_s`` [s]) and, with ``ready``, until it is ready
        (:func:`wait_ready`: its solvers built or loaded); returns self."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        env = {
            **os.environ,
            **self.env,
            "ASV_TWIN_DATA_DIR": str(self.data_dir),
            ADMIN_TOKEN_ENV: self.admin_token,
            "ASV_TWIN_HOST": LOOPBACK_HOST,
            "ASV_TWIN_PORT": str(self.port),
        }
        log = open(self.log_path, "a")  # noqa: SIM115 - the child holds it; closed here once started
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uvicorn",
                self.app,
                "--host",
                LOOPBACK_HOST,
                "--port",
                str(self.port),
                "--log-level",
                self.log_level,
            ],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        log.close()
        wait_healthy(self.url, timeout_s, self.proc)
        if ready:
            wait_ready(self.url, proc=self.proc)
        return self

    def stop(self, kill: bool = False, timeout_s: float = 30.0) -> None:
        """SIGTERM (graceful) or SIGKILL; waits for the process to go."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL if kill else signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def log_tail(self, n: int = 40) -> str:
        """The last ``n`` lines of the service's log ("" if there is none yet)."""
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def __enter__(self) -> LocalService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
