"""Where NMEA lines come from: a file, stdin, a TCP server or UDP datagrams (``open_source``).

Sources
    a file path (read to its end), ``-`` (stdin, to its end), ``tcp://HOST:PORT`` (a client of an
    NMEA server: lines are buffered across reads; when the connection drops it reconnects with
    exponential backoff, 0.5 s doubling up to 10 s, or with ``once`` it stops), ``udp://HOST:PORT``
    (binds and receives datagrams; each carries one or more lines, the end of a datagram ends a
    line). A line longer than 1024 characters without a newline is cut there (``partial``).

Every source yields :class:`Line` items, and None when nothing came for ``tick_s`` [s] of wall
time, so that the gateway posts on time and sees its ``stop`` event while the input is quiet.
"""

from __future__ import annotations

import os
import select
import socket
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Generator
from typing import NamedTuple
from urllib.parse import urlsplit

from clients.constants import SOURCE_TICK_S

#: a line longer than this without a newline is cut here (and refused as ``partial``)
MAX_LINE_CHARS = 1024
#: bytes read from a file or socket at once (a UDP datagram is at most 65535)
_READ_BYTES = 65536
_DATAGRAM_BYTES = 65535

#: what ``Source.lines`` yields: a line, or None when nothing came for ``tick_s``
LineStream = Generator["Line | None", None, None]


class Line(NamedTuple):
    """A line of text without its newline; ``terminated``: False where the input ended (or a line
    over MAX_LINE_CHARS was cut) before a newline."""

    text: str
    terminated: bool


class LineSplitter:
    """Bytes as they arrive (any chunks) -> whole lines; the rest is kept for the next chunk.

    Bytes that are not ASCII become U+FFFD (the parser refuses such lines by their checksum)."""

    def __init__(self) -> None:
        self._buf = b""

    def feed(self, data: bytes) -> list[Line]:
        """The lines that ``data`` completes (terminated), and the rest cut as an unterminated line
        once it is over MAX_LINE_CHARS."""
        self._buf += data
        *whole, self._buf = self._buf.split(b"\n")
        out = [Line(w.decode("ascii", "replace"), True) for w in whole]
        if len(self._buf) > MAX_LINE_CHARS:
            out.append(Line(self._buf.decode("ascii", "replace"), False))
            self._buf = b""
        return out

    def rest(self) -> Line | None:
        """What is left without a newline (cleared), or None."""
        rest, self._buf = self._buf, b""
        return Line(rest.decode("ascii", "replace"), False) if rest.strip() else None


class Source(ABC):
    """Lines from somewhere: ``lines(stop)`` yields :class:`Line` and, when nothing came for
    ``tick_s`` [s], None (so the caller can post on time and see ``stop``), until the input ends or
    ``stop`` is set. ``stats`` counts connections and datagrams."""

    def __init__(self, tick_s: float = SOURCE_TICK_S) -> None:
        self.tick_s = tick_s
        self.stats: Counter[str] = Counter()

    @abstractmethod
    def lines(self, stop: threading.Event) -> LineStream:
        """The lines until the input ends or ``stop`` is set (close the generator to let go early)."""


class FileSource(Source):
    """A file read to its end, or stdin (``path`` = ``-``) to its end. A file that cannot be opened
    raises OSError when ``lines`` starts."""

    def __init__(self, path: str, tick_s: float = SOURCE_TICK_S) -> None:
        super().__init__(tick_s)
        self.path = path

    def lines(self, stop: threading.Event) -> LineStream:
        """The file's lines; its last one unterminated if the file ends without a newline."""
        stream = sys.stdin.buffer if self.path == "-" else open(self.path, "rb")  # noqa: SIM115 - closed in the finally below
        splitter = LineSplitter()
        try:
            fd = stream.fileno()
            while not stop.is_set():
                if not select.select([fd], [], [], self.tick_s)[0]:
                    yield None
                    continue
                data = os.read(fd, _READ_BYTES)
                if not data:
                    break
                yield from splitter.feed(data)
            rest = splitter.rest()
            if rest is not None:
                yield rest
        finally:
            if stream is not sys.stdin.buffer:
                stream.close()


class TcpSource(Source):
    """A client of an NMEA server on ``host:port``. When the connection drops (or cannot be made)
    it reconnects with exponential backoff (``backoff_s`` [s] doubling up to ``max_backoff_s``; reset
    once data arrives); with ``once`` it stops at the end of the first connection instead (and a
    failed connect raises ConnectionError naming ``tcp://host:port``). ``connect_timeout_s`` [s]
    bounds each connect; ``log`` receives a line per connect, drop and failure."""

    def __init__(
        self,
        host: str,
        port: int,
        once: bool = False,
        tick_s: float = SOURCE_TICK_S,
        backoff_s: float = 0.5,
        max_backoff_s: float = 10.0,
        connect_timeout_s: float = 5.0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__(tick_s)
        self.host, self.port, self.once = host, port, once
        self.backoff_s, self.max_backoff_s, self.connect_timeout_s = backoff_s, max_backoff_s, connect_timeout_s
        self.log = log or (lambda _text: None)

    @property
    def url(self) -> str:
        """``tcp://host:port``, as the log lines and errors name the server."""
        return f"tcp://{self.host}:{self.port}"

    def lines(self, stop: threading.Event) -> LineStream:
        """The lines of each connection in turn (a connection's cut last line unterminated)."""
        delay = self.backoff_s
        while not stop.is_set():
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
            except OSError as exc:
                self.stats["connect_failures"] += 1
                if self.once:
                    raise ConnectionError(f"{self.url}: {exc}") from exc
                self.log(f"{self.url}: {exc}; trying again in {delay:g} s")
            else:
                self.stats["connects"] += 1
                self.log(f"connected to {self.url}")
                received = yield from self._connection(sock, stop)
                if received:
                    delay = self.backoff_s
                if self.once:
                    return
                self.log(f"{self.url}: the connection ended; reconnecting in {delay:g} s")
            yield from self._wait(delay, stop)
            delay = min(2.0 * delay, self.max_backoff_s)

    def _connection(self, sock: socket.socket, stop: threading.Event) -> Generator[Line | None, None, bool]:
        """The lines of one connection until it ends (or ``stop``); returns whether data came."""
        splitter = LineSplitter()
        received = False
        with sock:
            sock.settimeout(self.tick_s)
            while not stop.is_set():
                try:
                    data = sock.recv(_READ_BYTES)
                except TimeoutError:
                    yield None
                    continue
                except OSError:
                    data = b""
                if not data:
                    self.stats["disconnects"] += 1
                    break
                received = True
                yield from splitter.feed(data)
        rest = splitter.rest()
        if rest is not None:
            yield rest
        return received

    def _wait(self, delay_s: float, stop: threading.Event) -> LineStream:
        """None every ``tick_s`` for ``delay_s`` [s] (or until ``stop``): the backoff before a reconnect."""
        deadline = time.monotonic() + delay_s
        while not stop.is_set() and time.monotonic() < deadline:
            stop.wait(min(self.tick_s, max(0.0, deadline - time.monotonic())))
            yield None


class UdpSource(Source):
    """Datagrams received on ``host:port`` (bound here; port 0: any free port, see ``address``
    once ``ready`` is set). Each datagram holds whole lines: its end ends a line."""

    def __init__(self, host: str, port: int, tick_s: float = SOURCE_TICK_S) -> None:
        super().__init__(tick_s)
        self.host, self.port = host, port
        self.address: tuple[str, int] | None = None
        self.ready = threading.Event()

    def lines(self, stop: threading.Event) -> LineStream:
        """The lines of each datagram, all terminated. A port that cannot be bound raises OSError."""
        family, kind, proto, _name, addr = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(addr)
            sock.settimeout(self.tick_s)
            self.address = sock.getsockname()[:2]
            self.ready.set()
            while not stop.is_set():
                try:
                    data, _peer = sock.recvfrom(_DATAGRAM_BYTES)
                except TimeoutError:
                    yield None
                    continue
                self.stats["datagrams"] += 1
                splitter = LineSplitter()
                yield from splitter.feed(data)
                rest = splitter.rest()
                if rest is not None:
                    yield Line(rest.text, True)


def open_source(spec: str, once: bool = False, log: Callable[[str], None] | None = None) -> Source:
    """``FILE``, ``-``, ``tcp://HOST:PORT`` or ``udp://HOST:PORT`` -> a :class:`Source` (``once`` and
    ``log``, for its connections: :class:`TcpSource`). A spec without a host or port, or a file
    that does not exist, is a ValueError naming ``--source`` and the spec."""
    if spec.startswith(("tcp://", "udp://")):
        url = urlsplit(spec)
        try:
            port = url.port
        except ValueError as exc:
            raise ValueError(f"--source {spec!r}: {exc}") from exc
        if not url.hostname or port is None:
            raise ValueError(f"--source {spec!r}: give {url.scheme}://HOST:PORT")
        return (
            TcpSource(url.hostname, port, once=once, log=log) if url.scheme == "tcp" else UdpSource(url.hostname, port)
        )
    if spec != "-" and not os.path.isfile(spec):
        raise ValueError(f"--source {spec!r}: no such file (or give -, tcp://HOST:PORT or udp://HOST:PORT)")
    return FileSource(spec)
