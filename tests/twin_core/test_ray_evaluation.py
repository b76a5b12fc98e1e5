"""``asv-twin evaluate --ray``: the episodes as Ray tasks (a real local Ray, the ``ray_local``
fixture), to the local run's files digit for digit, and a bad address an error, not a hang."""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path

import pytest

from twin_core.cli.main import main
from twin_core.rl.env import EnvConfig
from twin_core.rl.evaluation import EvalSpec, evaluate

ROOT = Path(__file__).resolve().parents[2]
TIMING = "nmpc_solve_ms"  # the NMPC's measured solve times: wall clock, never the same twice


def _files(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_evaluate_on_ray_writes_the_local_runs_files(ray_local, tmp_path, capsys):
    # a closed-loop model-setting policy (its env, the DRL and least-squares estimates, the fidelity) beside
    # the baseline, two random episodes each; the Ray workers (two) share them in any order
    argv = [
        "evaluate",
        "--compare",
        str(ROOT / "models" / "model-drift-closed-loop.zip"),
        "baseline",
        "--episodes",
        "2",
    ]
    assert main([*argv, "--out", str(tmp_path / "local")]) == 0
    assert main([*argv, "--ray", "--out", str(tmp_path / "ray")]) == 0
    capsys.readouterr()
    local, on_ray = _files(tmp_path / "local"), _files(tmp_path / "ray")
    assert sorted(local) == sorted(on_ray)
    assert len([n for n in local if n.endswith(".csv")]) == 4
    for name in local:
        if name != "summary.json":
            assert local[name] == on_ray[name], name
    # summary.json line by line, to the last digit, but for the solve times (there and finite)
    lines = {k: (tmp_path / k / "summary.json").read_text().splitlines() for k in ("local", "ray")}
    assert [n for n in lines["local"] if TIMING not in n] == [n for n in lines["ray"] if TIMING not in n]
    assert len(lines["local"]) == len(lines["ray"])
    summary = json.loads((tmp_path / "ray" / "summary.json").read_text())["compare"]
    assert [s["controller"] for s in summary] == [argv[2], "baseline"]
    assert [e["seed"] for e in summary[0]["episodes"]] == [10_000, 10_001]
    assert {"drl", "least_squares", "fidelity"} <= set(summary[0]["identification"])
    assert all(math.isfinite(e["nmpc_solve_ms_median"]) for s in summary for e in s["episodes"])


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("address", "message"),
    [("127.0.0.1:{port}", "nothing answers at Ray address"), ("not-an-address", "is not HOST:PORT")],
    ids=["nothing-listens", "not-host-port"],
)
def test_a_bad_ray_address_is_an_error_not_a_hang(tmp_path, capsys, address, message):
    # (ray.init itself retries an address where nothing listens for many minutes)
    address = address.format(port=_free_loopback_port())
    out = tmp_path / "x"
    assert main(["evaluate", "--episodes", "1", "--ray", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --ray: ") and message in err and address in err
    assert "Traceback" not in err and not out.exists()


def test_a_loaded_policy_is_not_sent_to_ray():
    with pytest.raises(ValueError, match="the policy's path as controller"):
        evaluate("mine", EvalSpec(episodes=1), policy=(object(), EnvConfig()), ray_address="local")
