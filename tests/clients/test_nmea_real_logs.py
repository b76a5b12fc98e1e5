"""clients.nmea: the sentences real logs write beside RMC and MWV — GLL positions, ZDA dates (or
none: a stated start date), VWT winds — against hand-computed values, and a block of lines as
signalk-server's sample log ``plaka.log`` writes them."""

from __future__ import annotations

import datetime as dt
import math

import pytest

from clients.nmea import NmeaParser
from tests.clients.nmea_lines import T0, gll, hdt, hms, mwd, mwv, rmc, run, vtg, vwt, with_checksum, zda


def test_gll_is_a_fix_dated_by_the_last_rmc():
    p, out = run([rmc(hms(0)), hdt(90.0), gll(hms(1), lat="5957.600000"), hdt(91.0), vtg(91.0, 10.0)])
    assert [s["t"] for s in out] == [T0, T0 + 1.0]
    assert out[1]["lat"] == pytest.approx(59.96, abs=1e-12) and out[1]["lon"] == pytest.approx(-(10 + 43.654321 / 60))
    assert out[1]["u"] == pytest.approx(10.0 * 1852 / 3600) and out[1]["v"] == pytest.approx(0.0, abs=1e-12)
    assert p.stats["fixes"] == 2 and p.stats["samples"] == 2 and p.stats["no_date"] == 0


def test_an_invalid_gll_is_void():
    p, out = run([rmc(hms(0)), hdt(90.0), gll(hms(1), status="V"), gll(hms(2), mode="N"), hdt(91.0)])
    assert [s["t"] for s in out] == [T0] and p.stats["void"] == 2


def test_a_dated_zda_dates_gll_fixes_and_one_without_its_date_is_void():
    # ZDA 12:34:56.50 on 17 May 2024 = T0 (tests/clients/nmea_lines.py)
    p, out = run([zda(hms(0)), gll(hms(0)), hdt(45.0), vtg(45.0, 5.0), zda(hms(1), "", "", ""), gll(hms(1)), hdt(45.0)])
    assert [s["t"] for s in out] == [T0, T0 + 1.0]
    assert p.stats["void"] == 1 and p.stats["date_assumed"] == 0


def test_without_any_date_a_fix_is_no_date_unless_the_start_date_is_given():
    lines = [gll("235959.00"), hdt(10.0), vtg(10.0, 4.0), gll("000000.00"), hdt(10.0), gll("000001.00"), hdt(10.0)]
    p, out = run(lines)
    assert out == [] and p.stats["no_date"] == 3
    p, out = run(lines, NmeaParser(assume_date=dt.date(2024, 5, 17)))
    # 2024-05-17 23:59:59 = 19860 * 86400 + 86399; then midnight passes: the next day
    assert [s["t"] for s in out] == [1715990399.0, 1715990400.0, 1715990401.0]
    assert p.stats["date_assumed"] == 3 and p.stats["no_date"] == 0


def test_a_real_date_takes_over_from_the_assumed_one():
    p, out = run(
        [gll(hms(0)), hdt(1.0), vtg(1.0, 2.0), rmc(hms(1)), hdt(1.0), gll(hms(2)), hdt(1.0)],
        NmeaParser(assume_date=dt.date(2024, 5, 16)),  # a day early: the RMC's date wins from then on
    )
    assert [s["t"] for s in out] == [T0 - 86400.0, T0 + 1.0, T0 + 2.0]
    assert p.stats["date_assumed"] == 1


def test_vwt_is_the_apparent_wind_to_port_negative_when_no_mwv_gives_one():
    base = [rmc(hms(0), sog="0.0", cog=""), hdt(0.0)]
    _p, out = run([*base, vwt("039", "L", mps="4.17", knots="8.10")])
    assert out[0]["wind_speed_mps"] == pytest.approx(4.17)  # m/s first
    assert out[0]["wind_angle_rad"] == pytest.approx(-math.radians(39.0))
    _p, out = run([*base, vwt("120", "R", knots="10.0")])
    assert out[0]["wind_speed_mps"] == pytest.approx(10.0 * 1852 / 3600)
    assert out[0]["wind_angle_rad"] == pytest.approx(math.radians(120.0))
    _p, out = run([*base, vwt("039", "L", kmh="36.0")])
    assert out[0]["wind_speed_mps"] == pytest.approx(10.0)
    # an MWV R wins over a VWT; a VWT wins over a true wind (no conversion counted)
    _p, out = run([*base, vwt("039", "L", mps="4.17"), mwv("90.0", "3.0")])
    assert out[0]["wind_angle_rad"] == pytest.approx(math.radians(90.0))
    p, out = run([*base, mwd("180.0", mps="5.0"), vwt("039", "L", mps="4.17")])
    assert out[0]["wind_speed_mps"] == pytest.approx(4.17) and p.stats["wind_from_true"] == 0


@pytest.mark.parametrize("line", [vwt("039", "X", mps="4.0"), vwt("190", "L", mps="4.0")])
def test_a_vwt_with_a_bad_side_or_angle_is_unparsable(line: str):
    p, out = run([rmc(hms(0), sog="0.0", cog=""), hdt(0.0), line])
    assert p.stats["unparsable"] == 1 and "wind_speed_mps" not in out[0]


# two blocks of signalk-server 2.23.0's samples/plaka.log, as they are (HDT empty, ZDA undated)
PLAKA = """$IIVHW,,T,,M,06.11,N,11.31,K*51
$IIVPW,4.71,N,,*03
$IIVTG,224.44,T,224.44,M,5.81,N,,,D*68
$IIMWV,338,R,13.41,N,A*2C
$IIVWT,039,L,08.10,N,04.17,M,,*2B
$IIHDT,,T*0C
$GPWCV,,N,,D*5F
$GPXTE,A,A,,R,N,D*06
$GPZDA,095559,,,,00,*4D
$IIDBT,034.25,f,010.44,M,005.64,F*27
$GPGLL,6005.071,N,02332.346,E,095559,A,D*43
$GPGSV,,,,,,,,,,,,,,,,,,,*79
$IIHDM,,M*0C
$IIHDT,,T*0C
$IIMWD,,,,,08.16,N,04.20,M*54
$IIVDR,,,,,,N*0E
$IIVHW,,T,,M,06.12,N,11.33,K*50
$IIVPW,4.17,N,,*03
$IIVTG,225.18,T,225.18,M,5.80,N,,,D*69
$IIMWV,313,T,08.16,N,A*2B
$IIVWT,047,L,08.16,N,04.20,M,,*20
$IIHDT,,T*0C
$GPWCV,,N,,D*5F
$GPXTE,A,A,,R,N,D*06
$GPZDA,095601,,,,00,*43
$IIDBT,034.31,f,010.46,M,005.65,F*21
$GPGLL,6005.068,N,02332.341,E,095601,A,D*42
""".splitlines()


def test_plaka_lines_give_dated_gll_fixes_with_the_course_over_ground_as_heading():
    p, out = run(PLAKA, NmeaParser(assume_date=dt.date(2017, 1, 1)))
    # every GLL a fix, dated; the log has no heading (its HDT are empty): its VTG's course at 5.8 kn
    assert p.stats["fixes"] == 2 and p.stats["no_date"] == 0 and p.stats["no_heading"] == 0
    assert [s["heading_from_cog"] for s in out] == [True, True] and p.stats["heading_from_cog"] == 2
    assert out[-1]["psi"] == pytest.approx(math.radians(225.18) - 2 * math.pi)
    assert out[-1]["u"] == pytest.approx(5.8 * 1852 / 3600) and out[-1]["v"] == pytest.approx(0.0, abs=1e-9)
    assert p.stats["void"] >= 6  # empty HDT and HDM, undated ZDA, an MWD without a direction
    assert p.stats["bad_checksum"] == 0 and p.stats["unparsable"] == 0


def test_hostile_gll_zda_and_vwt_fields_never_raise_nor_give_non_finite_samples():
    base = [gll(hms(0)), zda(hms(0)), vwt("039", "L", mps="4.17", knots="8.10")]
    hostile = ["", "x", "-", "nan", "inf", "-1e999", "1e308", "99999999", "0", "32", ",", "A", "L", "-0"]
    p = NmeaParser(assume_date=dt.date(2024, 5, 17))
    samples: list[dict] = []
    k = 0
    for good in base:
        fields = good[1:].split("*")[0].split(",")
        for i in range(1, len(fields)):
            for value in hostile:
                k += 1
                samples += p.feed(with_checksum(",".join([*fields[:i], value, *fields[i + 1 :]])))
                samples += p.feed(rmc(hms(k)))  # a newer fix to complete the last
                samples += p.feed(hdt(10.0))
    samples += p.finish()
    assert samples and all(math.isfinite(v) for s in samples for v in s.values())
    assert all(-math.pi <= s["wind_angle_rad"] < math.pi for s in samples if "wind_angle_rad" in s)
    assert p.stats["unparsable"] > 0 and p.stats["void"] > 0
