"""The deployment's wiring: docker-compose.yml (postgres, two API replicas, nginx, the gateway
simulator) read as data, and deploy/nginx.conf checked by a real nginx (``nginx -t``, then nginx
in front of two loopback HTTP servers). No docker: no engine runs here."""

from __future__ import annotations

import http.client
import json
import re
import socket
import threading
import time
from collections.abc import Iterator, Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
import yaml
from sqlalchemy.engine import make_url

from tests.topology import (
    COMPOSE_FILE,
    NGINX_CONF,
    REPO,
    check_nginx_conf,
    free_port,
    listen_ports,
    nginx_in_front,
    render_nginx_conf,
    upstream_servers,
)

SERVICES = {"postgres", "ray-head", "ray-worker", "api-1", "api-2", "nginx", "gateway"}
REPLICAS = ("api-1", "api-2")

# ${VAR}, ${VAR:-default}, ${VAR-default}, ${VAR:?error}, ${VAR?error}, $VAR and $$ (a literal $)
_VARIABLE = re.compile(
    r"\$(?:(?P<escaped>\$)|\{(?P<braced>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:?[-?])(?P<arg>[^}]*))?\}"
    r"|(?P<bare>[A-Za-z_][A-Za-z0-9_]*))"
)


def interpolate(value: str, env: Mapping[str, str]) -> str:
    """``value`` as docker compose interpolates it with the environment ``env``."""

    def one(m: re.Match[str]) -> str:
        if m.group("escaped"):
            return "$"
        name = m.group("braced") or m.group("bare")
        op, arg = m.group("op"), m.group("arg")
        present = name in env and (env[name] != "" or op not in (":-", ":?"))
        if present:
            return env[name]
        if op in (":-", "-"):
            return str(arg)
        if op in (":?", "?"):
            raise ValueError(f"{name} must be set: {arg}")
        return ""

    return _VARIABLE.sub(one, value)


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load(COMPOSE_FILE.read_text())
    assert isinstance(data, dict)
    return data


@pytest.fixture(scope="module")
def services(compose: dict[str, Any]) -> dict[str, dict[str, Any]]:
    services = compose["services"]
    assert isinstance(services, dict)
    return services


@pytest.fixture(scope="module")
def nginx_conf() -> str:
    return NGINX_CONF.read_text()


def option(command: list[str], name: str) -> str:
    """The value after ``name`` in an exec-form command."""
    assert name in command, f"{name} not in {command}"
    return command[command.index(name) + 1]


def environment(service: dict[str, Any]) -> dict[str, str]:
    env = service.get("environment", {})
    assert isinstance(env, dict), "environment as a mapping"
    return {str(k): str(v) for k, v in env.items()}


def serve_port(service: dict[str, Any]) -> int:
    command = service["command"]
    assert command[:2] == ["asv-twin", "serve"], command
    assert option(command, "--host") == "0.0.0.0"
    return int(option(command, "--port"))


# environments to interpolate with: none (the defaults) and one that sets everything
ENVS: list[dict[str, str]] = [
    {},
    {"POSTGRES_USER": "u1", "POSTGRES_PASSWORD": "p2", "POSTGRES_DB": "d3", "ASV_TWIN_ADMIN_TOKEN": "t4"},
]


def test_interpolate() -> None:
    env = {"A": "a", "E": ""}
    assert interpolate("${A:-x}${B:-y}${E:-z}${E-w}$A$${A}", env) == "ayza${A}"  # ${E-w}: E is set (empty)
    with pytest.raises(ValueError, match="B must be set"):
        interpolate("${B:?set it}", env)


def test_the_seven_services(services: dict[str, dict[str, Any]]) -> None:
    assert set(services) == SERVICES


def test_postgres(compose: dict[str, Any], services: dict[str, dict[str, Any]]) -> None:
    pg = services["postgres"]
    assert pg["image"] == "postgres:15"
    env = environment(pg)
    for name in ("POSTGRES_USER", "POSTGRES_PASSWORD", "POSTGRES_DB"):
        # from the environment, with a default
        assert re.fullmatch(rf"\$\{{{name}:-[^}}]+\}}", env[name]), env[name]
    volume, _, target = pg["volumes"][0].partition(":")
    assert target == "/var/lib/postgresql/data"
    assert volume in compose["volumes"], "a named volume for the data"
    test = pg["healthcheck"]["test"]
    assert test[0] == "CMD-SHELL" and "pg_isready" in test[1]
    assert "ports" not in pg


def test_replicas_share_one_database_on_postgres(services: dict[str, dict[str, Any]]) -> None:
    urls = {environment(services[r])["ASV_TWIN_DATABASE_URL"] for r in REPLICAS}
    assert len(urls) == 1, urls
    (raw,) = urls
    pg = environment(services["postgres"])
    for env in ENVS:
        url = make_url(interpolate(raw, env))
        assert url.drivername == "postgresql+psycopg"
        assert url.host == "postgres"
        assert url.port in (None, 5432)
        assert url.username == interpolate(pg["POSTGRES_USER"], env)
        assert url.password == interpolate(pg["POSTGRES_PASSWORD"], env)
        assert url.database == interpolate(pg["POSTGRES_DB"], env)


def test_replicas(services: dict[str, dict[str, Any]]) -> None:
    ids = [environment(services[r])["ASV_TWIN_REPLICA_ID"] for r in REPLICAS]
    assert len(set(ids)) == len(ids), ids
    tokens = {environment(services[s])["ASV_TWIN_ADMIN_TOKEN"] for s in (*REPLICAS, "gateway")}
    assert len(tokens) == 1, "the replicas and the gateway share one admin token"
    for name in REPLICAS:
        replica = services[name]
        assert replica["image"] == "asv-twin:latest"
        assert replica["depends_on"] == {
            "postgres": {"condition": "service_healthy"},
            "ray-head": {"condition": "service_healthy"},
        }
        port = serve_port(replica)
        test = " ".join(replica["healthcheck"]["test"])
        assert f"http://127.0.0.1:{port}/healthz" in test
    # each replica writes its own data dir (Rerun recordings, scratch): not a shared volume
    mounts = [services[r]["volumes"][0].partition(":")[0] for r in REPLICAS]
    assert len(set(mounts)) == len(mounts), mounts


def test_the_replicas_share_one_ray_cluster(services: dict[str, dict[str, Any]]) -> None:
    head = services["ray-head"]
    assert head["command"][:4] == ["ray", "start", "--head", "--block"]
    port = int(option(head["command"], "--port"))
    for r in REPLICAS:
        env = environment(services[r])
        assert env["ASV_TWIN_EXECUTOR"] == "ray" and env["ASV_TWIN_RAY_ADDRESS"] == f"ray-head:{port}"
    worker = services["ray-worker"]
    assert worker["command"][:2] == ["ray", "start"] and "--head" not in worker["command"]
    assert option(worker["command"], "--address") == f"ray-head:{port}"
    assert worker["depends_on"] == {"ray-head": {"condition": "service_healthy"}}
    for node in (head, worker):
        assert node["image"] == "asv-twin:latest" and "--block" in node["command"]
    assert f"127.0.0.1:{port}" in " ".join(head["healthcheck"]["test"])


def test_one_ray_token_from_the_user_and_none_without_it(services: dict[str, dict[str, Any]]) -> None:
    """Ray's head refuses to start without a token: the head, the worker and both replicas get
    the one the user sets (RAY_AUTH_TOKEN), and compose refuses to start without it, saying so."""
    members = ("ray-head", "ray-worker", *REPLICAS)
    raw = {environment(services[s])["RAY_AUTH_TOKEN"] for s in members}
    assert len(raw) == 1, raw
    (value,) = raw
    assert {interpolate(value, {"RAY_AUTH_TOKEN": "t5"})} == {"t5"}
    for unset in ({}, {"RAY_AUTH_TOKEN": ""}):
        with pytest.raises(ValueError, match="RAY_AUTH_TOKEN must be set: set RAY_AUTH_TOKEN to the Ray cluster token"):
            interpolate(value, unset)
    for name, service in services.items():  # (no secret committed: every token comes from a variable)
        for key, v in environment(service).items():
            if "TOKEN" in key or "PASSWORD" in key:
                assert v.startswith("${"), (name, key, v)


def test_only_nginx_publishes_and_only_on_loopback(services: dict[str, dict[str, Any]]) -> None:
    published = {name: s["ports"] for name, s in services.items() if "ports" in s}
    assert list(published) == ["nginx"]
    for entry in published["nginx"]:
        assert isinstance(entry, str) and entry.startswith("127.0.0.1:"), entry
    assert not any("network_mode" in s for s in services.values())


def test_nginx(services: dict[str, dict[str, Any]], nginx_conf: str) -> None:
    nginx = services["nginx"]
    assert nginx["image"] == "nginx:1.27"
    (mount,) = nginx["volumes"]
    source, target, mode = mount.split(":")
    assert (REPO / source).resolve() == NGINX_CONF.resolve()
    assert target == "/etc/nginx/nginx.conf" and mode == "ro"
    assert nginx["depends_on"] == {r: {"condition": "service_healthy"} for r in REPLICAS}

    # the upstream names exactly the replicas, at the port each serves on; nowhere else
    assert upstream_servers(nginx_conf) == [(r, serve_port(services[r])) for r in REPLICAS]
    for r in REPLICAS:
        assert nginx_conf.count(r) == 1, f"{r} named outside the upstream block"

    (listen,) = listen_ports(nginx_conf)
    (published,) = nginx["ports"]
    assert published == f"127.0.0.1:{listen}:{listen}"


def test_gateway(services: dict[str, dict[str, Any]], nginx_conf: str) -> None:
    gateway = services["gateway"]
    assert gateway["command"][:2] == ["asv-twin", "gateway-sim"]
    (listen,) = listen_ports(nginx_conf)
    assert option(gateway["command"], "--url") == f"http://nginx:{listen}"
    assert set(gateway["depends_on"]) == {"nginx"}


def test_nginx_conf_syntax(tmp_path: Path) -> None:
    conf = render_nginx_conf([("127.0.0.1", free_port()), ("127.0.0.1", free_port())], free_port(), tmp_path)
    text = conf.read_text()
    for docker_only in (*REPLICAS, "/var/cache/nginx", "/run/nginx.pid", "/dev/stdout", "stderr"):
        assert docker_only not in text, docker_only
    result = check_nginx_conf(conf)
    assert result.returncode == 0, result.stderr
    assert "syntax is ok" in result.stderr and "test is successful" in result.stderr


# -- nginx in front of two loopback servers ----------------------------------------------------


class _Echo(BaseHTTPRequestHandler):
    """Answers every request with its server's name and the headers it got (JSON)."""

    def _answer(self) -> None:
        length = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(length) if length else b""
        payload = {
            "name": self.server.name,  # type: ignore[attr-defined]
            "path": self.path,
            "body_bytes": len(body),
            "headers": {k.lower(): v for k, v in self.headers.items()},
        }
        data = json.dumps(payload).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    do_GET = _answer
    do_POST = _answer

    def log_message(self, format: str, *args: Any) -> None:
        pass


class _Backend:
    """One :class:`_Echo` server on a free loopback port, on a thread."""

    def __init__(self, name: str) -> None:
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), _Echo)
        self.server.daemon_threads = True
        self.server.name = name  # type: ignore[attr-defined]
        self.port = int(self.server.server_address[1])
        self.thread = threading.Thread(target=self.server.serve_forever, name=f"backend-{name}", daemon=True)
        self.thread.start()
        self.running = True

    def stop(self) -> None:
        if self.running:
            self.running = False
            self.server.shutdown()
            self.server.server_close()
            self.thread.join(10)


@pytest.fixture
def balanced(tmp_path: Path) -> Iterator[tuple[int, list[_Backend]]]:
    backends = [_Backend("one"), _Backend("two")]
    try:
        with nginx_in_front([("127.0.0.1", b.port) for b in backends], tmp_path) as port:
            yield port, backends
    finally:
        for b in backends:
            b.stop()


def _request(port: int, method: str = "GET", path: str = "/healthz", body: bytes | None = None) -> tuple[int, Any]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.request(method, path, body=body, headers={"X-Forwarded-For": "203.0.113.9"})
        response = conn.getresponse()
        data = response.read()
        return response.status, json.loads(data) if response.status == 200 else data
    finally:
        conn.close()


def test_nginx_balances_over_both_and_fails_over(balanced: tuple[int, list[_Backend]]) -> None:
    port, backends = balanced
    answers = [_request(port) for _ in range(8)]
    assert {status for status, _ in answers} == {200}
    assert {a["name"] for _, a in answers} == {"one", "two"}
    headers = answers[0][1]["headers"]
    # nginx is the edge: a client's own X-Forwarded-For is replaced by its address
    assert headers["x-forwarded-for"] == "127.0.0.1" and headers["x-real-ip"] == "127.0.0.1"
    assert headers["host"] == f"127.0.0.1:{port}"
    assert "upgrade" not in headers and "connection" not in headers

    # a body of up to 8 MiB passes; a larger one nginx refuses
    status, answer = _request(port, "POST", "/v1/vessels/v/telemetry", b"x" * (7 * 1024 * 1024))
    assert status == 200 and answer["body_bytes"] == 7 * 1024 * 1024
    status, _ = _request(port, "POST", "/v1/vessels/v/telemetry", b"x" * (9 * 1024 * 1024))
    assert status == 413

    # one replica gone: every request still answered, by the other
    backends[1].stop()
    answers = [_request(port) for _ in range(6)]
    assert [(s, a["name"]) for s, a in answers] == [(200, "one")] * 6


def test_nginx_logs_no_query_string_and_no_authorization(balanced: tuple[int, list[_Backend]], tmp_path: Path) -> None:
    port, _ = balanced
    secret = "gw_" + "S3cr3t" * 8
    for path, headers in (
        (f"/v1/vessels/v-1/stream?token={secret}", {"Authorization": f"Bearer {secret}"}),
        ("/v1/vessels/v-1/twin", {"Referer": f"http://x/?token={secret}"}),
    ):
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        try:
            conn.request("GET", path, headers=headers)
            response = conn.getresponse()
            response.read()
            assert response.status == 200
        finally:
            conn.close()
    log = wait_for_lines(tmp_path / "access.log", 2)
    assert '"GET /v1/vessels/v-1/stream HTTP/1.1" 200' in log and '"GET /v1/vessels/v-1/twin HTTP/1.1" 200' in log
    assert secret not in log and "token" not in log


def wait_for_lines(path: Path, n: int, timeout_s: float = 30.0) -> str:
    """The file's text once it has ``n`` lines (nginx writes its access log line by line)."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = path.read_text() if path.exists() else ""
        if text.count("\n") >= n or time.monotonic() > deadline:
            return text
        time.sleep(0.05)


def test_nginx_passes_the_websocket_upgrade(balanced: tuple[int, list[_Backend]]) -> None:
    port, _ = balanced
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(
            b"GET /v1/vessels/v-1/stream HTTP/1.1\r\nHost: twin\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
        )
        response = http.client.HTTPResponse(s)
        response.begin()
        assert response.status == 200
        headers = json.loads(response.read())["headers"]
    assert headers["upgrade"] == "websocket"
    assert headers["connection"].lower() == "upgrade"
    assert headers["sec-websocket-key"] == "dGhlIHNhbXBsZSBub25jZQ=="
