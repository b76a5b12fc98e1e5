"""The compiled replay kernel against the numpy integration it replaces, and its cache key."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from twin_core.compiled import CompileConfig, code_key, jit_options
from twin_core.environment import Environment, EnvironmentBatch
from twin_core.replay_kernel import ReplayKernel, _graph, held_values, replay_kernel
from twin_core.vessel import VesselParams, step_many


def _case(k: int = 7, n: int = 60, seed: int = 0):
    rng = np.random.default_rng(seed)
    x0 = np.column_stack(
        [
            rng.normal(0, 10, (k, 2)),
            rng.uniform(-3, 3, k),
            rng.uniform(1, 5, k),
            rng.normal(0, 0.2, k),
            rng.normal(0, 0.05, k),
        ]
    )
    tau = np.stack([rng.uniform(-100, 900, (k, n)), rng.uniform(-300, 300, (k, n))], axis=2)
    dt = np.full((k, n), 0.2)
    dt[2, 40:] = 0.0  # a shorter replay: padded with steps of length 0
    d = rng.normal(0, 20, (k, 3))
    env = Environment(
        current_ne_mps=(0.3, -0.2),
        wind_speed_mps=7.0,
        wind_from_rad=1.0,
        bias_force=(5, 3, 1),
        wave_drift=(10, 5, 3, 2, 1, 4),
    )
    batch = EnvironmentBatch.of(env, k)
    wind = batch.wind.copy()
    wind[1] = np.nan  # a replay without a wind known: no wind force
    return (
        x0,
        tau,
        dt,
        d,
        EnvironmentBatch(batch.current_ne_mps, wind, batch.coefficients, batch.bias_force, batch.wave_drift),
    )


def _numpy(params, x0, tau, dt, d, env):
    x, out = x0.copy(), []
    for j in range(dt.shape[1]):
        active = dt[:, j] > 0
        stepped = step_many(params, x, tau[:, j], np.where(active, dt[:, j], 1.0), d=d, environment=env)
        x = np.where(active[:, None], stepped, x)
        out.append(x)
    return np.stack(out, axis=1)


NO_COMPILER = pytest.mark.skipif(not CompileConfig().jit, reason="no gcc: nothing is compiled or cached")


@pytest.mark.parametrize("jit", [pytest.param(True, marks=NO_COMPILER), False])
def test_the_kernel_integrates_as_step_many_does(jit):
    """Current, wind (and a row without), wave drift, bias, disturbances, saturated inputs, a
    padded replay: the same states to round-off, compiled or in CasADi's virtual machine."""
    params = VesselParams.telemetron()
    x0, tau, dt, d, env = _case()
    kernel = replay_kernel() if jit else ReplayKernel(CompileConfig(jit=False))
    saturated = np.clip(tau, params.limits.tau_lower, params.limits.tau_upper)
    got = kernel.run(x0, saturated, dt, held_values(params, d, env))
    want = _numpy(params, x0, tau, dt, d, env)
    assert got.shape == want.shape == (7, 60, 6)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert np.all(got[2, 40:] == got[2, 39])  # steps of length 0 leave the state
    # calm water: no environment at all
    calm = kernel.run(x0, saturated, dt, held_values(params, d, None))
    np.testing.assert_allclose(calm, _numpy(params, x0, tau, dt, d, None), rtol=0, atol=1e-9)


def test_the_cache_key_follows_the_generated_code():
    """The same graph and options: the same key (in another process too); another chunk length
    or other compiler options: another key; the JIT's scratch directory: none."""
    options = jit_options("asv_replay")
    key = code_key(_graph(25), options)
    assert key == code_key(_graph(25), options)
    assert key != code_key(_graph(20), options)
    flags = {**options, "jit_options": {**options["jit_options"], "flags": ["-O3"]}}
    assert key != code_key(_graph(25), flags)
    scratch = {**options, "jit_options": {**options["jit_options"], "directory": "/elsewhere/"}}
    assert key == code_key(_graph(25), scratch)
    script = (
        "from twin_core.compiled import code_key, jit_options; from twin_core.replay_kernel import _graph; "
        "print(code_key(_graph(25), jit_options('asv_replay')))"
    )
    other = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert other.stdout.strip() == key


@NO_COMPILER
def test_a_cached_kernel_is_loaded_and_a_corrupt_one_rebuilt(tmp_path):
    """The first kernel writes its file; the next loads it (the same results); a file that will
    not load is replaced by a fresh build."""
    params = VesselParams.telemetron()
    x0, tau, dt, d, env = _case(k=3, n=30)
    first = ReplayKernel(CompileConfig(jit=True, cache_dir=tmp_path), steps=10)
    assert first.path is not None and first.path.exists()
    second = ReplayKernel(CompileConfig(jit=True, cache_dir=tmp_path), steps=10)
    held = held_values(params, d, env)
    np.testing.assert_array_equal(first.run(x0, tau, dt, held), second.run(x0, tau, dt, held))
    first.path.write_bytes(b"not a function")
    third = ReplayKernel(CompileConfig(jit=True, cache_dir=tmp_path), steps=10)
    np.testing.assert_array_equal(third.run(x0, tau, dt, held), second.run(x0, tau, dt, held))
    assert first.path.stat().st_size > 100


def test_the_nmpc_cache_path_follows_the_generated_code(tmp_path):
    """The NMPC's cached solver: one file per generated code (the same in another process; another
    horizon, solver or Hessian: another file; the cache directory only moves it)."""
    from dataclasses import replace

    from twin_core.nmpc import NMPCConfig, solver_cache_path

    cfg = NMPCConfig(cache_dir=str(tmp_path))
    path = solver_cache_path(cfg)
    assert path.parent == tmp_path and path.name.startswith("nmpc-")
    assert solver_cache_path(replace(cfg, cache_dir=str(tmp_path / "other"))).name == path.name
    others = {
        solver_cache_path(replace(cfg, **change)).name for change in ({"horizon": 12}, {"hessian": "gauss-newton"})
    }
    assert path.name not in others and len(others) == 2
    script = (
        "import sys; from twin_core.nmpc import NMPCConfig, solver_cache_path; "
        "print(solver_cache_path(NMPCConfig(cache_dir=sys.argv[1])).name)"
    )
    other = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, check=True)
    assert other.stdout.strip() == path.name
