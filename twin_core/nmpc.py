"""The NMPC of eq. (10): direct multiple shooting, RK4, APF obstacle costs, CasADi.

The solver is built once per :class:`NMPCConfig` and cached (per process, and, for the
JIT-compiled variant, on disk). Everything that changes at run time is an NLP parameter:
the weights Q, R, W, all 14 model parameters, the disturbance estimate d (eq. 10e), the
references psi_des/u_des per stage, and the obstacle slots. Changing any of them never
rebuilds or recompiles the solver.

Decision variables per stage k: the state X_k (6) and the *normalised* input U_k = tau_k / tau_scale
(2; tau_scale = the largest admissible |tau_u|, |tau_r|), so that R weighs inputs of order one.
Q and W weigh the state error of eq. (9) in SI units (rad, m/s, rad/s).

Slack variables (10f, 10g): with ``slack_formulation="explicit"`` the OCP carries xi_k with
``-xi_k <= x~_k <= xi_k`` and ``xi_k >= 0`` literally. With W >= 0 the inner minimum over xi is
attained at xi = |x~| (elementwise), so the slack term equals ``x~' W x~`` exactly; the default
``"eliminated"`` formulation uses that closed form, which gives the same optimum with fewer
variables and without the sign-switching inequalities that make the active-set QP slow.
Both report xi = |x~| as the slack trajectory. (Only the psi, u and r rows of eq. (9) are not
identically zero, so only those slacks exist; W[0], W[1], W[4] multiply zero.)
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twin_core.colav import APF_SLOT_SIZE, INACTIVE_SLOT, APFSlot, casadi_apf_residual
from twin_core.vessel import N_PARAMS, VesselLimits, VesselParams, casadi_rk4, wrap_angle

log = logging.getLogger(__name__)

#: Rows of the state error of eq. (9) that are not identically zero: psi, u, r.
ERROR_ROWS = (2, 3, 5)
#: Input normalisation U = tau / TAU_SCALE, a structural constant of the OCP (Telemetron-class
#: magnitudes); the admissible range itself (the bounds) is passed with every solve.
TAU_SCALE = VesselLimits().tau_scale


@dataclass(frozen=True)
class NMPCWeights:
    """Diagonals of Q (6), R (2) and W (6) of eq. (10)."""

    Q: tuple[float, ...]
    R: tuple[float, ...]
    W: tuple[float, ...]

    def __post_init__(self) -> None:
        for name, size in (("Q", 6), ("R", 2), ("W", 6)):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != size:
                raise ValueError(f"{name} must have {size} entries, got {len(values)}")
            if any(not math.isfinite(v) or v < 0.0 for v in values):
                raise ValueError(f"{name} entries must be finite and non-negative, got {values}")
            object.__setattr__(self, name, values)

    @classmethod
    def baseline(cls) -> NMPCWeights:
        """The manually tuned weights (the paper's 'initial guess' role; DRL bounds sit around them)."""
        return cls(Q=(0.0, 0.0, 8.0, 1.0, 0.0, 40.0), R=(0.05, 0.5), W=(0.0, 0.0, 2.0, 0.5, 0.0, 10.0))

    def to_vector(self) -> np.ndarray:
        return np.array([*self.Q, *self.R, *self.W], dtype=float)

    @classmethod
    def from_vector(cls, vector: Sequence[float]) -> NMPCWeights:
        v = [float(x) for x in vector]
        if len(v) != 14:
            raise ValueError(f"weight vector must have 14 entries (Q 6, R 2, W 6), got {len(v)}")
        return cls(Q=tuple(v[0:6]), R=tuple(v[6:8]), W=tuple(v[8:14]))

    def to_dict(self) -> dict[str, list[float]]:
        return {"Q": list(self.Q), "R": list(self.R), "W": list(self.W)}


def _default_jit() -> bool:
    env = os.environ.get("ASV_TWIN_NMPC_JIT")
    if env is not None:
        return env.strip().lower() not in ("0", "false", "no", "off", "")
    return shutil.which("gcc") is not None


def _default_cache_dir() -> str:
    return os.environ.get("ASV_TWIN_CACHE_DIR", str(Path.home() / ".cache" / "asv-twin"))


@dataclass(frozen=True)
class NMPCConfig:
    """Structure of the OCP: what requires a (cached) build. Everything else is a parameter."""

    horizon: int = 10
    dt_s: float = 1.0
    rk4_substeps: int = 1
    max_obstacles: int = 5
    solver: Literal["sqp", "ipopt"] = "sqp"
    jit: bool = field(default_factory=_default_jit)
    slack_formulation: Literal["eliminated", "explicit"] = "eliminated"
    hessian: Literal["exact", "gauss-newton"] = "exact"
    max_iter: int = 50
    # Stopping tolerances of the SQP: primal (dynamics residual, SI units) and dual (gradient of
    # the Lagrangian, cost units per unit of decision variable; the cost is O(1..1e3), so 1e-3
    # changes it by well under 1e-5 relative while saving the tail of linear convergence near
    # an obstacle dead ahead, where the convexified Hessian of the APF saddle converges slowly).
    tol_pr: float = 1e-6
    tol_du: float = 1e-3
    cache_dir: str = field(default_factory=_default_cache_dir)

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if not self.dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        if self.max_obstacles < 0:
            raise ValueError(f"max_obstacles must be >= 0, got {self.max_obstacles}")
        if self.solver not in ("sqp", "ipopt"):
            raise ValueError(f"solver must be 'sqp' or 'ipopt', got {self.solver!r}")
        if self.hessian not in ("gauss-newton", "exact"):
            raise ValueError(f"hessian must be 'gauss-newton' or 'exact', got {self.hessian!r}")
        if self.slack_formulation not in ("eliminated", "explicit"):
            raise ValueError(f"slack_formulation must be 'eliminated' or 'explicit', got {self.slack_formulation!r}")

    def structure_key(self) -> str:
        """Hash of everything that shapes the compiled solver."""
        d = asdict(self)
        d.pop("cache_dir")
        return hashlib.sha256(repr(sorted(d.items())).encode()).hexdigest()[:16]


@dataclass
class NMPCSolution:
    """Result of one solve. ``tau`` is what to apply now (the fallback's input on a failure)."""

    tau: np.ndarray
    states: np.ndarray  # (N+1, 6) predicted states, X_0 = x(t)
    inputs: np.ndarray  # (N, 2) predicted inputs, SI units
    slacks: np.ndarray  # (N, 3) xi for the psi, u, r rows
    success: bool
    status: str
    iterations: int
    solve_time_ms: float
    cost: float
    used_fallback: bool = False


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


def _build_solver(cfg: NMPCConfig) -> tuple[Any, _Layout, dict[str, np.ndarray]]:
    import casadi as ca

    lay = _Layout(cfg)
    n = cfg.horizon
    p = ca.SX.sym("p", lay.np)
    par = {name: p[s] for name, s in lay.p_slices.items()}
    w = ca.SX.sym("w", lay.nw)
    X = [w[lay.x_idx[k]] for k in range(n + 1)]
    U = [w[lay.u_idx[k]] for k in range(n)]
    tau_scale = ca.DM(TAU_SCALE)
    Q, R, W = par["Q"], par["R"], par["W"]
    obstacles = ca.reshape(par["obstacles"], APF_SLOT_SIZE, cfg.max_obstacles) if cfg.max_obstacles else None

    # The cost is a weighted sum of squared residuals: the state errors of eq. (9) (weights Q and
    # W), the normalised inputs (R), the slacks (W) and the APF residuals (their field weights).
    weights: list[Any] = []
    residuals: list[Any] = []
    g_dyn: list[Any] = []
    g_slack: list[Any] = []
    q_err = ca.vertcat(*[Q[i] for i in ERROR_ROWS])
    w_err = ca.vertcat(*[W[i] for i in ERROR_ROWS])
    for k in range(n):
        x_next = casadi_rk4(X[k], U[k] * tau_scale, par["d"], par["model"], cfg.dt_s, cfg.rk4_substeps)
        g_dyn.append(X[k + 1] - x_next)
        err = ca.vertcat(par["psi_ref"][k] - X[k][2], par["u_ref"][k] - X[k][3], X[k][5])
        weights.append(R)
        residuals.append(U[k])
        if cfg.slack_formulation == "explicit":
            xi = w[lay.xi_idx[k]]
            weights += [q_err, w_err]
            residuals += [err, xi]
            g_slack += [err - xi, err + xi]
        else:
            weights.append(q_err + w_err)
            residuals.append(err)
        if obstacles is not None:
            for j in range(cfg.max_obstacles):
                weight, residual = casadi_apf_residual(X[k + 1][0:2], obstacles[:, j], (k + 1) * cfg.dt_s)
                weights.append(weight)
                residuals.append(residual)
    res = ca.vertcat(*residuals)
    res_w = ca.vertcat(*weights)
    cost = ca.dot(res_w, res**2)
    g_parts = []
    for k in range(n):
        g_parts.append(g_dyn[k])
        if g_slack:
            g_parts += g_slack[2 * k : 2 * k + 2]
    g = ca.vertcat(*g_parts)
    nlp = {"x": w, "p": p, "f": cost, "g": g}

    constants = _constraint_bounds(cfg)

    jit_opts: dict[str, Any] = {}
    if cfg.jit:
        jit_opts = {
            "jit": True,
            "compiler": "shell",
            # scratch files in the temp dir, not in whatever directory the process runs in
            "jit_options": {
                "compiler": "gcc",
                "flags": ["-O2"],
                "verbose": False,
                "directory": os.path.join(tempfile.gettempdir(), ""),
            },
            "jit_name": "asv_nmpc_jit",
            "jit_temp_suffix": True,
            "jit_serialize": "embed",
        }
    if cfg.solver == "sqp":
        opts = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
            "convexify_strategy": "eigen-clip",
            "max_iter_ls": 20,
            "max_iter": cfg.max_iter,
            "tol_pr": cfg.tol_pr,
            "tol_du": cfg.tol_du,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            **jit_opts,
        }
        if cfg.hessian == "gauss-newton":
            # H = 2 J'J of the residuals: positive semi-definite by construction, no convexification
            lam_f = ca.SX.sym("lam_f")
            lam_g = ca.SX.sym("lam_g", g.shape[0])
            jac = ca.jacobian(res, w)
            hess = lam_f * 2.0 * ca.mtimes(jac.T, ca.mtimes(ca.diag(res_w), jac))
            opts["hess_lag"] = ca.Function(
                "nlp_hess_l", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"], jit_opts
            )
            opts.pop("convexify_strategy")
        solver = ca.nlpsol("asv_nmpc", "sqpmethod", nlp, opts)
    else:
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": max(cfg.max_iter, 100),
            "ipopt.warm_start_init_point": "yes",
            "print_time": False,
            "calc_lam_p": False,
            "error_on_fail": False,
            **jit_opts,
        }
        solver = ca.nlpsol("asv_nmpc", "ipopt", nlp, opts)
    return solver, lay, constants


_SOLVER_CACHE: dict[str, tuple[Any, _Layout, dict[str, np.ndarray]]] = {}
_SOLVER_LOCK = threading.Lock()
#: one lock per cached solver: a CasADi Function keeps its work memory and stats() per object, so
#: NMPC instances that share it in one process (threads) must not call it at the same time
_CALL_LOCKS: dict[str, threading.Lock] = {}
_FORMULATION_MODULES = ("nmpc.py", "vessel.py", "colav.py")


def _formulation_digest() -> str:
    """Hash of the source that defines the OCP, so a cached compiled solver never goes stale."""
    digest = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in _FORMULATION_MODULES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:12]


def solver_cache_path(cfg: NMPCConfig) -> Path:
    import casadi as ca

    return Path(cfg.cache_dir) / f"nmpc-{cfg.structure_key()}-{_formulation_digest()}-casadi{ca.__version__}.casadi"


def _load_or_build(cfg: NMPCConfig) -> tuple[Any, _Layout, dict[str, np.ndarray]]:
    import casadi as ca

    if not cfg.jit:
        return _build_solver(cfg)
    path = solver_cache_path(cfg)
    if path.exists():
        try:
            solver = ca.Function.load(str(path))
            lay = _Layout(cfg)
            return solver, lay, _constraint_bounds(cfg)
        except Exception as exc:  # noqa: BLE001 - a corrupt cache entry is rebuilt
            log.warning("ignoring unreadable NMPC cache %s: %s", path, exc)
    built = _build_solver(cfg)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
        built[0].save(str(tmp))
        os.replace(tmp, path)  # atomic: concurrent builders never see a half-written file
    except OSError as exc:
        log.warning("could not cache the compiled NMPC solver at %s: %s", path, exc)
    return built


def get_solver(cfg: NMPCConfig) -> tuple[Any, _Layout, dict[str, np.ndarray]]:
    """The solver for a configuration: built (or loaded from the disk cache) once per process."""
    key = cfg.structure_key()
    with _SOLVER_LOCK:
        if key not in _SOLVER_CACHE:
            started = time.perf_counter()
            _SOLVER_CACHE[key] = _load_or_build(cfg)
            _CALL_LOCKS[key] = threading.Lock()
            log.info("NMPC solver %s ready in %.2f s", key, time.perf_counter() - started)
        return _SOLVER_CACHE[key]


# "search direction too small" at a feasible point is a converged SQP (the step would not move it)
_OK_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small"}
_FEASIBILITY_TOL = 1e-5


class NMPC:
    """Receding-horizon controller around one cached solver.

    Typical loop::

        mpc = NMPC(NMPCConfig(), VesselParams.telemetron(), NMPCWeights.baseline())
        mpc.set_disturbance(observer.estimate)
        mpc.set_obstacles(field.slots(x, mpc.config.max_obstacles))
        sol = mpc.solve(x, psi_des, u_des)
        apply(sol.tau)

    ``solve`` never raises on a failed solve: it reports ``success=False`` and returns the
    next input of the previous plan (shifted), or zero thrust if there is none.
    """

    def __init__(
        self,
        config: NMPCConfig | None = None,
        params: VesselParams | None = None,
        weights: NMPCWeights | None = None,
        limits: VesselLimits | None = None,
    ) -> None:
        self.config = config or NMPCConfig()
        self.solver, self._lay, self._const = get_solver(self.config)
        self._call_lock = _CALL_LOCKS[self.config.structure_key()]
        self.params = params or VesselParams.telemetron()
        self.limits = limits or self.params.limits
        self.weights = weights or NMPCWeights.baseline()
        self.disturbance = np.zeros(3)
        self._obstacles = np.array([INACTIVE_SLOT.to_vector()] * self.config.max_obstacles, dtype=float).reshape(
            self.config.max_obstacles, APF_SLOT_SIZE
        )
        self._bounds_cache: tuple[np.ndarray, np.ndarray] | None = None
        self.reset()

    # --- run-time parameters (never rebuild) ---------------------------------------------------
    def set_weights(self, weights: NMPCWeights) -> None:
        self.weights = weights

    def set_model(self, params: VesselParams) -> None:
        self.params = params

    def set_disturbance(self, d_hat: Sequence[float]) -> None:
        d = np.asarray(d_hat, dtype=float).reshape(3)
        if not np.all(np.isfinite(d)):
            raise ValueError(f"disturbance estimate must be finite, got {d}")
        self.disturbance = d

    def set_obstacles(self, slots: Sequence[APFSlot]) -> None:
        m = self.config.max_obstacles
        if len(slots) > m:
            raise ValueError(f"at most {m} obstacle slots (NMPCConfig.max_obstacles), got {len(slots)}")
        rows = [s.to_vector() for s in slots] + [INACTIVE_SLOT.to_vector()] * (m - len(slots))
        self._obstacles = np.array(rows, dtype=float).reshape(m, APF_SLOT_SIZE)

    def reset(self) -> None:
        """Forget the warm start (a new episode)."""
        self._w0: np.ndarray | None = None
        self._lam_x0 = np.zeros(self._lay.nw)
        self._lam_g0 = np.zeros(len(self._const["lbg"]))
        self._last: NMPCSolution | None = None
        self._fallback_step = 0

    # --- solving --------------------------------------------------------------------------------
    def _bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._bounds_cache is None:
            lay, lim = self._lay, self.limits
            lbx = np.full(lay.nw, -np.inf)
            ubx = np.full(lay.nw, np.inf)
            for k in range(1, lay.n + 1):
                lbx[lay.x_idx[k][3:]] = [lim.u_min_mps, -lim.v_max_mps, -lim.r_max_radps]
                ubx[lay.x_idx[k][3:]] = [lim.u_max_mps, lim.v_max_mps, lim.r_max_radps]
            for k in range(lay.n):
                lbx[lay.u_idx[k]] = lim.tau_lower / TAU_SCALE
                ubx[lay.u_idx[k]] = lim.tau_upper / TAU_SCALE
                if lay.n_slack:
                    lbx[lay.xi_idx[k]] = 0.0
            self._bounds_cache = (lbx, ubx)
        lbx, ubx = self._bounds_cache[0].copy(), self._bounds_cache[1].copy()
        lbx[self._lay.x_idx[0]] = x0  # eq. (10b)
        ubx[self._lay.x_idx[0]] = x0
        return lbx, ubx

    def parameter_vector(self, x0: np.ndarray, psi_ref: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        lay = self._lay
        p = np.empty(lay.np)
        s = lay.p_slices
        p[s["x0"]] = x0
        p[s["psi_ref"]] = psi_ref
        p[s["u_ref"]] = u_ref
        p[s["Q"]] = self.weights.Q
        p[s["R"]] = self.weights.R
        p[s["W"]] = self.weights.W
        p[s["model"]] = self.params.to_vector()
        p[s["d"]] = self.disturbance
        p[s["obstacles"]] = self._obstacles.reshape(-1)  # slot-major, as ca.reshape(.., 9, m) reads it
        return p

    def _initial_guess(self, x0: np.ndarray) -> np.ndarray:
        lay = self._lay
        if self._w0 is None:
            w0 = np.zeros(lay.nw)
            for k in range(lay.n + 1):
                w0[lay.x_idx[k]] = x0
            return w0
        w0 = self._w0.copy()
        # keep the predicted headings on the same branch as the measured one
        psi_guess = w0[lay.x_idx[0][2]]
        w0[lay.x_idx[:, 2]] += 2.0 * math.pi * round((x0[2] - psi_guess) / (2.0 * math.pi))
        w0[lay.x_idx[0]] = x0
        return w0

    def solve(
        self, x: Sequence[float], psi_des: float | Sequence[float], u_des: float | Sequence[float]
    ) -> NMPCSolution:
        """Solve the OCP from state ``x`` for references (scalars or one value per stage)."""
        lay = self._lay
        n = lay.n
        x0 = np.asarray(x, dtype=float).reshape(6).copy()
        psi_des_a = np.broadcast_to(np.asarray(psi_des, dtype=float), (n,))
        u_ref = np.broadcast_to(np.asarray(u_des, dtype=float), (n,)).copy()
        # heading error of eq. (9), wrapped: references on the branch nearest the measured heading
        psi_ref = x0[2] + np.array([wrap_angle(a - x0[2]) for a in psi_des_a])
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(psi_ref)) and np.all(np.isfinite(u_ref))):
            return self._fallback("non-finite state or reference", 0, 0.0, x0)
        p = self.parameter_vector(x0, psi_ref, u_ref)
        lbx, ubx = self._bounds(x0)
        w0 = self._initial_guess(x0)
        started = time.perf_counter()
        try:
            with self._call_lock:
                out = self.solver(
                    x0=w0,
                    p=p,
                    lbx=lbx,
                    ubx=ubx,
                    lbg=self._const["lbg"],
                    ubg=self._const["ubg"],
                    lam_x0=self._lam_x0,
                    lam_g0=self._lam_g0,
                )
                stats = self.solver.stats()
        except Exception as exc:  # noqa: BLE001 - a solver crash must never stop the loop
            elapsed = 1e3 * (time.perf_counter() - started)
            return self._fallback(f"solver exception: {exc}", 0, elapsed, x0)
        elapsed = 1e3 * (time.perf_counter() - started)
        w = np.asarray(out["x"]).reshape(-1)
        g = np.asarray(out["g"]).reshape(-1)
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", -1))
        viol = self._violation(g, w, lbx, ubx)
        finite = bool(np.all(np.isfinite(w)))
        success = finite and viol < _FEASIBILITY_TOL and (bool(stats.get("success", False)) or status in _OK_STATUSES)
        if not success:
            return self._fallback(status if finite else f"{status} (non-finite iterate)", iterations, elapsed, x0)
        sol = self._unpack(w, float(out["f"]), status, iterations, elapsed, psi_ref, u_ref)
        self._shift_warm_start(w, np.asarray(out["lam_x"]).reshape(-1), np.asarray(out["lam_g"]).reshape(-1))
        self._last = sol
        self._fallback_step = 0
        return sol

    @staticmethod
    def _shift(v: np.ndarray, stage: int) -> np.ndarray:
        """Drop the first stage, repeat the last one."""
        return np.concatenate([v[stage:], v[len(v) - stage :]])

    def _shift_warm_start(self, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> None:
        """Primal and dual warm start of the next solve: the plan shifted by one stage."""
        stage = self._lay.stage
        self._w0 = self._shift(w, stage)
        self._lam_x0 = self._shift(lam_x, stage)
        self._lam_g0 = self._shift(lam_g, len(lam_g) // self._lay.n)

    def _violation(self, g: np.ndarray, w: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> float:
        lbg, ubg = self._const["lbg"], self._const["ubg"]
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(w))):
            return math.inf
        vg = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        vx = np.maximum(np.maximum(lbx - w, w - ubx), 0.0)
        # states are O(1..1e3): measure the dynamics residual relatively
        return float(max(vg.max(initial=0.0) / (1.0 + np.abs(w).max()), vx.max(initial=0.0)))

    def _unpack(
        self,
        w: np.ndarray,
        cost: float,
        status: str,
        iterations: int,
        elapsed_ms: float,
        psi_ref: np.ndarray,
        u_ref: np.ndarray,
    ) -> NMPCSolution:
        lay = self._lay
        states = w[lay.x_idx]
        inputs = w[lay.u_idx] * TAU_SCALE
        err = np.stack([psi_ref - states[:-1, 2], u_ref - states[:-1, 3], states[:-1, 5]], axis=1)
        slacks = w[lay.xi_idx] if lay.n_slack else np.abs(err)
        tau = self.limits.saturate(inputs[0])
        return NMPCSolution(
            tau=tau,
            states=states,
            inputs=inputs,
            slacks=slacks,
            success=True,
            status=status,
            iterations=iterations,
            solve_time_ms=elapsed_ms,
            cost=cost,
        )

    def _fallback(self, status: str, iterations: int, elapsed_ms: float, x0: np.ndarray) -> NMPCSolution:
        """Shifted previous plan: the next input it planned for now, and its remaining states."""
        lay = self._lay
        self._fallback_step += 1
        last = self._last
        if last is not None and self._fallback_step < lay.n:
            k = self._fallback_step
            inputs = np.vstack([last.inputs[k:], np.repeat(last.inputs[-1:], k, axis=0)])
            states = np.vstack([last.states[k:], np.repeat(last.states[-1:], k, axis=0)])
            states[0] = x0
        else:
            inputs = np.zeros((lay.n, 2))
            states = np.repeat(x0.reshape(1, 6), lay.n + 1, axis=0)
        # the next solve starts from the last good plan, shifted once more
        if self._w0 is not None:
            self._shift_warm_start(self._w0, self._lam_x0, self._lam_g0)
        tau = self.limits.saturate(inputs[0]) if np.all(np.isfinite(inputs[0])) else np.zeros(2)
        log.debug("NMPC solve failed (%s); falling back to the shifted previous plan", status)
        return NMPCSolution(
            tau=tau,
            states=states,
            inputs=inputs,
            slacks=np.zeros((lay.n, 3)),
            success=False,
            status=status,
            iterations=iterations,
            solve_time_ms=elapsed_ms,
            cost=math.nan,
            used_fallback=True,
        )
