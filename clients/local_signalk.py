"""A throwaway signalk-server (the tests, the benchmarks): ``signalk-server@2.23.0`` from npm, on a
free loopback port, with its own config directory, security on, and nothing sent anywhere else.

Where it is installed: ``ASV_TWIN_SIGNALK_DIR``, else ``~/.cache/asv-twin/signalk-server-2.23.0``
(``npm install --prefix DIR signalk-server@2.23.0``; ``.ci/run`` does it when missing). A missing
server is an error, never a skip.

How it is kept on loopback and quiet: the server listens on every interface by itself, so this
binds 127.0.0.1:PORT and hands the socket over as systemd's socket activation does (fd 3,
``LISTEN_FDS=1``); its npm version check is off (``SIGNALK_DISABLE_SERVER_UPDATES``), and so are
mDNS, the chart-plotter multicast advert (``mfd_webapp``), the app store and the TCP listeners.
Security: the token strategy with a fixed secret (tokens survive a restart), users with bcrypt
hashes (the server's own bcryptjs), no read access without a token. The own vessel's MMSI is
fixed (``baseDeltas.json``) so that its context stays across restarts. The bundled
resources-provider plugin is linked into the config directory (the npm layout hides it), for the
routes API.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from clients.settings import SIGNALK_DIR_ENV, ClientSettings

#: the version the project tests against (newer versions' dependencies are not all reachable)
SIGNALK_VERSION = "2.23.0"
DEFAULT_SIGNALK_DIR = Path.home() / ".cache" / "asv-twin" / f"signalk-server-{SIGNALK_VERSION}"
#: the own vessel's MMSI on the test server
OWN_MMSI = "230099999"

#: binds 127.0.0.1:PORT, puts the socket on fd 3 and becomes the server (argv: PORT, BIN, args...)
_LAUNCHER = """
import os, socket, sys
port, argv = int(sys.argv[1]), sys.argv[2:]
s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("127.0.0.1", port))
s.listen(511)
if s.fileno() != 3:
    os.dup2(s.fileno(), 3)
os.set_inheritable(3, True)
os.environ["LISTEN_FDS"] = "1"
os.execv(argv[0], argv)
"""


def install_dir() -> Path:
    """The signalk-server install (its ``node_modules``), or RuntimeError saying how to install it."""
    root = ClientSettings.from_environment().signalk_dir or DEFAULT_SIGNALK_DIR
    if not (root / "node_modules" / ".bin" / "signalk-server").exists():
        raise RuntimeError(
            f"signalk-server {SIGNALK_VERSION} is not installed in {root}: npm install --prefix {root} "
            f"signalk-server@{SIGNALK_VERSION} (or set {SIGNALK_DIR_ENV}); the tests that need it do not skip"
        )
    return root


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bcrypt_hash(root: Path, password: str) -> str:
    """A bcrypt hash of ``password`` by the server's own bcryptjs (node)."""
    script = "process.stdout.write(require(process.argv[1]).hashSync(process.argv[2], 10))"
    out = subprocess.run(
        ["node", "-e", script, str(root / "node_modules" / "bcryptjs"), password],
        check=True,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return out.stdout.strip()


class SignalKServer:
    """One server in a temp config dir on a free loopback port (module docstring). ``users``:
    name -> (password, type: ``readonly``, ``readwrite`` or ``admin``); ``providers``: its
    settings' ``pipedProviders``; ``sample_n2k``: play the package's ``samples/aava-n2k.data`` (10
    minutes of a motor vessel's NMEA 2000 bus, looped, its 2014 timestamps)."""

    def __init__(
        self,
        users: dict[str, tuple[str, str]],
        providers: list[dict[str, Any]] | None = None,
        sample_n2k: bool = False,
    ) -> None:
        self.root = install_dir()
        self.config = Path(tempfile.mkdtemp(prefix="asv-signalk-"))
        self.port = _free_port()
        self.users, self.providers, self.sample_n2k = users, providers or [], sample_n2k
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = self.config / "server.log"

    @property
    def url(self) -> str:
        """The WebSocket URL a gateway takes (``ws://127.0.0.1:PORT``)."""
        return f"ws://127.0.0.1:{self.port}"

    @property
    def http(self) -> str:
        """Its HTTP base URL (REST, login)."""
        return f"http://127.0.0.1:{self.port}"

    def _configure(self) -> None:
        settings = {
            "mdns": False,
            "ssl": False,
            "accessLogging": False,
            "interfaces": {"mfd_webapp": False, "tcp": False, "nmea-tcp": False, "appstore": False},
            "security": {"strategy": "./tokensecurity"},
            "pipedProviders": self.providers,
        }
        security = {
            "allow_readonly": False,
            "expiration": "1d",
            "secretKey": secrets.token_hex(32),
            "users": [
                {"username": name, "type": kind, "password": bcrypt_hash(self.root, password)}
                for name, (password, kind) in self.users.items()
            ],
            "devices": [],
            "immutableConfig": False,
            "acls": [],
            "allowDeviceAccessRequests": False,
            "allowNewUserRegistration": False,
        }
        base = [
            {
                "context": "vessels.self",
                "updates": [{"values": [{"path": "", "value": {"name": "ASV Twin", "mmsi": OWN_MMSI}}]}],
            }
        ]
        (self.config / "settings.json").write_text(json.dumps(settings, indent=1))
        (self.config / "security.json").write_text(json.dumps(security, indent=1))
        (self.config / "security.json").chmod(0o600)
        (self.config / "baseDeltas.json").write_text(json.dumps(base))
        plugins = self.config / "node_modules" / "@signalk"
        plugins.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError):
            (plugins / "resources-provider").symlink_to(self.root / "node_modules" / "@signalk" / "resources-provider")

    def start(self, timeout_s: float = 120.0) -> SignalKServer:
        """Configure (first time) and start; returns once ``GET /signalk`` answers."""
        import httpx

        if not (self.config / "settings.json").exists():
            self._configure()
        binary = str(self.root / "node_modules" / ".bin" / "signalk-server")
        args = [binary, "-c", str(self.config), *(["--sample-n2k-data"] if self.sample_n2k else [])]
        env = {**os.environ, "SIGNALK_DISABLE_SERVER_UPDATES": "1", "PORT": str(self.port), "DO_NOT_TRACK": "1"}
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _LAUNCHER, str(self.port), *args],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"signalk-server exited ({self.proc.returncode}): {self.log_tail()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.http}/signalk", timeout=2.0, trust_env=False).status_code == 200:
                    return self
            if time.monotonic() > deadline:
                raise RuntimeError(f"signalk-server did not answer within {timeout_s} s: {self.log_tail()}")
            time.sleep(0.2)

    def stop(self) -> None:
        """SIGTERM the server (its process group), wait for it."""
        if self.proc is None or self.proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=20)

    def remove(self) -> None:
        """Stop it and remove its config directory."""
        self.stop()
        shutil.rmtree(self.config, ignore_errors=True)

    def log_tail(self, n: int = 3000) -> str:
        """The end of its log (for a failing test's message)."""
        return self.log_path.read_text(errors="replace")[-n:] if self.log_path.exists() else ""

    def token(self, user: str) -> str:
        """A token of ``user`` (``POST /signalk/v1/auth/login``)."""
        import httpx

        password = self.users[user][0]
        r = httpx.post(
            f"{self.http}/signalk/v1/auth/login", json={"username": user, "password": password}, trust_env=False
        )
        r.raise_for_status()
        return str(r.json()["token"])

    def get(self, path: str, user: str) -> Any:
        """``GET /signalk/v1/api/<path>`` as ``user`` (JSON; None for a path it does not have)."""
        import httpx

        r = httpx.get(
            f"{self.http}/signalk/v1/api/{path}",
            headers={"Authorization": f"Bearer {self.token(user)}"},
            trust_env=False,
        )
        return r.json() if r.status_code == 200 and "json" in r.headers.get("content-type", "") else None


class StreamRecorder:
    """A client of the server that records every value of the paths it subscribed to, in stream
    order, as (context, path, t [the update's timestamp, unix s], value, wall time of arrival,
    ``$source``), until :meth:`stop` (the tests' and benchmarks' view of what the server sent)."""

    def __init__(self, sk: SignalKServer, subscriptions: list[dict[str, Any]], user: str) -> None:
        from websockets.sync.client import connect

        from clients.signalk.mapping import unix_time

        self._unix_time = unix_time
        self.ws = connect(
            f"{sk.url}/signalk/v1/stream?subscribe=none",
            additional_headers={"Authorization": f"Bearer {sk.token(user)}"},
            proxy=None,
            legacy=True,
        )
        self.self_context = str(json.loads(self.ws.recv(timeout=30))["self"])
        for message in subscriptions:
            self.ws.send(json.dumps(message))
        self.values: list[tuple[str, str, float, Any, float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._stop.is_set():
            try:
                msg = json.loads(self.ws.recv(timeout=0.2))
            except TimeoutError:
                continue
            except (OSError, ConnectionClosed, ValueError):
                return
            if not isinstance(msg, dict):
                continue
            now = time.time()
            for update in msg.get("updates") or []:
                t = self._unix_time(update["timestamp"])
                for v in update.get("values") or []:
                    source = str(update.get("$source", ""))
                    self.values.append((str(msg.get("context")), v["path"], t, v["value"], now, source))

    def stop(self) -> list[tuple[str, str, float, Any, float, str]]:
        """Stop recording; what it recorded."""
        self._stop.set()
        self._thread.join(10)
        self.ws.close()
        return list(self.values)


def nmea_tcp_provider(provider_id: str, port: int) -> dict[str, Any]:
    """A provider that connects to an NMEA 0183 TCP server on 127.0.0.1:``port`` (ours, in a test)."""
    return {
        "id": provider_id,
        "enabled": True,
        "pipeElements": [
            {
                "type": "providers/simple",
                "options": {
                    "logging": False,
                    "type": "NMEA0183",
                    "subOptions": {"type": "tcp", "host": "127.0.0.1", "port": port, "validateChecksum": True},
                },
            }
        ],
    }


@contextlib.contextmanager
def server(
    users: dict[str, tuple[str, str]], providers: list[dict[str, Any]] | None = None, sample_n2k: bool = False
) -> Iterator[SignalKServer]:
    """A started server, stopped and removed afterwards."""
    sk = SignalKServer(users, providers, sample_n2k).start()
    try:
        yield sk
    finally:
        sk.remove()
