"""A throwaway Ray cluster (the tests, the benchmarks): ``ray start --head --block`` on a free port
with a temp dir of its own, as a subprocess in a process group of its own; the services connect to
it by address (``ASV_TWIN_EXECUTOR=ray``, ``ASV_TWIN_RAY_ADDRESS``), as replicas on several hosts
connect to a real cluster's head.

Stopping it ends that process group only (never ``ray stop``, which ends every Ray on the host).
Ray gives its node the host's own address, not 127.0.0.1 (it refuses loopback as a node address),
so its traffic goes to this host's own interface and stays on this host.

Ray (2.61) authenticates every connection with a token, and ``ray start`` refuses to start without
one. The cluster takes ``RAY_AUTH_TOKEN`` (or the file ``RAY_AUTH_TOKEN_PATH`` names) when this
process has one, else it makes a token of its own; never the one a machine may keep in
``~/.ray/auth_token``. :meth:`RayCluster.env` is what every process that joins it needs.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from clients.settings import ClientSettings


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cluster_token() -> str:
    """The token of a cluster started here: ``RAY_AUTH_TOKEN``, else the content of the file
    ``RAY_AUTH_TOKEN_PATH`` names, else a new one (256 random bits, hex, as ``ray get-auth-token
    --generate`` makes them). ValueError for a path that cannot be read or holds no token."""
    settings = ClientSettings.from_environment()
    if settings.ray_token:
        return settings.ray_token
    path = settings.ray_token_path
    if path:
        try:
            token = Path(path).expanduser().read_text().strip()
        except OSError as exc:
            raise ValueError(f"RAY_AUTH_TOKEN_PATH={path!r} cannot be read: {exc}") from exc
        if not token:
            raise ValueError(f"RAY_AUTH_TOKEN_PATH={path!r} holds no token")
        return token
    return secrets.token_hex(32)


def token_env(token: str) -> dict[str, str]:
    """The environment of a process that joins a cluster with ``token`` (the token itself; Ray
    reads ``RAY_AUTH_TOKEN`` before ``RAY_AUTH_TOKEN_PATH`` and ``~/.ray``)."""
    return {"RAY_AUTH_TOKEN": token}


def ray_binary() -> str:
    """The ``ray`` command of this interpreter's environment (or PATH's)."""
    here = Path(sys.executable).parent / "ray"
    found = str(here) if here.exists() else shutil.which("ray")
    if not found:
        raise RuntimeError("the ray command is not installed (pip install ray); the Ray tests do not skip")
    return found


class RayCluster:
    """A head node with ``num_cpus`` CPUs; :attr:`address` is what the services connect to, with
    :meth:`env` (its token) in their environment. ``token`` None: :func:`cluster_token`."""

    def __init__(self, num_cpus: int = 2, token: str | None = None) -> None:
        self.num_cpus = num_cpus
        self.token = token or cluster_token()
        self.port = _free_port()
        # (short: Ray's sockets live under it, and a Unix socket path has at most 107 characters)
        self.temp_dir = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
        self.address = ""
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 180.0) -> None:
        """Start the head and wait until it takes connections."""
        log = open(self.temp_dir / "head.log", "wb")  # noqa: SIM115 - the process writes it while it runs
        cmd = [
            ray_binary(),
            "start",
            "--head",
            "--block",
            f"--port={self.port}",
            f"--num-cpus={self.num_cpus}",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={self.temp_dir}",
        ]
        env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **self.env()}
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while not self._listening():
            if self.proc.poll() is not None:
                raise RuntimeError(f"ray start exited with {self.proc.returncode}: {self.log_tail()}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the Ray head did not listen on port {self.port} in {timeout_s:.0f} s")
            time.sleep(0.2)
        self.address = f"{self._host()}:{self.port}"

    def env(self) -> dict[str, str]:
        """What a process that joins this cluster needs in its environment: the cluster's token."""
        return token_env(self.token)

    def _host(self) -> str:
        """The address the head registered with (the host's own: Ray does not take 127.0.0.1)."""
        for host in (socket.gethostbyname(socket.gethostname()), "127.0.0.1"):
            with contextlib.suppress(OSError), socket.create_connection((host, self.port), timeout=1.0):
                return host
        return "127.0.0.1"

    def _listening(self) -> bool:
        for host in ("127.0.0.1", socket.gethostbyname(socket.gethostname())):
            with contextlib.suppress(OSError), socket.create_connection((host, self.port), timeout=0.5):
                return True
        return False

    def log_tail(self, chars: int = 2000) -> str:
        """The end of ``ray start``'s output."""
        path = self.temp_dir / "head.log"
        return path.read_text(errors="replace")[-chars:] if path.exists() else ""

    def worker_pids(self, title: str) -> list[int]:
        """The processes of this cluster whose title starts with ``title`` (Ray titles an actor's
        process ``ray::Class`` while idle and ``ray::Class.method`` during a call)."""
        import psutil

        if self.proc is None:
            return []
        try:
            procs = psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        out = []
        for p in procs:
            with contextlib.suppress(psutil.Error):
                if " ".join(p.cmdline()).startswith(title):
                    out.append(p.pid)
        return out

    def stop(self) -> None:
        """End the head and every process of its group (its workers included)."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:  # (ray start's own cleanup; what is left after a few seconds is killed)
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        self.proc = None
        shutil.rmtree(self.temp_dir, ignore_errors=True)


@contextlib.contextmanager
def cluster(num_cpus: int = 2, token: str | None = None) -> Iterator[RayCluster]:
    """A started :class:`RayCluster`, stopped on exit."""
    head = RayCluster(num_cpus, token)
    try:
        head.start()
        yield head
    finally:
        head.stop()
