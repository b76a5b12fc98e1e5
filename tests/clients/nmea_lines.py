"""NMEA 0183 lines for the clients tests, built with pynmea2 (and pyais for AIS), and the times and
positions they give by hand."""

from __future__ import annotations

import pynmea2
from pyais import encode_dict

from clients.nmea import NmeaParser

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


def vhw(knots: str = "9.5", kmh: str = "17.6") -> str:
    """Water speed along the hull (and no heading)."""
    return str(pynmea2.VHW("II", "VHW", ("", "T", "", "M", knots, "N", kmh, "K")))


def vbw(lon_kn: str = "9.0", trans_kn: str = "-0.4", valid: str = "A") -> str:
    """A two-axis log: water speeds (kn, negative trans = port), no ground speeds."""
    return str(pynmea2.VBW("VD", "VBW", (lon_kn, trans_kn, valid, "", "", "V")))


def mwv(angle_deg: str, speed: str, units: str = "M", reference: str = "R", status: str = "A") -> str:
    """Wind angle (deg clockwise from the bow) and speed, relative (R) or theoretical/true (T)."""
    return str(pynmea2.MWV("WI", "MWV", (angle_deg, reference, speed, units, status)))


def mwd(direction_true: str, knots: str = "", mps: str = "") -> str:
    """The true wind: the direction it comes from (deg true) and its speed in knots and/or m/s."""
    return str(pynmea2.MWD("WI", "MWD", (direction_true, "T", "", "M", knots, "N", mps, "M")))


def gll(hms: str, lat: str = "5957.123456", lon: str = "01043.654321", status: str = "A", mode: str = "A") -> str:
    """A position and its UTC time (no date), as RMC's."""
    return str(pynmea2.GLL("GP", "GLL", (lat, "N", lon, "W", hms, status, mode)))


def zda(hms: str, day: str = "17", month: str = "05", year: str = "2024") -> str:
    """UTC time and date (day, month, year: empty in many loggers' ZDA)."""
    return str(pynmea2.ZDA("GP", "ZDA", (hms, day, month, year, "00", "")))


def vwt(angle_deg: str, side: str, mps: str = "", knots: str = "", kmh: str = "") -> str:
    """The relative wind: 0-180 deg off the bow to port (L) or starboard (R), and its speed."""
    return str(pynmea2.VWT("II", "VWT", (angle_deg, side, knots, "N", mps, "M", kmh, "K")))


def run(lines: list[str], parser: NmeaParser | None = None) -> tuple[NmeaParser, list[dict]]:
    """Each line through ``parser`` (a default one if None) as a terminated line, then its end:
    the parser and every sample it gave."""
    parser = parser or NmeaParser()
    out: list[dict] = []
    for line in lines:
        out += parser.feed(line + "\r\n")
    return parser, out + parser.finish()


def with_checksum(body: str) -> str:
    """``$body*hh`` with the right checksum (for sentences pynmea2 will not build)."""
    return f"${body}*{pynmea2.NMEASentence.checksum(body):02X}"


def hms(seconds_after_noon: float) -> str:
    """The RMC/GGA time ``seconds_after_noon`` after T0's (12:34:56.5)."""
    s = 12 * 3600 + 34 * 60 + 56.5 + seconds_after_noon
    return f"{int(s // 3600):02d}{int(s % 3600 // 60):02d}{s % 60:05.2f}"


def track(n: int) -> list[str]:
    """``n`` fixes one second apart (T0, T0 + 1, ...), each an RMC and an HDT of k degrees."""
    return [line for k in range(n) for line in (rmc(hms(k)), hdt(float(k)))]


def ais_line(mmsi: int = 257000001) -> str:
    """A class A position report of ``mmsi``: 59.95 N 10.7 W, 8 kn, course 180 deg."""
    return encode_dict(
        {"type": 1, "mmsi": mmsi, "lat": 59.95, "lon": -10.7, "speed": 8.0, "course": 180.0, "heading": 181},
        talker_id="AI",
        sentence_type="VDM",
    )[0]
