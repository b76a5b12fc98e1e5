"""``asv-twin gateway-nmea`` end to end: an NMEA file of a vessel in a steady turn (with AIS lines
of one target and some bad lines) through the command, into a real service on loopback."""

from __future__ import annotations

import math
import signal
import socketserver
import subprocess
import sys
import threading
import time

import numpy as np
import pynmea2
import pytest
from pyais import encode_dict

from clients.service_client import ServiceClient
from tests.support import wait_until
from twin_core.geodesy import Origin, geodetic_to_ned, ned_to_geodetic

pytestmark = pytest.mark.slow

# a steady turn: speed over ground U, yaw rate R, course = heading + BETA (the hull crabs)
U_MPS, R_RAD_S, BETA_DEG, PSI0_DEG = 4.0, 0.02, 4.0, 30.0
RATE_HZ, N_FIXES = 2.0, 120
RPM, RUDDER_DEG = 2100.0, 5.0
ORIGIN = Origin(59.9, 10.7)
MMSI = 257123456


def nmea_lat_lon(lat: float, lon: float) -> tuple[str, str, str, str]:
    """Degrees -> NMEA ddmm.mmmmmmm (7 decimals of minutes: 0.2 mm) and hemispheres."""

    def dm(value: float, width: int) -> str:
        deg = int(abs(value))
        return f"{deg:0{width}d}{(abs(value) - deg) * 60.0:010.7f}"

    return dm(lat, 2), "N" if lat >= 0 else "S", dm(lon, 3), "E" if lon >= 0 else "W"


def utc(t: float) -> tuple[str, str]:
    """Unix time -> (hhmmss.ss, ddmmyy)."""
    d = time.gmtime(math.floor(t))
    return f"{d.tm_hour:02d}{d.tm_min:02d}{d.tm_sec + (t - math.floor(t)):05.2f}", time.strftime("%d%m%y", d)


def write_log(path, t0: float) -> dict:
    """The NMEA file; returns what was sailed (times, NED positions, headings)."""
    k = np.arange(N_FIXES)
    t = t0 + k / RATE_HZ
    psi = np.radians(PSI0_DEG) + R_RAD_S * (t - t0)
    chi = psi + np.radians(BETA_DEG)
    chi0 = chi[0]
    # ground velocity U (cos chi, sin chi) integrated from the origin
    x = U_MPS / R_RAD_S * (np.sin(chi) - np.sin(chi0))
    y = -U_MPS / R_RAD_S * (np.cos(chi) - np.cos(chi0))
    lat, lon = ned_to_geodetic(x, y, ORIGIN)
    sog_kn = U_MPS * 3600.0 / 1852.0
    tx, ty = 500.0, 300.0  # the AIS target, NED about the origin
    tlat, tlon = ned_to_geodetic(tx, ty, ORIGIN)
    lines = ["", "hello, this is not NMEA"]
    for i in range(N_FIXES):
        hms, date = utc(t[i])
        la, ns, lo, ew = nmea_lat_lon(float(lat[i]), float(lon[i]))
        cog = f"{math.degrees(chi[i]) % 360.0:.5f}"
        block = [
            str(pynmea2.RMC("GP", "RMC", (hms, "A", la, ns, lo, ew, f"{sog_kn:.6f}", cog, date, "", "", "A"))),
            str(pynmea2.GGA("GP", "GGA", (hms, la, ns, lo, ew, "4", "12", "0.6", "2.0", "M", "18.0", "M", "", ""))),
            str(pynmea2.HDT("HE", "HDT", (f"{math.degrees(psi[i]) % 360.0:.5f}", "T"))),
            str(pynmea2.ROT("HE", "ROT", (f"{math.degrees(R_RAD_S) * 60.0:.4f}", "A"))),
            str(pynmea2.RPM("ER", "RPM", ("S", "1", f"{RPM:.1f}", "0.0", "A"))),
            str(pynmea2.RSA("II", "RSA", (f"{RUDDER_DEG:.1f}", "A", "", ""))),
        ]
        if i % 20 == 5:
            block += encode_dict(
                {
                    "type": 1,
                    "mmsi": MMSI,
                    "lat": float(tlat),
                    "lon": float(tlon),
                    "speed": 6.0,
                    "course": 200.0,
                    "heading": 199,
                },
                talker_id="AI",
                sentence_type="VDM",
            )
        if i == 7:
            block += encode_dict(
                {"type": 5, "mmsi": MMSI, "shipname": "TEST TARGET", "to_bow": 22, "to_stern": 8},
                talker_id="AI",
                sentence_type="VDM",
                seq_id=1,
            )
        if i == 30:
            body, checksum = block[2].split("*")  # $HEHDT,<heading>,T: a digit of the heading changed
            block.append(body[:7] + ("9" if body[7] != "9" else "8") + body[8:] + "*" + checksum)
            block.append(block[0][:30] + block[3])  # a sentence cut by the next
        lines += block
    path.write_text("\r\n".join(lines) + "\r\n" + lines[-6][:25])  # the file ends mid-sentence
    return {"t": t, "x": x, "y": y, "psi": psi, "origin": (float(lat[0]), float(lon[0])), "target": (tx, ty)}


@pytest.fixture(scope="module")
def service(module_service_factory):
    # a long update interval: the twin's worker stays out of the way of this test
    return module_service_factory(env={"ASV_TWIN_UPDATE_INTERVAL_S": "600"})


def test_gateway_nmea_file_into_the_service(service, tmp_path):
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        created = admin.register("nmea-1")
    token = created["gateway_token"]
    t0 = math.floor(time.time()) - 1800.0 + 0.5
    sailed = write_log(tmp_path / "log.nmea", t0)
    cmd = [
        sys.executable,
        "-m",
        "twin_core.cli.main",
        "gateway-nmea",
        "--source",
        str(tmp_path / "log.nmea"),
        "--vessel",
        "nmea-1",
        "--token",
        token,
        "--url",
        service.url,
        "--batch-size",
        "25",
        "--batch-interval-s",
        "600",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr + service.log_tail()
    out = proc.stdout
    assert "had no origin: set it to the first fix" in out
    assert f"samples posted: {N_FIXES} in 5 batches, acknowledged {N_FIXES} ({N_FIXES} new, 0 already stored)" in out
    assert "bad_checksum 1" in out and "partial 2" in out and "not_nmea 1" in out and "blank 1" in out

    with ServiceClient(service.url, token) as gw:
        vessel = gw.get_vessel("nmea-1")
        stored = gw.all_telemetry("nmea-1")
        targets = gw.get_targets("nmea-1")["targets"]
    origin = Origin(vessel["origin"]["lat"], vessel["origin"]["lon"])
    assert (origin.lat_deg, origin.lon_deg) == pytest.approx(sailed["origin"], abs=1e-8)

    assert [s["t"] for s in stored] == pytest.approx(list(sailed["t"]), abs=1e-6)
    x = np.array([s["x"] for s in stored])
    y = np.array([s["y"] for s in stored])
    # NMEA's 1e-7 minutes of lat/lon are 0.2 mm; the origin is the first fix as the file gives it
    assert np.max(np.hypot(x - sailed["x"], y - sailed["y"])) < 1e-3
    assert math.hypot(sailed["x"][-1], sailed["y"][-1]) > 200.0  # (it went somewhere: a 226 m chord)
    psi = np.array([s["psi"] for s in stored])
    assert np.max(np.abs(np.angle(np.exp(1j * (psi - sailed["psi"]))))) < 1e-6
    for s in stored:
        assert s["u"] == pytest.approx(U_MPS * math.cos(math.radians(BETA_DEG)), abs=1e-5)
        assert s["v"] == pytest.approx(U_MPS * math.sin(math.radians(BETA_DEG)), abs=1e-5)
        assert s["r"] == pytest.approx(R_RAD_S, abs=1e-6)
        assert s["tau_u"] == pytest.approx(6419.0)  # 13100 (2100 / 3000)^2
        assert s["tau_r"] == pytest.approx(368.571429, abs=1e-5)  # 2580 (5 / 35)

    [target] = targets
    assert target["target_id"] == str(MMSI) and target["name"] == "TEST TARGET" and target["length_m"] == 30.0
    assert target["t"] == pytest.approx(sailed["t"][105])  # the last report, in the block of fix 105
    assert target["sog_mps"] == pytest.approx(6.0 * 1852.0 / 3600.0) and target["cog_rad"] == pytest.approx(
        math.radians(200.0)
    )
    tx, ty = geodetic_to_ned(target["lat"], target["lon"], origin)
    assert math.hypot(float(tx) - sailed["target"][0], float(ty) - sailed["target"][1]) < 0.5  # AIS: 1e-4 min

    # the same file again: every sample is acknowledged as already stored
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"acknowledged {N_FIXES} (0 new, {N_FIXES} already stored)" in again.stdout
    assert "had no origin" not in again.stdout


def test_gateway_nmea_unacknowledged_batch_exits_1(service, tmp_path):
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        token = admin.register("nmea-2")["gateway_token"]
    # a log from 2 hours in the future: beyond the service's allowed clock skew
    write_log(tmp_path / "future.nmea", math.floor(time.time()) + 7200.0)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "twin_core.cli.main",
            "gateway-nmea",
            "--source",
            str(tmp_path / "future.nmea"),
            "--vessel",
            "nmea-2",
            "--token",
            token,
            "--url",
            service.url,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "posting 50 samples" in proc.stderr and "422" in proc.stderr and "in the future" in proc.stderr


def test_gateway_nmea_tcp_stream_until_sigterm(service, tmp_path):
    """A TCP NMEA server that sends 10 fixes and stays connected: the command posts them on time,
    and on SIGTERM posts the fix still pending, says so and exits 0."""
    with ServiceClient(service.url, service.admin_token, retry=None) as admin:
        token = admin.register("nmea-3", origin=(ORIGIN.lat_deg, ORIGIN.lon_deg))["gateway_token"]
    write_log(tmp_path / "log.nmea", math.floor(time.time()) - 900.0)
    blocks = (tmp_path / "log.nmea").read_bytes().split(b"$GPRMC")[1:11]  # 10 fix blocks
    hold = threading.Event()

    class Talker(socketserver.BaseRequestHandler):
        def handle(self) -> None:
            for block in blocks:
                self.request.sendall(b"$GPRMC" + block)
            hold.wait(30.0)

    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Talker)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "twin_core.cli.main",
            "gateway-nmea",
            "--source",
            f"tcp://127.0.0.1:{server.server_address[1]}",
            "--vessel",
            "nmea-3",
            "--token",
            token,
            "--url",
            service.url,
            "--batch-interval-s",
            "0.2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with ServiceClient(service.url, token) as gw:
            wait_until(lambda: gw.get_vessel("nmea-3")["telemetry_count"] >= 9, 120, "the gateway's first 9 fixes", 0.1)
            assert gw.get_vessel("nmea-3")["telemetry_count"] == 9  # the 10th fix waits for a newer one
            proc.send_signal(signal.SIGTERM)
            stdout, stderr = proc.communicate(timeout=30)
            assert proc.returncode == 0, stdout + stderr
            assert gw.get_vessel("nmea-3")["telemetry_count"] == 10
    finally:
        hold.set()
        if proc.poll() is None:
            proc.kill()
        server.shutdown()
        server.server_close()
    assert "connected to tcp://127.0.0.1" in stdout and "stopped; what was pending has been posted" in stdout
    assert "samples posted: 10" in stdout and "had no origin" not in stdout
