"""``asv-twin gateway-signalk`` against a real signalk-server (2.23.0 from npm, on loopback, its own
config directory, security on, a user for the gateway; clients.local_signalk): its own recording of
a motor vessel's NMEA 2000 bus (aava), and our vessel's NMEA 0183 through the server's TCP
provider, each through the gateway into a real service; what the service stored checked against
what the server reports, the targets, a restart of the server, and the write-back as the server's
REST API shows it. A missing server fails these tests (``.ci/run`` installs it), never skips."""

from __future__ import annotations

import itertools
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pynmea2
import pytest

from clients.local_signalk import OWN_MMSI, SignalKServer, StreamRecorder, nmea_tcp_provider
from clients.nmea import NmeaParser
from clients.service_client import ServiceClient
from tests.support import wait_until
from twin_core.geodesy import Origin, ned_to_geodetic

pytestmark = pytest.mark.slow

USERS = {"twin": ("twin-pw", "readwrite"), "viewer": ("viewer-pw", "readonly")}
OWN = f"vessels.urn:mrn:imo:mmsi:{OWN_MMSI}"
M_PER_DEG_LAT = 111_320.0


@pytest.fixture(scope="module")
def service(module_service_factory):
    # passes every 2 s: revisions (and their write-back) come while the test runs
    return module_service_factory(env={"ASV_TWIN_UPDATE_INTERVAL_S": "2"})


def register(service, vessel_id: str) -> str:
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        return str(admin.register(vessel_id)["gateway_token"])


class Gateway:
    """``asv-twin gateway-signalk`` as a process, stopped by SIGTERM (its summary then printed)."""

    def __init__(
        self, sk: SignalKServer, service, vessel_id: str, token: str, user: str, *extra: str, as_token: bool = False
    ) -> None:
        cmd = [sys.executable, "-m", "twin_core.cli.main", "gateway-signalk", "--url", sk.url]
        cmd += ["--vessel", vessel_id, "--token", token, "--twin-url", service.url, "--batch-interval-s", "0.5", *extra]
        if as_token:  # the user's token given (as a device token is), no login
            env = {**os.environ, "SIGNALK_TOKEN": sk.token(user)}
        else:
            cmd += ["--user", user]
            env = {**os.environ, "SIGNALK_PASSWORD": USERS[user][0]}
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def stop(self) -> tuple[int, str, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=60)
        return self.proc.returncode, out, err


def stored(service, vessel_id: str, token: str) -> list[dict]:
    with ServiceClient(service.url, token, retry=None) as gw:
        return gw.get_telemetry(vessel_id, limit=10_000)["items"]


# --- aava: the server's own recording of a motor vessel's NMEA 2000 bus ---------------------------
@pytest.fixture(scope="module")
def aava() -> Iterator[SignalKServer]:
    sk = SignalKServer(USERS, sample_n2k=True).start()
    yield sk
    sk.remove()


def test_aava_through_the_server_gives_its_fixes_headings_and_ais_vessels(service, aava):
    token = register(service, "aava")
    recorder = StreamRecorder(
        aava,
        [
            {
                "context": "vessels.self",
                "subscribe": [{"path": "navigation.position"}, {"path": "navigation.headingTrue"}],
            },
            {"context": "vessels.*", "subscribe": [{"path": "navigation.position"}]},
        ],
        "viewer",
    )
    gateway = Gateway(aava, service, "aava", token, "twin")
    wait_until(lambda: len(stored(service, "aava", token)) >= 40, 180, "40 samples of aava stored")
    rc, out, err = gateway.stop()
    values = recorder.stop()
    assert rc == 0, out + err
    samples = stored(service, "aava", token)
    own = [(path, t, v) for ctx, path, t, v, _at, _src in values if ctx == recorder.self_context]
    # each position update once (the recorder's two subscriptions both match the own vessel's)
    fixes = sorted(
        {round(t, 3): (t, v) for path, t, v in own if path == "navigation.position"}.values(), key=lambda f: f[0]
    )
    # every position update of the server while both ran became a sample (t = the update's timestamp)
    by_t = {round(s["t"], 3): s for s in samples}
    inside = [(t, v) for t, v in fixes if samples[0]["t"] <= t <= samples[-1]["t"]]
    matched = [(by_t[round(t, 3)], v) for t, v in inside if round(t, 3) in by_t]
    assert len(inside) >= 30 and len(matched) >= 0.95 * len(inside), (len(matched), len(inside))
    for sample, position in matched:  # within 1 m of the server's position
        dlat = (sample["lat"] - position["latitude"]) * M_PER_DEG_LAT
        dlon = (sample["lon"] - position["longitude"]) * M_PER_DEG_LAT * math.cos(math.radians(position["latitude"]))
        assert math.hypot(dlat, dlon) < 1.0
    # the heading: the server's latest before the next fix (the rule both gateways follow)
    heading, heads = None, {}
    for path, t, v in own:
        if path == "navigation.headingTrue":
            heading = v
        elif path == "navigation.position" and heading is not None:
            heads[round(t, 3)] = heading
    times = sorted(by_t)
    compared = 0
    for this, nxt in itertools.pairwise(times):
        if nxt in heads:
            diff = math.remainder(by_t[this]["psi"] - float(heads[nxt]), 2 * math.pi)
            assert abs(math.degrees(diff)) < 0.1
            compared += 1
    assert compared >= 20
    # no actuators on this bus: no inputs, never 0
    assert all(s["tau_u"] is None and s["tau_r"] is None for s in samples)
    assert "inputs not reported: tau_u_absent" in out
    # every AIS vessel with a position heard while the gateway ran (bar the last second) is a target
    cutoff = max(t for _c, _p, t, _v, _at, _src in values) - 1.0
    ais = {
        ctx.rsplit(":", 1)[-1]
        for ctx, path, t, _v, _at, _src in values
        if ctx != recorder.self_context and path == "navigation.position" and t < cutoff
    }
    with ServiceClient(service.url, token, retry=None) as gw:
        targets = {t["target_id"] for t in gw.get_targets("aava")["targets"]}
    assert len(ais) >= 10 and ais <= targets, sorted(ais - targets)
    # GET twin says what it cannot know of a vessel that reports no actuators
    with ServiceClient(service.url, token, retry=None) as gw:
        twin = wait_until(lambda: gw.get_twin("aava").get("knowledge"), 120, "a pass over aava's samples")
    assert twin["hull"]["known"] is False and "actuators" in twin["hull"]["how"]


# --- our simulated vessel's NMEA 0183 through the server's TCP provider ---------------------------
class NmeaFeed:
    """A TCP server on loopback that the Signal K server's provider connects to; :meth:`send`
    writes lines to every connection (and keeps them, for gateway-nmea's parser)."""

    def __init__(self) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.conns: list[socket.socket] = []
        self.lines: list[str] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except OSError:
                return
            self.conns.append(conn)

    def send(self, lines: list[str]) -> None:
        data = "".join(f"{line}\r\n" for line in lines).encode()
        self.lines += lines
        for conn in list(self.conns):
            try:
                conn.sendall(data)
            except OSError:
                self.conns.remove(conn)

    def close(self) -> None:
        self.listener.close()
        for conn in self.conns:
            conn.close()


def nmea_block(t: float, k: int, origin: Origin) -> list[str]:
    """One fix of a vessel in a steady turn at 4 m/s with its engine and rudder (and a speed log
    and an anemometer), stamped ``t`` (now: the server stamps the sentences without a time with
    its clock)."""
    psi = math.radians(30.0) + 0.02 * k * 0.5
    chi = psi + math.radians(4.0)
    x, y = 2.0 * k * math.cos(chi), 2.0 * k * math.sin(chi)
    lat, lon = ned_to_geodetic(x, y, origin)
    d = time.gmtime(math.floor(t))
    hms = f"{d.tm_hour:02d}{d.tm_min:02d}{d.tm_sec + (t - math.floor(t)):05.2f}"
    la = f"{int(lat):02d}{(lat - int(lat)) * 60.0:010.7f}"
    lo = f"{int(lon):03d}{(lon - int(lon)) * 60.0:010.7f}"
    sog_kn = 4.0 * 3600.0 / 1852.0
    heading = f"{math.degrees(psi) % 360.0:.4f}"
    return [
        str(
            pynmea2.RMC(
                "GP",
                "RMC",
                (
                    hms,
                    "A",
                    la,
                    "N",
                    lo,
                    "E",
                    f"{sog_kn:.4f}",
                    f"{math.degrees(chi) % 360:.4f}",
                    time.strftime("%d%m%y", d),
                    "",
                    "",
                    "A",
                ),
            )
        ),
        str(pynmea2.HDT("HE", "HDT", (heading, "T"))),
        str(pynmea2.ROT("HE", "ROT", (f"{math.degrees(0.02) * 60.0:.3f}", "A"))),
        str(pynmea2.RPM("ER", "RPM", ("E", "1", f"{1800.0 + 10 * (k % 7):.1f}", "0.0", "A"))),
        str(pynmea2.RSA("II", "RSA", (f"{5.0 - 0.5 * (k % 5):.1f}", "A", "", ""))),
        str(pynmea2.VHW("VW", "VHW", (heading, "T", "", "M", "7.40", "N", "13.70", "K"))),
        str(pynmea2.MWV("WI", "MWV", ("30.0", "R", "12.0", "N", "A"))),
    ]


@pytest.fixture
def fed() -> Iterator[tuple[SignalKServer, NmeaFeed]]:
    feed = NmeaFeed()
    sk = SignalKServer(USERS, providers=[nmea_tcp_provider("twin-nmea", feed.port)]).start()
    wait_until(lambda: feed.conns, 60, "the server's NMEA provider connected")
    yield sk, feed
    sk.remove()
    feed.close()


def sail(feed: NmeaFeed, origin: Origin, start: int, n: int, rate_hz: float = 2.0) -> None:
    """``n`` fixes in real time from fix number ``start``."""
    for k in range(start, start + n):
        feed.send(nmea_block(time.time(), k, origin))
        time.sleep(1.0 / rate_hz)


def test_our_nmea_through_the_server_gives_the_samples_gateway_nmea_gives(service, fed):
    sk, feed = fed
    token = register(service, "nmea-sk")
    origin = Origin(59.9, 10.7)
    gateway = Gateway(sk, service, "nmea-sk", token, "twin")
    sail(feed, origin, 0, 4)  # the gateway connects meanwhile
    wait_until(lambda: stored(service, "nmea-sk", token), 60, "the first samples through the server")
    sail(feed, origin, 4, 24)
    parser = NmeaParser()
    direct = {round(s["t"], 2): s for line in feed.lines for s in parser.feed(line)}

    def through_sk() -> dict[float, dict]:
        return {round(s["t"], 2): s for s in stored(service, "nmea-sk", token)}

    # the samples the assertion below needs have come through the server (not a time to let them)
    wait_until(lambda: len(set(through_sk()) & set(direct)) >= 20, 60, "20 of the fixes through the server stored")
    rc, out, err = gateway.stop()
    assert rc == 0, out + err
    stored_sk = through_sk()
    common = sorted(set(stored_sk) & set(direct))
    assert len(common) >= 20
    keys = ("psi", "u", "v", "r", "tau_u", "tau_r", "u_w", "wind_speed_mps", "wind_angle_rad")
    for t in common:
        a, b = stored_sk[t], direct[t]
        assert (a["lat"], a["lon"]) == pytest.approx((b["lat"], b["lon"]), abs=1e-6)
        for key in keys:
            assert a[key] == pytest.approx(b[key], abs=1e-4), (t, key, a[key], b[key])


def test_a_restarted_server_is_resumed_without_duplicates_and_the_twin_is_written_back(service, fed):
    sk, feed = fed
    token = register(service, "publish")
    origin = Origin(59.9, 10.7)
    gateway = Gateway(sk, service, "publish", token, "twin", "--publish")
    sail(feed, origin, 0, 20)
    wait_until(lambda: len(stored(service, "publish", token)) >= 10, 60, "samples through the server")
    # the server restarts (it keeps nothing a client wrote); the gateway reconnects and resumes
    sk.stop()
    sk.start()
    wait_until(lambda: feed.conns, 60, "the provider connected again")
    sail(feed, origin, 20, 20)

    def written() -> dict | None:
        current = sk.get("vessels/self/environment/current", "viewer")
        if not current or current.get("$source") != "asv-twin":
            return None
        return current

    current = wait_until(written, 120, "the twin's current in the server's REST API")
    assert 0.0 <= current["value"]["setTrue"] < 2 * math.pi and current["value"]["drift"] >= 0.0
    wind = wait_until(lambda: sk.get("vessels/self/environment/wind/directionTrue", "viewer"), 60, "the true wind")
    assert wind["$source"] == "asv-twin"
    routes = wait_until(lambda: _routes(sk), 120, "the predicted track as a route resource")
    [route] = routes.values()
    assert (
        route["feature"]["geometry"]["type"] == "LineString" and len(route["feature"]["geometry"]["coordinates"]) >= 2
    )
    rc, out, err = gateway.stop()
    assert rc == 0, out + err
    connects = re.search(r"connects (\d+)", out)
    assert connects is not None and int(connects.group(1)) >= 2, out  # connected again after the restart
    samples = stored(service, "publish", token)
    assert len(samples) >= 30 and all(b["t"] > a["t"] for a, b in itertools.pairwise(samples))
    assert re.search(r"samples posted: \d+ in \d+ batches, acknowledged \d+ \(\d+ new, 0 already stored\)", out), out


def _routes(sk: SignalKServer) -> dict | None:
    import httpx

    r = httpx.get(f"{sk.http}/signalk/v2/api/resources/routes", trust_env=False)
    routes = r.json() if r.status_code == 200 else {}
    return routes or None


def test_a_user_without_write_permission_is_a_clear_error(service, fed):
    sk, feed = fed
    token = register(service, "readonly")
    gateway = Gateway(sk, service, "readonly", token, "viewer", "--publish", as_token=True)
    sail(feed, Origin(59.9, 10.7), 0, 10)
    wait_until(lambda: gateway.proc.poll() is not None or None, 120, "the gateway to stop on the refused write")
    rc, out, err = gateway.stop()
    assert rc == 1 and "write permission" in err, out + err
    # it read with the token all the same: the samples are stored
    assert stored(service, "readonly", token)
