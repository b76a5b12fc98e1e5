"""clients.nmea.sources: the file, stdin, TCP and UDP readers on loopback, and how they split and
cut lines."""

from __future__ import annotations

import math
import os
import socket
import socketserver
import sys
import threading
import time
import types

import pytest

from clients.nmea import FileSource, Line, LineSplitter, NmeaParser, TcpSource, UdpSource, open_source
from tests.clients.nmea_lines import T0, hdt, hms, rmc, rot


def test_line_splitter_reassembles_any_chunking():
    data = (rmc() + "\r\n" + hdt(3.0) + "\r\n" + rot(1.0)).encode()
    for size in (1, 2, 7, 13, len(data)):
        sp = LineSplitter()
        lines = [ln for i in range(0, len(data), size) for ln in sp.feed(data[i : i + size])]
        assert [ln.text.strip() for ln in lines] == [rmc(), hdt(3.0)] and all(ln.terminated for ln in lines)
        assert sp.rest() == Line(rot(1.0), False) and sp.rest() is None
    sp = LineSplitter()
    assert sp.feed(b"x" * 2000) == [Line("x" * 2000, False)]


def read_all(source, parser: NmeaParser) -> list[dict]:
    out: list[dict] = []
    for item in source.lines(threading.Event()):
        if item is not None:
            out += parser.feed(item.text, item.terminated)
    return out + parser.finish()


def test_file_with_truncated_last_line(tmp_path):
    path = tmp_path / "log.nmea"
    path.write_text("\r\n".join([rmc(hms(0)), hdt(1.0), rmc(hms(1)), hdt(2.0)]) + "\r\n" + rmc(hms(2))[:30])
    p = NmeaParser()
    out = read_all(open_source(str(path)), p)
    assert [s["t"] for s in out] == [T0, T0 + 1.0] and p.stats["partial"] == 1 and p.stats["lines"] == 5
    # a whole last sentence without its newline is kept
    path.write_text(rmc(hms(0)) + "\n" + hdt(1.0))
    p = NmeaParser()
    assert len(read_all(FileSource(str(path)), p)) == 1 and p.stats["partial"] == 0


def test_stdin_read_to_its_end(monkeypatch):
    r, w = os.pipe()
    os.write(w, f"{rmc()}\r\n{hdt(4.0)}\r\n".encode())
    os.close(w)
    with os.fdopen(r, "rb") as stdin:
        monkeypatch.setattr(sys, "stdin", types.SimpleNamespace(buffer=stdin))
        out = read_all(open_source("-"), NmeaParser())
    assert len(out) == 1 and out[0]["psi"] == pytest.approx(math.radians(4.0))


def test_open_source_refuses_bad_specs(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        open_source(str(tmp_path / "missing.nmea"))
    with pytest.raises(ValueError, match="give tcp://HOST:PORT"):
        open_source("tcp://127.0.0.1")
    assert isinstance(open_source("udp://127.0.0.1:10110"), UdpSource)
    with pytest.raises(ValueError, match=r"--source 'tcp://127\.0\.0\.1:port'"):
        open_source("tcp://127.0.0.1:port")
    logged: list[str] = []
    tcp = open_source("tcp://127.0.0.1:10110", once=True, log=logged.append)
    assert isinstance(tcp, TcpSource) and (tcp.host, tcp.port, tcp.once) == ("127.0.0.1", 10110, True)
    assert tcp.url == "tcp://127.0.0.1:10110"


class _Chunky(socketserver.BaseRequestHandler):
    """Connection k sends script[k] in 7-byte chunks (the first ends mid-sentence), later ones nothing."""

    def handle(self) -> None:
        server = self.server
        k = server.connections
        server.connections += 1
        data = server.script[k] if k < len(server.script) else b""
        for i in range(0, len(data), 7):
            self.request.sendall(data[i : i + 7])
            time.sleep(0.001)


def test_tcp_lines_across_odd_chunks_and_a_reconnect():
    cut = rmc(hms(2))
    first = "\r\n".join([rmc(hms(0)), hdt(1.0), rot(6.0), rmc(hms(1)), hdt(2.0)]) + "\r\n" + cut[:25]
    second = "\r\n".join([rmc(hms(3)), hdt(3.0), rmc(hms(4)), hdt(4.0)]) + "\r\n"
    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), _Chunky)
    server.daemon_threads = True
    server.connections, server.script = 0, [first.encode(), second.encode()]
    threading.Thread(target=server.serve_forever, daemon=True).start()
    stop = threading.Event()
    timer = threading.Timer(10.0, stop.set)
    timer.start()
    source = TcpSource("127.0.0.1", server.server_address[1], backoff_s=0.05)
    parser = NmeaParser()
    out: list[dict] = []
    try:
        for item in source.lines(stop):
            if item is not None:
                out += parser.feed(item.text, item.terminated)
            if parser.stats["lines"] == 10:
                stop.set()
    finally:
        timer.cancel()
        server.shutdown()
        server.server_close()
    out += parser.finish()
    assert [s["t"] - T0 for s in out] == [0.0, 1.0, 3.0, 4.0]
    assert out[0]["r"] == pytest.approx(math.radians(6.0) / 60.0)
    assert parser.stats["partial"] == 1 and parser.stats["samples"] == 4
    assert source.stats["connects"] >= 2 and source.stats["disconnects"] >= 1


def test_tcp_once_refused_connection_is_an_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConnectionError, match=f"tcp://127.0.0.1:{port}"):
        list(TcpSource("127.0.0.1", port, once=True).lines(threading.Event()))


def test_udp_datagrams_with_several_lines():
    source = UdpSource("127.0.0.1", 0, tick_s=0.05)
    stop = threading.Event()
    got: list[Line] = []

    def receive() -> None:
        for item in source.lines(stop):
            if item is not None:
                got.append(item)
                if len(got) == 4:
                    stop.set()

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    assert source.ready.wait(5.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(f"{rmc(hms(0))}\r\n{hdt(8.0)}\r\n{rmc(hms(1))}".encode(), source.address)
        tx.sendto(hdt(9.0).encode(), source.address)
    thread.join(5.0)
    stop.set()
    assert [ln.text.strip() for ln in got] == [rmc(hms(0)), hdt(8.0), rmc(hms(1)), hdt(9.0)]
    assert all(ln.terminated for ln in got) and source.stats["datagrams"] == 2
    p = NmeaParser()
    out = [s for ln in got for s in p.feed(ln.text, ln.terminated)] + p.finish()
    assert [s["t"] for s in out] == [T0, T0 + 1.0]


def test_a_quiet_source_ticks_and_stops_when_told(monkeypatch):
    r, w = os.pipe()  # stdin that stays open and silent
    items: list[Line | None] = []
    with os.fdopen(r, "rb") as quiet:
        monkeypatch.setattr(sys, "stdin", types.SimpleNamespace(buffer=quiet))
        stop = threading.Event()
        for item in FileSource("-", tick_s=0.01).lines(stop):
            items.append(item)
            if len(items) == 3:
                stop.set()
    os.close(w)
    assert items == [None, None, None]  # nothing came: a tick each tick_s, until stop


def test_tcp_reconnects_with_exponential_backoff():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # refused once the socket is closed
    logged: list[str] = []
    source = TcpSource("127.0.0.1", port, tick_s=0.005, backoff_s=0.01, max_backoff_s=0.04, log=logged.append)
    stop = threading.Event()
    for _item in source.lines(stop):
        if source.stats["connect_failures"] == 5:
            stop.set()
    delays = [line.rsplit("trying again in ", 1)[1] for line in logged]
    assert delays == ["0.01 s", "0.02 s", "0.04 s", "0.04 s", "0.04 s"]
    assert all(line.startswith(f"tcp://127.0.0.1:{port}: ") for line in logged)
    assert source.stats["connects"] == 0
