"""The NMPC's configuration and its results: the structure of the OCP (what a build depends on),
the weights Q, R, W of eq. (10) (run-time parameters), and one solve's solution."""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from twin_core.arrays import Vector
from twin_core.compiled import CompileConfig
from twin_core.vessel import VesselLimits

#: How a failed solve is retried (:attr:`NMPCConfig.retry`): the Gauss-Newton SQP, or not at all.
NMPCRetry = Literal["gauss-newton", "off"]
NMPC_RETRIES: tuple[str, ...] = ("gauss-newton", "off")
#: the solvers a closed loop may run (IPOPT is the reference of the benchmark)
NMPCSolver = Literal["sqp", "rti"]
NMPC_SOLVERS: tuple[str, ...] = ("sqp", "rti")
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
    def from_vector(cls, vector: Vector) -> NMPCWeights:
        v = [float(x) for x in vector]
        if len(v) != 14:
            raise ValueError(f"weight vector must have 14 entries (Q 6, R 2, W 6), got {len(v)}")
        return cls(Q=tuple(v[0:6]), R=tuple(v[6:8]), W=tuple(v[8:14]))

    def to_dict(self) -> dict[str, list[float]]:
        return {"Q": list(self.Q), "R": list(self.R), "W": list(self.W)}


def _default_jit() -> bool:
    return CompileConfig().jit


def _default_cache_dir() -> str:
    return str(CompileConfig().cache_dir)


@dataclass(frozen=True)
class NMPCConfig:
    """Structure of the OCP: what requires a (cached) build. Everything else is a parameter."""

    horizon: int = 10
    dt_s: float = 1.0
    rk4_substeps: int = 1
    max_obstacles: int = 5
    #: "sqp": SQP iterated to convergence; "rti": the real-time iteration (one Gauss-Newton SQP
    #: step per control step from the shifted plan, full step, a second and third only where the
    #: convergence check asks: :class:`twin_core.nmpc.rti.RealTimeIteration`); "ipopt": the reference
    solver: Literal["sqp", "ipopt", "rti"] = "sqp"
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
    #: a failed solve of the exact-Hessian SQP (success false: also the one that stops at its first
    #: step without a QP, when the eigen-clip convexification of an indefinite Lagrangian Hessian
    #: fails) is solved again, in the same call and from the same warm start, by the Gauss-Newton
    #: SQP (positive semi-definite by construction), before the shifted previous plan is used;
    #: "off" is the paper's configuration (no retry). Not part of the structure: it builds a second
    #: solver beside the first, and the first is the same either way.
    retry: NMPCRetry = "gauss-newton"
    #: the next solve's warm start, the plan shifted by a stage: "repeat" its last stage (the
    #: SQP's and IPOPT's default) or "model" (its last two stages made by the model's step with
    #: the penultimate input held: the RTI's default, whose one step needs a near-feasible start);
    #: None: the solver's default
    warm_start: Literal["repeat", "model"] | None = None
    #: RTI: at most this many SQP steps per control step (the first always; the next ones while the
    #: step is not converged by :attr:`rti_tol_pr` and :attr:`rti_tol_step`)
    rti_max_iterations: int = 6
    #: RTI: the converged step's dynamics residual (relative to the state's size) ...
    rti_tol_pr: float = 1e-4
    #: ... and its largest change of a normalised input (|tau| / TAU_SCALE) from the warm start
    rti_tol_step: float = 0.05
    #: RTI: an iterate not converged after ``rti_max_iterations`` steps is applied (as the RTI
    #: applies every step) if its relative dynamics residual is under this, else the retry solves
    rti_tol_applied: float = 1e-2
    cache_dir: str = field(default_factory=_default_cache_dir)

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if not self.dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        if self.max_obstacles < 0:
            raise ValueError(f"max_obstacles must be >= 0, got {self.max_obstacles}")
        if self.solver not in ("sqp", "ipopt", "rti"):
            raise ValueError(f"solver must be 'sqp', 'rti' or 'ipopt', got {self.solver!r}")
        if self.solver == "rti" and self.hessian != "gauss-newton":
            raise ValueError("the real-time iteration takes the Gauss-Newton Hessian: hessian='gauss-newton'")
        if self.warm_start not in (None, "repeat", "model"):
            raise ValueError(f"warm_start must be 'repeat', 'model' or None, got {self.warm_start!r}")
        if self.rti_max_iterations < 1:
            raise ValueError(f"rti_max_iterations must be >= 1, got {self.rti_max_iterations}")
        if self.hessian not in ("gauss-newton", "exact"):
            raise ValueError(f"hessian must be 'gauss-newton' or 'exact', got {self.hessian!r}")
        if self.slack_formulation not in ("eliminated", "explicit"):
            raise ValueError(f"slack_formulation must be 'eliminated' or 'explicit', got {self.slack_formulation!r}")
        if self.retry not in NMPC_RETRIES:
            raise ValueError(f"retry must be one of {NMPC_RETRIES}, got {self.retry!r}")

    @classmethod
    def of_solver(cls, solver: str, **changes: Any) -> NMPCConfig:
        """The OCP solved by ``solver``: the RTI with its Gauss-Newton Hessian, the SQP and IPOPT
        as the defaults have them; ``changes`` to the other fields."""
        if solver == "rti":
            changes.setdefault("hessian", "gauss-newton")
        return cls(solver=solver, **changes)  # type: ignore[arg-type]

    @property
    def shift(self) -> Literal["repeat", "model"]:
        """The warm start the solver uses (``warm_start``, else its default)."""
        if self.warm_start is not None:
            return self.warm_start
        return "model" if self.solver == "rti" else "repeat"

    def structure_key(self) -> str:
        """Hash of everything that shapes the compiled solver."""
        d = asdict(self)
        for run_time in (
            "cache_dir",
            "retry",
            "warm_start",
            "rti_max_iterations",
            "rti_tol_pr",
            "rti_tol_step",
            "rti_tol_applied",
        ):
            d.pop(run_time)
        return hashlib.sha256(repr(sorted(d.items())).encode()).hexdigest()[:16]

    def retry_config(self) -> NMPCConfig | None:
        """The solver a failed solve is retried with: the Gauss-Newton SQP of the same OCP iterated
        to convergence, for the exact-Hessian SQP and for the RTI with ``retry`` on; None otherwise
        (the Gauss-Newton SQP's Hessian needs no convexification, and IPOPT regularises its own)."""
        if self.retry == "off" or self.solver == "ipopt" or (self.solver == "sqp" and self.hessian != "exact"):
            return None
        return replace(self, solver="sqp", hessian="gauss-newton", retry="off")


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
    #: the first solver failed and the solve was run again with the retry solver (``status`` and
    #: ``iterations`` are the retry's; ``success`` says whether it solved)
    retried: bool = False
