"""``asv-twin report``: a real tiny training run and evaluation, then the figures and tables drawn
from them; the rolling mean by hand; trajectories round-tripping; the error paths."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from twin_core.cli.main import main
from twin_core.experiments.report import (
    ReportError,
    choose_episodes,
    load_training_curves,
    make_report,
    read_trajectory,
    rolling_mean_std,
)
from twin_core.rl.evaluation import EvalSpec, evaluate
from twin_core.rl.training import EPISODE_COLUMNS, EpisodeLog

BIN = Path(sys.executable).parent
PNG = b"\x89PNG\r\n\x1a\n"


def _asv_twin(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    exe = BIN / "asv-twin"
    cmd = [str(exe), *args] if exe.exists() else [sys.executable, "-m", "twin_core.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    """(policy .zip, run dir) of 2048 real PPO steps (8 rollouts of 256, one env), ~10 s."""
    root = tmp_path_factory.mktemp("train")
    res = _asv_twin(
        "train",
        "--mode",
        "weights",
        "--timesteps",
        "2048",
        "--n-steps",
        "256",
        "--envs",
        "1",
        "--final-eval-episodes",
        "0",
        "--no-progress",
        "--run-dir",
        str(root / "run"),
        "--out",
        str(root / "tiny"),
    )
    assert res.returncode == 0, res.stderr
    return root / "tiny.zip", root / "run"


@pytest.fixture(scope="module")
def evaluated(trained, tmp_path_factory) -> Path:
    """``evaluate --compare POLICY baseline`` over 2 random episodes (seeds 10000, 10001)."""
    out = tmp_path_factory.mktemp("eval") / "cmp"
    res = _asv_twin("evaluate", "--compare", str(trained[0]), "baseline", "--episodes", "2", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out


def _image(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    assert path.read_bytes()[:8] == PNG
    return mpimg.imread(path)[..., :3]


@pytest.mark.slow
def test_train_writes_one_row_per_episode_and_the_run_dir_in_the_card(trained):
    policy, run = trained
    with (run / "episodes.csv").open() as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == EPISODE_COLUMNS
        rows = list(reader)
    assert len(rows) >= 3  # episodes of random routes last 30-600 steps
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[0] > 0 and steps[-1] <= 2048
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    # one env: an episode ends exactly its length after the one before it
    assert [int(r["steps"]) for r in rows] == np.diff([0, *steps]).tolist()
    for r in rows:
        assert r["goal_reached"] in ("0", "1") and float(r["cte_avg_m"]) >= 0.0 and math.isfinite(float(r["reward"]))
    card = yaml.safe_load(policy.with_suffix(".yaml").read_text())
    assert (policy.parent / card["run_dir"]).resolve() == run.resolve()
    assert f"| run_dir | {card['run_dir']} |" in policy.with_suffix(".md").read_text()


def test_episode_log_resumes_from_the_checkpoint_step(tmp_path):
    path = tmp_path / "episodes.csv"
    log = EpisodeLog(path)
    for t, reward in ((100, 1.0), (250, 2.0), (400, 3.0)):
        log.append(
            t,
            {
                "reward": reward,
                "cte_avg_m": 1.5,
                "goal_reached": True,
                "heading_err_avg_deg": 2.0,
                "infeasible_solves": 0,
                "steps": 100,
                "termination": "goal",
            },
        )
    resumed = EpisodeLog(path, start_timesteps=300)  # the checkpoint at 300: the episode at 400 is replayed
    assert resumed.episodes == 2
    resumed.append(
        390,
        {
            "reward": 4.0,
            "cte_avg_m": 0.5,
            "goal_reached": False,
            "heading_err_avg_deg": 1.0,
            "infeasible_solves": 2,
            "steps": 140,
            "termination": "t_max",
        },
    )
    rows = list(csv.DictReader(path.open()))
    assert [(r["timesteps"], r["episode"], r["reward"], r["goal_reached"]) for r in rows] == [
        ("100", "1", "1", "1"),
        ("250", "2", "2", "1"),
        ("390", "3", "4", "0"),
    ]
    assert rows[0]["surge_err_avg_mps"] == "nan"  # a metric the episode lacked
    curves = load_training_curves(tmp_path)
    assert curves is not None and curves.label == f"{tmp_path.name} (3 episodes)"
    np.testing.assert_allclose(curves.timesteps, [100, 250, 390])
    np.testing.assert_allclose(curves.mean["reward"], [1.0, 1.5, 7.0 / 3.0])
    np.testing.assert_allclose(curves.mean["goals_reached_pct"], [100.0, 100.0, 200.0 / 3.0])
    np.testing.assert_allclose(curves.std["cte_avg_m"], [0.0, 0.0, np.std([1.5, 1.5, 0.5])])
    np.testing.assert_allclose(curves.mean["infeasible_solves"], [0.0, 0.0, 2.0 / 3.0])
    EpisodeLog(path)  # a fresh run in the same dir starts the file again
    assert list(csv.DictReader(path.open())) == []


def test_rolling_mean_and_std_by_hand():
    mean, std = rolling_mean_std([1, 2, 3, 4], window=3)
    np.testing.assert_allclose(mean, [1.0, 1.5, 2.0, 3.0])
    np.testing.assert_allclose(std, [0.0, 0.5, math.sqrt(2 / 3), math.sqrt(2 / 3)])
    mean, std = rolling_mean_std([5, -1, 7], window=1)
    np.testing.assert_allclose(mean, [5, -1, 7])
    np.testing.assert_allclose(std, [0, 0, 0])
    mean, _ = rolling_mean_std([2, 4, 9], window=100)
    np.testing.assert_allclose(mean, [2.0, 3.0, 5.0])
    mean, _ = rolling_mean_std([1, np.nan, 3, 5], window=2)
    np.testing.assert_allclose(mean, [1.0, 1.0, 3.0, 4.0])
    assert rolling_mean_std([], window=3)[0].size == 0
    with pytest.raises(ValueError):
        rolling_mean_std([1.0], window=0)


@pytest.mark.slow
def test_trajectory_csv_round_trips_against_the_episode(evaluated, tmp_path):
    from twin_core.experiments.report import episode_writer

    episodes = []
    write = episode_writer(tmp_path)
    evaluate("baseline", EvalSpec(episodes=1, seed=10_000), on_episode=lambda ep: (episodes.append(ep), write(ep)))
    ep = episodes[0]
    tr = read_trajectory(tmp_path / "10000.csv", tmp_path / "10000.yaml")
    np.testing.assert_array_equal(tr.t_s, ep.t_s)
    for got, want in (
        (tr.states, ep.states),
        (tr.psi_des_rad, ep.psi_des_rad),
        (tr.u_des_mps, ep.u_des_mps),
        (tr.cte_m, ep.cte_m),
        (tr.target_positions, ep.target_positions),
    ):
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-12)  # %.6g
    np.testing.assert_allclose(tr.headings_unwrapped_rad(), ep.headings_unwrapped_rad(), rtol=1e-5, atol=1e-6)
    assert tr.scenario.to_dict() == ep.scenario.to_dict()
    # what the command wrote for the same seed is this file, byte for byte (evaluation is deterministic)
    assert (evaluated / "episodes" / "baseline" / "10000.csv").read_bytes() == (tmp_path / "10000.csv").read_bytes()
    # and its CTE is the episode's metric of summary.json
    summary = json.loads((evaluated / "summary.json").read_text())["compare"][1]
    assert summary["controller"] == "baseline"
    assert np.mean(np.abs(tr.cte_m)) == pytest.approx(summary["episodes"][0]["cte_avg_m"], rel=1e-5)


@pytest.mark.slow
def test_report_draws_training_curves_paths_and_tables(evaluated, trained):
    res = _asv_twin("report", str(evaluated))
    assert res.returncode == 0, res.stderr
    out = evaluated / "report"
    summaries = json.loads((evaluated / "summary.json").read_text())["compare"]
    a, b = ({e["seed"]: e for e in s["episodes"]} for s in summaries)
    widest = max(a, key=lambda seed: abs(a[seed]["cte_avg_m"] - b[seed]["cte_avg_m"]))
    seeds = sorted({10_000, widest})
    written = [out / "training.png", *(out / f"paths_{s}.png" for s in seeds), out / "tables.md"]
    assert res.stdout.splitlines() == [f"wrote {p}" for p in written]

    img = _image(out / "training.png")
    assert img.shape == (684, 1485, 3)  # 5 panels (infeasible solves included) at 90 dpi
    c0 = (img[..., 2] - img[..., 0] > 0.1).mean()  # the C0 curve and its shaded band
    assert c0 > 0.03, c0
    for seed in seeds:
        img = _image(out / f"paths_{seed}.png")
        assert img.shape == (1215, 1116, 3)  # two columns
        assert img.std() > 0.05
        blue = ((img[..., 2] > 0.8) & (img[..., 0] < 0.2) & (img[..., 1] < 0.2)).sum()  # the two CTE curves
        assert blue > 1000, blue
        assert (img.min(axis=2) < 0.2).mean() > 0.005  # the black paths and states

    md = (out / "tables.md").read_text()
    agg = [s["aggregate"] for s in summaries]
    assert f"| metric | A: {summaries[0]['controller']} | B: baseline | better |" in md
    assert f"| CTE avg [m] | {agg[0]['cte_avg_m']:.2f} | {agg[1]['cte_avg_m']:.2f} |" in md
    assert f"| goals reached [%] | {agg[0]['goals_reached_pct']:.0f} | {agg[1]['goals_reached_pct']:.0f} |" in md
    assert f"| time steps | {agg[0]['steps']:.1f} | {agg[1]['steps']:.1f} |" in md
    assert md.startswith((evaluated / "summary.md").read_text())
    assert "![training curves](training.png)" in md and "tiny (" in md
    for seed in seeds:
        assert f"![paths and metrics, seed {seed}](paths_{seed}.png)" in md
        assert f"| CTE avg [m] | {a[seed]['cte_avg_m']:.2f} | {b[seed]['cte_avg_m']:.2f} |" in md


def test_report_one_controller_without_training_and_chosen_episode(tmp_path, capsys):
    ev = tmp_path / "ev"
    assert (
        main(
            ["evaluate", "--policy", "baseline", "--episodes", "2", "--scenario", "crossing_give_way", "--out", str(ev)]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["report", str(ev), "--episode", "10001", "--out", str(tmp_path / "rep")]) == 0
    stdout = capsys.readouterr().out
    assert "note: no training run found (pass --training RUN_DIR); training.png skipped" in stdout
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == ["paths_10001.png", "tables.md"]
    img = _image(tmp_path / "rep" / "paths_10001.png")
    assert img.shape == (1215, 558, 3)  # one column
    red = ((img[..., 0] > 0.8) & (img[..., 0] - img[..., 1] > 0.3) & (img[..., 0] - img[..., 2] > 0.3)).sum()
    assert red > 300, red  # the crossing target ship's track, ~750 m across
    # --episode must name an evaluated seed
    assert main(["report", str(ev), "--episode", "7"]) == 2
    assert "--episode 7: not an evaluated seed (evaluated: 10000..10001)" in capsys.readouterr().err


@pytest.mark.slow
def test_progress_csv_fallback_is_labelled(tmp_path, evaluated):
    run = tmp_path / "old-run"
    (run / "logs").mkdir(parents=True)
    (run / "logs" / "progress.csv").write_text(
        "time/total_timesteps,train/loss,episode/reward,episode/cte_avg_m,episode/goals_reached_pct,episode/heading_err_avg_deg\n"
        "1024,0.5,,,,\n2048,0.4,-50,8,20,3\n3072,0.3,10,4,60,2\n"
    )
    curves = load_training_curves(run)
    assert curves is not None and "progress.csv" in curves.label and curves.std == {}
    np.testing.assert_allclose(curves.timesteps, [2048, 3072])
    np.testing.assert_allclose(curves.mean["reward"], [-50, 10])
    written = make_report(evaluated, tmp_path / "rep", training=[run], episodes=[10_000], note=lambda _t: None)
    assert [p.name for p in written] == ["training.png", "paths_10000.png", "tables.md"]
    assert _image(written[0]).shape == (684, 990, 3)  # four panels, 2x2
    assert "Runs: old-run (logs/progress.csv: 100-episode means, no std)." in written[-1].read_text()


@pytest.mark.slow
def test_errors_name_the_file_and_exit_2(tmp_path, evaluated, capsys):
    res = _asv_twin("report", str(tmp_path / "nowhere"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"error: {tmp_path / 'nowhere'}: no such directory" in res.stderr

    empty = tmp_path / "empty"
    empty.mkdir()
    cases: list[tuple[list[str], str]] = [([str(empty)], f"{empty / 'summary.json'}: missing")]
    bad_json = tmp_path / "bad_json"
    bad_json.mkdir()
    (bad_json / "summary.json").write_text("{not json")
    cases.append(([str(bad_json)], f"{bad_json / 'summary.json'}: not JSON"))
    no_keys = tmp_path / "no_keys"
    no_keys.mkdir()
    (no_keys / "summary.json").write_text(json.dumps({"compare": [{"controller": "x"}]}))
    cases.append(([str(no_keys)], "a summary lacks spec, env, aggregate, episodes"))
    broken = tmp_path / "broken"
    shutil.copytree(evaluated, broken, ignore=shutil.ignore_patterns("report"))
    (broken / "episodes" / "baseline" / "10000.csv").write_text("t_s,x_m\n0,1\n")
    cases.append(
        ([str(broken), "--episode", "10000"], f"{broken / 'episodes' / 'baseline' / '10000.csv'}: not a trajectory CSV")
    )
    cases.append(
        (
            [str(evaluated), "--training", str(tmp_path / "no-run")],
            f"--training {tmp_path / 'no-run'}: no such directory",
        )
    )
    for args, message in cases:
        assert main(["report", *args, "--out", str(tmp_path / "out")]) == 2, args
        err = capsys.readouterr().err
        assert message in err, (args, err)
    with pytest.raises(ReportError, match="not an evaluated seed"):
        choose_episodes(json.loads((evaluated / "summary.json").read_text())["compare"], [1])
