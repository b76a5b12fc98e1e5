"""clients.signalk.mapping: Signal K deltas (as signalk-server sends them: SI units, radians, ISO
timestamps) -> samples by the shared mapping's rules and targets, values checked by hand; the same
samples as gateway-nmea's parser gives for the same readings; refusals counted, never raised."""

from __future__ import annotations

import datetime as dt
import math

import pytest

from clients.signalk import SignalKMapping
from clients.signalk.mapping import unix_time
from tests.clients.nmea_lines import hdt, hms, rmc, rot, rpm, rsa, run, vbw

OWN = "vessels.urn:mrn:imo:mmsi:230099999"
T0_ISO = "2014-08-15T19:00:08.000Z"
T0 = 1408129208.0
KN = 1852.0 / 3600.0


def iso(dt_s: float) -> str:
    """The timestamp ``dt_s`` after T0, as Signal K writes it (milliseconds, Z)."""
    stamp = dt.datetime.fromtimestamp(T0 + dt_s, dt.UTC).isoformat(timespec="milliseconds")
    return stamp.replace("+00:00", "Z")


def delta(dt_s: float, *values: tuple[str, object], context: str = OWN) -> dict:
    return {
        "context": context,
        "updates": [
            {"$source": "n2k.160", "timestamp": iso(dt_s), "values": [{"path": p, "value": v} for p, v in values]}
        ],
    }


def mapping() -> SignalKMapping:
    m = SignalKMapping()
    m.self_context = OWN  # (the hello's self)
    return m


def feed(m: SignalKMapping, *deltas: dict, finish: bool = True) -> list[dict]:
    """The samples of the deltas (a fix's when the next comes, the last at the end)."""
    return [s for d in deltas for s in m.feed(d)] + (m.finish() if finish else [])


def test_timestamps_are_the_vessel_clock():
    assert unix_time(T0_ISO) == T0 and unix_time(iso(1.25)) == T0 + 1.25
    assert unix_time("2014-08-15T19:00:08+00:00") == T0
    with pytest.raises(ValueError):
        unix_time(None)


def test_a_fix_with_every_reading_gives_the_sample_the_rules_say():
    m = mapping()
    [s] = feed(
        m,
        delta(
            0.0,
            ("navigation.headingTrue", math.radians(90.0)),
            ("navigation.rateOfTurn", math.radians(1.0)),
            ("navigation.speedOverGround", 10.0 * KN),
            ("navigation.courseOverGroundTrue", math.radians(95.0)),
            ("navigation.speedThroughWater", 4.8),
            ("navigation.speedThroughWaterTransverse", -0.2),
            ("environment.wind.angleApparent", -0.5),
            ("environment.wind.speedApparent", 7.5),
            ("steering.rudderAngle", math.radians(17.5)),
            ("propulsion.port.revolutions", 25.0),  # 1500 rpm
        ),
        delta(0.1, ("navigation.position", {"latitude": 59.7247595, "longitude": 24.7365244})),
    )
    assert s["t"] == pytest.approx(T0 + 0.1) and (s["lat"], s["lon"]) == (59.7247595, 24.7365244)
    assert s["psi"] == pytest.approx(math.pi / 2) and s["r"] == pytest.approx(math.radians(1.0))
    assert s["u"] == pytest.approx(10.0 * KN * math.cos(math.radians(5.0)))
    assert s["v"] == pytest.approx(10.0 * KN * math.sin(math.radians(5.0)))
    assert (s["u_w"], s["v_w"], s["wind_speed_mps"], s["wind_angle_rad"]) == (4.8, -0.2, 7.5, -0.5)
    assert s["tau_u"] == pytest.approx(3275.0) and s["tau_r"] == pytest.approx(1290.0)  # the NMEA map's values
    assert "heading_from_cog" not in s and m.stats["samples"] == 1


def test_the_same_readings_give_gateway_nmea_s_sample():
    """One mapping: the NMEA sentences of a fix and the Signal K values of it, the same sample."""
    _p, [nmea] = run([rmc(hms(0), sog="10.0", cog="95.0"), hdt(90.0), rot(60.0), rpm("S", 1, 1500.0), rsa(17.5), vbw()])
    stamp = dt.datetime.fromtimestamp(nmea["t"], dt.UTC).isoformat()
    values = [
        ("navigation.headingTrue", math.radians(90.0)),
        ("navigation.rateOfTurn", math.radians(60.0) / 60.0),
        ("navigation.speedOverGround", 10.0 * KN),
        ("navigation.courseOverGroundTrue", math.radians(95.0)),
        ("steering.rudderAngle", math.radians(17.5)),
        ("propulsion.0.revolutions", 1500.0 / 60.0),
        ("navigation.speedThroughWater", 9.0 * KN),
        ("navigation.speedThroughWaterTransverse", -0.4 * KN),
        ("navigation.position", {"latitude": nmea["lat"], "longitude": nmea["lon"]}),
    ]
    m = mapping()
    update = {"timestamp": stamp, "values": [{"path": p, "value": v} for p, v in values]}
    [sk] = m.feed({"context": OWN, "updates": [update]}) + m.finish()
    assert sk.keys() == nmea.keys()
    assert all(sk[k] == pytest.approx(nmea[k], abs=1e-9) for k in nmea)


def test_without_a_true_heading_magnetic_plus_variation_then_the_course_over_ground():
    m = mapping()
    [a] = feed(
        m,
        delta(0.0, ("navigation.headingMagnetic", 1.0), ("navigation.magneticVariation", 0.1)),
        delta(0.0, ("navigation.speedOverGround", 3.0), ("navigation.courseOverGroundTrue", 1.2)),
        delta(0.1, ("navigation.position", {"latitude": 60.0, "longitude": 24.0})),
    )
    assert a["psi"] == pytest.approx(1.1) and m.stats["heading_from_magnetic"] == 1
    m = mapping()
    [b] = feed(
        m,
        delta(0.0, ("navigation.speedOverGround", 3.0), ("navigation.courseOverGroundTrue", 1.2)),
        delta(0.1, ("navigation.position", {"latitude": 60.0, "longitude": 24.0})),
    )
    assert b["heading_from_cog"] is True and b["psi"] == pytest.approx(1.2) and b["v"] == pytest.approx(0.0)
    assert "tau_u" not in b and m.stats["tau_u_absent"] == 1  # no actuators reported: absent
    # readings go stale after max_age_s of vessel time (5 s): no heading, no course, no sample
    assert feed(m, delta(7.0, ("navigation.position", {"latitude": 60.0, "longitude": 24.0}))) == []
    assert m.stats["no_heading"] == 1


def test_a_fix_is_made_when_the_next_comes_from_the_readings_heard_before_it():
    m = mapping()
    first = feed(
        m,
        delta(0.0, ("navigation.headingTrue", 0.5), ("navigation.speedOverGround", 2.0)),
        # one update, as the server makes of an RMC: the position is the fix's, its course the fix's too
        delta(
            0.1,
            ("navigation.courseOverGroundTrue", 0.5),
            ("navigation.position", {"latitude": 60.0, "longitude": 24.0}),
        ),
        delta(0.2, ("navigation.headingTrue", 0.6)),  # heard before the next fix: this fix's heading
        finish=False,
    )
    assert first == []  # pending until the next position
    [a] = m.feed(
        delta(1.1, ("navigation.headingTrue", 0.9), ("navigation.position", {"latitude": 60.0, "longitude": 24.0}))
    )
    assert a["t"] == pytest.approx(T0 + 0.1) and a["psi"] == pytest.approx(0.6)
    [b] = m.finish()
    assert b["psi"] == pytest.approx(0.9)


def test_one_sample_per_position_update_and_none_at_or_before_the_last():
    m = mapping()
    heading = ("navigation.headingTrue", 0.5)
    course = [("navigation.speedOverGround", 2.0), ("navigation.courseOverGroundTrue", 0.5)]
    pos = ("navigation.position", {"latitude": 60.0, "longitude": 24.0})
    out = feed(m, delta(0.0, heading, *course), delta(0.1, pos), delta(0.2, pos), delta(0.2, pos), delta(0.15, pos))
    assert [round(s["t"] - T0, 3) for s in out] == [0.1, 0.2] and m.stats["non_increasing"] == 2


def test_other_vessels_become_targets_with_a_position():
    m = mapping()
    targets = m.targets
    ferry = "vessels.urn:mrn:imo:mmsi:230000001"
    feed(
        m,
        delta(0.0, ("", {"name": "FERRY"}), ("design.length", {"overall": 24.0}), context=ferry),
        delta(0.5, ("navigation.courseOverGroundTrue", 1.0), ("navigation.speedOverGround", 5.0), context=ferry),
    )
    assert not targets.has_updates()  # no position yet
    feed(m, delta(1.0, ("navigation.position", {"latitude": 60.1, "longitude": 24.9}), context=ferry))
    feed(
        m,
        delta(
            1.0, ("navigation.position", {"latitude": 59.0, "longitude": 24.0}), context="vessels.urn:mrn:imo:mmsi:2"
        ),
    )
    assert targets.take_updated() == [
        {"target_id": "2", "t": T0 + 1.0, "lat": 59.0, "lon": 24.0, "sog_mps": 0.0, "cog_rad": 0.0},
        {
            "target_id": "230000001",
            "t": T0 + 1.0,
            "lat": 60.1,
            "lon": 24.9,
            "sog_mps": 5.0,
            "cog_rad": 1.0,
            "length_m": 24.0,
            "name": "FERRY",
        },
    ]
    assert m.stats["target_without_course"] == 1 and not targets.has_updates()
    # the own vessel (its urn) is never a target; a target not heard for ttl_s is dropped
    feed(m, delta(0.0, ("navigation.position", {"latitude": 60.0, "longitude": 24.0})))
    assert OWN[len("vessels.urn:mrn:imo:mmsi:") :] not in targets.targets
    feed(m, delta(200.0, ("navigation.position", {"latitude": 60.0, "longitude": 24.0})))
    assert targets.targets == {} and m.stats["expired"] == 2


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ("not json", "not_a_delta"),
        ({"updates": "x"}, "not_a_delta"),
        ({"context": OWN, "updates": [{"timestamp": "yesterday", "values": []}]}, "bad_timestamp"),
        (delta(0.0, ("navigation.position", {"latitude": 91.0, "longitude": 0.0})), "bad_value"),
        (delta(0.0, ("navigation.position", "north")), "bad_value"),
        (delta(0.0, ("navigation.headingTrue", float("nan"))), "bad_value"),
        (delta(0.0, ("navigation.headingTrue", True)), "bad_value"),
        (delta(0.0, ("navigation.speedOverGround", -1.0)), "bad_value"),
        (delta(0.0, ("propulsion.port.revolutions", "fast")), "bad_value"),
        (delta(0.0, ("environment.depth.belowKeel", 66.0)), "unknown_path"),
    ],
)
def test_refused_values_are_counted_never_raised(bad, reason):
    m = mapping()
    assert m.feed(bad) == [] and m.stats[reason] == 1
