"""A Signal K server's WebSocket stream, authenticated, reconnected with backoff.

:class:`SignalKAuth` holds what the gateway authenticates with: a token (a device token, or any
JWT the server issued), or a user and password, logged in at ``POST /signalk/v1/auth/login`` (the
token it answers is used until a minute before it expires, or until the server refuses it, then
the gateway logs in again). :class:`SignalKStream` connects to ``/signalk/v1/stream?subscribe=none``
with ``Authorization: Bearer <token>``, reads the hello (whose ``self`` names the own vessel),
sends the subscriptions, and yields each delta; on a closed or failed connection it connects again
after a backoff (0.5 s doubling to 30 s, reset once a connection is up), until stopped. A server
that refuses the credentials (401/403 on the handshake, or on the login) is a
:class:`SignalKAuthError`: the gateway stops with it rather than retrying forever.

``wss://`` verifies the server against the system's CAs, or ``ca_file``; ``insecure`` skips
verification (an explicit choice on the command line). Only the server named is contacted: no
proxy is used.
"""

from __future__ import annotations

import base64
import json
import ssl
import threading
import time
import urllib.parse
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from clients.constants import REQUEST_TIMEOUT_S, SOURCE_TICK_S

#: the backoff between reconnects [s]: from the first, doubling, to the last
BACKOFF_S = (0.5, 30.0)
#: a logged-in token is renewed this long [s] before it expires
RENEW_BEFORE_S = 60.0


class SignalKAuthError(Exception):
    """The server refused the credentials (or the login): the message says which and why."""


@dataclass
class SignalKAuth:
    """A ``token``, or a ``user`` and ``password`` to log in with (both None: no security)."""

    token: str | None = None
    user: str | None = None
    password: str | None = None

    def __post_init__(self) -> None:
        if self.token and self.user:
            raise ValueError("give a token or a user and password, not both")
        if bool(self.user) != (self.password is not None):
            raise ValueError("a user needs a password (and a password a user)")
        self._expires: float | None = _expiry(self.token) if self.token else None

    @property
    def can_login(self) -> bool:
        """Whether a refused or expiring token can be renewed (a user and password)."""
        return bool(self.user)

    def current(self, http_base: str, ssl_context: ssl.SSLContext | None) -> str | None:
        """The token to send now: logged in (again) when there is none, or it expires within a minute."""
        if self.can_login and (
            self.token is None or (self._expires is not None and self._expires - time.time() < RENEW_BEFORE_S)
        ):
            self.login(http_base, ssl_context)
        return self.token

    def refused(self) -> None:
        """The server refused the token: a logged-in one is dropped (the next :meth:`current` logs
        in again); a given one cannot be renewed: :class:`SignalKAuthError`."""
        if not self.can_login:
            raise SignalKAuthError("the server refused the token (expired, revoked or without permission)")
        self.token = None

    def login(self, http_base: str, ssl_context: ssl.SSLContext | None) -> None:
        """``POST /signalk/v1/auth/login``: the token, or :class:`SignalKAuthError` naming the reason."""
        import httpx

        url = f"{http_base}/signalk/v1/auth/login"
        try:
            r = httpx.post(
                url,
                json={"username": self.user, "password": self.password},
                timeout=REQUEST_TIMEOUT_S,
                verify=ssl_context if ssl_context is not None else True,
                trust_env=False,
            )
        except httpx.HTTPError as exc:
            raise ConnectionError(f"{url}: {exc}") from exc
        if r.status_code in (401, 403):
            raise SignalKAuthError(f"the login of user {self.user!r} was refused: {r.status_code} {r.text[:200]}")
        if r.status_code >= 400:
            raise ConnectionError(f"{url}: {r.status_code} {r.text[:200]}")
        token = r.json().get("token") if r.headers.get("content-type", "").startswith("application/json") else None
        if not isinstance(token, str) or not token:
            raise SignalKAuthError(f"the login of user {self.user!r} answered no token: {r.text[:200]}")
        self.token, self._expires = token, _expiry(token)


def _expiry(token: str) -> float | None:
    """The ``exp`` claim [unix s] of a JWT (None: not a JWT, or none)."""
    parts = token.split(".")
    if len(parts) != 3:
        return None
    try:
        claims = json.loads(base64.urlsafe_b64decode(parts[1] + "=" * (-len(parts[1]) % 4)))
    except ValueError:
        return None
    exp = claims.get("exp") if isinstance(claims, dict) else None
    return float(exp) if isinstance(exp, int | float) else None


def ssl_context_for(url: str, ca_file: str | None = None, insecure: bool = False) -> ssl.SSLContext | None:
    """The TLS context of a ``wss://`` (or ``https://``) URL: verified against ``ca_file`` or the
    system's CAs, or not at all with ``insecure``; None for ``ws://``."""
    if not url.startswith(("wss://", "https://")):
        if ca_file or insecure:
            raise ValueError("--ca-file and --insecure are for wss:// URLs")
        return None
    if insecure:
        context = ssl.create_default_context()
        context.check_hostname = False
        context.verify_mode = ssl.CERT_NONE
        return context
    return ssl.create_default_context(cafile=ca_file)


def urls_of(url: str) -> tuple[str, str]:
    """(the stream's URL, the HTTP base) of a server URL ``ws[s]://HOST:PORT`` (a path, if given,
    is the stream's); anything else is a ValueError."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("ws", "wss") or not parts.hostname:
        raise ValueError(f"--url {url!r}: give ws://HOST:PORT or wss://HOST:PORT")
    path = parts.path.rstrip("/") or "/signalk/v1/stream"
    stream = urllib.parse.urlunsplit((parts.scheme, parts.netloc, path, "subscribe=none", ""))
    http = urllib.parse.urlunsplit(("https" if parts.scheme == "wss" else "http", parts.netloc, "", "", ""))
    return stream, http


class SignalKStream:
    """The deltas of a Signal K server (module docstring). ``subscriptions``: the messages sent
    after each hello; ``on_hello(hello)``: receives each hello (the gateway learns the own vessel's
    context from it); ``log``: a line per connection event. ``stats`` counts ``connects``,
    ``disconnects``, ``connect_failures`` and ``not_json`` messages."""

    def __init__(
        self,
        url: str,
        auth: SignalKAuth,
        subscriptions: Sequence[dict[str, Any]],
        on_hello: Callable[[dict[str, Any]], None] = lambda hello: None,
        ssl_context: ssl.SSLContext | None = None,
        log: Callable[[str], None] = print,
        tick_s: float = SOURCE_TICK_S,
    ) -> None:
        self.stream_url, self.http_base = urls_of(url)
        self.auth, self.subscriptions, self.on_hello = auth, list(subscriptions), on_hello
        self.ssl_context, self.log, self.tick_s = ssl_context, log, tick_s
        self.stats: Counter[str] = Counter()

    def connect(self) -> Any:
        """An open connection, its hello read and passed on (not subscribed): the websockets
        client's errors, or :class:`SignalKAuthError` for a refused token that cannot be renewed."""
        from websockets.exceptions import InvalidStatus
        from websockets.sync.client import connect

        token = self.auth.current(self.http_base, self.ssl_context)
        headers = {"Authorization": f"Bearer {token}"} if token else None
        try:
            ws = connect(
                self.stream_url,
                ssl=self.ssl_context,
                additional_headers=headers,
                proxy=None,
                open_timeout=REQUEST_TIMEOUT_S,
                max_size=None,
                legacy=True,
            )
        except InvalidStatus as exc:
            if exc.response.status_code in (401, 403):
                self.auth.refused()  # (a given token: SignalKAuthError)
                status = exc.response.status_code
                raise ConnectionError(f"the server refused the token ({status}): logging in again") from exc
            raise
        hello = json.loads(ws.recv(timeout=REQUEST_TIMEOUT_S))
        self.on_hello(hello if isinstance(hello, dict) else {})
        return ws

    def deltas(self, stop: threading.Event) -> Iterator[dict[str, Any] | None]:
        """Each delta (parsed JSON) as it comes, None on each ``tick_s`` without one (the gateway's
        clock), over every reconnect, until ``stop`` is set."""
        from websockets.exceptions import ConnectionClosed, InvalidHandshake

        delay = BACKOFF_S[0]
        while not stop.is_set():
            try:
                ws = self.connect()
            except (OSError, InvalidHandshake, ConnectionClosed, TimeoutError, ValueError) as exc:
                self.stats["connect_failures"] += 1
                self.log(f"signalk: cannot connect to {self.stream_url}: {exc}; again in {delay:g} s")
                yield None
                stop.wait(delay)
                delay = min(2.0 * delay, BACKOFF_S[1])
                continue
            self.stats["connects"] += 1
            try:
                for message in self.subscriptions:
                    ws.send(json.dumps(message))
                delay = BACKOFF_S[0]
                while not stop.is_set():
                    try:
                        raw = ws.recv(timeout=self.tick_s)
                    except TimeoutError:
                        yield None
                        continue
                    try:
                        delta = json.loads(raw)
                    except ValueError:
                        self.stats["not_json"] += 1
                        continue
                    yield delta if isinstance(delta, dict) else None
            except (ConnectionClosed, OSError) as exc:
                self.stats["disconnects"] += 1
                self.log(f"signalk: the connection closed ({exc}); connecting again in {delay:g} s")
                stop.wait(delay)
            finally:
                ws.close()
