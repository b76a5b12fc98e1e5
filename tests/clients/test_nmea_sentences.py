"""clients.nmea.sentences: sentences built with pynmea2 -> samples checked against hand-computed
values; refused lines by reason, never an exception."""

from __future__ import annotations

import math

import pynmea2
import pytest

from clients.ais import AisTracker
from clients.nmea import ActuatorMap, NmeaParser, wrap_pi
from tests.clients.nmea_lines import LAT0, T0, gga, hdt, hms, rmc, rot, rpm, rsa, run, vtg, with_checksum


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
    assert not any(p.stats[k] for k in ("r_from_heading", "r_unknown", "tau_u_absent", "tau_r_absent"))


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


def test_inputs_absent_and_counted_without_rpm_and_rsa():
    p, [s] = run([rmc(), hdt(10.0), rot(0.0)])
    assert "tau_u" not in s and "tau_r" not in s  # absent, never 0
    assert p.stats["tau_u_absent"] == 1 and p.stats["tau_r_absent"] == 1
    p, [s] = run([rmc(), hdt(10.0), rpm("S", 1, 1500.0, status="V"), rsa(10.0, status="V")])
    assert "tau_u" not in s and "tau_r" not in s and p.stats["void"] == 2
    p, [s] = run([rmc(), hdt(10.0), rpm("S", 1, 1500.0)])  # an engine without a rudder sensor
    assert s["tau_u"] == pytest.approx(3275.0) and "tau_r" not in s and p.stats["tau_r_absent"] == 1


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


def test_missing_and_stale_heading_make_incomplete_fixes_below_1_kn():
    p, out = run([rmc(hms(0), sog="0.9")])  # too slow for the course over ground to be a heading
    assert out == [] and p.stats["no_heading"] == 1
    lines = [rmc(hms(0), sog="0.9"), hdt(10.0)] + [rmc(hms(k), sog="0.9") for k in range(1, 8)]
    p, out = run(lines)
    # the heading heard in the block of T0 stays usable for 5 s of vessel time
    assert [s["t"] - T0 for s in out] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert p.stats["no_heading"] == 2 and p.stats["samples"] == 6


def test_without_a_heading_the_course_over_ground_at_1_kn_or_more_is_flagged_as_the_heading():
    lines = [rmc(hms(0), sog="1.0", cog="45.0"), rmc(hms(1), sog="6.0", cog="47.0"), rmc(hms(2)), hdt(50.0)]
    p, [a, b, c] = run(lines)
    # no heading: psi = COG, u = SOG, v = 0 by construction; flagged so the twin reads no sway from it
    assert a["heading_from_cog"] is True and a["psi"] == pytest.approx(math.radians(45.0))
    assert a["u"] == pytest.approx(1852.0 / 3600.0) and a["v"] == pytest.approx(0.0, abs=1e-12)
    assert b["heading_from_cog"] is True and b["u"] == pytest.approx(6.0 * 1852.0 / 3600.0)
    assert b["r"] == pytest.approx(math.radians(2.0))  # from the two courses, 1 s apart
    assert "heading_from_cog" not in c and c["psi"] == pytest.approx(math.radians(50.0))  # a heading again
    assert p.stats["heading_from_cog"] == 2 and p.stats["no_heading"] == 0
    p, out = run([rmc(hms(0), sog="0.99", cog="45.0"), vtg(45.0, 5.0), rmc(hms(1), sog="5.0", cog="")])
    assert [s["heading_from_cog"] for s in out] == [True]  # the VTG's 5 kn; then no COG: no heading
    assert p.stats["no_heading"] == 1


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


def test_hostile_field_values_never_raise_nor_give_non_finite_samples():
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


def test_vtg_speed_in_kmh_when_the_knots_are_empty():
    sentence = str(pynmea2.VTG("GP", "VTG", ("45.0", "T", "", "M", "", "N", "18.52", "K", "A")))
    _p, [s] = run([rmc(sog="", cog=""), sentence, hdt(45.0)])
    assert s["u"] == pytest.approx(10.0 * 1852.0 / 3600.0) and s["v"] == pytest.approx(0.0, abs=1e-12)


def test_every_reading_goes_stale_after_max_age_s():
    lines = [rmc(hms(0)), hdt(10.0), rot(60.0), rpm("S", 1, 3000.0), rsa(35.0)]
    lines += [rmc(hms(1.5)), hdt(11.0), rmc(hms(2.5)), hdt(13.0)]  # no ROT, RPM, RSA after T0
    p, [a, b, c] = run(lines, NmeaParser(max_age_s=2.0))
    assert (a["r"], a["tau_u"], a["tau_r"]) == (pytest.approx(math.radians(1.0)), 13100.0, 2580.0)
    assert (b["r"], b["tau_u"], b["tau_r"]) == (pytest.approx(math.radians(1.0)), 13100.0, 2580.0)  # 1.5 s old
    # 2.5 s old: r from the headings (2 deg in 1 s), no inputs
    assert c["r"] == pytest.approx(math.radians(2.0)) and not {"tau_u", "tau_r"} & set(c)
    assert p.stats["r_from_heading"] == 1 and p.stats["tau_u_absent"] == 1 and p.stats["tau_r_absent"] == 1
    with pytest.raises(ValueError, match="max_age_s must be > 0"):
        NmeaParser(max_age_s=0.0)


def test_readings_before_the_first_fix_count_from_its_time():
    # a heading heard before any dated fix is stamped with the first fix time: usable for 5 s from it
    p, out = run([hdt(20.0), rmc(hms(0), sog="0.5"), rmc(hms(5), sog="0.5"), rmc(hms(6), sog="0.5")])
    assert [s["t"] - T0 for s in out] == [0.0, 5.0] and p.stats["no_heading"] == 1
    assert out[0]["psi"] == pytest.approx(math.radians(20.0))
