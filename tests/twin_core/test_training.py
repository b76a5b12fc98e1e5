"""PPO training (a short real run), resume, model cards, evaluation determinism, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from twin_core.rl.env import EnvConfig
from twin_core.rl.evaluation import EvalSpec, evaluate
from twin_core.rl.policy import load_policy
from twin_core.rl.training import PPOConfig, TrainConfig, train

BIN = Path(sys.executable).parent


def _asv_twin(*args, timeout=600):
    exe = BIN / "asv-twin"
    cmd = [str(exe), *args] if exe.exists() else [sys.executable, "-m", "twin_core.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """512 steps of real PPO (2 rollouts of 256), model mode with the residual observation."""
    root = tmp_path_factory.mktemp("train")
    cfg = TrainConfig(
        env=EnvConfig(mode="model", identification="drift", residual_observation=True),
        ppo=PPOConfig(n_steps=256, batch_size=64, n_epochs=2),
        timesteps=512,
        envs=1,
        seed=3,
        out=str(root / "tiny"),
        run_dir=str(root / "run"),
        checkpoint_every=256,
        progress_bar=False,
        final_eval_episodes=1,
        command="test",
    )
    card = train(cfg)
    return root, cfg, card


def test_training_changes_the_policy_and_writes_card_logs_checkpoints(tiny_policy):
    from stable_baselines3 import PPO

    from twin_core.rl.env import TwinEnv

    root, cfg, card = tiny_policy
    for suffix in (".zip", ".md", ".yaml"):
        assert (root / f"tiny{suffix}").exists()
    assert card["timesteps"] == 512 and card["seed"] == 3 and card["command"] == "test"
    assert card["final_eval"]["episodes"] == 1 and card["wall_time_s"] > 0
    assert sorted(p.name for p in (root / "run" / "checkpoints").glob("rl_model_*_steps.zip")) == [
        "rl_model_256_steps.zip",
        "rl_model_512_steps.zip",
    ]
    progress = (root / "run" / "logs" / "progress.csv").read_text()
    assert "episode/cte_avg_m" in progress or "train/loss" in progress
    assert list((root / "run" / "logs").glob("events.out.tfevents.*"))
    model, env_cfg, loaded_card = load_policy(root / "tiny.zip")
    assert env_cfg == cfg.env and loaded_card["timesteps"] == 512
    # the same seed's untrained initialisation differs from what was saved: learning happened
    fresh = PPO(
        "MlpPolicy",
        TwinEnv(cfg.env),
        seed=3,
        device="cpu",
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0),
    )
    trained_w = model.policy.state_dict()
    fresh_w = fresh.policy.state_dict()
    assert any(not np.allclose(trained_w[k].numpy(), fresh_w[k].numpy()) for k in trained_w)
    md = (root / "tiny.md").read_text()
    assert "| command | `test` |" in md and "| timesteps | 512 |" in md


def test_resume_continues_to_the_total(tiny_policy, tmp_path):
    root, cfg, _ = tiny_policy
    import dataclasses

    resumed = dataclasses.replace(
        cfg,
        timesteps=768,
        resume=str(root / "run" / "checkpoints" / "rl_model_256_steps.zip"),
        out=str(tmp_path / "resumed"),
        run_dir=str(tmp_path / "run"),
        final_eval_episodes=0,
    )
    import shutil

    shutil.copy(root / "tiny.yaml", tmp_path / "resumed.yaml")  # the card of the run being continued
    card = train(resumed)
    assert card["timesteps"] == 768 and card["timesteps_this_run"] == 512
    assert card["resumed_from"].endswith("rl_model_256_steps.zip")
    assert [(h["from_timesteps"], h["to_timesteps"]) for h in card["history"]] == [(0, 512), (256, 768)]
    assert card["wall_time_total_s"] >= card["wall_time_s"]
    assert "## Training history" in (tmp_path / "resumed.md").read_text()
    with pytest.raises(FileNotFoundError):
        train(dataclasses.replace(resumed, resume=str(tmp_path / "missing.zip")))


@pytest.mark.slow
def test_evaluation_is_deterministic(tiny_policy):
    root, _, _ = tiny_policy
    spec = EvalSpec(episodes=2, seed=10_000, identification="drift")
    a = evaluate(str(root / "tiny.zip"), spec)
    b = evaluate(str(root / "tiny.zip"), spec)
    timing = ("nmpc_solve_ms_median", "nmpc_solve_ms_p99")
    same = lambda d: {k: v for k, v in d.items() if k not in timing}  # noqa: E731
    assert same(a["aggregate"]) == same(b["aggregate"])
    assert [same(e) for e in a["episodes"]] == [same(e) for e in b["episodes"]]
    assert a["episodes"][0]["seed"] == 10_000 and a["episodes"][1]["seed"] == 10_001
    ident = a["identification"]
    assert {"drl", "least_squares", "fidelity"} <= set(ident)
    assert len(ident["drl"]["rows"]) == 14 and ident["fidelity"]["stale"]["ratio_to_stale"] == pytest.approx(1.0)
    # the true model's open-loop error is a fraction of the stale one's (the drifted hull is different)
    assert ident["fidelity"]["true"]["mean_m"] < 0.5 * ident["fidelity"]["stale"]["mean_m"]


def test_baseline_evaluation_reports_the_paper_columns():
    s = evaluate("baseline", EvalSpec(episodes=2, seed=10_000))
    agg = s["aggregate"]
    for key in (
        "reward_avg",
        "reward_std",
        "cte_avg_m",
        "cte_mean_m",
        "cte_std_m",
        "cte_max_over_episodes_m",
        "steps",
        "duration_s",
        "goals_reached_pct",
        "infeasible_solves_total",
        "heading_err_avg_deg",
        "heading_err_mean_deg",
        "heading_err_std_deg",
        "heading_err_max_over_episodes_deg",
        "surge_err_avg_mps",
        "surge_err_mean_mps",
        "surge_err_std_mps",
        "surge_err_max_over_episodes_mps",
    ):
        assert key in agg and np.isfinite(agg[key]), key
    assert agg["goals_reached_pct"] == 100.0 and agg["episodes"] == 2
    assert "identification" not in s


def test_cli_evaluate_compare_and_errors(tmp_path):
    out = tmp_path / "cmp"
    res = _asv_twin(
        "evaluate",
        "--compare",
        "baseline",
        "true-model",
        "--episodes",
        "2",
        "--scenario",
        "crossing_give_way",
        "--disturbances",
        "light",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    data = json.loads((out / "summary.json").read_text())
    assert [s["controller"] for s in data["compare"]] == ["baseline", "true-model"]
    md = (out / "summary.md").read_text()
    assert "| metric | A: baseline | B: true-model | better |" in md and "| goals reached [%] | 100 | 100 | = |" in md
    colreg = data["compare"][0]["colreg"]
    assert "## COLREG" in md and colreg["passed_astern_pct"] == 100.0 and colreg["cpa_min_m"] > 30.0
    flags = [e["colreg"]["colreg_compliant"] for e in data["compare"][0]["episodes"]]
    assert colreg["compliant_pct"] == 100.0 * sum(flags) / len(flags)
    bad = _asv_twin("evaluate", "--policy", str(tmp_path / "nope.zip"), "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "a .json weights file nor an existing policy file" in bad.stderr
    bad = _asv_twin("evaluate", "--episodes", "0", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "episodes must be >= 1" in bad.stderr


@pytest.mark.slow
def test_cli_train_writes_policy_and_card(tmp_path):
    out = tmp_path / "cli_policy"
    res = _asv_twin(
        "train",
        "--mode",
        "weights",
        "--timesteps",
        "256",
        "--n-steps",
        "128",
        "--envs",
        "2",
        "--final-eval-episodes",
        "0",
        "--no-progress",
        "--run-dir",
        str(tmp_path / "run"),
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    card = yaml.safe_load(out.with_suffix(".yaml").read_text())
    assert card["timesteps"] == 256 and card["envs"] == 2 and card["env"]["mode"] == "weights"
    assert card["command"].startswith("asv-twin train --mode weights --timesteps 256")
    bad = _asv_twin("train", "--timesteps", "0", "--out", str(tmp_path / "y"))
    assert bad.returncode == 2 and "timesteps must be >= 1" in bad.stderr
