"""The receding-horizon controller around one cached solver (:mod:`twin_core.nmpc.ocp`)."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin_core.arrays import Vector
from twin_core.colav import APF_SLOT_SIZE, INACTIVE_SLOT, APFSlot
from twin_core.compiled import Buffered
from twin_core.environment import Environment
from twin_core.nmpc.config import TAU_SCALE, NMPCConfig, NMPCSolution, NMPCWeights
from twin_core.nmpc.ocp import CALL_LOCKS, get_shift, get_solver
from twin_core.nmpc.rti import RealTimeIteration
from twin_core.vessel import VesselLimits, VesselParams, wrap_angle

log = logging.getLogger("twin_core.nmpc")


# "search direction too small" at a feasible point is a converged SQP (the step would not move it)
_OK_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small"}
_FEASIBILITY_TOL = 1e-5


@dataclass(frozen=True)
class _Attempt:
    """One solver call: its output (None: it did not solve), its status and iterations."""

    out: dict[str, Any] | None
    status: str
    iterations: int


def environment_parameters(environment: Environment) -> dict[str, np.ndarray]:
    """The NLP parameters of an environment (:data:`twin_core.nmpc.dynamics.ENVIRONMENT_SIZES`):
    the current over ground and the true wind's velocity over ground, both NED where they go TO
    (no trigonometry of a parameter in the OCP), the wind coefficients with their areas and the
    mean wave drift's harmonics; with
    no wind known the wind and the coefficients are zero (no wind force at all, as
    :class:`twin_core.environment.EnvironmentBatch` replays it)."""
    coef = environment.wind_coefficients
    areas = [coef.frontal_area_m2, coef.lateral_area_m2, coef.length_m]
    if environment.has_wind:
        speed, from_rad = float(environment.wind_speed_mps or 0.0), float(environment.wind_from_rad or 0.0)
        wind = [-speed * math.cos(from_rad), -speed * math.sin(from_rad)]
        coefficients = [coef.c_x, coef.c_y, coef.c_n, *areas]
    else:
        wind, coefficients = [0.0, 0.0], [0.0, 0.0, 0.0, *areas]
    return {
        "current": np.asarray(environment.current_ne_mps, float).reshape(2),
        "wind": np.array(wind, float),
        "wind_coefficients": np.array(coefficients, float),
        "wave_drift": np.asarray(environment.wave_drift, float).reshape(6),
    }


class NMPC:
    """Receding-horizon controller around one cached solver.

    Typical loop::

        mpc = NMPC(NMPCConfig(), VesselParams.telemetron(), NMPCWeights.baseline())
        mpc.set_environment(environment)  # current and true wind (calm by default)
        mpc.set_disturbance(observer.estimate)  # the body force on top (not both it and a bias)
        mpc.set_obstacles(field.slots(x, mpc.config.max_obstacles))
        sol = mpc.solve(x, psi_des, u_des)
        apply(sol.tau)

    ``solve`` never raises on a failed solve: a failure of the exact-Hessian SQP is first solved
    again by the Gauss-Newton SQP (``NMPCConfig.retry``; ``retried=True``, counted in
    :attr:`retries`); if that fails too it reports ``success=False`` and returns the next input
    of the previous plan (shifted), or zero thrust if there is none.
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
        self._call_lock = CALL_LOCKS[self.config.structure_key()]
        retry = self.config.retry_config()
        #: the retry solver and its call lock (same layout and bounds: the same OCP), or None
        self._retry = None if retry is None else (get_solver(retry)[0], CALL_LOCKS[retry.structure_key()])
        #: solves retried with the retry solver since this controller was made
        self.retries = 0
        #: the real-time iteration on the solver (``config.solver == "rti"``), else None
        self._rti = (
            RealTimeIteration(self.solver, self.config, self._lay.u_idx, self._lay.x_idx)
            if self.config.solver == "rti"
            else None
        )
        #: the model's step, for the shifted plan's new last stage
        self._shift_step = Buffered(get_shift(self.config))
        self._p_last: np.ndarray | None = None
        self.params = params or VesselParams.telemetron()
        self.limits = limits or self.params.limits
        self.weights = weights or NMPCWeights.baseline()
        self.disturbance = np.zeros(3)
        self.environment = Environment()
        self._environment_p = environment_parameters(self.environment)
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

    def set_disturbance(self, d_hat: Vector) -> None:
        d = np.asarray(d_hat, dtype=float).reshape(3)
        if not np.all(np.isfinite(d)):
            raise ValueError(f"disturbance estimate must be finite, got {d}")
        self.disturbance = d

    def set_environment(self, environment: Environment) -> None:
        """Predict in ``environment``: its current over ground in the damping and the force of its
        true wind (none while no wind is known). Its ``bias_force`` is not added: ``d``
        (:meth:`set_disturbance`) is the one free body force of the model; pass the bias there
        when it is what models the residual (as :func:`twin_core.twin.prediction.predict` does)."""
        values = environment_parameters(environment)
        if not all(np.all(np.isfinite(v)) for v in values.values()):
            raise ValueError(f"environment must be finite, got {environment}")
        self.environment = environment
        self._environment_p = values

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
        for name, values in self._environment_p.items():
            p[s[name]] = values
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

    def solve(self, x: Vector, psi_des: float | Vector, u_des: float | Vector) -> NMPCSolution:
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
        self._p_last = p
        lbx, ubx = self._bounds(x0)
        w0 = self._initial_guess(x0)
        started = time.perf_counter()
        if self._rti is not None:
            attempt = self._rti_attempt(w0, p, lbx, ubx)
        else:
            attempt = self._attempt(self.solver, self._call_lock, w0, p, lbx, ubx)
        retried = False
        if attempt.out is None and self._retry is not None:  # (the same warm start, the other Hessian)
            retried = True
            self.retries += 1
            log.debug("NMPC solve failed (%s); solving again with the Gauss-Newton Hessian", attempt.status)
            attempt = self._attempt(*self._retry, w0, p, lbx, ubx)
        elapsed = 1e3 * (time.perf_counter() - started)
        if attempt.out is None:
            sol = self._fallback(attempt.status, attempt.iterations, elapsed, x0)
            sol.retried = retried
            return sol
        out = attempt.out
        w = np.asarray(out["x"]).reshape(-1)
        sol = self._unpack(
            w, float(np.asarray(out["f"]).reshape(-1)[0]), attempt.status, attempt.iterations, elapsed, psi_ref, u_ref
        )
        sol.retried = retried
        self._shift_warm_start(w, np.asarray(out["lam_x"]).reshape(-1), np.asarray(out["lam_g"]).reshape(-1))
        self._last = sol
        self._fallback_step = 0
        return sol

    def _attempt(
        self, solver: Any, lock: threading.Lock, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray
    ) -> _Attempt:
        """One call of ``solver`` from the warm start: its output if it solved (finite, feasible,
        and converged by its own account), else None, with its status and iterations."""
        try:
            with lock:
                out = solver(
                    x0=w0,
                    p=p,
                    lbx=lbx,
                    ubx=ubx,
                    lbg=self._const["lbg"],
                    ubg=self._const["ubg"],
                    lam_x0=self._lam_x0,
                    lam_g0=self._lam_g0,
                )
                stats = solver.stats()
        except Exception as exc:  # noqa: BLE001 - a solver crash must never stop the loop
            return _Attempt(None, f"solver exception: {exc}", 0)
        w = np.asarray(out["x"]).reshape(-1)
        g = np.asarray(out["g"]).reshape(-1)
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", -1))
        finite = bool(np.all(np.isfinite(w)))
        solved = bool(stats.get("success", False))
        # (the SQP that stops before its first QP says "Solve_Succeeded" with success false)
        no_qp = not solved and stats.get("n_call_QP", 1) == 0
        converged = (solved or status in _OK_STATUSES) and not no_qp
        if finite and converged and self._violation(g, w, lbx, ubx) < _FEASIBILITY_TOL:
            return _Attempt(out, status, iterations)
        if no_qp:
            status = f"stopped without a QP ({status})"
        elif not finite:
            status = f"{status} (non-finite iterate)"
        return _Attempt(None, status, iterations)

    def _rti_attempt(self, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> _Attempt:
        """The real-time iteration from the warm start (:mod:`twin_core.nmpc.rti`): its iterate
        when finite and within the dynamics tolerance (converged, or still moving after its last
        step), else None (then the retry solver's converged SQP, or the fallback)."""
        assert self._rti is not None
        bounds = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": self._const["lbg"], "ubg": self._const["ubg"]}
        try:
            with self._call_lock:
                result = self._rti.iterate(w0, self._lam_x0, self._lam_g0, **bounds)
        except Exception as exc:  # noqa: BLE001 - a solver crash must never stop the loop
            return _Attempt(None, f"solver exception: {exc}", 0)
        if not result.finite:
            return _Attempt(None, "RTI: non-finite iterate", result.steps)
        violation = self._violation(result.out["g"], result.out["x"], lbx, ubx)
        if violation >= (self.config.rti_tol_pr if result.converged else self.config.rti_tol_applied):
            return _Attempt(None, f"RTI: infeasible after {result.steps} steps ({violation:.1e})", result.steps)
        status = "RTI converged" if result.converged else f"RTI: still moving after {result.steps} steps"
        return _Attempt(dict(result.out), status, result.steps)

    @staticmethod
    def _shift(v: np.ndarray, stage: int) -> np.ndarray:
        """Drop the first stage, repeat the last one."""
        return np.concatenate([v[stage:], v[len(v) - stage :]])

    def _shift_warm_start(self, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> None:
        """Primal and dual warm start of the next solve: the plan shifted by one stage, its last
        stage repeated (``shift`` "repeat"), or (``"model"``) its last two stages made anew: a
        repeated last stage breaks the last dynamics constraint by a step's travel, and the plan's
        last input, which only the unweighted terminal state feels, is near zero, far from the next
        optimum once shifted into a weighted stage; so the penultimate input is the old one, and the
        last two states are the model's steps with them."""
        lay = self._lay
        self._w0 = self._shift(w, lay.stage)
        self._lam_x0 = self._shift(lam_x, lay.stage)
        self._lam_g0 = self._shift(lam_g, len(lam_g) // lay.n)
        if self._p_last is None or self.config.shift == "repeat":
            return
        n, w0 = lay.n, self._w0
        if n >= 2:
            w0[lay.u_idx[n - 2]] = w[lay.u_idx[n - 2]]
        for k in range(max(n - 2, 0), n):
            nxt = self._model_step(w0[lay.x_idx[k]], w0[lay.u_idx[k]])
            if nxt is None:
                return
            w0[lay.x_idx[k + 1]] = nxt

    def _model_step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The OCP's model step from ``x`` with the normalised input ``u`` in the last solve's
        parameters (None: not finite)."""
        step = self._shift_step
        step.inputs["x"][:] = x
        step.inputs["u"][:] = u
        assert self._p_last is not None
        step.inputs["p"][:] = self._p_last
        if step.evaluate() != 0 or not np.all(np.isfinite(step.outputs["x_next"])):
            return None
        return step.outputs["x_next"].copy()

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
