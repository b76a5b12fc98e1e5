import pytest

from twin_core.colav import (
    APFConfig,
    CircleObstacle,
    Encounter,
    ObstacleField,
    PolygonObstacle,
    TargetShip,
    classify_encounter,
    segment_distance,
    target_slot,
)


def test_geometry():
    assert segment_distance((5.0, 5.0), (0.0, 0.0), (10.0, 0.0)) == pytest.approx(5.0)
    assert segment_distance((15.0, 0.0), (0.0, 0.0), (10.0, 0.0)) == pytest.approx(5.0)
    square = PolygonObstacle(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)))
    assert square.contains((5.0, 5.0)) and not square.contains((15.0, 5.0))
    assert square.distance_m((5.0, 5.0)) == pytest.approx(-5.0)
    assert square.distance_m((13.0, 14.0)) == pytest.approx(5.0)
    assert CircleObstacle((0.0, 0.0), 10.0).distance_m((0.0, 25.0)) == pytest.approx(15.0)
    with pytest.raises(ValueError, match="at least 3 vertices"):
        PolygonObstacle(((0.0, 0.0), (1.0, 1.0)))


OWN = ((0.0, 0.0), 0.0, (5.0, 0.0))  # at the origin heading north at 5 m/s


@pytest.mark.parametrize(
    "target, expected",
    [
        (TargetShip((300.0, 300.0), (0.0, -4.0)), Encounter.CROSSING_GIVE_WAY),  # from starboard, heading west
        (TargetShip((300.0, -300.0), (0.0, 4.0)), Encounter.CROSSING_STAND_ON),  # from port, heading east
        (TargetShip((500.0, 5.0), (-4.0, 0.0)), Encounter.HEAD_ON),
        (TargetShip((200.0, 10.0), (2.0, 0.0)), Encounter.OVERTAKING),  # slower, same course, ahead
        (TargetShip((-300.0, 0.0), (-4.0, 0.0)), Encounter.SAFE),  # astern and opening
        (TargetShip((3000.0, 0.0), (-4.0, 0.0)), Encounter.SAFE),  # beyond range
    ],
)
def test_colreg_classification(target, expected):
    assert classify_encounter(*OWN, target) == expected


def test_give_way_field_reaches_ahead_of_the_target_bow():
    cfg = APFConfig()
    target = TargetShip((300.0, 300.0), (0.0, -4.0))
    slot = target_slot(*OWN, target, cfg)
    assert slot.encounter == Encounter.CROSSING_GIVE_WAY
    # the capsule extends 4 m/s * 40 s = 160 m ahead of the target (west), none astern
    assert slot.a_ne == (300.0, 300.0)
    assert slot.b_ne == pytest.approx((300.0, 300.0 - 160.0))
    ahead = slot.distance_m((300.0, 200.0))
    astern = slot.distance_m((300.0, 400.0))
    assert ahead < 0.0 < astern


def test_field_picks_nearest_slots_and_pads():
    near, far = CircleObstacle((100.0, 0.0), 5.0), CircleObstacle((1000.0, 0.0), 5.0)
    triangle = PolygonObstacle(((50.0, 20.0), (60.0, 20.0), (60.0, 30.0)))
    field = ObstacleField(statics=[far, near, triangle])
    own = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0]
    # 3 edges + 2 circles = 5 candidates; with 4 slots the far circle is the one left out
    slots = field.slots(own, max_slots=4)
    assert len(slots) == 4 and all(s.weight > 0 for s in slots)
    assert all(s.a_ne != far.center_ne for s in slots)
    dists = [s.distance_m(own[:2]) for s in slots]
    assert dists == sorted(dists)
    # with more slots than fields the rest are switched off (zero weight)
    slots = field.slots(own, max_slots=7)
    assert [s.weight > 0 for s in slots] == [True] * 5 + [False] * 2
