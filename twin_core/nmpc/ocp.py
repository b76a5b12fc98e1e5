"""The OCP of eq. (10) built once per :class:`~twin_core.nmpc.config.NMPCConfig`: the layout of
the decision and parameter vectors, the symbolic problem by multiple shooting (RK4, APF residuals),
the SQP or IPOPT solver over it, and the per-process and on-disk caches of the built solver."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin_core.colav import APF_SLOT_SIZE, casadi_apf_residual
from twin_core.compiled import code_key, jit_options, load_or_build
from twin_core.nmpc.config import ERROR_ROWS, TAU_SCALE, NMPCConfig
from twin_core.nmpc.dynamics import ENVIRONMENT_SIZES, casadi_environment_rk4
from twin_core.vessel import N_PARAMS

log = logging.getLogger("twin_core.nmpc")


class _Layout:
    """Index bookkeeping of the decision vector and the parameter vector."""

    def __init__(self, cfg: NMPCConfig) -> None:
        n = cfg.horizon
        self.n = n
        self.n_slack = 3 if cfg.slack_formulation == "explicit" else 0
        self.stage = 6 + 2 + self.n_slack
        self.nw = n * self.stage + 6
        self.x_idx = np.array([[k * self.stage + i for i in range(6)] for k in range(n + 1)])
        self.u_idx = np.array([[k * self.stage + 6 + i for i in range(2)] for k in range(n)])
        self.xi_idx = np.array([[k * self.stage + 8 + i for i in range(self.n_slack)] for k in range(n)]).reshape(
            n, self.n_slack
        )
        # parameters
        self.p_sizes = {
            "x0": 6,
            "psi_ref": n,
            "u_ref": n,
            "Q": 6,
            "R": 2,
            "W": 6,
            "model": N_PARAMS,
            "d": 3,
            **ENVIRONMENT_SIZES,
            "obstacles": APF_SLOT_SIZE * cfg.max_obstacles,
        }
        self.p_slices: dict[str, slice] = {}
        start = 0
        for name, size in self.p_sizes.items():
            self.p_slices[name] = slice(start, start + size)
            start += size
        self.np = start


def _constraint_bounds(cfg: NMPCConfig) -> dict[str, np.ndarray]:
    """lbg/ubg: dynamics == 0 per stage; explicit slacks add err - xi <= 0 and err + xi >= 0."""
    lbg: list[float] = []
    ubg: list[float] = []
    for _ in range(cfg.horizon):
        lbg += [0.0] * 6
        ubg += [0.0] * 6
        if cfg.slack_formulation == "explicit":
            lbg += [-np.inf] * 3 + [0.0] * 3
            ubg += [0.0] * 3 + [np.inf] * 3
    return {"lbg": np.array(lbg), "ubg": np.array(ubg)}


@dataclass
class _OCP:
    """The symbolic OCP of eq. (10): decision vector ``w``, parameters ``p``, constraints ``g``,
    and the cost as weighted squared residuals (``cost = sum(weights * residuals**2)``)."""

    w: Any
    p: Any
    g: Any
    residuals: Any
    weights: Any

    @property
    def nlp(self) -> dict[str, Any]:
        import casadi as ca

        return {"x": self.w, "p": self.p, "f": ca.dot(self.weights, self.residuals**2), "g": self.g}


def _stage_terms(
    cfg: NMPCConfig, lay: _Layout, w: Any, par: dict[str, Any], k: int
) -> tuple[list[Any], list[Any], Any, list[Any]]:
    """Stage ``k``: its cost weights and residuals, its dynamics constraint and its slack constraints.

    The cost is a weighted sum of squared residuals: the state errors of eq. (9) (weights Q and W),
    the normalised inputs (R), the slacks (W) and the APF residuals (their field weights)."""
    import casadi as ca

    x_k, x_next_var, u_k = w[lay.x_idx[k]], w[lay.x_idx[k + 1]], w[lay.u_idx[k]]
    Q, R, W = par["Q"], par["R"], par["W"]
    q_err = ca.vertcat(*[Q[i] for i in ERROR_ROWS])
    w_err = ca.vertcat(*[W[i] for i in ERROR_ROWS])
    env = {name: par[name] for name in ENVIRONMENT_SIZES}
    tau_k = u_k * ca.DM(TAU_SCALE)
    x_next = casadi_environment_rk4(x_k, tau_k, par["d"], par["model"], env, cfg.dt_s, cfg.rk4_substeps)
    err = ca.vertcat(par["psi_ref"][k] - x_k[2], par["u_ref"][k] - x_k[3], x_k[5])
    weights: list[Any] = [R]
    residuals: list[Any] = [u_k]
    slack: list[Any] = []
    if cfg.slack_formulation == "explicit":
        xi = w[lay.xi_idx[k]]
        weights += [q_err, w_err]
        residuals += [err, xi]
        slack = [err - xi, err + xi]
    else:
        weights.append(q_err + w_err)
        residuals.append(err)
    if cfg.max_obstacles:
        obstacles = ca.reshape(par["obstacles"], APF_SLOT_SIZE, cfg.max_obstacles)
        for j in range(cfg.max_obstacles):
            weight, residual = casadi_apf_residual(x_next_var[0:2], obstacles[:, j], (k + 1) * cfg.dt_s)
            weights.append(weight)
            residuals.append(residual)
    return weights, residuals, x_next_var - x_next, slack


def _build_ocp(cfg: NMPCConfig, lay: _Layout) -> _OCP:
    """Eq. (10) by multiple shooting over ``cfg.horizon`` stages; every run-time quantity is in ``p``."""
    import casadi as ca

    p = ca.SX.sym("p", lay.np)
    par = {name: p[s] for name, s in lay.p_slices.items()}
    w = ca.SX.sym("w", lay.nw)
    weights: list[Any] = []
    residuals: list[Any] = []
    g_parts: list[Any] = []
    for k in range(cfg.horizon):
        stage_weights, stage_residuals, dynamics, slack = _stage_terms(cfg, lay, w, par, k)
        weights += stage_weights
        residuals += stage_residuals
        g_parts += [dynamics, *slack]
    return _OCP(w, p, ca.vertcat(*g_parts), ca.vertcat(*residuals), ca.vertcat(*weights))


def _jit_options(cfg: NMPCConfig) -> dict[str, Any]:
    """CasADi's JIT (:func:`twin_core.compiled.jit_options`), or none."""
    return jit_options("asv_nmpc") if cfg.jit else {}


def _sqp_options(cfg: NMPCConfig, ocp: _OCP, jit_opts: dict[str, Any], compile_hessian: bool = True) -> dict[str, Any]:
    """SQP (qrqp) options; with the Gauss-Newton Hessian H = 2 J'J of the residuals (positive
    semi-definite by construction, no convexification), a Function of its own (JIT-compiled as it
    is made, unless ``compile_hessian`` is off: the cache key's copy)."""
    import casadi as ca

    opts: dict[str, Any] = {
        "qpsol": "qrqp",
        "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
        "convexify_strategy": "eigen-clip",
        # (RTI: one full step per call, the controller decides on more)
        "max_iter_ls": 0 if cfg.solver == "rti" else 20,
        "max_iter": 1 if cfg.solver == "rti" else cfg.max_iter,
        "tol_pr": cfg.tol_pr,
        "tol_du": cfg.tol_du,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
        # (an RTI's full step may leave the model's domain: a non-finite iterate the controller
        # catches and retries, not a warning on stderr for each)
        "show_eval_warnings": cfg.solver != "rti",
        **jit_opts,
    }
    if cfg.hessian == "gauss-newton" or cfg.solver == "rti":
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", ocp.g.shape[0])
        jac = ca.jacobian(ocp.residuals, ocp.w)
        hess = lam_f * 2.0 * ca.mtimes(jac.T, ca.mtimes(ca.diag(ocp.weights), jac))
        opts["hess_lag"] = ca.Function(
            "nlp_hess_l",
            [ocp.w, ocp.p, lam_f, lam_g],
            [hess],
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
            jit_opts if compile_hessian else {},
        )
        opts.pop("convexify_strategy")
    return opts


def _ipopt_options(cfg: NMPCConfig, jit_opts: dict[str, Any]) -> dict[str, Any]:
    """IPOPT options (the reference solver), warm-started."""
    return {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max(cfg.max_iter, 100),
        "ipopt.warm_start_init_point": "yes",
        "print_time": False,
        "calc_lam_p": False,
        "error_on_fail": False,
        **jit_opts,
    }


def _solver_options(cfg: NMPCConfig, ocp: _OCP, compile_now: bool = False) -> tuple[str, dict[str, Any]]:
    """The plugin and options of ``cfg``'s solver over ``ocp`` (``compile_now``: the options' own
    Functions JIT-compiled, as the build needs them; else as the cache key reads them, nothing
    compiled)."""
    jit_opts = _jit_options(cfg)
    if cfg.solver in ("sqp", "rti"):
        return "sqpmethod", _sqp_options(cfg, ocp, jit_opts, compile_hessian=compile_now)
    return "ipopt", _ipopt_options(cfg, jit_opts)


def _solver_path(cfg: NMPCConfig, ocp: _OCP) -> Path:
    """The solver's cache file, keyed by :func:`twin_core.compiled.code_key` of the NLP's
    expressions, the plugin and its options."""
    import casadi as ca

    plugin, options = _solver_options(cfg, ocp)
    graph = ca.Function("asv_nmpc_nlp", [ocp.w, ocp.p], [ocp.nlp["f"], ocp.nlp["g"]])
    return Path(cfg.cache_dir) / f"nmpc-{code_key(graph, {'plugin': plugin, **options})}.casadi"


def _shift_graph(cfg: NMPCConfig, lay: _Layout) -> Any:
    """The model's step (the OCP's own, eq. 10a) as a Function (x (6), U (2, normalised), p) -> the
    next state: what the shifted plan's new last stage is."""
    import casadi as ca

    p = ca.SX.sym("p", lay.np)
    par = {name: p[s] for name, s in lay.p_slices.items()}
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
    env = {name: par[name] for name in ENVIRONMENT_SIZES}
    x_next = casadi_environment_rk4(x, u * ca.DM(TAU_SCALE), par["d"], par["model"], env, cfg.dt_s, cfg.rk4_substeps)
    return ca.Function("asv_nmpc_shift", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])


_SHIFT_CACHE: dict[str, Any] = {}


def _shift_recipe(cfg: NMPCConfig) -> tuple[Any, dict[str, Any], Path]:
    """The shift step's graph, its JIT options and its cache file."""
    graph = _shift_graph(cfg, _Layout(cfg))
    options = jit_options("asv_nmpc_shift")
    return graph, options, Path(cfg.cache_dir) / f"nmpc-shift-{code_key(graph, options)}.casadi"


def shift_cache_path(cfg: NMPCConfig) -> Path:
    """Where the compiled shift step of ``cfg``'s OCP is cached (keyed by its code)."""
    return _shift_recipe(cfg)[2]


def get_shift(cfg: NMPCConfig) -> Any:
    """The model's step of ``cfg``'s OCP (:func:`_shift_graph`): compiled once (cached on disk by
    its code), once per process."""
    import casadi as ca

    key = cfg.structure_key()
    with _SOLVER_LOCK:
        if key not in _SHIFT_CACHE:
            graph, options, path = _shift_recipe(cfg)
            if cfg.jit:
                symbols = graph.sx_in()
                names = (["x", "u", "p"], ["x_next"])
                graph = load_or_build(
                    path,
                    lambda: ca.Function("asv_nmpc_shift", symbols, graph.call(symbols), *names, options),
                    "NMPC shift",
                )
            _SHIFT_CACHE[key] = graph
        return _SHIFT_CACHE[key]


_SOLVER_CACHE: dict[str, tuple[Any, _Layout, dict[str, np.ndarray]]] = {}
_SOLVER_LOCK = threading.Lock()
#: one lock per cached solver: a CasADi Function keeps its work memory and stats() per object, so
#: NMPC instances that share it in one process (threads) must not call it at the same time
CALL_LOCKS: dict[str, threading.Lock] = {}


def solver_cache_path(cfg: NMPCConfig) -> Path:
    """Where the compiled solver of ``cfg`` is cached: keyed by the code it generates (another
    equation, horizon or option: another file; a comment: the same)."""
    return _solver_path(cfg, _build_ocp(cfg, _Layout(cfg)))


def _load_or_build(cfg: NMPCConfig) -> tuple[Any, _Layout, dict[str, np.ndarray]]:
    """The solver, its layout and bounds: compiled once, then loaded from the cache."""
    import casadi as ca

    lay = _Layout(cfg)
    ocp = _build_ocp(cfg, lay)

    def build() -> Any:
        plugin, options = _solver_options(cfg, ocp, compile_now=cfg.jit)
        return ca.nlpsol("asv_nmpc", plugin, ocp.nlp, options)

    if not cfg.jit:
        return build(), lay, _constraint_bounds(cfg)
    return load_or_build(_solver_path(cfg, ocp), build, "NMPC solver"), lay, _constraint_bounds(cfg)


def get_solver(cfg: NMPCConfig) -> tuple[Any, _Layout, dict[str, np.ndarray]]:
    """The solver for a configuration: built (or loaded from the disk cache) once per process."""
    key = cfg.structure_key()
    with _SOLVER_LOCK:
        if key not in _SOLVER_CACHE:
            started = time.perf_counter()
            _SOLVER_CACHE[key] = _load_or_build(cfg)
            CALL_LOCKS[key] = threading.Lock()
            log.info("NMPC solver %s ready in %.2f s", key, time.perf_counter() - started)
        return _SOLVER_CACHE[key]
