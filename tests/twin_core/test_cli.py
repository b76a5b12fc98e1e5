"""The asv-twin command, run as a user runs it (a subprocess of the installed console script)."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _run(*args, timeout=300):
    exe = BIN / "asv-twin"
    cmd = [str(exe), *args] if exe.exists() else [sys.executable, "-m", "twin_core.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_simulate_writes_the_four_outputs(tmp_path):
    out = tmp_path / "run"
    res = _run(
        "simulate", "--scenario", "crossing_give_way", "--seed", "2", "--disturbances", "light", "--out", str(out)
    )
    assert res.returncode == 0, res.stderr
    assert "crossing_give_way seed 2 (light): goal" in res.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["termination"] == "goal" and metrics["collisions"] == 0
    for key in (
        "cte_avg_m",
        "cte_mean_m",
        "cte_std_m",
        "cte_max_m",
        "heading_err_avg_deg",
        "surge_err_max_mps",
        "steps",
        "duration_s",
        "goal_reached",
        "waypoints_reached",
        "waypoints_passed",
        "infeasible_solves",
        "min_distance_m",
        "collisions",
        "groundings",
        "nmpc_solve_ms_median",
    ):
        assert key in metrics
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == metrics["steps"]
    assert {
        "t_s",
        "x_m",
        "y_m",
        "psi_rad",
        "u_mps",
        "v_mps",
        "r_radps",
        "tau_u_n",
        "tau_r_nm",
        "psi_des_rad",
        "u_des_mps",
        "cte_m",
    } <= set(rows[0])
    assert float(rows[1]["t_s"]) == 1.0
    png = (out / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    rrd = out / "episode.rrd"
    assert rrd.stat().st_size > 10_000
    rerun = shutil.which("rerun", path=str(BIN)) or shutil.which("rerun")
    if rerun:
        verify = subprocess.run(
            [rerun, "rrd", "verify", str(rrd)],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
        )
        assert verify.returncode == 0, verify.stderr + verify.stdout
    # the scenario that ran is saved and replays to the same result
    again = tmp_path / "again"
    res = _run("simulate", "--scenario", str(out / "scenario.yaml"), "--out", str(again), "--no-rerun", "--no-figure")
    assert res.returncode == 0, res.stderr
    replay = json.loads((again / "metrics.json").read_text())
    assert replay["steps"] == metrics["steps"] and replay["cte_avg_m"] == pytest.approx(metrics["cte_avg_m"], rel=1e-9)


def test_bad_arguments_give_clear_errors(tmp_path):
    res = _run("simulate", "--scenario", "atlantis", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "unknown scenario 'atlantis'" in res.stderr
    res = _run("simulate", "--disturbances", "storm", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "invalid choice: 'storm'" in res.stderr
    res = _run("simulate", "--weights", '{"Q": [1]}', "--out", str(tmp_path / "x"))
    assert res.returncode != 0 and "--weights" in res.stderr


def test_scenario_command_writes_yaml(tmp_path):
    path = tmp_path / "np.yaml"
    res = _run("scenario", "--name", "narrow_passage", "--out", str(path))
    assert res.returncode == 0 and path.exists()
    assert "polygon" in path.read_text()
