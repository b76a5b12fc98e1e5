"""clients.nmea.sensors through NmeaParser: the speed log (VHW, VBW) and the wind (MWV R, MWV T,
MWD) on real sentences with their checksums -> the samples' u_w, v_w, wind_speed_mps and
wind_angle_rad, unit conversions and the true-to-apparent conversion checked against values
computed by hand; which reading wins, stale readings, refusals by reason, never an exception."""

from __future__ import annotations

import math

import pytest

from clients.nmea import NmeaParser
from clients.nmea.sensors import SENSOR_KEYS, apparent_of_true
from tests.clients.nmea_lines import T0, hdt, hms, mwd, mwv, rmc, run, vbw, vhw, with_checksum
from twin_core.environment import apparent_wind
from twin_core.telemetry import SENSOR_FIELDS

KN = 1852.0 / 3600.0  # m/s per knot
BASE_KEYS = ["t", "lat", "lon", "psi", "u", "v", "r"]  # no RPM nor RSA: no tau_u, tau_r
# real sentences as they come off the wire, with their checksums
VHW_LINE = "$IIVHW,245.1,T,245.1,M,05.20,N,09.63,K*5E"  # 5.20 kn (9.63 km/h) through the water
VBW_LINE = "$VDVBW,05.10,-0.80,A,05.30,-0.10,A*5A"  # 5.10 kn ahead, 0.80 kn to port through the water
MWV_R_LINE = "$IIMWV,045.0,R,12.5,N,A*0A"  # apparent: 12.5 kn from 45 deg to starboard
MWV_T_LINE = "$IIMWV,315.5,T,07.2,M,A*0F"  # true: 7.2 m/s from 44.5 deg to port
MWD_LINE = "$WIMWD,210.0,T,208.5,M,15.6,N,8.0,M*6C"  # true: from 210 deg true, 8.0 m/s (15.6 kn)


def fix(*sensor_lines: str, k: float = 0.0, heading: float = 90.0) -> list[str]:
    """One fix at T0 + k: RMC (10 kn, course 90 deg true), HDT ``heading``, then ``sensor_lines``.
    With heading 90: u = 10 kn = 5.144444 m/s, v = 0."""
    return [rmc(hms(k)), hdt(heading), *sensor_lines]


def sensors(sample: dict) -> dict:
    return {k: sample[k] for k in SENSOR_KEYS if k in sample}


def test_the_sample_keys_are_the_service_s():
    assert SENSOR_KEYS == SENSOR_FIELDS
    _p, [s] = run(fix(VBW_LINE, MWV_R_LINE))
    assert list(s) == [*BASE_KEYS, *SENSOR_FIELDS]
    _p, [s] = run(fix())
    assert list(s) == BASE_KEYS  # no log, no anemometer: no keys (the service refuses null)


# --- the speed log ------------------------------------------------------------------------------
def test_vhw_gives_u_w_in_knots_or_km_h():
    _p, [s] = run(fix(VHW_LINE))
    assert sensors(s) == {"u_w": pytest.approx(2.675111, abs=1e-6)}  # 5.20 kn x 1852 / 3600
    _p, [s] = run(fix(vhw(knots="", kmh="18.0")))
    assert sensors(s) == {"u_w": pytest.approx(5.0, abs=1e-12)}  # 18 km/h / 3.6
    _p, [s] = run(fix(vhw(knots="9.5", kmh="")))
    assert s["u_w"] == pytest.approx(4.887222, abs=1e-6)


def test_vbw_gives_u_w_and_v_w_negative_to_port_and_wins_over_vhw():
    _p, [s] = run(fix(VBW_LINE))
    assert sensors(s) == {"u_w": pytest.approx(2.623667, abs=1e-6), "v_w": pytest.approx(-0.411556, abs=1e-6)}
    _p, [s] = run(fix(VBW_LINE, VHW_LINE))  # the two-axis log, whichever came last
    assert s["u_w"] == pytest.approx(2.623667, abs=1e-6) and "v_w" in s
    _p, [s] = run(fix(vbw(lon_kn="9.0", trans_kn="")))  # no transverse speed: u_w only
    assert sensors(s) == {"u_w": pytest.approx(4.63, abs=1e-12)}
    p, [s] = run(fix(vbw(valid="V"), VHW_LINE))  # water speeds not valid: void, the VHW instead
    assert sensors(s) == {"u_w": pytest.approx(2.675111, abs=1e-6)} and p.stats["void"] == 1


# --- the wind -----------------------------------------------------------------------------------
def test_mwv_relative_is_the_apparent_wind_in_every_unit():
    _p, [s] = run(fix(MWV_R_LINE))
    assert sensors(s) == {
        "wind_speed_mps": pytest.approx(6.430556, abs=1e-6),  # 12.5 kn
        "wind_angle_rad": pytest.approx(0.785398, abs=1e-6),  # 45 deg to starboard
    }
    cases = [
        (mwv("330.0", "36.0", "K"), 10.0, -0.5235988),  # 330 deg clockwise = 30 deg to port; 36 km/h
        (mwv("180.0", "7.5", "M"), 7.5, -math.pi),  # from astern: -pi (wrapped to [-pi, pi))
        (mwv("0.0", "14.0", "N"), 7.202222, 0.0),  # from ahead, 14 kn
        (mwv("359.9", "1.0", "M"), 1.0, -0.0017453),
    ]
    for line, speed, angle in cases:
        p, [s] = run(fix(line))
        assert s["wind_speed_mps"] == pytest.approx(speed, abs=1e-6), line
        assert s["wind_angle_rad"] == pytest.approx(angle, abs=1e-7), line
        assert -math.pi <= s["wind_angle_rad"] < math.pi and p.stats["wind_from_true"] == 0


def test_mwv_true_is_converted_to_apparent_with_the_fix_s_own_motion():
    # heading 90, 10 kn ahead (u = 5.144444, v = 0); the true wind 7.2 m/s from 44.5 deg to port:
    # air over ground in body axes -7.2 (cos -44.5, sin -44.5) = (-5.135403, 5.046547), relative to
    # the hull (-10.279848, 5.046547): 11.451764 m/s from atan2(-5.046547, 10.279848) = -0.456354 rad
    p, [s] = run(fix(MWV_T_LINE))
    assert s["wind_speed_mps"] == pytest.approx(11.451764, abs=1e-6)
    assert s["wind_angle_rad"] == pytest.approx(-0.456354, abs=1e-6)
    assert p.stats["wind_from_true"] == 1
    # crabbing: heading 0, course 30 deg, 10 kn: u = 4.455220, v = 2.572222; a true head wind of
    # 5 m/s: relative air (-9.455220, -2.572222): 9.798852 m/s from 0.265615 rad to starboard
    _p, [s] = run([rmc(hms(0), cog="30.0"), hdt(0.0), mwv("0.0", "5.0", reference="T")])
    assert (s["u"], s["v"]) == (pytest.approx(4.455220, abs=1e-6), pytest.approx(2.572222, abs=1e-6))
    assert s["wind_speed_mps"] == pytest.approx(9.798852, abs=1e-6)
    assert s["wind_angle_rad"] == pytest.approx(0.265615, abs=1e-6)
    # at rest (SOG 0 without a course) the true wind is the apparent one
    _p, [s] = run([rmc(hms(0), sog="0.0", cog=""), hdt(0.0), mwv("90.0", "5.0", reference="T")])
    assert (s["wind_speed_mps"], s["wind_angle_rad"]) == (pytest.approx(5.0), pytest.approx(math.pi / 2))


def test_mwd_true_from_north_is_converted_with_heading_and_motion():
    # from 210 deg true, heading 90: 120 deg off the bow (starboard quarter), 8.0 m/s (the m/s field
    # before the knots); relative air (4 - 5.144444, -6.928203): 7.022090 m/s from 1.407088 rad
    p, [s] = run(fix(MWD_LINE))
    assert s["wind_speed_mps"] == pytest.approx(7.022090, abs=1e-6)
    assert s["wind_angle_rad"] == pytest.approx(1.407088, abs=1e-6)
    assert p.stats["wind_from_true"] == 1
    # from north at 20 kn (knots only), heading east at 10 kn: from port, twice the own speed,
    # so 5.144444 sqrt(5) = 11.503327 m/s from -atan(2) = -1.107149 rad
    _p, [s] = run(fix(mwd("0.0", knots="20.0")))
    assert s["wind_speed_mps"] == pytest.approx(11.503327, abs=1e-6)
    assert s["wind_angle_rad"] == pytest.approx(-1.107149, abs=1e-6)
    # twin_core's apparent wind of the same true wind and motion agrees
    assert apparent_wind(20.0 * KN, 0.0, math.pi / 2, 10.0 * KN, 0.0) == pytest.approx(
        (s["wind_speed_mps"], s["wind_angle_rad"]), abs=1e-12
    )


def test_apparent_of_true_agrees_with_twin_core_everywhere():
    for speed in (0.0, 3.0, 12.0):
        for from_deg in range(0, 360, 30):
            for psi_deg, u, v in ((0.0, 0.0, 0.0), (77.0, 5.0, -1.0), (200.0, -2.0, 0.5)):
                off_bow = math.radians(from_deg - psi_deg)
                ours = apparent_of_true(speed, off_bow, u, v)
                theirs = apparent_wind(speed, math.radians(from_deg), math.radians(psi_deg), u, v)
                assert ours[0] == pytest.approx(theirs[0], abs=1e-9)
                if ours[0] > 1e-9:
                    assert math.cos(ours[1] - theirs[1]) == pytest.approx(1.0, abs=1e-12)
    assert apparent_of_true(0.0, 1.0, 0.0, 0.0) == (0.0, 0.0)


def test_the_apparent_wind_wins_over_a_true_one():
    p, [s] = run(fix(MWV_T_LINE, MWV_R_LINE, MWD_LINE))
    assert s["wind_angle_rad"] == pytest.approx(math.pi / 4) and p.stats["wind_from_true"] == 0
    _p, [s] = run(fix(MWV_T_LINE, MWD_LINE))  # of two true winds, the latest (MWD)
    assert s["wind_speed_mps"] == pytest.approx(7.022090, abs=1e-6)


# --- freshness ----------------------------------------------------------------------------------
def test_sensor_readings_go_stale_after_max_age_s():
    lines = fix(VBW_LINE, MWV_R_LINE) + [line for k in range(1, 8) for line in fix(k=float(k))]
    _p, out = run(lines)
    assert [s["t"] - T0 for s in out] == [float(k) for k in range(8)]
    with_sensors = [s["t"] - T0 for s in out if "u_w" in s and "wind_speed_mps" in s]
    assert with_sensors == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # within 5 s of vessel time; not at 6, 7
    assert all(set(sensors(s)) == set() for s in out[6:])
    # a stale apparent wind leaves a fresh true one to be used
    lines = fix(MWV_R_LINE) + fix(k=6.0) + [MWV_T_LINE]
    p, [_a, b] = run(lines)
    assert b["wind_speed_mps"] == pytest.approx(11.451764, abs=1e-6) and p.stats["wind_from_true"] == 1
    _p, [a, b] = run(fix(VHW_LINE) + fix(k=3.0), NmeaParser(max_age_s=2.0))
    assert "u_w" in a and "u_w" not in b


def test_sensor_readings_before_the_first_fix_count_from_its_time():
    _p, out = run([VBW_LINE, MWV_R_LINE, *fix(), *fix(k=5.0), *fix(k=6.0)])
    assert [("u_w" in s, "wind_angle_rad" in s) for s in out] == [(True, True), (True, True), (False, False)]


# --- refusals -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (mwv("45.0", "10.0", status="V"), "void"),
        (mwv("", "10.0"), "void"),
        (mwv("45.0", ""), "void"),
        (mwv("45.0", "10.0", reference="X"), "unparsable"),
        (mwv("45.0", "10.0", units="Q"), "unparsable"),
        (mwv("45.0", "-1.0"), "unparsable"),  # a negative speed
        (mwv("45.0", "81.0", units="M"), "unparsable"),  # beyond the service's 80 m/s
        (mwv("45.0", "nan"), "unparsable"),
        (mwd("", knots="10.0"), "void"),  # no true direction (the magnetic one is not used)
        (mwd("10.0"), "void"),  # no speed
        (vhw(knots="", kmh=""), "void"),
        (vhw(knots="70.0"), "unparsable"),  # 36 m/s through the water: beyond 30
        (vbw(valid="V"), "void"),
        (vbw(lon_kn=""), "void"),
        (vbw(trans_kn="40.0"), "unparsable"),  # 20.6 m/s sideways: beyond 15
        (with_checksum("IIMWV,45.0,R,10.0"), "void"),  # cut short: no units, no status
    ],
)
def test_bad_sensor_sentences_are_counted_by_reason_and_not_attached(line: str, reason: str):
    p, [s] = run(fix(line))
    assert sensors(s) == {} and p.stats[reason] == 1, (line, dict(p.stats))


def test_hostile_sensor_field_values_never_raise_nor_give_bad_samples():
    base = [VHW_LINE, VBW_LINE, MWV_R_LINE, MWV_T_LINE, MWD_LINE]
    hostile = ["", "x", "-", "nan", "inf", "-1e999", "1e308", "99999999", ",", "A", "R", "T", "-0"]
    p = NmeaParser()
    samples: list[dict] = []
    k = 0
    for good in base:
        fields = good[1:].split("*")[0].split(",")
        for i in range(1, len(fields)):
            for value in hostile:
                k += 1
                samples += p.feed(rmc(hms(k)))
                samples += p.feed(hdt(90.0))
                samples += p.feed(with_checksum(",".join([*fields[:i], value, *fields[i + 1 :]])))
    samples += p.finish()
    assert len(samples) == k
    for s in samples:
        assert all(math.isfinite(v) for v in s.values())
        assert -10.0 <= s.get("u_w", 0.0) <= 30.0 and abs(s.get("v_w", 0.0)) <= 15.0
        assert 0.0 <= s.get("wind_speed_mps", 0.0) <= 80.0 and -math.pi <= s.get("wind_angle_rad", 0.0) < math.pi
        assert ("wind_speed_mps" in s) == ("wind_angle_rad" in s) and ("v_w" not in s or "u_w" in s)
    assert p.stats["unparsable"] > 0 and p.stats["void"] > 0
