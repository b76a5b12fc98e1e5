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
    "model-drift": ("model", "off", "drift"),
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_policy_loads_and_has_its_card(name):
    path = MODELS / f"{name}.zip"
    assert path.stat().st_size < 1_000_000  # an MLP 64x64, not a dataset
    model, env_cfg, card = load_policy(path)
    mode, disturbances, identification = SHIPPED[name]
    assert (env_cfg.mode, env_cfg.disturbances, env_cfg.identification) == (mode, disturbances, identification)
    assert card["command"].startswith("asv-twin train ") and f"--out models/{name}" in card["command"]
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
