"""Open-loop replays of many start states at once, compiled: the twin's fidelity replays in C.

The equations are the NMPC's prediction model (:func:`twin_core.nmpc.dynamics.casadi_environment_rk4`:
the hull of :mod:`twin_core.vessel` in the current, the wind and the mean wave drift, RK4), with
the exact air speed, as :func:`twin_core.vessel.step_many` with an
:class:`~twin_core.environment.EnvironmentBatch` integrates them in numpy; one call advances every
replay by :data:`CHUNK_STEPS` steps of its own inputs and step lengths (a step of length 0 leaves
the state as it is: shorter replays are padded with them). Compiled once per process, or loaded
from the on-disk cache keyed by its generated code (:mod:`twin_core.compiled`).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from twin_core.compiled import Buffered, CompileConfig, code_key, jit_options, load_or_build
from twin_core.environment import EnvironmentBatch
from twin_core.vessel import N_PARAMS, VesselParams, wrap_angle

#: steps per compiled call
CHUNK_STEPS = 25
#: per replay, what it holds over its steps: the body force (3: a disturbance estimate plus the
#: bias), the current over ground (2, NED TO), the true wind's velocity over ground (2, NED TO),
#: the wind coefficients with their areas and length (6), the wave drift's harmonics (6), the
#: model's parameters (N_PARAMS)
HELD_SIZE = 3 + 2 + 2 + 6 + 6 + N_PARAMS


def _graph(steps: int) -> Any:
    """The chunk as a CasADi SX Function: (x0 (6), inputs (3, steps): tau_u, tau_r, dt; held
    (HELD_SIZE)) -> the states after each step (6, steps)."""
    import casadi as ca

    from twin_core.nmpc.dynamics import casadi_environment_rk4

    x0 = ca.SX.sym("x0", 6)
    inputs = ca.SX.sym("inputs", 3, steps)
    held = ca.SX.sym("held", HELD_SIZE)
    env = {"current": held[3:5], "wind": held[5:7], "wind_coefficients": held[7:13], "wave_drift": held[13:19]}
    step_x, step_in = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    rk4 = casadi_environment_rk4(step_x, step_in[0:2], held[0:3], held[19:], env, step_in[2], 1, air_speed_eps=0.0)
    one = ca.Function("asv_replay_step", [step_x, step_in, held], [rk4])
    x, out = x0, []
    for k in range(steps):
        x = one(x, inputs[:, k], held)
        out.append(x)
    return ca.Function("asv_replay", [x0, inputs, held], [ca.horzcat(*out)])


class ReplayKernel:
    """The compiled chunk (see the module docstring) and the loop over chunks."""

    def __init__(self, config: CompileConfig | None = None, steps: int = CHUNK_STEPS) -> None:
        self.config = config or CompileConfig()
        self.steps = steps
        self._maps: dict[int, tuple[Buffered, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()
        graph = _graph(steps)
        if not self.config.jit:
            self.function = graph
            self.path: Path | None = None
            return
        options = jit_options("asv_replay")
        self.path = self.config.cache_dir / f"replay-{steps}-{code_key(graph, options)}.casadi"
        self.function = load_or_build(self.path, lambda: self._compile(graph, options), "replay kernel")

    @staticmethod
    def _compile(graph: Any, options: dict[str, Any]) -> Any:
        import casadi as ca

        symbols = graph.sx_in()
        return ca.Function("asv_replay", symbols, graph.call(symbols), options)

    def _bound(self, k: int) -> tuple[Buffered, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The chunk mapped over k replays on bound buffers (:class:`~twin_core.compiled.Buffered`),
        and views of its buffers: x0 (k, 6), inputs (k, S, 3), held (k, HELD_SIZE) and the states
        out (k, S, 6), each C-ordered as the map's column-major arguments lay them out."""
        if k not in self._maps:
            mapped = Buffered(self.function.map(k) if k > 1 else self.function)
            x0, inputs, held = mapped.inputs.values()
            (out,) = mapped.outputs.values()
            self._maps[k] = (
                mapped,
                x0.reshape(k, 6),
                inputs.reshape(k, self.steps, 3),
                held.reshape(k, HELD_SIZE),
                out.reshape(k, self.steps, 6),
            )
        return self._maps[k]

    def run(self, x0: np.ndarray, tau: np.ndarray, dt_s: np.ndarray, held: np.ndarray) -> np.ndarray:
        """k replays: from ``x0`` (k, 6) with inputs ``tau`` (k, n, 2) (not saturated here) over
        steps ``dt_s`` (k, n) (0: stays), each holding ``held`` (k, HELD_SIZE). Returns the states
        after each step (k, n, 6), headings wrapped to [-pi, pi)."""
        k, n = dt_s.shape
        chunks = -(-n // self.steps)
        result = np.empty((k, chunks * self.steps, 6))
        with self._lock:
            mapped, x, inputs, held_in, out = self._bound(k)
            x[:] = x0
            held_in[:] = held
            for c in range(chunks):
                part = slice(c * self.steps, min((c + 1) * self.steps, n))
                width = part.stop - part.start
                inputs[:] = 0.0  # (past the replays' last step: steps of length 0)
                inputs[:, :width, :2] = tau[:, part]
                inputs[:, :width, 2] = dt_s[:, part]
                mapped.evaluate()
                result[:, c * self.steps : (c + 1) * self.steps] = out
                x[:] = out[:, -1]
        result = result[:, :n]
        result[..., 2] = wrap_angle(result[..., 2])
        return result


def held_values(params: VesselParams, d: np.ndarray, environment: EnvironmentBatch | None) -> np.ndarray:
    """(k, HELD_SIZE) for k replays with body forces ``d`` (k, 3) in ``environment`` (None: calm
    water, no wind), as :class:`~twin_core.environment.EnvironmentBatch` applies it (a row without
    a wind known has no wind force: a still true wind, whose share of the air force is nil)."""
    k = len(d)
    out = np.zeros((k, HELD_SIZE))
    out[:, 0:3] = d
    out[:, 19:] = params.to_vector()
    if environment is None:
        return out
    out[:, 0:3] += environment.bias_force
    out[:, 3:5] = environment.current_ne_mps
    has_wind = np.isfinite(environment.wind[:, 0])
    speed = np.where(has_wind, environment.wind[:, 0], 0.0)
    from_rad = np.where(has_wind, environment.wind[:, 1], 0.0)
    out[:, 5] = -speed * np.cos(from_rad)
    out[:, 6] = -speed * np.sin(from_rad)
    c = environment.coefficients
    out[:, 7:13] = (c.c_x, c.c_y, c.c_n, c.frontal_area_m2, c.lateral_area_m2, c.length_m)
    out[:, 13:19] = environment.wave_drift
    return out


_KERNEL: dict[str, ReplayKernel] = {}
_LOCK = threading.Lock()
#: the compile configuration of this process's replays (:func:`use_compile_config`)
_PROCESS_CONFIG: list[CompileConfig] = []


def use_compile_config(config: CompileConfig) -> None:
    """Where this process's replays (:func:`replay_kernel` without a config) compile and cache
    their kernel: a service's compute process says so when it starts."""
    _PROCESS_CONFIG[:] = [config]


def replay_kernel(config: CompileConfig | None = None) -> ReplayKernel:
    """The kernel for ``config`` (default: the process's, :func:`use_compile_config`, else
    :class:`CompileConfig`'s defaults), built or loaded from the cache on first use."""
    config = config or (_PROCESS_CONFIG[0] if _PROCESS_CONFIG else CompileConfig())
    key = f"{config.jit}:{config.cache_dir}"
    with _LOCK:
        if key not in _KERNEL:
            _KERNEL[key] = ReplayKernel(config)
        return _KERNEL[key]
