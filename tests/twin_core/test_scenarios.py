import math

import numpy as np
import pytest

from twin_core.scenarios import Scenario, crossing_give_way, make_scenario, narrow_passage, random_scenario


@pytest.mark.parametrize("seed", range(40))
def test_random_scenarios_respect_the_generator_ranges(seed):
    sc = random_scenario(seed)
    wps = np.array(sc.route.waypoints)
    assert 2 <= len(wps) <= 6
    legs = np.diff(wps, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    assert np.all(lengths >= 100.0 - 1e-9) and np.all(lengths <= 800.0 + 1e-9)
    courses = np.arctan2(legs[:, 1], legs[:, 0])
    turns = (np.diff(courses) + math.pi) % (2 * math.pi) - math.pi
    assert np.all(np.abs(turns) <= math.radians(90.0) + 1e-9)
    assert all(2.0 <= s <= 7.5 for s in sc.route.speeds)
    assert math.hypot(sc.start_state[0], sc.start_state[1]) <= math.sqrt(2) * 10.0
    assert sc.t_max_s > sc.route.nominal_duration_s()


def test_same_seed_same_scenario_and_yaml_round_trip(tmp_path):
    a = random_scenario(11, "light")
    b = random_scenario(11, "light")
    assert a.to_dict() == b.to_dict()
    assert random_scenario(12).to_dict() != a.to_dict()
    path = tmp_path / "s.yaml"
    a.save(path)
    assert Scenario.load(path).to_dict() == a.to_dict()
    for named in (crossing_give_way(3, "heavy"), narrow_passage(0)):
        named.save(path)
        assert Scenario.load(path).to_dict() == named.to_dict()


def _distance_to_route(route, point):
    from twin_core.colav import segment_distance

    return min(segment_distance(point, *route.leg(i)) for i in range(route.n_legs))


def test_targets_and_statics_on_request():
    from twin_core.scenarios import RandomScenarioConfig

    for seed in range(10):
        sc = random_scenario(seed, config=RandomScenarioConfig(n_targets=2, n_statics=3))
        assert len(sc.targets) == 2 and len(sc.statics) == 3
        for t in sc.targets:
            # heading for a route point that lies 150-800 m along its track
            along = [t.position_at(run_m / t.speed_mps) for run_m in range(150, 801)]
            assert min(_distance_to_route(sc.route, p) for p in along) < 1.0
        for o in sc.statics:  # beside the route, at least 25 m clear of it
            assert _distance_to_route(sc.route, o.center_ne) - o.radius_m >= 25.0 - 1e-6


def test_make_scenario_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("nowhere")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        make_scenario(str(bad))
    missing = tmp_path / "missing.yaml"
    missing.write_text("name: x\n")
    with pytest.raises(ValueError, match="missing: route, start_state"):
        make_scenario(str(missing))
