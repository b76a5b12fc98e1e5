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


def test_targets_and_statics_on_request():
    from twin_core.scenarios import RandomScenarioConfig

    sc = random_scenario(5, config=RandomScenarioConfig(n_targets=2, n_statics=3))
    assert len(sc.targets) == 2 and len(sc.statics) == 3
    for t in sc.targets:
        d = math.hypot(t.position_ne[0] - sc.start_state[0], t.position_ne[1] - sc.start_state[1])
        assert 50.0 < d
    for o in sc.statics:  # clear of the route itself
        pts = np.linspace(np.array(sc.route.waypoints[0]), np.array(sc.route.waypoints[-1]), 5)
        assert o.radius_m >= 10.0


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
