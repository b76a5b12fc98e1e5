"""The shipped policies in models/: present, small, loadable, with a model card that says how they were trained."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twin_core.rl.env import TwinEnv
from twin_core.rl.policy import load_policy

MODELS = Path(__file__).resolve().parents[2] / "models"
SHIPPED = {
    "weights": ("weights", "off", "none"),
    "weights-disturbances": ("weights", "light", "none"),
    "weights-from-naive": ("weights", "off", "none"),
    "model-drift-closed-loop": ("model", "off", "drift"),
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_policy_loads_and_has_its_card(name):
    path = MODELS / f"{name}.zip"
    assert path.stat().st_size < 1_000_000  # an MLP 64x64, not a dataset
    model, env_cfg, card = load_policy(path)
    mode, disturbances, identification = SHIPPED[name]
    assert (env_cfg.mode, env_cfg.disturbances, env_cfg.identification) == (mode, disturbances, identification)
    # (a card of a renamed policy says what it was trained as)
    out = card.get("renamed_from", f"models/{name}")
    assert card["command"].startswith("asv-twin train ") and f"--out {out}" in card["command"]
    assert card["timesteps"] >= 500_000 and card["wall_time_s"] > 0 and isinstance(card["seed"], int)
    assert card["policy"].startswith("MlpPolicy 64x64")
    md = (MODELS / f"{name}.md").read_text()
    assert card["command"] in md and "timesteps" in md
    # it acts on the observation of its own environment, deterministically, inside the action space
    env = TwinEnv(env_cfg)
    obs, _ = env.reset(options={"scenario_seed": 10_000})
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(a1, a2) and a1.shape == env.action_space.shape


def test_shipped_identifier_beats_least_squares_and_the_null_on_its_held_out_windows():
    """models/model-drift.zip, the ls-correction identifier: its card's held-out windows (seeds
    90000 + i, noisy 10 Hz) and one window of an evaluation episode through the estimator the
    service runs."""
    from twin_core.rl.evaluation import EpisodeRunner, EvalSpec
    from twin_core.rl.policy import DRLEstimator

    path = MODELS / "model-drift.zip"
    assert path.stat().st_size < 1_000_000
    model, env_cfg, card = load_policy(path)
    assert (env_cfg.mode, env_cfg.identification, env_cfg.identifier) == ("model", "drift", "ls-correction")
    assert card["command"].startswith("asv-twin train-identifier ") and "--out models/model-drift" in card["command"]
    held_out = card["final_eval"]
    assert held_out["windows"] >= 100
    assert held_out["drl"] < held_out["least_squares"] and held_out["drl"] < held_out["null"]
    assert card["command"] in (MODELS / "model-drift.md").read_text()
    spec = EvalSpec(episodes=1, identification="drift")
    runner = EpisodeRunner("models/model-drift.zip", env_cfg, model)
    _ep, rec = runner.run(spec, 0)
    est = np.array(rec["identification"]["drl"]["estimate"])
    assert np.all(np.isfinite(est)) and est.shape == (14,)
    assert isinstance(runner.drl, DRLEstimator) and runner.env is None  # it acts after the episode, not in the loop
