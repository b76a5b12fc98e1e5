import math

import numpy as np
import pytest

from twin_core.colav import APFSlot
from twin_core.nmpc import NMPC, TAU_SCALE, NMPCConfig, NMPCWeights
from twin_core.vessel import VesselParams, step, wrap_angle


def _closed_loop(mpc, x, psi_des, u_des, steps, truth):
    log = []
    for _ in range(steps):
        sol = mpc.solve(x, psi_des, u_des)
        log.append(sol)
        x = step(truth, x, sol.tau, mpc.config.dt_s, substeps=4)
    return x, log


def test_heading_step_is_tracked(mpc, telemetron):
    x = np.array([0.0, 0.0, 0.0, 4.0, 0.0, 0.0])
    x, log = _closed_loop(mpc, x, 0.8, 4.0, 60, telemetron)
    assert all(s.success for s in log)
    assert abs(wrap_angle(0.8 - x[2])) < math.radians(1.0)
    assert abs(x[3] - 4.0) < 0.1 and abs(x[5]) < math.radians(0.5)
    # the yaw-rate bound of 15 deg/s holds along the way
    assert max(abs(s.states[1, 5]) for s in log) <= math.radians(15.0) + 1e-6


def test_speed_step_is_tracked(mpc, telemetron):
    x = np.array([0.0, 0.0, 0.5, 3.0, 0.0, 0.0])
    x, log = _closed_loop(mpc, x, 0.5, 6.5, 60, telemetron)
    assert all(s.success for s in log)
    assert x[3] == pytest.approx(6.5, abs=0.1)
    # thrust at the input bound while accelerating, then the steady value (50 u + 135 u^2)
    assert log[0].tau[0] == pytest.approx(13100.0, rel=1e-3)
    assert log[-1].tau[0] == pytest.approx(50.0 * 6.5 + 135.0 * 6.5**2, rel=0.03)


def test_heading_error_is_wrapped(mpc):
    """psi_des = -179 deg seen from psi = +179 deg is a 2 deg turn to starboard, not 358 to port."""
    sol = mpc.solve([0.0, 0.0, math.radians(179.0), 4.0, 0.0, 0.0], math.radians(-179.0), 4.0)
    assert sol.success
    assert sol.tau[1] > 0.0  # positive yaw moment: turn to starboard
    assert sol.states[-1, 2] == pytest.approx(math.radians(181.0), abs=math.radians(1.5))


def test_solution_shapes_and_bounds(mpc):
    sol = mpc.solve([0.0, 0.0, 0.0, 5.0, 0.0, 0.0], 1.2, 8.0)
    n = mpc.config.horizon
    assert sol.states.shape == (n + 1, 6) and sol.inputs.shape == (n, 2) and sol.slacks.shape == (n, 3)
    assert sol.success and sol.iterations >= 1 and sol.solve_time_ms > 0.0 and sol.status
    np.testing.assert_allclose(sol.states[0], [0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    lim = mpc.limits
    assert np.all(sol.inputs[:, 0] <= lim.tau_u_max_n + 1e-6) and np.all(sol.inputs[:, 0] >= lim.tau_u_min_n - 1e-6)
    assert np.all(np.abs(sol.inputs[:, 1]) <= lim.tau_r_max_nm + 1e-6)
    # the predicted trajectory obeys the model: re-simulate the planned inputs
    x = sol.states[0]
    for k in range(n):
        x = step(VesselParams.telemetron(), x, sol.inputs[k], 1.0)
        assert np.allclose(x[[0, 1, 3, 4, 5]], sol.states[k + 1][[0, 1, 3, 4, 5]], atol=1e-5)
    # slacks equal |x~| (eq. 10f, g at the optimum)
    np.testing.assert_allclose(sol.slacks[:, 1], np.abs(8.0 - sol.states[:-1, 3]), atol=1e-9)


def test_run_time_changes_never_rebuild(mpc, telemetron):
    solver = mpc.solver
    x = [0.0, 0.0, 0.0, 5.0, 0.0, 0.0]
    base = mpc.solve(x, 0.6, 5.0)
    mpc.reset()
    mpc.set_weights(NMPCWeights(Q=(0, 0, 8.0, 1.0, 0, 40.0), R=(0.05, 20.0), W=(0, 0, 2.0, 0.5, 0, 10.0)))
    heavy_r = mpc.solve(x, 0.6, 5.0)
    assert abs(heavy_r.tau[1]) < 0.5 * abs(base.tau[1])  # expensive yaw moment: gentler turn
    mpc.reset()
    mpc.set_weights(NMPCWeights.baseline())
    mpc.set_model(VesselParams.from_vector(telemetron.to_vector() * 1.3))
    heavier = mpc.solve(x, 0.0, 5.0)
    assert heavier.tau[0] > base.tau[0] * 1.2 or heavier.tau[0] > 1.2 * (50 * 5 + 135 * 25)
    mpc.reset()
    mpc.set_model(telemetron)
    mpc.set_disturbance([-800.0, 0.0, 0.0])
    pushed = mpc.solve(x, 0.0, 5.0)
    assert pushed.tau[0] == pytest.approx(50.0 * 5 + 135.0 * 25 + 800.0, rel=0.02)
    mpc.set_disturbance([0.0, 0.0, 0.0])
    mpc.set_obstacles([APFSlot(60.0, (60.0, 8.0), (60.0, 8.0), (0.0, 0.0), 10.0, 12.0)])
    mpc.reset()
    avoid = mpc.solve(x, 0.0, 5.0)
    # an islet 60 m ahead, 8 m to starboard: slow down and turn to port
    assert avoid.tau[1] < -500.0 and avoid.states[-1, 1] < -2.0 and avoid.tau[0] < 0.0
    assert mpc.solver is solver  # the same compiled solver throughout


def test_explicit_slacks_give_the_same_optimum(telemetron):
    """Eq. (10f,g) with slack variables and their exact elimination have the same solution."""
    x = [0.0, 0.0, 0.2, 3.0, 0.1, 0.02]
    sols = {}
    for form in ("explicit", "eliminated"):
        mpc = NMPC(NMPCConfig(slack_formulation=form, jit=False), telemetron)
        sols[form] = mpc.solve(x, 1.0, 6.0)
        assert sols[form].success
    a, b = sols["explicit"], sols["eliminated"]
    np.testing.assert_allclose(a.inputs, b.inputs, rtol=1e-3, atol=2.0)
    np.testing.assert_allclose(a.slacks, b.slacks, atol=1e-3)
    assert a.cost == pytest.approx(b.cost, rel=1e-4)


def test_ipopt_solves_the_same_ocp(telemetron):
    x = [0.0, 0.0, 0.2, 3.0, 0.1, 0.02]
    sqp = NMPC(NMPCConfig(jit=False), telemetron).solve(x, 1.0, 6.0)
    ipopt = NMPC(NMPCConfig(solver="ipopt", jit=False), telemetron).solve(x, 1.0, 6.0)
    assert ipopt.success
    np.testing.assert_allclose(sqp.inputs, ipopt.inputs, rtol=2e-3, atol=5.0)


def test_failure_is_reported_and_falls_back_to_the_shifted_plan(mpc):
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    good = mpc.solve(x, 0.5, 5.0)
    assert good.success
    bad = mpc.solve([np.nan, 0.0, 0.0, 5.0, 0.0, 0.0], 0.5, 5.0)
    assert not bad.success and bad.used_fallback
    np.testing.assert_allclose(bad.tau, good.inputs[1])  # the previous plan's next input
    again = mpc.solve(x, 0.5, 5.0)
    assert again.success  # and the controller recovers at the next step


def test_heading_reversal_has_no_failed_solves(mpc, telemetron):
    """The test on which SQP with default convexification diverged (measured-here.md)."""
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    failures = 0
    for k in range(240):
        sol = mpc.solve(x, math.pi if (k // 60) % 2 == 0 else 0.0, 5.0)
        failures += int(not sol.success)
        x = step(telemetron, x, sol.tau, 1.0, substeps=4)
    assert failures == 0
    assert abs(wrap_angle(x[2])) < math.radians(3.0)  # ends on the last reference, psi = 0


def test_config_validation():
    with pytest.raises(ValueError, match="horizon"):
        NMPCConfig(horizon=0)
    with pytest.raises(ValueError, match="solver"):
        NMPCConfig(solver="acados")
    with pytest.raises(ValueError, match="Q must have 6"):
        NMPCWeights(Q=(1.0,), R=(1.0, 1.0), W=(0.0,) * 6)
    with pytest.raises(ValueError, match="non-negative"):
        NMPCWeights(Q=(0.0,) * 6, R=(-1.0, 1.0), W=(0.0,) * 6)


def _naive_episode(retry: str):
    """Held-out episode 10000 in calm water with the naive tuning (Q = R = W = I), every solve kept."""
    from twin_core.rl.env import EnvConfig, draw_scenario
    from twin_core.rl.tunings import tuning
    from twin_core.simulation import ClosedLoop

    cfg = EnvConfig(nmpc_retry=retry)
    sim = cfg.simulation_config()
    assert sim.nmpc.retry == retry
    nmpc = NMPC(sim.nmpc)
    solutions = []
    solve = nmpc.solve
    nmpc.solve = lambda *a: solutions.append(solve(*a)) or solutions[-1]  # type: ignore[method-assign]
    loop = ClosedLoop(draw_scenario(cfg, 10_000), VesselParams.telemetron(), tuning("naive"), sim, nmpc)
    while not loop.done:
        loop.step()
    return loop.episode(total_reward=0.0).metrics, solutions, nmpc


def test_a_solve_that_stops_without_a_qp_is_retried_with_the_gauss_newton_hessian():
    # the paper's NMPC: from the second step on the exact-Hessian SQP stops before its first QP
    paper, solutions, nmpc = _naive_episode("off")
    assert solutions[0].success and not solutions[1].success and solutions[1].used_fallback
    assert solutions[1].status.startswith("stopped without a QP") and solutions[1].iterations == 0
    assert not any(s.retried for s in solutions) and nmpc.retries == 0
    assert paper["infeasible_solves"] > len(solutions) // 2 and not paper["goal_reached"]
    assert paper["solve_retries"] == 0
    # with the retry: the same solve is solved again, in the same call, by the Gauss-Newton SQP
    fixed, solutions, nmpc = _naive_episode("gauss-newton")
    assert solutions[0].success and not solutions[0].retried
    assert solutions[1].success and solutions[1].retried and solutions[1].iterations > 0
    assert all(s.success for s in solutions) and fixed["infeasible_solves"] == 0 and fixed["goal_reached"]
    retried = sum(s.retried for s in solutions)
    assert fixed["solve_retries"] == retried == nmpc.retries and retried > 10


def test_the_retry_is_no_part_of_the_solver_structure():
    on, off = NMPCConfig(jit=False), NMPCConfig(jit=False, retry="off")
    assert on.structure_key() == off.structure_key()  # (one primary solver, shared)
    assert on.retry_config() == NMPCConfig(jit=False, hessian="gauss-newton", retry="off")
    assert off.retry_config() is None
    assert NMPCConfig(jit=False, hessian="gauss-newton").retry_config() is None
    assert NMPCConfig(jit=False, solver="ipopt").retry_config() is None
    with pytest.raises(ValueError, match="retry must be one of"):
        NMPCConfig(retry="ipopt")  # type: ignore[arg-type]


def test_baseline_solves_need_no_retry(mpc, telemetron):
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    _, log = _closed_loop(mpc, x, 1.2, 5.0, 40, telemetron)
    assert all(s.success and not s.retried for s in log) and mpc.retries == 0


def _settled(mpc, telemetron, steps=40):
    """A closed loop held on heading 1.2 rad at 5 m/s until it has settled; its last state."""
    x, _log = _closed_loop(mpc, np.array([0.0, 0.0, 1.2, 5.0, 0.0, 0.0]), 1.2, 5.0, steps, telemetron)
    return x


def test_rti_plans_as_the_converged_sqp_on_a_settled_step(telemetron):
    """On a settled step the real-time iteration's one step from the shifted plan gives the plan
    the SQP iterated to convergence gives from the same state (the same OCP)."""
    rti = NMPC(NMPCConfig.of_solver("rti", jit=False), telemetron)
    sqp = NMPC(NMPCConfig(jit=False), telemetron)
    x = _settled(rti, telemetron)
    _settled(sqp, telemetron)
    a, b = rti.solve(x, 1.2, 5.0), sqp.solve(x, 1.2, 5.0)
    assert a.success and a.status == "RTI converged" and a.iterations == 1 and not a.retried
    np.testing.assert_allclose(a.inputs, b.inputs, rtol=1e-3, atol=1.0)
    np.testing.assert_allclose(a.states, b.states, rtol=1e-4, atol=1e-3)
    assert a.cost == pytest.approx(b.cost, rel=1e-3, abs=1e-6)


def test_rti_steps_again_after_a_reference_jump_until_converged(telemetron):
    rti = NMPC(NMPCConfig.of_solver("rti", jit=False), telemetron)
    x = _settled(rti, telemetron, 20)
    jump = rti.solve(x, 1.2 + 1.5, 5.0)  # 86 degrees to port at once
    assert jump.success and not jump.retried
    assert jump.status == "RTI converged" and 1 < jump.iterations <= rti.config.rti_max_iterations
    sqp = NMPC(NMPCConfig(jit=False), telemetron).solve(x, 1.2 + 1.5, 5.0)
    np.testing.assert_allclose(jump.tau, sqp.tau, rtol=1e-3, atol=1.0)


def test_rti_closes_the_heading_reversal_without_failures(telemetron):
    rti = NMPC(NMPCConfig.of_solver("rti", jit=False), telemetron)
    x = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    statuses = []
    for k in range(120):
        sol = rti.solve(x, math.pi if k < 60 else 0.0, 5.0)
        statuses.append(sol.status)
        assert sol.success
        x = step(telemetron, x, sol.tau, 1.0, substeps=4)
    assert abs(wrap_angle(x[2])) < math.radians(3.0)
    assert statuses.count("RTI converged") >= 110  # (the rest: the retry's converged SQP)


@pytest.mark.parametrize("solver", ["rti", "sqp"])
def test_the_model_shifted_plan_keeps_the_dynamics(telemetron, solver):
    """The warm start "model" (the RTI's default): the plan shifted by one stage, its last two
    stages the model's steps (no broken last constraint), the penultimate input the old one."""
    mpc = NMPC(NMPCConfig.of_solver(solver, jit=False, warm_start="model"), telemetron)
    x = _settled(mpc, telemetron, 10)
    sol = mpc.solve(x, 1.2, 5.0)
    lay, w0 = mpc._lay, mpc._w0
    assert w0 is not None
    n = lay.n
    np.testing.assert_allclose(w0[lay.x_idx[: n - 1]], sol.states[1:n])
    np.testing.assert_allclose(w0[lay.u_idx[n - 2]] * 1.0, sol.inputs[n - 2] / TAU_SCALE)
    for k in (n - 2, n - 1):
        nxt = mpc._model_step(w0[lay.x_idx[k]], w0[lay.u_idx[k]])
        np.testing.assert_allclose(w0[lay.x_idx[k + 1]], nxt)


def test_the_repeat_shifted_plan_repeats_its_last_stage(mpc, telemetron):
    """The SQP's and IPOPT's default warm start: the plan shifted by one stage, its last repeated."""
    assert mpc.config.shift == "repeat"
    sol = mpc.solve(_settled(mpc, telemetron, 10), 1.2, 5.0)
    lay, w0 = mpc._lay, mpc._w0
    np.testing.assert_allclose(w0[lay.x_idx[: lay.n]], sol.states[1:])
    np.testing.assert_allclose(w0[lay.x_idx[lay.n]], sol.states[-1])
    np.testing.assert_allclose(w0[lay.u_idx[lay.n - 1]] * TAU_SCALE, sol.inputs[-1])


def test_rti_configuration():
    cfg = NMPCConfig.of_solver("rti", jit=False)
    assert cfg.hessian == "gauss-newton" and cfg.shift == "model"
    assert cfg.retry_config() == NMPCConfig(jit=False, hessian="gauss-newton", retry="off")
    with pytest.raises(ValueError, match="Gauss-Newton"):
        NMPCConfig(solver="rti", hessian="exact")
    with pytest.raises(ValueError, match="rti_max_iterations"):
        NMPCConfig.of_solver("rti", rti_max_iterations=0)
    # the RTI's tolerances are run-time: no other solver structure
    assert cfg.structure_key() == NMPCConfig.of_solver("rti", jit=False, rti_tol_step=0.5).structure_key()
