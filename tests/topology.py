"""The deployment's topology for the tests: ``deploy/nginx.conf`` (the load balancer that
docker-compose.yml runs in front of the API replicas) rendered for loopback, and a real nginx
started on it, in front of whatever servers a test runs.

:func:`render_nginx_conf` rewrites only what ties the file to docker: the upstream servers (the
replicas' names, in order), the ``listen`` port, and the runtime paths (the lines the file tags
``# RUNTIME``: pid, logs, temp dirs), which go into a temp dir. Everything else (balancing,
retries, WebSocket upgrade, timeouts, body size) is the file as deployed.

nginx is Debian's ``nginx`` (or any on PATH). A missing one is an error, never a skip: CI
(``.ci/run``) installs the package when it is missing.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NGINX_CONF = REPO / "deploy" / "nginx.conf"
COMPOSE_FILE = REPO / "docker-compose.yml"

#: where Debian puts nginx (not on PATH for every user)
DEBIAN_NGINX = Path("/usr/sbin/nginx")
#: what the tests run nginx with (the file itself has no ``daemon``: the docker image passes it too)
GLOBAL_DIRECTIVES = "daemon off; master_process on;"

_UPSTREAM = re.compile(r"^\s*upstream\s+\S+\s*\{(?P<body>[^}]*)\}", re.MULTILINE)
_SERVER = re.compile(r"^(?P<indent>\s*)server\s+(?P<address>[^\s;]+)(?P<rest>[^;]*);", re.MULTILINE)
_LISTEN = re.compile(r"^(?P<indent>\s*)listen\s+(?P<address>[^\s;]+)(?P<rest>[^;]*);", re.MULTILINE)
#: the directives that name a file or directory nginx writes
_RUNTIME = re.compile(
    r"^(?P<indent>\s*)(?P<directive>pid|error_log|access_log|\w+_temp_path)\s+(?P<path>[^\s;]+)(?P<rest>[^;]*);",
    re.MULTILINE,
)


def nginx_binary() -> str:
    """The path of ``nginx``: on PATH, else Debian's ``/usr/sbin/nginx``."""
    found = shutil.which("nginx")
    if found:
        return found
    if DEBIAN_NGINX.exists():
        return str(DEBIAN_NGINX)
    raise RuntimeError(
        "nginx is not installed: apt-get install nginx (Debian), or put it on PATH; "
        "the tests of deploy/nginx.conf do not skip"
    )


def free_port() -> int:
    """A TCP port free on 127.0.0.1 just now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _split_address(address: str) -> tuple[str, int]:
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"not HOST:PORT: {address!r}")
    return host, int(port)


def _upstream_body(conf: str) -> re.Match[str]:
    blocks = list(_UPSTREAM.finditer(_strip_comments(conf)))
    if len(blocks) != 1:
        raise ValueError(f"expected one upstream block in the nginx config, found {len(blocks)}")
    return blocks[0]


def _strip_comments(conf: str) -> str:
    """``conf`` with every comment blanked out (same length, so offsets still hold)."""
    return re.sub(r"#[^\n]*", lambda m: " " * len(m.group(0)), conf)


def upstream_servers(conf: str) -> list[tuple[str, int]]:
    """The (host, port) of each server of the config's one upstream block, in order."""
    body = _upstream_body(conf).group("body")
    return [_split_address(m.group("address")) for m in _SERVER.finditer(body)]


def listen_ports(conf: str) -> list[int]:
    """The port of each ``listen`` directive of the config."""
    ports = []
    for m in _LISTEN.finditer(_strip_comments(conf)):
        address = m.group("address")
        ports.append(_split_address(address)[1] if ":" in address else int(address))
    return ports


def render_nginx_conf(
    upstreams: list[tuple[str, int]], listen_port: int, workdir: Path, source: Path = NGINX_CONF
) -> Path:
    """``source`` (deploy/nginx.conf) for loopback: its upstream servers at ``upstreams`` (as many
    as the file has, in order), listening on 127.0.0.1:``listen_port``, its pid, logs and temp dirs
    in ``workdir``; when run as root its workers stay root (a worker as ``nobody`` could not enter
    a private temp dir). Written to ``workdir/nginx.conf``; its path. Anything unexpected in the
    file (no or several upstream blocks or listens, a runtime path not tagged ``# RUNTIME``) is an
    error: the file changed and this must follow."""
    text = source.read_text()
    bare = _strip_comments(text)
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)

    # the upstream servers, in order (offsets from the comment-free copy hold in the original)
    block = _upstream_body(text)
    servers = list(_SERVER.finditer(block.group("body")))
    if len(servers) != len(upstreams):
        raise ValueError(f"{source} has {len(servers)} upstream servers, {len(upstreams)} given")
    edits: list[tuple[int, int, str]] = []
    base = block.start("body")
    for m, (host, port) in zip(servers, upstreams, strict=True):
        edits.append((base + m.start("address"), base + m.end("address"), f"{host}:{port}"))

    listens = list(_LISTEN.finditer(bare))
    if len(listens) != 1:
        raise ValueError(f"expected one listen directive in {source}, found {len(listens)}")
    edits.append((listens[0].start("address"), listens[0].end("address"), f"127.0.0.1:{listen_port}"))

    lines_tagged = {i for i, line in enumerate(text.splitlines()) if line.rstrip().endswith("# RUNTIME")}
    lines_rewritten = set()
    for m in _RUNTIME.finditer(bare):
        directive = m.group("directive")
        target = {"pid": "nginx.pid", "error_log": "error.log", "access_log": "access.log"}.get(directive, directive)
        path = workdir / target
        if directive.endswith("_temp_path"):
            path.mkdir(exist_ok=True)
        edits.append((m.start("path"), m.end("path"), str(path)))
        lines_rewritten.add(text.count("\n", 0, m.start("path")))
    if lines_rewritten != lines_tagged:
        raise ValueError(
            f"{source}: the runtime paths (lines {sorted(n + 1 for n in lines_rewritten)}) and the lines "
            f"tagged '# RUNTIME' ({sorted(n + 1 for n in lines_tagged)}) differ"
        )

    for start, end, replacement in sorted(edits, reverse=True):
        text = text[:start] + replacement + text[end:]
    if os.geteuid() == 0:
        text = (
            "user root;  # rendered for loopback: the workers stay root (they write into a private temp dir)\n" + text
        )
    out = workdir / "nginx.conf"
    out.write_text(text)
    return out


def nginx_command(conf_path: Path, *args: str) -> list[str]:
    """The nginx command line on ``conf_path`` (its dir as the prefix and the startup error log)."""
    conf_path = Path(conf_path).resolve()
    workdir = conf_path.parent
    return [
        nginx_binary(),
        "-c",
        str(conf_path),
        "-p",
        f"{workdir}/",
        "-e",
        str(workdir / "error.log"),
        "-g",
        GLOBAL_DIRECTIVES,
        *args,
    ]


def check_nginx_conf(conf_path: Path) -> subprocess.CompletedProcess[str]:
    """``nginx -t`` on ``conf_path`` (its output is on stderr)."""
    return subprocess.run(nginx_command(conf_path, "-t"), capture_output=True, text=True, timeout=60)


def _error_log(conf_path: Path) -> str:
    workdir = Path(conf_path).resolve().parent
    parts = [p.read_text(errors="replace") for p in (workdir / "nginx.out", workdir / "error.log") if p.exists()]
    return "\n".join(parts)[-4000:]


def start_nginx(conf_path: Path, timeout_s: float = 30.0) -> subprocess.Popen[bytes]:
    """nginx in the foreground on ``conf_path`` (as :func:`render_nginx_conf` wrote it), in its own
    session (its workers with it); returns once it accepts connections on its listen port. Its
    output goes to ``nginx.out`` next to the config. Stop it with :func:`stop_nginx`."""
    conf_path = Path(conf_path).resolve()
    ports = listen_ports(conf_path.read_text())
    with open(conf_path.parent / "nginx.out", "wb") as out:
        proc = subprocess.Popen(
            nginx_command(conf_path),
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"nginx exited with {proc.returncode}:\n{_error_log(conf_path)}")
        try:
            with socket.create_connection(("127.0.0.1", ports[0]), timeout=1):
                return proc
        except OSError:
            pass
        if time.monotonic() >= deadline:
            stop_nginx(proc)
            raise RuntimeError(
                f"nginx did not listen on 127.0.0.1:{ports[0]} within {timeout_s} s:\n{_error_log(conf_path)}"
            )
        time.sleep(0.05)


def stop_nginx(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    """End the nginx that :func:`start_nginx` started: SIGTERM to its master (by its pid; the master
    ends its workers), else SIGKILL to the process group that master leads."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
            return
        except subprocess.TimeoutExpired:
            pass
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout_s)


#: the name other tests may expect
stop = stop_nginx


@contextlib.contextmanager
def nginx_in_front(upstreams: list[tuple[str, int]], workdir: Path) -> Iterator[int]:
    """nginx on deploy/nginx.conf in front of ``upstreams`` (loopback), on a free port: yields the
    port, stops nginx afterwards."""
    port = free_port()
    proc = start_nginx(render_nginx_conf(upstreams, port, workdir))
    try:
        yield port
    finally:
        stop_nginx(proc)
