"""clients.ais: AIS sentences built with pyais's encoder -> the target table and the service's JSON."""

from __future__ import annotations

import math

import pytest
from pyais import encode_dict

from clients.ais import AisTracker

MMSI = 257000001


def vdm(data: dict, seq_id: int | None = None, channel: str = "A") -> list[str]:
    return encode_dict(data, talker_id="AI", sentence_type="VDM", radio_channel=channel, seq_id=seq_id)


def pos(mmsi: int = MMSI, kind: int = 1, **over) -> dict:
    d = {"type": kind, "mmsi": mmsi, "lat": 59.95, "lon": -10.7, "speed": 12.3, "course": 45.6, "heading": 44}
    d.update(over)
    return d


def static5(mmsi: int = MMSI) -> dict:
    return {
        "type": 5,
        "mmsi": mmsi,
        "shipname": "NORDIC STAR",
        "callsign": "LA1234",
        "to_bow": 20,
        "to_stern": 12,
        "to_port": 4,
        "to_starboard": 5,
    }


def feed(tracker: AisTracker, sentences: list[str], t: float | None = 1000.0) -> None:
    for s in sentences:
        tracker.feed(s, t)


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_class_a_position_report_to_service_json():
    tr = AisTracker()
    feed(tr, vdm(pos()))
    [target] = tr.take_updated()
    assert target == {
        "target_id": "257000001",
        "t": 1000.0,
        "lat": pytest.approx(59.95, abs=2e-6),
        "lon": pytest.approx(-10.7, abs=2e-6),
        "sog_mps": pytest.approx(6.327667, abs=1e-6),  # 12.3 kn * 1852 / 3600
        "cog_rad": pytest.approx(0.795870, abs=1e-6),
    }  # 45.6 deg
    assert tr.targets[MMSI].heading_deg == 44.0
    assert tr.take_updated() == []  # nothing new since
    assert tr.stats["messages"] == 1 and tr.stats["position_reports"] == 1


def test_class_b_type_18_and_long_range_27():
    tr = AisTracker()
    feed(tr, vdm(pos(mmsi=211000002, kind=18, speed=3.0, course=270.0)))
    feed(tr, vdm({"type": 27, "mmsi": 211000003, "lat": 59.5, "lon": 10.25, "speed": 10, "course": 100}))
    out = {x["target_id"]: x for x in tr.take_updated()}
    assert out["211000002"]["cog_rad"] == pytest.approx(3 * math.pi / 2)
    assert out["211000002"]["sog_mps"] == pytest.approx(1.543333, abs=1e-6)
    assert out["211000003"]["lat"] == pytest.approx(59.5) and out["211000003"]["sog_mps"] == pytest.approx(
        5.144444, abs=1e-6
    )


def test_type_5_in_two_fragments_gives_name_and_length():
    tr = AisTracker()
    parts = vdm(static5(), seq_id=3)
    assert len(parts) == 2
    feed(tr, parts[:1])
    assert MMSI not in tr.targets  # waiting for the second fragment
    feed(tr, parts[1:] + vdm(pos()))
    t = tr.targets[MMSI]
    assert (t.name, t.length_m) == ("NORDIC STAR", 32.0)
    [out] = tr.take_updated()
    assert out["name"] == "NORDIC STAR" and out["length_m"] == 32.0
    assert tr.stats["static_reports"] == 1 and tr.stats["fragments_dropped"] == 0


def test_static_data_of_a_target_with_a_position_updates_it():
    tr = AisTracker()
    feed(tr, vdm(pos()))
    tr.take_updated()
    feed(tr, vdm(static5(), seq_id=1))
    [out] = tr.take_updated()
    assert out["length_m"] == 32.0 and out["t"] == 1000.0


def test_type_24_parts_a_and_b():
    tr = AisTracker()
    feed(tr, vdm({"type": 24, "mmsi": MMSI, "partno": 0, "shipname": "SMALL ONE"}))
    feed(tr, vdm({"type": 24, "mmsi": MMSI, "partno": 1, "to_bow": 6, "to_stern": 3, "callsign": "LB99"}))
    assert tr.take_updated() == []  # no position yet: nothing to post
    feed(tr, vdm(pos(kind=18)))
    [out] = tr.take_updated()
    assert out["name"] == "SMALL ONE" and out["length_m"] == 9.0


def test_lone_second_fragment_and_out_of_order_fragments_dropped():
    tr = AisTracker()
    first, second = vdm(static5(), seq_id=4)
    feed(tr, [second])
    assert tr.stats["fragments_dropped"] == 1 and tr.stats["messages"] == 0
    feed(tr, [first])  # its second fragment came before it: the message cannot complete
    tr.finish()
    assert tr.stats["fragments_dropped"] == 2 and MMSI not in tr.targets


def test_a_new_sequence_drops_the_incomplete_one():
    tr = AisTracker()
    a1, _a2 = vdm(static5(), seq_id=2)
    b1, b2 = vdm(static5(mmsi=257000009), seq_id=2)
    feed(tr, [a1, b1, b2])
    assert tr.stats["fragments_dropped"] == 1
    assert tr.targets[257000009].name == "NORDIC STAR" and MMSI not in tr.targets


def test_fragments_time_out():
    clock = FakeClock()
    tr = AisTracker(fragment_timeout_s=2.0, clock=clock)
    first, second = vdm(static5(), seq_id=5)
    feed(tr, [first])
    clock.now = 2.5
    feed(tr, [second])
    assert tr.stats["fragments_dropped"] == 2 and tr.stats["static_reports"] == 0
    first, second = vdm(static5(), seq_id=6)
    feed(tr, [first])
    clock.now = 4.0
    feed(tr, [second])
    assert tr.stats["static_reports"] == 1


def test_not_available_values():
    tr = AisTracker()
    feed(
        tr,
        vdm(pos(lat=91.0))
        + vdm(pos(lon=181.0))
        + vdm(pos(speed=102.3))
        + vdm(pos(course=360.0, speed=5.0))
        + vdm({"type": 27, "mmsi": 5, "lat": 50.0, "lon": 3.0, "speed": 63, "course": 100}),
    )
    assert tr.stats["not_available"] == 5 and tr.targets == {}
    # no course, (almost) no speed: at rest, course = its true heading
    feed(tr, vdm(pos(course=360.0, speed=0.1, heading=90)))
    [out] = tr.take_updated()
    assert out["sog_mps"] == 0.0 and out["cog_rad"] == pytest.approx(math.pi / 2)
    feed(tr, vdm(pos(mmsi=7, course=360.0, speed=0.0, heading=511)))
    [out] = tr.take_updated()
    assert out["sog_mps"] == 0.0 and out["cog_rad"] == 0.0 and tr.targets[7].heading_deg is None


def test_reports_before_the_first_fix_skipped():
    tr = AisTracker()
    feed(tr, vdm(pos()), t=None)
    assert tr.stats["no_clock"] == 1 and MMSI not in tr.targets


def test_targets_expire_after_ttl_of_vessel_time():
    tr = AisTracker(ttl_s=180.0)
    feed(tr, vdm(pos(mmsi=1)) + vdm(pos(mmsi=2)), t=0.0)
    feed(tr, vdm(pos(mmsi=2)), t=100.0)  # 2 refreshed
    feed(tr, vdm(pos(mmsi=3)), t=180.0)
    assert set(tr.targets) == {1, 2, 3}  # exactly ttl_s old: still there
    feed(tr, vdm(pos(mmsi=3)), t=181.0)
    assert set(tr.targets) == {2, 3} and tr.stats["expired"] == 1
    tr.take_updated()
    feed(tr, vdm(pos(mmsi=3)), t=400.0)
    assert set(tr.targets) == {3} and [x["target_id"] for x in tr.take_updated()] == ["3"]


def test_static_data_before_the_clock_expires_from_the_first_clock():
    tr = AisTracker(ttl_s=180.0)
    feed(tr, vdm(static5(), seq_id=1), t=None)
    feed(tr, vdm(pos(mmsi=9)), t=5000.0)
    assert tr.targets[MMSI].name == "NORDIC STAR"
    feed(tr, vdm(pos(mmsi=9)), t=5181.0)
    assert MMSI not in tr.targets


def test_own_ship_is_not_a_target():
    tr = AisTracker()
    own = encode_dict(pos(mmsi=258000000), talker_id="AI", sentence_type="VDO")
    feed(tr, own + vdm(pos(mmsi=258000000)))  # AIVDO, then the same MMSI heard as AIVDM
    assert tr.targets == {} and tr.own_mmsi == 258000000 and tr.stats["own_ship"] == 2
    tr = AisTracker(own_mmsi=MMSI)
    feed(tr, vdm(pos()) + vdm(pos(mmsi=MMSI + 1)))
    assert set(tr.targets) == {MMSI + 1}


def test_bad_missing_checksum_and_garbage_counted_and_skipped():
    tr = AisTracker()
    [good] = vdm(pos())
    body, checksum = good.rsplit("*", 1)
    flipped = body[:20] + ("A" if body[20] != "A" else "B") + body[21:] + "*" + checksum
    feed(tr, [flipped, body, "!AIVDM,x,1,,A,1,0*5E", "!AIVDM,1,1,,A,w,0*51", "!AIVDM,1,1,,A,1,0*17"])
    assert (tr.stats["bad_checksum"], tr.stats["no_checksum"], tr.stats["unparsable"], tr.stats["undecodable"]) == (
        1,
        1,
        1,
        2,
    )
    assert tr.targets == {}
    feed(tr, [good])
    assert set(tr.targets) == {MMSI}


def test_overlong_dimensions_are_no_length():
    tr = AisTracker()
    feed(tr, vdm({**static5(), "to_bow": 511, "to_stern": 511}, seq_id=1) + vdm(pos()))
    [out] = tr.take_updated()
    assert "length_m" not in out and out["name"] == "NORDIC STAR"
