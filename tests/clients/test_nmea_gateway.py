"""clients.nmea.gateway: the gateway loop through the real ServiceClient to a stand-in of the
service's HTTP on loopback (tests/clients/http_stub.py): the origin, the batches, the AIS targets,
the errors it reports and the summary it prints."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter

import pytest

from clients.ais import AisTracker
from clients.constants import MAX_TARGETS_PER_POST
from clients.nmea import FileSource, Line, NmeaGateway, NmeaParser, Source, TcpSource, summary
from clients.nmea.sources import LineStream
from clients.service_client import RetryPolicy, ServiceClient
from tests.clients.http_stub import Reply, Request, StubServer
from tests.clients.nmea_lines import LAT0, LON0, T0, ais_line, hdt, hms, rmc, track

FAST = RetryPolicy(attempts=2, backoff_s=0.001, max_backoff_s=0.01)


class VesselService:
    """The endpoints the gateway uses, for one vessel ``v1``: its record (and origin), telemetry
    acknowledged in full (or one short), targets; or every telemetry batch refused with ``refuse``."""

    def __init__(self, origin: dict | None = None, ack_short: bool = False, refuse: dict | None = None) -> None:
        self.origin, self.ack_short, self.refuse = origin, ack_short, refuse

    def __call__(self, request: Request) -> Reply:
        if (request.method, request.path) == ("GET", "/v1/vessels/v1"):
            return Reply(200, {"vessel_id": "v1", "origin": self.origin})
        if (request.method, request.path) == ("PUT", "/v1/vessels/v1/origin"):
            self.origin = request.body
            return Reply(200, {"vessel_id": "v1", "origin": self.origin})
        if (request.method, request.path) == ("POST", "/v1/vessels/v1/telemetry"):
            if self.refuse is not None:
                return Reply(422, self.refuse)
            n = len(request.body["samples"]) - (1 if self.ack_short else 0)
            return Reply(202, {"accepted": n, "duplicates": 0, "last_t": request.body["samples"][-1]["t"]})
        if (request.method, request.path) == ("POST", "/v1/vessels/v1/targets"):
            n = len(request.body["targets"])
            return Reply(202, {"accepted": n, "stale": 0, "active": n})
        return Reply(404, {"detail": "Not Found"})


class ListSource(Source):
    """Lines from a list (None: nothing came for a tick, after ``quiet_s``); sets ``stop`` after
    ``stop_after`` lines (a SIGTERM), as a stream would see it."""

    def __init__(self, lines: list[str | None], stop_after: int | None = None, quiet_s: float = 0.0) -> None:
        super().__init__()
        self.items, self.stop_after, self.quiet_s = lines, stop_after, quiet_s

    def lines(self, stop: threading.Event) -> LineStream:
        for k, text in enumerate(self.items):
            if stop.is_set():
                return
            if text is None:
                time.sleep(self.quiet_s)
                yield None
            else:
                yield Line(text, True)
            if self.stop_after is not None and k + 1 == self.stop_after:
                stop.set()


def gateway(url: str, batch_size: int = 2, batch_interval_s: float = 3600.0, retry: RetryPolicy = FAST):
    client = ServiceClient(url, "gw-token", retry=retry)
    tracker = AisTracker()
    parser = NmeaParser(on_ais=tracker.feed)
    logged: list[str] = []
    gw = NmeaGateway(
        client, "v1", parser, tracker, batch_size=batch_size, batch_interval_s=batch_interval_s, log=logged.append
    )
    return gw, parser, tracker, logged


def posted_times(server: StubServer) -> list[list[float]]:
    return [[s["t"] for s in r.body["samples"]] for r in server.requests if r.path.endswith("/telemetry")]


def test_gateway_sets_origin_batches_and_posts_targets(tmp_path):
    lines = track(5)
    lines.insert(3, ais_line())  # in the block of the fix at T0 + 1
    path = tmp_path / "log.nmea"
    path.write_text("\r\n".join(lines) + "\r\n")
    with StubServer(VesselService()) as server:
        gw, parser, tracker, logged = gateway(server.url)
        source = FileSource(str(path))
        report = gw.run(source)
    assert report.error is None
    assert server.paths()[:2] == ["GET /v1/vessels/v1", "PUT /v1/vessels/v1/origin"]
    assert server.requests[1].body == {"lat": pytest.approx(LAT0), "lon": pytest.approx(LON0)}
    assert posted_times(server) == [[T0, T0 + 1], [T0 + 2, T0 + 3], [T0 + 4]]
    [targets] = [r.body["targets"] for r in server.requests if r.path.endswith("/targets")]
    assert [(x["target_id"], x["t"]) for x in targets] == [("257000001", T0 + 1)]
    assert server.paths().index("POST /v1/vessels/v1/targets") == 3  # with the batch of that fix, after it
    assert all(r.headers["authorization"] == "Bearer gw-token" for r in server.requests)
    assert (report.batches, report.samples_posted, report.accepted, report.targets_posted) == (3, 5, 5, 1)
    assert report.origin == (pytest.approx(LAT0), pytest.approx(LON0))
    assert logged == [f"vessel v1 had no origin: set it to the first fix, lat {LAT0:.7f} lon {LON0:.7f}"]
    assert summary(report, parser, tracker, source) == "\n".join(
        [
            "samples posted: 5 in 3 batches, acknowledged 5 (5 new, 0 already stored)",
            "AIS target reports posted: 1 (targets in the table now: 1)",
            "lines read: 11 (10 NMEA sentences used, 1 AIS); skipped: none",
            "fixes: 5, samples 5; dropped: none",
            "approximated: r_from_heading 4, r_unknown 1",
            "inputs not reported: tau_u_absent 5, tau_r_absent 5",
            "AIS: messages 1, position_reports 1",
        ]
    )


def test_gateway_keeps_an_existing_origin_and_flushes_when_stopped():
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, _parser, _tracker, logged = gateway(server.url, batch_size=50)
        report = gw.run(ListSource(track(10), stop_after=7))  # stopped in the block of the 4th fix
    assert "PUT /v1/vessels/v1/origin" not in server.paths() and report.origin is None and logged == []
    assert posted_times(server) == [[T0, T0 + 1, T0 + 2, T0 + 3]]


def test_gateway_posts_on_time_when_the_input_goes_quiet():
    lines: list[str | None] = [rmc(hms(0)), hdt(1.0), rmc(hms(1)), hdt(2.0), None]
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, _p, _t, _l = gateway(server.url, batch_size=50, batch_interval_s=0.05)
        gw.run(ListSource(lines, quiet_s=0.1))
    # the first sample went out when the interval had passed, before the input ended
    assert posted_times(server) == [[T0], [T0 + 1]]


def test_targets_go_in_requests_of_at_most_max_targets_per_post():
    n = MAX_TARGETS_PER_POST + 1
    lines = [rmc(hms(0)), hdt(1.0), *(ais_line(200000000 + k) for k in range(n)), rmc(hms(1)), hdt(2.0)]
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, _p, tracker, _l = gateway(server.url)
        report = gw.run(ListSource(lines))
    chunks = [r.body["targets"] for r in server.requests if r.path.endswith("/targets")]
    assert [len(c) for c in chunks] == [MAX_TARGETS_PER_POST, 1]
    assert [x["target_id"] for c in chunks for x in c] == [str(200000000 + k) for k in range(n)]
    assert report.targets_posted == n and not tracker.has_updates()


def test_gateway_errors_name_what_it_was_doing_and_the_service_message():
    refusal = {"message": "samples[0].lat: lat must be in [-90, 90]", "field": "samples[0].lat"}
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0}, refuse=refusal)) as server:
        gw, _p, _t, _l = gateway(server.url)
        report = gw.run(ListSource(track(3)))
    assert report.error == (
        f"posting 2 samples (t {T0:.3f} .. {T0 + 1:.3f}): 422: samples[0].lat: lat must be in [-90, 90]"
    )
    assert report.batches == 0 and len(posted_times(server)) == 1  # it stopped at the refusal
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0}, ack_short=True)) as server:
        gw, _p, _t, _l = gateway(server.url)
        report = gw.run(ListSource(track(3)))
    assert report.error == f"posting 2 samples (t {T0:.3f} .. {T0 + 1:.3f}): the service acknowledged 1 of them"


def test_gateway_errors_of_an_absent_service_and_an_absent_source():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once the socket is closed
    gw, _p, _t, _l = gateway(f"http://127.0.0.1:{port}")
    report = gw.run(ListSource(track(3)))
    assert report.error is not None
    assert report.error.startswith("reading vessel v1: the service did not answer (after retries): ")
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, _p, _t, _l = gateway(server.url)
        report = gw.run(TcpSource("127.0.0.1", port, once=True))
    assert report.error is not None and report.error.startswith(f"the source: tcp://127.0.0.1:{port}: ")
    assert server.paths() == ["GET /v1/vessels/v1"]


def test_summary_counts_skips_drops_and_the_source():
    source = ListSource(["hello", "", rmc(hms(0), sog="0.5"), rmc(hms(1)), hdt(3.0), rmc(hms(0))])
    source.stats = Counter({"disconnects": 1, "connects": 2})
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, parser, tracker, _l = gateway(server.url)
        report = gw.run(source)
    lines = summary(report, parser, tracker, source).splitlines()
    assert lines[0] == "samples posted: 1 in 1 batches, acknowledged 1 (1 new, 0 already stored)"
    assert lines[2] == "lines read: 6 (3 NMEA sentences used, 0 AIS); skipped: blank 1, not_nmea 1"
    assert lines[3] == "fixes: 2, samples 1; dropped: no_heading 1, non_increasing 1"
    assert lines[5] == "inputs not reported: tau_u_absent 1, tau_r_absent 1"
    assert lines[6] == "AIS: none"
    assert lines[7] == "source: connects 2, disconnects 1"


def test_the_log_and_the_wind_go_out_with_the_samples_and_the_summary_counts_true_winds():
    from tests.clients.nmea_lines import mwd, mwv, vbw

    lines = [rmc(hms(0)), hdt(90.0), vbw(), mwd("0.0", knots="20.0")]  # 10 kn ahead, heading 90; a true wind
    lines += [rmc(hms(1)), hdt(90.0), mwv("45.0", "12.5", "N")]  # the log again (1 s old), the apparent wind
    lines += [rmc(hms(7)), hdt(90.0)]  # 7 s on: nothing fresh
    with StubServer(VesselService(origin={"lat": 1.0, "lon": 2.0})) as server:
        gw, parser, tracker, _logged = gateway(server.url, batch_size=50)
        source = ListSource(lines)
        report = gw.run(source)
    assert report.error is None
    [a, b, c] = [s for r in server.requests if r.path.endswith("/telemetry") for s in r.body["samples"]]
    assert (a["u_w"], a["v_w"]) == (pytest.approx(4.63), pytest.approx(-0.205778, abs=1e-6))  # 9.0, -0.4 kn
    # 20 kn from north, heading east at 10 kn: 5.144444 sqrt(5) m/s from -atan(2)
    assert (a["wind_speed_mps"], a["wind_angle_rad"]) == (pytest.approx(11.503327), pytest.approx(-1.107149))
    assert b["u_w"] == a["u_w"] and b["v_w"] == a["v_w"]
    # the apparent wind, measured, before the (still fresh) true one
    assert (b["wind_speed_mps"], b["wind_angle_rad"]) == (pytest.approx(6.430556, abs=1e-6), pytest.approx(0.785398))
    assert not {"u_w", "v_w", "wind_speed_mps", "wind_angle_rad"} & set(c)
    assert (
        "approximated: r_from_heading 1, r_unknown 2, wind_from_true 1"
        in summary(report, parser, tracker, source).splitlines()
    )
