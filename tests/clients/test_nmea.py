"""clients.nmea: sentences built with pynmea2 -> samples checked against hand-computed values;
refused lines by reason; the file, stdin, TCP and UDP readers on loopback; the gateway loop."""

from __future__ import annotations

import math
import os
import socket
import socketserver
import sys
import threading
import time
import types

import pynmea2
import pytest

from clients.ais import AisTracker
from clients.gateway import ServiceError
from clients.nmea import (
    ActuatorMap,
    FileSource,
    Line,
    LineSplitter,
    NmeaGateway,
    NmeaParser,
    TcpSource,
    UdpSource,
    open_source,
    summary,
    wrap_pi,
)

# 2024-05-17 12:34:56.5 UTC: 19860 days after 1970-01-01 (54 years with 13 leap days, + 137 days
# of 2024) -> 19860 * 86400 + 12 * 3600 + 34 * 60 + 56.5
T0 = 1715949296.5
LAT0 = 59.0 + 57.123456 / 60.0  # 5957.123456 N
LON0 = -(10.0 + 43.654321 / 60.0)  # 01043.654321 W


def rmc(
    hms: str = "123456.50",
    date: str = "170524",
    lat: str = "5957.123456",
    ns: str = "N",
    lon: str = "01043.654321",
    ew: str = "W",
    sog: str = "10.0",
    cog: str = "90.0",
    status: str = "A",
) -> str:
    return str(pynmea2.RMC("GP", "RMC", (hms, status, lat, ns, lon, ew, sog, cog, date, "", "", "A")))


def gga(hms: str, lat: str = "5957.123456", lon: str = "01043.654321", qual: str = "1") -> str:
    return str(pynmea2.GGA("GP", "GGA", (hms, lat, "N", lon, "W", qual, "10", "0.8", "1.0", "M", "40.0", "M", "", "")))


def hdt(deg: float) -> str:
    return str(pynmea2.HDT("HE", "HDT", (f"{deg:.1f}", "T")))


def rot(deg_per_min: float, status: str = "A") -> str:
    return str(pynmea2.ROT("HE", "ROT", (f"{deg_per_min:.1f}", status)))


def vtg(cog: float, sog_kn: float) -> str:
    return str(
        pynmea2.VTG("GP", "VTG", (f"{cog:.1f}", "T", "", "M", f"{sog_kn:.2f}", "N", f"{sog_kn * 1.852:.2f}", "K", "A"))
    )


def rpm(source: str, number: int, n: float, status: str = "A") -> str:
    return str(pynmea2.RPM("ER", "RPM", (source, str(number), f"{n:.1f}", "0.0", status)))


def rsa(starboard: float, status: str = "A", port: str = "", port_status: str = "") -> str:
    return str(pynmea2.RSA("II", "RSA", (f"{starboard:.1f}", status, port, port_status)))


def hms(seconds_after_noon: float) -> str:
    s = 12 * 3600 + 34 * 60 + 56.5 + seconds_after_noon
    return f"{int(s // 3600):02d}{int(s % 3600 // 60):02d}{s % 60:05.2f}"


def run(lines: list[str], parser: NmeaParser | None = None) -> tuple[NmeaParser, list[dict]]:
    parser = parser or NmeaParser()
    out: list[dict] = []
    for line in lines:
        out += parser.feed(line + "\r\n")
    return parser, out + parser.finish()


# --- one sample, by hand ------------------------------------------------------------------------
def test_sample_from_rmc_hdt_rot_rpm_rsa_by_hand():
    p, out = run([rmc(sog="10.0", cog="90.0"), hdt(60.0), rot(30.0), rpm("S", 1, 1500.0), rsa(17.5)])
    assert len(out) == 1
    s = out[0]
    assert set(s) == {"t", "lat", "lon", "psi", "u", "v", "r", "tau_u", "tau_r"}
    assert s["t"] == T0
    assert s["lat"] == pytest.approx(59.9520576, abs=1e-7) and s["lat"] == pytest.approx(LAT0, abs=1e-12)
    assert s["lon"] == pytest.approx(-10.72757202, abs=1e-8)
    assert s["psi"] == pytest.approx(1.0471976, abs=1e-7)  # 60 deg
    # 10 kn = 5.144444 m/s; course 30 deg to starboard of the heading: u = 5.144444 cos 30, v = sin 30
    assert s["u"] == pytest.approx(4.455220, abs=1e-6)
    assert s["v"] == pytest.approx(2.572222, abs=1e-6)
    assert s["r"] == pytest.approx(0.00872665, abs=1e-8)  # 30 deg/min = 0.5 deg/s
    assert s["tau_u"] == pytest.approx(3275.0)  # 13100 (1500 / 3000)^2
    assert s["tau_r"] == pytest.approx(1290.0)  # 2580 (17.5 / 35)
    assert p.stats["samples"] == 1 and p.stats["sentences"] == 5 and p.stats["lines"] == 5
    assert not any(p.stats[k] for k in ("r_from_heading", "r_unknown", "tau_u_zero", "tau_r_zero"))


def test_actuator_map_ahead_astern_and_rudder_clipping():
    m = ActuatorMap()
    assert m.tau_u(3000.0) == 13100.0 and m.tau_u(6000.0) == 13100.0
    assert m.tau_u(750.0) == pytest.approx(818.75)  # 13100 / 16
    assert m.tau_u(-1500.0) == pytest.approx(-1637.5)  # astern: -6550 / 4
    assert m.tau_u(-9000.0) == -6550.0
    assert m.tau_r(-10.0) == pytest.approx(-737.142857, abs=1e-6)
    assert m.tau_r(70.0) == 2580.0 and m.tau_r(-35.0) == -2580.0
    assert ActuatorMap(rpm_max=2000.0).tau_u(1000.0) == pytest.approx(3275.0)
    assert ActuatorMap(rudder_max_deg=20.0).tau_r(10.0) == pytest.approx(1290.0)
    with pytest.raises(ValueError, match="rpm_max must be a finite number > 0"):
        ActuatorMap(rpm_max=0.0)


def test_port_rudder_astern_and_twin_engines():
    lines = [rmc(), hdt(0.0), rot(-12.0), rsa(-7.0), rpm("S", 1, 1500.0), rpm("S", 2, 3000.0), rpm("E", 1, 100.0)]
    _p, [s] = run(lines)
    assert s["r"] == pytest.approx(-0.00349066, abs=1e-8)  # -12 deg/min: turning to port
    assert s["tau_r"] == pytest.approx(-516.0)  # 2580 (-7 / 35)
    assert s["tau_u"] == pytest.approx(8187.5)  # shafts only: mean of 3275 and 13100
    _p, [s] = run([rmc(), hdt(0.0), rpm("E", 1, -3000.0), rsa(10.0, port="20.0", port_status="A")])
    assert s["tau_u"] == pytest.approx(-6550.0)
    assert s["tau_r"] == pytest.approx(1105.714286, abs=1e-6)  # mean rudder 15 deg


def test_heading_wraps_and_vtg_course_overrides_rmc():
    _p, [s] = run([rmc(sog="10.0", cog="90.0"), vtg(270.0, 4.0), hdt(270.0)])
    assert s["psi"] == pytest.approx(-math.pi / 2)
    assert s["u"] == pytest.approx(2.057778, abs=1e-6) and s["v"] == pytest.approx(0.0, abs=1e-12)
    _p, [s] = run([rmc(), hdt(180.0)])
    assert s["psi"] == -math.pi
    assert wrap_pi(math.pi) == -math.pi and wrap_pi(-math.pi - 1e-12) == pytest.approx(math.pi - 1e-12)


def test_rest_without_course_and_moving_without_course():
    p, out = run([rmc(sog="0.1", cog=""), hdt(45.0)])
    assert out[0]["u"] == 0.0 and out[0]["v"] == 0.0
    p, out = run([rmc(sog="5.0", cog=""), hdt(45.0)])
    assert out == [] and p.stats["no_velocity"] == 1


def test_inputs_zero_and_counted_without_rpm_and_rsa():
    p, [s] = run([rmc(), hdt(10.0), rot(0.0)])
    assert s["tau_u"] == 0.0 and s["tau_r"] == 0.0
    assert p.stats["tau_u_zero"] == 1 and p.stats["tau_r_zero"] == 1
    p, [s] = run([rmc(), hdt(10.0), rpm("S", 1, 1500.0, status="V"), rsa(10.0, status="V")])
    assert s["tau_u"] == 0.0 and s["tau_r"] == 0.0 and p.stats["void"] == 2


# --- fixes: merging, order, incomplete ----------------------------------------------------------
def test_rmc_and_gga_of_one_second_merge_and_gga_takes_the_rmc_date():
    lines = [
        gga(hms(0), lat="5957.000000"),
        rmc(hms(0)),
        hdt(90.0),  # GGA first, then RMC of the same second
        gga(hms(1), lat="5957.600000"),
        hdt(91.0),  # GGA alone: the date of the last RMC
        rmc(hms(2)),
        gga(hms(2), lat="5958.200000"),
        hdt(92.0),
    ]
    p, out = run(lines)
    assert [s["t"] for s in out] == [T0, T0 + 1.0, T0 + 2.0]
    assert out[0]["lat"] == pytest.approx(LAT0)  # the later sentence of the fix (RMC) gives its position
    assert out[1]["lat"] == pytest.approx(59.96, abs=1e-12) and out[2]["lat"] == pytest.approx(59.97, abs=1e-12)
    assert p.stats["fixes"] == 3 and p.stats["samples"] == 3


def test_gga_after_midnight_rolls_the_date():
    _p, out = run([rmc("235959.00", date="170524"), hdt(1.0), gga("000000.00"), hdt(2.0)])
    # 2024-05-17 23:59:59 = 19860 * 86400 + 86399
    assert [s["t"] for s in out] == [1715990399.0, 1715990400.0]


def test_gga_before_any_rmc_has_no_date():
    p, out = run([gga(hms(0)), hdt(1.0), rmc(hms(1)), hdt(2.0)])
    assert p.stats["no_date"] == 1 and [s["t"] for s in out] == [T0 + 1.0]


def test_repeated_and_older_fixes_dropped_t_strictly_increasing():
    parser = NmeaParser()
    first = []
    for line in [rmc(hms(0)), hdt(1.0), rmc(hms(1)), hdt(2.0), rmc(hms(0)), rmc(hms(1)), hdt(3.0)]:
        first += parser.feed(line)
    first += parser.finish()
    assert [s["t"] for s in first] == [T0, T0 + 1.0]
    assert parser.stats["non_increasing"] == 1  # the older one; the repeat of T0 + 1 merged
    # a later batch: the same times again are dropped, newer ones go on
    again = parser.feed(rmc(hms(1))) + parser.feed(rmc(hms(2))) + parser.feed(hdt(4.0)) + parser.finish()
    assert [s["t"] for s in again] == [T0 + 2.0] and parser.stats["non_increasing"] == 2


def test_missing_and_stale_heading_make_incomplete_fixes():
    p, out = run([rmc(hms(0))])
    assert out == [] and p.stats["no_heading"] == 1
    lines = [rmc(hms(0)), hdt(10.0)] + [rmc(hms(k)) for k in range(1, 8)]
    p, out = run(lines)
    # the heading heard in the block of T0 stays usable for 5 s of vessel time
    assert [s["t"] - T0 for s in out] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert p.stats["no_heading"] == 2 and p.stats["samples"] == 6


def test_r_from_successive_headings_without_rot():
    lines = [rmc(hms(0)), hdt(358.0), rmc(hms(1)), hdt(1.0), rmc(hms(3)), hdt(5.0), rmc(hms(10)), hdt(6.0)]
    p, out = run(lines)
    assert out[0]["r"] == 0.0  # nothing before it
    assert out[1]["r"] == pytest.approx(0.05235988, abs=1e-8)  # 358 -> 1 deg: +3 deg in 1 s
    assert out[2]["r"] == pytest.approx(0.03490659, abs=1e-8)  # +4 deg in 2 s
    assert out[3]["r"] == 0.0  # 7 s after the last sample: older than max_age_s
    assert p.stats["r_from_heading"] == 2 and p.stats["r_unknown"] == 2


# --- refused lines -------------------------------------------------------------------------------
def test_bad_and_missing_checksums_counted_and_skipped():
    good = rmc()
    body, checksum = good.split("*")
    flipped = body.replace("5957.123456", "5957.123457") + "*" + checksum
    lines = [flipped, body, hdt(5.0)[:-2] + "ZZ", good, hdt(5.0)]
    p, out = run(lines)
    assert p.stats["bad_checksum"] == 1 and p.stats["no_checksum"] == 2  # "*ZZ" is no checksum either
    assert len(out) == 1 and out[0]["lat"] == pytest.approx(LAT0)


def test_every_refusal_reason_counted_never_raised():
    def with_checksum(body: str) -> str:
        return f"${body}*{pynmea2.NMEASentence.checksum(body):02X}"

    lines = [
        "",
        "   ",
        "hello world",
        "\x00\xff garbage",
        with_checksum("GPXYZ,1,2"),
        str(pynmea2.GSV("GP", "GSV", ("1", "1", "00"))),
        with_checksum("PGRME,15.0,M,45.0,M,25.0,M"),
        rmc(status="V"),
        gga(hms(0), qual="0"),
        with_checksum("GPRMC,abc,A,5957.1,N,01043.6,W,1.0,2.0,170524,,,A"),
        with_checksum("GPRMC,123456.50,A,5957.1,X,01043.6,W,1.0,2.0,170524,,,A"),
        "$G,1*5A",
        str(pynmea2.HDT("HE", "HDT", ("", "T"))),
        "$GPRMC,1234" + hdt(7.0),
        rmc(),
    ]
    p, out = run(lines)
    st = p.stats
    assert (
        st["blank"],
        st["not_nmea"],
        st["unknown_type"],
        st["proprietary"],
        st["void"],
        st["unparsable"],
        st["partial"],
    ) == (2, 2, 2, 1, 3, 3, 1)
    assert st["lines"] == len(lines)
    assert len(out) == 1 and out[0]["psi"] == pytest.approx(math.radians(7.0))  # the HDT after the cut sentence


def test_tag_block_dropped_and_ais_routed_with_the_vessel_clock():
    got: list[tuple[str, float | None]] = []
    p = NmeaParser(on_ais=lambda sentence, t: got.append((sentence, t)))
    ais = "!AIVDM,1,1,,A,13aEOK?P00PD2wVMdLDRhgvL289?,0*26"
    p.feed(ais)
    p.feed(rmc(hms(0)))
    p.feed("\\s:rcv1,c:1715949296*5C\\" + ais + "\r\n")
    assert got == [(ais, None), (ais, T0)] and p.stats["ais_lines"] == 2
    p.feed(ais[:20], terminated=False)
    assert p.stats["partial"] == 1 and len(got) == 2


# --- readers -------------------------------------------------------------------------------------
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
    assert isinstance(open_source("udp://0.0.0.0:10110"), UdpSource)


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


# --- the gateway loop against a recording client --------------------------------------------------
class FakeClient:
    def __init__(self, origin: dict | None = None, ack_short: bool = False, refuse: ServiceError | None = None) -> None:
        self.origin, self.ack_short, self.refuse = origin, ack_short, refuse
        self.calls: list[tuple] = []

    def get_vessel(self, vessel_id: str) -> dict:
        self.calls.append(("get_vessel", vessel_id))
        return {"vessel_id": vessel_id, "origin": self.origin}

    def set_origin(self, vessel_id: str, lat: float, lon: float) -> dict:
        self.calls.append(("set_origin", lat, lon))
        self.origin = {"lat": lat, "lon": lon}
        return {}

    def post_telemetry(self, vessel_id: str, samples: list[dict]) -> dict:
        if self.refuse is not None:
            raise self.refuse
        self.calls.append(("telemetry", [s["t"] for s in samples]))
        n = len(samples) - (1 if self.ack_short else 0)
        return {"accepted": n, "duplicates": 0, "last_t": samples[-1]["t"]}

    def post_targets(self, vessel_id: str, targets: list[dict]) -> dict:
        self.calls.append(("targets", [(x["target_id"], x["t"]) for x in targets]))
        return {"accepted": len(targets), "stale": 0, "active": len(targets)}


class ListSource:
    """Lines from a list; sets ``stop`` after ``stop_after`` lines (a SIGTERM), as a stream would see."""

    def __init__(self, lines: list[str], stop_after: int | None = None) -> None:
        self.items, self.stop_after = lines, stop_after
        self.stats: dict = {}

    def lines(self, stop: threading.Event):
        for k, text in enumerate(self.items):
            if stop.is_set():
                return
            yield Line(text, True)
            if self.stop_after is not None and k + 1 == self.stop_after:
                stop.set()


def track(n: int) -> list[str]:
    return [line for k in range(n) for line in (rmc(hms(k)), hdt(float(k)))]


def ais_line(mmsi: int = 257000001) -> str:
    from pyais import encode_dict

    return encode_dict(
        {"type": 1, "mmsi": mmsi, "lat": 59.95, "lon": -10.7, "speed": 8.0, "course": 180.0, "heading": 181},
        talker_id="AI",
        sentence_type="VDM",
    )[0]


def gateway(client, batch_size: int = 2):
    tracker = AisTracker()
    parser = NmeaParser(on_ais=tracker.feed)
    return (
        NmeaGateway(
            client, "v1", parser, tracker, batch_size=batch_size, batch_interval_s=3600.0, log=lambda _text: None
        ),
        parser,
        tracker,
    )


def test_gateway_sets_origin_batches_and_posts_targets():
    client = FakeClient()
    gw, parser, tracker = gateway(client)
    lines = track(5)
    lines.insert(3, ais_line())  # in the block of the fix at T0 + 1
    report = gw.run(ListSource(lines))
    assert report.error is None
    assert client.calls[0] == ("get_vessel", "v1")
    assert client.calls[1] == ("set_origin", pytest.approx(LAT0), pytest.approx(LON0))
    assert [c[1] for c in client.calls if c[0] == "telemetry"] == [[T0, T0 + 1], [T0 + 2, T0 + 3], [T0 + 4]]
    assert [c for c in client.calls if c[0] == "targets"] == [("targets", [("257000001", T0 + 1)])]
    assert (report.batches, report.samples_posted, report.accepted, report.targets_posted) == (3, 5, 5, 1)
    assert report.origin == (pytest.approx(LAT0), pytest.approx(LON0))
    text = summary(report, parser, tracker, ListSource([]))
    assert "samples posted: 5 in 3 batches, acknowledged 5" in text and "AIS target reports posted: 1" in text


def test_gateway_keeps_an_existing_origin_and_flushes_when_stopped():
    client = FakeClient(origin={"lat": 1.0, "lon": 2.0})
    gw, _parser, _tracker = gateway(client, batch_size=50)
    report = gw.run(ListSource(track(10), stop_after=7))  # stopped in the block of the 4th fix
    assert not any(c[0] == "set_origin" for c in client.calls) and report.origin is None
    assert [c[1] for c in client.calls if c[0] == "telemetry"] == [[T0, T0 + 1, T0 + 2, T0 + 3]]


def test_gateway_errors_name_the_batch_and_the_service_message():
    refusal = ServiceError(422, "samples[0].lat: lat must be in [-90, 90]")
    gw, _p, _t = gateway(FakeClient(refuse=refusal))
    report = gw.run(ListSource(track(3)))
    assert report.error == (
        f"posting 2 samples (t {T0:.3f} .. {T0 + 1:.3f}): 422: samples[0].lat: lat must be in [-90, 90]"
    )
    gw, _p, _t = gateway(FakeClient(ack_short=True))
    assert "the service acknowledged 1 of them" in gw.run(ListSource(track(3))).error


def test_hostile_field_values_never_raise_nor_give_non_finite_samples():
    def with_checksum(body: str) -> str:
        return f"${body}*{pynmea2.NMEASentence.checksum(body):02X}"

    base = [rmc(), gga(hms(0)), hdt(10.0), rot(5.0), vtg(90.0, 3.0), rpm("S", 1, 1000.0), rsa(5.0)]
    hostile = ["", "x", "-", "nan", "inf", "-1e999", "1e308", "99999999", ",", "A", "-0"]
    p = NmeaParser(on_ais=AisTracker().feed)
    samples: list[dict] = []
    for k, good in enumerate(base):
        fields = good[1:].split("*")[0].split(",")
        for i in range(1, len(fields)):
            for value in hostile:
                bad = [*fields[:i], value, *fields[i + 1 :]]
                samples += p.feed(with_checksum(",".join(bad)))
                samples += p.feed(rmc(hms(len(samples) + k * 1000 + i)))  # a newer fix to complete the last
                samples += p.feed(hdt(10.0))
    samples += p.feed("!AIVDM,1,1,,A,\x00\xff,0*00") + p.feed("\\unterminated tag") + p.finish()
    assert samples and all(math.isfinite(v) for s in samples for v in s.values())
    assert p.stats["unparsable"] > 0 and p.stats["void"] > 0
