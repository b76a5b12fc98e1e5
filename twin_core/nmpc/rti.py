"""The real-time iteration (Diehl, Bock and Schloeder 2005; Gros et al. 2020): per control step
one Gauss-Newton SQP step of the OCP from the previous plan shifted by one stage, taken in full
(no line search), with a convergence check: where that step is not converged (its dynamics
residual over ``rti_tol_pr`` relative to the state's size, or an input moved by more than
``rti_tol_step`` of its scale from the warm start, as after a jump of the reference) another step
follows from it, at most ``rti_max_iterations`` in all. A settled step is converged after one.

The solver is the one-step SQP of :mod:`twin_core.nmpc.ocp`, evaluated on bound buffers
(:class:`twin_core.compiled.Buffered`: no conversion per call).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twin_core.compiled import Buffered
from twin_core.nmpc.config import NMPCConfig


@dataclass(frozen=True)
class RTIResult:
    """The iterate after the last step (the solver's outputs, copied), how many steps were taken
    and whether the convergence check passed."""

    out: dict[str, np.ndarray]
    steps: int
    converged: bool
    finite: bool


class RealTimeIteration:
    """The one-step SQP ``solver`` (a CasADi nlpsol Function) on bound buffers, stepped by
    :meth:`iterate` (see the module docstring)."""

    def __init__(self, solver: Any, config: NMPCConfig, u_index: np.ndarray, x_index: np.ndarray) -> None:
        self.config = config
        self._u = u_index.reshape(-1)
        self._x = x_index.reshape(-1)
        self._solver = Buffered(solver)
        self._in, self._out = self._solver.inputs, self._solver.outputs

    def iterate(self, w0: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray, **bounds: np.ndarray) -> RTIResult:
        """Steps from the warm start ``w0`` (with its multipliers) with the parameter vector and
        bounds ``bounds`` (p, lbx, ubx, lbg, ubg)."""
        for name, value in bounds.items():
            self._in[name][:] = value
        w, lam_x, lam_g = w0, lam_x0, lam_g0
        steps, converged, finite = 0, False, True
        while steps < self.config.rti_max_iterations and not converged:
            self._in["x0"][:], self._in["lam_x0"][:], self._in["lam_g0"][:] = w, lam_x, lam_g
            self._solver.evaluate()
            steps += 1
            new = self._out["x"]
            finite = bool(np.all(np.isfinite(new)) and np.all(np.isfinite(self._out["g"])))
            if not finite:
                break
            converged = self._converged(w, new)
            w, lam_x, lam_g = new.copy(), self._out["lam_x"].copy(), self._out["lam_g"].copy()
        return RTIResult({k: v.copy() for k, v in self._out.items()}, steps, converged, finite)

    def _converged(self, before: np.ndarray, after: np.ndarray) -> bool:
        """The step's dynamics residual and input change within the tolerances."""
        g = self._out["g"]
        lbg, ubg = self._in["lbg"], self._in["ubg"]
        residual = float(np.max(np.maximum(np.maximum(lbg - g, g - ubg), 0.0), initial=0.0))
        scale = 1.0 + float(np.max(np.abs(after[self._x]), initial=0.0))
        moved = float(np.max(np.abs(after[self._u] - before[self._u]), initial=0.0))
        return residual / scale < self.config.rti_tol_pr and moved < self.config.rti_tol_step
