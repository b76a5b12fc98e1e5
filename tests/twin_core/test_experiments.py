"""The paper's experiments: fixed tunings by name, one sea per comparison, Table 5 with its null
in every setting, and the ls-correction DRL identifier."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from twin_core.nmpc import NMPCWeights
from twin_core.rl.actions import WeightBounds, weight_action_entries
from twin_core.rl.env import EnvConfig
from twin_core.rl.evaluation import EvalSpec, compare_spec, evaluate, is_fixed_controller
from twin_core.rl.identifier import Sample, centre_scale, corrected, mean_relative_error_pct
from twin_core.rl.identifier_training import IdentifierEnv
from twin_core.rl.tunings import TUNINGS, tuning
from twin_core.vessel import VesselParams

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]


def _asv_twin(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    exe = BIN / "asv-twin"
    cmd = [str(exe), *args] if exe.exists() else [sys.executable, "-m", "twin_core.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


# --- tunings ---------------------------------------------------------------------------------


def test_named_tunings_and_weights_files(tmp_path):
    assert set(TUNINGS) == {"baseline", "naive", "mid"}
    assert tuning("baseline") == NMPCWeights.baseline()
    assert tuning("naive") == NMPCWeights(Q=(1.0,) * 6, R=(1.0, 1.0), W=(1.0,) * 6)
    # mid: the middle of the weights policy's bounds (1..200, 0.2..5, 1..100, ...), inactive rows the baseline's
    mid = tuning("mid")
    assert weight_action_entries(mid) == pytest.approx([100.5, 2.6, 50.5, 0.2525, 0.5025, 25.0, 1.25, 25.0])
    assert mid.Q[0] == 0.0 and mid.W[4] == 0.0
    f = tmp_path / "w.json"
    f.write_text(json.dumps({"Q": [0, 0, 3, 1, 0, 9], "R": [0.1, 0.2], "W": [0, 0, 1, 1, 0, 1]}))
    assert tuning(str(f)).Q[2] == 3.0 and is_fixed_controller(str(f)) and is_fixed_controller("naive")
    assert not is_fixed_controller("models/weights.zip")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        tuning(str(tmp_path / "missing.json"))
    f.write_text('{"Q": [1, 2], "R": [1, 1], "W": [1, 1, 1, 1, 1, 1]}')
    with pytest.raises(ValueError, match="Q must have 6 entries"):
        tuning(str(f))
    with pytest.raises(ValueError, match="unknown tuning 'clever'"):
        tuning("clever")


def test_bounds_centred_on_a_tuning_put_its_weights_at_the_zero_action():
    b = WeightBounds.centred_on(tuning("naive"))
    assert b.lower == (0.0,) * 8 and b.upper == (2.0,) * 8
    assert weight_action_entries(b.centre()) == pytest.approx([1.0] * 8)
    b = WeightBounds.centred_on(NMPCWeights.baseline())
    assert weight_action_entries(b.centre()) == pytest.approx(weight_action_entries(NMPCWeights.baseline()))


# --- one table, one sea ----------------------------------------------------------------------


def _card(tmp_path: Path, name: str, **env: str) -> str:
    """A policy file with its card (compare_spec reads nothing but the card)."""
    (tmp_path / f"{name}.zip").write_bytes(b"")
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump({"env": EnvConfig(**env).to_dict()}))
    return str(tmp_path / f"{name}.zip")


def test_compare_spec_applies_one_set_of_conditions_to_both(tmp_path):
    light = _card(tmp_path, "light", disturbances="light")
    drift = _card(tmp_path, "drift", mode="model", identification="drift")
    spec = EvalSpec(episodes=1)
    # the first policy's card, whichever column it is in
    for pair in ((light, "baseline"), ("baseline", light)):
        s = compare_spec(pair, spec)
        assert (s.disturbances, s.identification) == ("light", "none")
    assert (
        compare_spec(("naive", "baseline"), spec).disturbances,
        compare_spec(("naive", "baseline"), spec).identification,
    ) == ("off", "none")
    # flags win over every card
    s = compare_spec((light, drift), EvalSpec(episodes=1, disturbances="heavy", identification="drift"))
    assert (s.disturbances, s.identification) == ("heavy", "drift")
    # two cards that disagree where no flag settles it: refused, naming both and the flag
    with pytest.raises(
        ValueError, match=r"light\.zip \(disturbances light\) and .*drift\.zip \(disturbances off\).*--disturbances"
    ):
        compare_spec((light, drift), spec)
    with pytest.raises(ValueError, match="--identification"):
        compare_spec((light, drift), EvalSpec(episodes=1, disturbances="off"))


def test_cli_compare_runs_both_columns_in_the_policys_sea(tmp_path):
    """Without flags a fixed controller beside a policy sails the policy's training sea; the
    header states each column's conditions; a conflict is refused before any episode runs."""
    out = tmp_path / "cmp"
    res = _asv_twin(
        "evaluate", "--compare", "baseline", str(REPO / "models/weights-disturbances.zip"), "--episodes", "1",
        "--out", str(out),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    a, b = json.loads((out / "summary.json").read_text())["compare"]
    assert a["env"]["disturbances"] == b["env"]["disturbances"] == "light"
    assert a["env"]["identification"] == b["env"]["identification"] == "none"
    md = (out / "summary.md").read_text()
    assert "- A: baseline: mode weights, disturbances light, identification none" in md
    assert "- B: " in md and md.count("disturbances light") == 2
    bad = _asv_twin(
        "evaluate", "--compare", str(REPO / "models/weights.zip"), str(REPO / "models/weights-disturbances.zip"),
        "--episodes", "1", "--out", str(tmp_path / "x"),
    )  # fmt: skip
    assert bad.returncode == 2 and "were trained in different conditions" in bad.stderr
    assert "--disturbances" in bad.stderr and not (tmp_path / "x" / "summary.json").exists()


def test_cli_evaluate_weights_file_is_a_controller(tmp_path):
    f = tmp_path / "mine.json"
    f.write_text(json.dumps(NMPCWeights.baseline().to_dict()))
    res = _asv_twin("evaluate", "--weights", str(f), "--episodes", "1", "--out", str(tmp_path / "w"))
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / "w" / "summary.json").read_text())
    base = evaluate("baseline", EvalSpec(episodes=1))
    assert s["controller"] == str(f) and s["aggregate"]["cte_avg_m"] == pytest.approx(base["aggregate"]["cte_avg_m"])
    bad = _asv_twin("evaluate", "--weights", str(tmp_path / "none.json"), "--out", str(tmp_path / "y"))
    assert bad.returncode == 2 and "none.json' does not exist" in bad.stderr


# --- Table 5 and its null --------------------------------------------------------------------


def test_table5_has_the_null_beside_least_squares_in_each_setting():
    drift = evaluate("baseline", EvalSpec(episodes=1, identification="drift"))["identification"]
    centre = EnvConfig(identification="drift").model_original().to_vector()
    assert {"least_squares", "null", "fidelity"} <= set(drift)
    assert [r["estimate_mean"] for r in drift["null"]["rows"]] == pytest.approx(centre.tolist())
    assert np.isfinite(drift["fidelity"]["null"]["mean_m"])
    # the paper's setting: the zero action is the truth, so the null is exact
    tc = evaluate("baseline", EvalSpec(episodes=1, identification="truth-centred"))["identification"]
    assert tc["null"]["mean_rel_error_pct"] == 0.0 and tc["null"]["max_rel_error_any_episode_pct"] == 0.0
    assert tc["fidelity"]["null"]["mean_m"] == pytest.approx(tc["fidelity"]["true"]["mean_m"])


# --- the ls-correction identifier ------------------------------------------------------------


def test_correction_moves_scored_parameters_and_keeps_the_zero_centred_ones():
    centre = EnvConfig(identification="drift").model_original()
    ls = VesselParams.telemetron()
    a = np.zeros(14)
    a[0], a[2], a[5] = 0.5, 1.0, -0.2  # m11, m23 (centre 0), d_l_u
    est = corrected(ls, a, centre, alpha=0.5).to_vector()
    assert est[0] == pytest.approx(ls.m11 + 0.5 * 0.5 * centre.m11)
    assert est[1] == pytest.approx(ls.m22 + 0.5 * 0.5 * centre.m22)  # m22 takes m11's correction
    a[1] = -1.0  # (its own action is ignored)
    assert corrected(ls, a, centre, alpha=0.5).m22 == pytest.approx(est[1])
    assert est[2] == ls.m23 == 0.0  # a zero centre keeps least squares' value
    assert est[5] == pytest.approx(ls.d_l[0] - 0.5 * 0.2 * centre.d_l[0])
    assert centre_scale(centre)[2] == 1000.0


def test_identifier_env_rewards_the_error_removed_less_the_force_error_added():
    cfg = EnvConfig(mode="model", identification="drift", alpha=0.5, identifier="ls-correction")
    centre = cfg.model_original()
    truth = centre.to_vector().copy()
    truth[[0, 1]] *= 1.1  # the rigid-body mass 10% heavier than least squares says
    sample = Sample(np.zeros(cfg.observation_size(), np.float32), centre.to_vector(), truth)
    env = IdentifierEnv([sample], cfg, force_weight=1.0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    _obs, r, terminated, truncated, info = env.step(np.zeros(14, np.float32))
    assert r == 0.0 and terminated and not truncated  # no correction, no gain
    e_ls = mean_relative_error_pct(centre.to_vector(), truth)
    # 9 parameters have a truth not 0; two of them are 0.1 / 1.1 off
    assert info["ls_rel_error_pct"] == pytest.approx(e_ls) and e_ls == pytest.approx(100 * 2 * (0.1 / 1.1) / 9)
    a = np.zeros(14, np.float32)
    a[0] = 0.2  # m11 and m22 + 0.5 * 0.2 * centre = 1.1 * centre: the truth
    env.reset()
    _obs, r, _t, _tr, info = env.step(a)
    assert r == pytest.approx(e_ls, rel=1e-5) and info["force_error_pct"] == 0.0
    # a surge damping correction where least squares was right: its relative error and the
    # damping force it breaks (surge: 6.25 u over 1-8 m/s against (62.5 + 168.75 u) u) both cost
    a = np.zeros(14, np.float32)
    a[5] = 0.2  # d_l_u + 0.5 * 0.2 * 62.5 = +6.25
    env.reset()
    _obs, r, _t, _tr, info = env.step(a)
    u = np.linspace(1.0, 8.0, 15)
    force_pct = 100 * np.sqrt(np.mean((6.25 * u) ** 2)) / np.sqrt(np.mean(((62.5 + 168.75 * u) * u) ** 2)) / 3
    assert info["force_error_pct"] == pytest.approx(force_pct)
    added = 100 * (6.25 / 62.5) / 9
    assert r == pytest.approx(-added - force_pct, rel=1e-6)


@pytest.mark.slow
def test_train_identifier_writes_a_policy_that_evaluate_and_the_twin_run(tmp_path):
    out = tmp_path / "ident"
    res = _asv_twin(
        "train-identifier", "--windows", "3", "--check-windows", "2", "--timesteps", "512", "--workers", "1",
        "--samples-cache", str(tmp_path / "samples.npz"), "--out", str(out),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    card = yaml.safe_load(out.with_suffix(".yaml").read_text())
    assert card["env"]["identifier"] == "ls-correction" and card["windows"] == 3
    assert set(card["final_eval"]) >= {"drl", "least_squares", "null"}
    s = evaluate(str(out.with_suffix(".zip")), EvalSpec(episodes=1))
    ident = s["identification"]
    assert s["env"]["identification"] == "drift" and {"drl", "least_squares", "null"} <= set(ident)
    base = evaluate("baseline", EvalSpec(episodes=1, identification="drift"))
    # its episodes are the baseline controller's; its least squares the same fit
    assert s["aggregate"]["cte_avg_m"] == pytest.approx(base["aggregate"]["cte_avg_m"])
    assert ident["least_squares"]["mean_rel_error_pct"] == pytest.approx(
        base["identification"]["least_squares"]["mean_rel_error_pct"]
    )
