"""A throwaway PostgreSQL cluster (the tests, the benchmarks): ``initdb`` and ``pg_ctl`` from Debian's
``postgresql`` package (or any on PATH), on a free loopback port with its socket in a temp dir,
run as the ``postgres`` user when the tests run as root (PostgreSQL refuses to run as root).

A missing server is an error, never a skip: CI (``.ci/run``) installs the package when it is
missing, so a test that needs PostgreSQL and cannot have it fails.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

#: where Debian puts the server binaries (not on PATH)
DEBIAN_BIN = Path("/usr/lib/postgresql")


def server_binary(name: str) -> str:
    """The path of ``initdb`` / ``pg_ctl``: on PATH, else Debian's newest version's."""
    found = shutil.which(name)
    if found:
        return found
    versions = [p for p in DEBIAN_BIN.glob("*") if p.name.isdigit()]
    for version in sorted(versions, key=lambda p: int(p.name), reverse=True):
        candidate = version / "bin" / name
        if candidate.exists():
            return str(candidate)
    raise RuntimeError(
        f"PostgreSQL's {name} is not installed: apt-get install postgresql (Debian), or put it on PATH; "
        "the tests that need a PostgreSQL server do not skip"
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresCluster:
    """One cluster in a temp dir, started on a free loopback port; :meth:`database` makes a fresh
    database and gives its SQLAlchemy URL (psycopg)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="asv-pg-"))
        self.data = self.root / "data"
        self.socket_dir = self.root / "sock"
        self.port = _free_port()
        self.user = "postgres" if os.geteuid() == 0 else None

    def _run(self, *args: str) -> subprocess.CompletedProcess[str]:
        cmd = list(args)
        if self.user is not None:
            cmd = ["runuser", "-u", self.user, "--", *cmd]
        return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)

    def start(self) -> PostgresCluster:
        """initdb (trust, loopback only) and start the server (fsync and synchronous_commit on:
        a commit is on disk); returns self."""
        self.socket_dir.mkdir(parents=True)
        if self.user is not None:
            shutil.chown(self.root, self.user)
            shutil.chown(self.socket_dir, self.user)
        self._run(server_binary("initdb"), "-D", str(self.data), "-U", "postgres", "-A", "trust", "-E", "UTF8")
        options = f"-p {self.port} -k {self.socket_dir} -c listen_addresses=127.0.0.1 -c fsync=on"
        self._run(
            server_binary("pg_ctl"), "-D", str(self.data), "-o", options, "-l", str(self.root / "log"), "-w", "start"
        )
        return self

    def url(self, database: str = "postgres") -> str:
        """The SQLAlchemy URL of ``database`` (psycopg, over TCP on loopback)."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def database(self) -> str:
        """A fresh, empty database: its URL."""
        import psycopg

        name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        """Stop the server (fast shutdown) and remove its files."""
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            self._run(server_binary("pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)


@contextlib.contextmanager
def cluster() -> Iterator[PostgresCluster]:
    """A started cluster, stopped and removed afterwards."""
    pg = PostgresCluster().start()
    try:
        yield pg
    finally:
        pg.stop()
