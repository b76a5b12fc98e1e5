"""twin_core.rl: reward terms, action maps, observation, environment, training and evaluation."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from twin_core.guidance import LOSGuidance, Route, WaypointEvent
from twin_core.nmpc import NMPCWeights
from twin_core.rl.actions import (
    ModelActionConfig,
    WeightBounds,
    action_from_model,
    model_from_action,
    weights_from_action,
)
from twin_core.rl.env import DriftConfig, EnvConfig, TwinEnv, draw_scenario
from twin_core.rl.observation import path_observation
from twin_core.rl.reward import (
    RewardConfig,
    goal_passed_reward,
    goal_reached_reward,
    path_reward,
    solver_error_reward,
    step_reward,
)
from twin_core.vessel import VesselParams

# --- reward, eq. (12)-(16) -----------------------------------------------------------------------


def test_path_reward_by_hand():
    # speed 4/5 = 0.8, heading (1 + cos 60 deg)/2 = 0.75, CTE 1/(1 + 1) = 0.5
    assert path_reward(4.0, 5.0, math.radians(60.0), -1.0) == pytest.approx(0.3)
    assert path_reward(5.0, 5.0, 0.0, 0.0) == pytest.approx(1.0)
    assert path_reward(5.0, 5.0, math.pi, 0.0) == pytest.approx(0.0)


def test_event_and_solver_terms_by_hand():
    cfg = RewardConfig()  # lambda1 -10, gamma1 0.1, lambda2 10, gamma2 1, lambda3 -0.5
    assert solver_error_reward(50.0, 100.0, cfg) == pytest.approx(-10.0 / (0.25 + 0.1))
    assert solver_error_reward(0.0, 100.0, cfg) == pytest.approx(-100.0)
    assert goal_reached_reward(2.0, cfg) == pytest.approx(10.0 / 5.0)
    assert goal_passed_reward(3.0, cfg) == pytest.approx(-4.5)
    terms = step_reward(
        t_s=50.0,
        t_max_s=100.0,
        u_mps=4.0,
        u_des_mps=5.0,
        heading_err_rad=math.radians(60.0),
        cte_m=1.0,
        solver_failed=True,
        events=[WaypointEvent("reached", 1, 2.0), WaypointEvent("passed", 2, 3.0)],
        cfg=cfg,
        residual_sq=0.5,
    )
    assert terms["path"] == pytest.approx(0.3)
    assert terms["goal_reached"] == pytest.approx(2.0) and terms["goal_passed"] == pytest.approx(-4.5)
    assert terms["fidelity"] == 0.0  # off by default: the paper's reward
    assert terms["total"] == pytest.approx(0.3 - 10.0 / 0.35 + 2.0 - 4.5)
    with_fidelity = step_reward(
        t_s=0.0,
        t_max_s=100.0,
        u_mps=5.0,
        u_des_mps=5.0,
        heading_err_rad=0.0,
        cte_m=0.0,
        solver_failed=False,
        events=[],
        cfg=RewardConfig(fidelity_weight=2.0),
        residual_sq=0.5,
    )
    assert with_fidelity["total"] == pytest.approx(1.0 - 1.0)


@pytest.mark.parametrize("field,value", [("lambda1", 1.0), ("lambda2", -1.0), ("lambda3", 0.5), ("gamma1", 0.0)])
def test_reward_config_rejects_wrong_signs(field, value):
    with pytest.raises(ValueError, match=field):
        RewardConfig(**{field: value})


# --- actions, eq. (17)-(19) and (26)-(27) ---------------------------------------------------------


def test_weight_action_map_at_0_half_and_1():
    b = WeightBounds()
    lo, hi = np.array(b.lower), np.array(b.upper)
    for a, expected in ((0.0, lo), (0.5, (lo + hi) / 2.0), (1.0, hi)):
        w = weights_from_action(np.full(8, a), b)
        assert (w.Q[2], w.Q[3], w.Q[5], w.R[0], w.R[1], w.W[2], w.W[3], w.W[5]) == pytest.approx(tuple(expected))
        base = NMPCWeights.baseline()
        assert (w.Q[0], w.Q[1], w.Q[4], w.W[0], w.W[1], w.W[4]) == (
            base.Q[0],
            base.Q[1],
            base.Q[4],
            base.W[0],
            base.W[1],
            base.W[4],
        )
    assert weights_from_action(np.full(8, 7.0), b).Q[2] == pytest.approx(hi[0])  # clipped to [0, 1]
    # the manual baseline lies inside the bounds
    base = NMPCWeights.baseline()
    active = np.array([base.Q[2], base.Q[3], base.Q[5], *base.R, base.W[2], base.W[3], base.W[5]])
    assert np.all(lo <= active) and np.all(active <= hi)


def test_model_action_map_at_minus1_0_1(telemetron):
    cfg = ModelActionConfig(alpha=0.25, original=telemetron)
    p = telemetron.to_vector()
    nonzero = p != 0.0
    for a, factor in ((-1.0, 0.75), (0.0, 1.0), (1.0, 1.25)):
        q = model_from_action(np.full(14, a), cfg).to_vector()
        assert q[nonzero] == pytest.approx(p[nonzero] * factor)
    # zero nominal -> 1000: d_q_r, d_c_u, d_c_v and m23/m32 move by alpha * 1000
    up = model_from_action(np.full(14, 1.0), cfg)
    assert up.d_q[2] == pytest.approx(250.0) and up.d_c[0] == pytest.approx(250.0) and up.m23 == pytest.approx(250.0)
    down = model_from_action(np.full(14, -1.0), cfg)
    assert down.d_q[2] == 0.0 and down.d_c[1] == 0.0  # damping clipped at 0, never negative
    rng = np.random.default_rng(3)
    a = rng.uniform(-1, 1, 14)
    a[[10, 11, 12]] = np.abs(a[[10, 11, 12]])  # keep the zero-nominal damping entries off the clip
    assert action_from_model(model_from_action(a, cfg), cfg) == pytest.approx(a)


# --- observation, eq. (11) -------------------------------------------------------------------------


def test_observation_by_hand():
    route = Route(((0.0, 0.0), (400.0, 0.0), (400.0, 400.0)), (5.0, 4.0))
    state = (100.0, 5.0, 0.1, 5.0, 0.2, 0.01)
    g = LOSGuidance(route).update(state)
    obs = path_observation(state, g, route)
    assert obs.shape == (11,)
    assert obs[0] == pytest.approx(2.0 * 300.0 / 800.0 - 1.0)  # 300 m to go on the leg
    # the next leg runs east along x = 400: we are 300 m short of its line
    assert abs(obs[1]) == pytest.approx(300.0 / 400.0)
    assert obs[2] == pytest.approx(0.1 / math.pi)
    assert obs[3:6] == pytest.approx([0.5, 0.05, 0.01 / math.radians(15.0)])
    assert obs[6] == pytest.approx(5.0 / 50.0)
    assert obs[8] == pytest.approx(0.5) and obs[10] == pytest.approx(0.0)
    assert obs[9] == pytest.approx((g.psi_des_rad - 0.1) / math.pi)
    far = path_observation(
        (100.0, 900.0, 3.0, 15.0, -9.0, 1.0), LOSGuidance(route).update((100.0, 900.0, 3.0, 15.0, -9.0, 1.0)), route
    )
    assert np.all(np.abs(far) <= 1.0) and far[6] == 1.0  # clipped


# --- environment ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mode,residual,n_act,n_obs",
    [("weights", False, 8, 11), ("model", True, 14, 28), ("both", True, 22, 28), ("model", False, 14, 11)],
)
def test_spaces_per_mode(mode, residual, n_act, n_obs):
    env = TwinEnv(EnvConfig(mode=mode, residual_observation=residual))
    assert env.action_space.shape == (n_act,) and env.observation_space.shape == (n_obs,)


def test_episode_is_deterministic_and_observations_stay_in_range():
    env = TwinEnv(EnvConfig(mode="both", identification="drift", residual_observation=True))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(60, 22)).astype(np.float32)
    runs = []
    for _ in range(2):
        obs, info = env.reset(options={"scenario_seed": 10_003})
        assert info["scenario_seed"] == 10_003
        trace = [obs]
        for a in actions:
            obs, reward, term, trunc, _ = env.step(a)
            assert env.observation_space.contains(obs)
            assert np.isfinite(reward)
            trace.append(obs)
            if term or trunc:
                break
        runs.append(np.array(trace))
    assert np.array_equal(runs[0], runs[1])
    # the last action set the NMPC's model by eq. (26)-(27)
    assert env.current_model().to_vector() == pytest.approx(env.model_for(actions[len(runs[0]) - 2]).to_vector())


def test_zero_weight_action_runs_an_episode_to_the_goal():
    env = TwinEnv(EnvConfig(mode="weights"))
    env.reset(options={"scenario_seed": 10_002})
    total, done, info = 0.0, False, {}
    while not done:
        _obs, r, term, trunc, info = env.step(np.zeros(8, np.float32))
        total += r
        done = term or trunc
    m = info["episode_metrics"]
    assert m["termination"] == "goal" and m["infeasible_solves"] == 0
    assert m["reward"] == pytest.approx(total)
    assert sum(info["reward_terms"].values()) == pytest.approx(total)
    assert info["reward_terms"]["goal_reached"] > 0.0 and m["cte_avg_m"] < 3.0


def test_drift_truth_is_seeded_and_within_the_prior():
    cfg = EnvConfig(identification="drift")
    nominal = VesselParams.telemetron().to_vector()
    truths = [draw_scenario(cfg, s).true_params for s in range(10_000, 10_020)]
    assert draw_scenario(cfg, 10_005).true_params == truths[5]
    ratios = (
        np.array([t.to_vector() for t in truths])[:, [0, 1, 4, 5, 6, 7, 8, 9, 13]]
        / nominal[[0, 1, 4, 5, 6, 7, 8, 9, 13]]
    )
    assert np.all(ratios[:, :3] >= 0.95) and np.all(ratios[:, :3] <= 1.15)
    assert np.all(ratios[:, 3:] >= 1.0) and np.all(ratios[:, 3:] <= 1.5)
    assert all(t.m11 == t.m22 for t in truths)  # no Munk moment from the drift itself
    assert len({t.d_l[0] for t in truths}) == 20
    center = DriftConfig().center(VesselParams.telemetron())
    assert center.m11 == pytest.approx(3980.0 * 1.05) and center.d_l[0] == pytest.approx(50.0 * 1.25)


def test_env_config_round_trips_through_a_dict():
    cfg = EnvConfig(
        mode="model",
        disturbances="light",
        identification="drift",
        residual_observation=True,
        reward=RewardConfig(fidelity_weight=0.5),
    )
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="mode"):
        EnvConfig(mode="rudder")
    with pytest.raises(ValueError, match="unknown"):
        EnvConfig.from_dict({"mode": "weights", "horizon": 3})


def test_off_centre_setting_starts_the_nmpc_from_a_wrong_model():
    from twin_core.rl.env import OFF_CENTRE_FACTORS

    cfg = EnvConfig(mode="model", identification="off-centre")
    env = TwinEnv(cfg)
    env.reset(options={"scenario_seed": 10_000})
    truth = VesselParams.telemetron()
    assert env.scenario.true_params == truth
    start = env.current_model().to_vector()
    assert start == pytest.approx(truth.to_vector() * np.array(OFF_CENTRE_FACTORS))
    assert start[0] == pytest.approx(0.9 * 3980.0) and start[5] == pytest.approx(1.2 * 50.0)
    # a card written when the setting was called "paper" loads as off-centre
    assert EnvConfig.from_dict({**cfg.to_dict(), "identification": "paper"}).identification == "off-centre"


def test_truth_centred_setting_centres_the_actions_on_each_episodes_truth():
    """The paper's eq. (26)-(27) as written: the zero action is the episode's (drawn) true model,
    and an action of a moves a parameter by alpha a of the truth."""
    env = TwinEnv(EnvConfig(mode="model", identification="truth-centred", residual_observation=True))
    for seed in (10_000, 10_001):
        env.reset(options={"scenario_seed": seed})
        truth = env.scenario.true_params
        assert truth != VesselParams.telemetron()  # drawn as in the drift setting
        assert env.current_model() == truth
        action = np.zeros(env.action_space.shape, np.float32)
        action[0] = 0.4
        env.step(action)
        assert env.current_model().m11 == pytest.approx(truth.m11 * (1.0 + 0.25 * 0.4))


@pytest.mark.parametrize(
    "mode,identification,residual",
    [
        ("weights", "none", False),
        ("model", "drift", True),
        ("both", "drift", True),
        ("model", "off-centre", False),
        ("model", "truth-centred", True),
    ],
)
def test_gymnasium_env_checker_passes_in_every_mode(mode, identification, residual):
    """gymnasium's own checker: declared spaces, reset/step signatures and types, observations
    inside the observation space, seeding (the same seed, the same first observation)."""
    from gymnasium.utils.env_checker import check_env

    env = TwinEnv(EnvConfig(mode=mode, identification=identification, residual_observation=residual))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's findings come as warnings: each one fails the test
        check_env(env, skip_render_check=True)
