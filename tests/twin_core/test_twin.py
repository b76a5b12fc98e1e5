"""twin_core.twin (the online twin pass) and the simulated vessel it is tested against."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from clients.simulated_vessel import (
    FoulingSchedule,
    SimulatedVessel,
    SimulatedVesselConfig,
    samples_to_arrays,
    samples_to_sensors,
)
from twin_core import twin as tw
from twin_core.guidance import Route, nearest_leg
from twin_core.identification import damping_force_error, open_loop_error
from twin_core.identification.at_sea import SeaEstimator
from twin_core.telemetry import TelemetryWindow, contiguous_tail, decimate, identifiable_tail, resample_1hz
from twin_core.twin.steps import prediction_errors
from twin_core.vessel import PARAM_NAMES, VesselParams


def run_pass(previous, t, X, U, route=None, config=None, force=False):
    """One pass of the twin over the telemetry (t, X, U)."""
    return tw.update(
        previous,
        TelemetryWindow(t, X, U),
        tw.VesselContext(route=route),
        config,
        budget=tw.EstimationBudget(force=force),
    )


def sail(cfg: SimulatedVesselConfig, seconds: int) -> tuple[SimulatedVessel, np.ndarray, np.ndarray, np.ndarray]:
    sim = SimulatedVessel(cfg)
    samples = []
    for _ in range(seconds):
        samples += sim.step()
    return (sim, *samples_to_arrays(samples))


@pytest.fixture(scope="module")
def fouled():
    """5 minutes at 10 Hz of a hull 30% fouled from the start, calm water, sensor noise on."""
    return sail(SimulatedVesselConfig(seed=3, disturbances="off", fouling=FoulingSchedule(steps=((0.0, 0.3),))), 300)


def test_fouling_schedule():
    f = FoulingSchedule(rate_per_hour=0.3, steps=((600.0, 0.1),))
    assert f.factor(0.0) == 1.0
    assert f.factor(1800.0) == pytest.approx(1.0 + 0.15 + 0.1)
    assert f.factor(599.0) == pytest.approx(1.0 + 0.3 * 599 / 3600)
    with pytest.raises(ValueError):
        FoulingSchedule(rate_per_hour=-0.1)
    sim = SimulatedVessel(SimulatedVesselConfig(fouling=f))
    truth = sim.true_params(1800.0).to_vector()
    nominal = VesselParams.telemetron().to_vector()
    assert np.allclose(truth[5:], nominal[5:] * 1.25) and np.allclose(truth[:5], nominal[:5])


def test_simulated_vessel_samples(fouled):
    sim, t, X, U = fouled
    assert len(t) == 3000 and np.allclose(np.diff(t), 0.1)
    assert np.all(np.abs(X[:, 2]) <= math.pi)
    # the inputs are held over each 1 s control step
    assert np.all(U[0:10] == U[0]) and sim.solver_failures == 0
    # it sails its route at the route's speeds (3 .. 7 m/s)
    assert 2.0 < np.median(X[:, 3]) < 7.5


def test_grouped_params_round_trip():
    p = VesselParams.telemetron()
    g = p.to_grouped()
    assert g["d_l"] == [p.to_dict()["d_l_u"], p.to_dict()["d_l_v"], p.to_dict()["d_l_r"]]
    assert np.allclose(VesselParams.from_grouped(g).to_vector(), p.to_vector())
    with pytest.raises(ValueError):
        VesselParams.from_grouped({**g, "d_q": [1.0, 2.0]})


VALIDATED = tw.TwinConfig(validation_s=60.0)


def estimate_then_validate(sim, t, X, U):
    """Pass 1 on all but the last 60 s (an estimation: a pending proposal), pass 2 on everything
    (the proposal judged on the data it was not fitted to)."""
    head = t <= t[-1] - VALIDATED.validation_s
    first = run_pass(tw.TwinRevision.initial(sim.nominal), t[head], X[head], U[head], sim.route, VALIDATED, force=True)
    return first, run_pass(first, t, X, U, route=sim.route, config=VALIDATED)


def test_estimate_validate_publish_corrects_fouling(fouled):
    sim, t, X, U = fouled
    first, rev = estimate_then_validate(sim, t, X, U)
    assert (
        first.estimator == "nominal" and first.pending is not None and first.pending.source in ("least_squares", "sea")
    )
    assert 239.5 < first.pending.fitted_until_t_s < 240.0
    # the proposal was judged and published (a newer fit may wait for its own verdict)
    assert rev.estimator in ("least_squares", "sea")
    assert rev.pending is None or rev.pending.fitted_until_t_s > first.pending.fitted_until_t_s
    assert rev.candidates.validation.accepted is True
    assert rev.candidates.validation.proposal_m < 0.2 * rev.candidates.validation.published_m
    truth = sim.true_params()
    force = damping_force_error(rev.params, truth, X[:, 3:])
    stale = damping_force_error(sim.nominal, truth, X[:, 3:])
    assert stale[0] == pytest.approx(0.3 / 1.3, rel=1e-6)  # the stale model is 1/1.3 of the truth
    assert force[0] < 0.05 and force[1] < 0.05, force
    window = TelemetryWindow(t, X, U)
    ratio = open_loop_error(rev.params, window).mean() / open_loop_error(sim.nominal, window).mean()
    assert ratio < 0.2, ratio
    # the next pass starts from this one: nothing new -> nothing to do
    assert run_pass(rev, t, X, U, route=sim.route) is None
    # round trip through the store's form
    again = tw.TwinRevision.from_dict(rev.to_dict())
    assert np.allclose(again.params.to_vector(), rev.params.to_vector()) and again.estimator == rev.estimator
    # without validation (the default) the proposal is published at once
    at_once = run_pass(tw.TwinRevision.initial(sim.nominal), t, X, U, route=sim.route, force=True)
    assert at_once.estimator in ("least_squares", "sea") and at_once.pending is None


def test_a_proposal_that_does_not_carry_over_is_dropped(fouled):
    """Judged on newer data from a hull it was not fitted to (here: the clean one), the proposal
    loses and the published model stays."""
    sim, t, X, U = fouled
    head = t <= 239.9
    first = run_pass(tw.TwinRevision.initial(sim.nominal), t[head], X[head], U[head], sim.route, VALIDATED, force=True)
    assert first.pending is not None
    _clean, tc, Xc, Uc = sail(SimulatedVesselConfig(seed=3, disturbances="off"), 300)
    later = tc > t[head][-1]
    t2 = np.concatenate([t[head], tc[later]])
    X2 = np.concatenate([X[head], Xc[later]])
    U2 = np.concatenate([U[head], Uc[later]])
    cfg = tw.TwinConfig(estimation_interval_s=1e9, validation_s=60.0)
    rev = run_pass(first, t2, X2, U2, route=sim.route, config=cfg)
    assert rev.candidates.validation.accepted is False and rev.estimator == "nominal"


def test_in_calm_water_the_joint_fit_carries_its_posterior_without_competing():
    """With a log and an anemometer in calm water the hulls compete as without them (least
    squares publishes), and the joint estimator's posterior goes on in the revision."""
    sim = SimulatedVessel(
        SimulatedVesselConfig(seed=3, disturbances="off", fouling=FoulingSchedule(steps=((0.0, 0.3),)))
    )
    samples = []
    for _ in range(200):
        samples += sim.step()
    t, X, U = samples_to_arrays(samples)
    window = TelemetryWindow(t, X, U, sensors=samples_to_sensors(samples))
    assert window.has_log and window.has_anemometer
    rev = tw.update(tw.TwinRevision.initial(sim.nominal), window, budget=tw.EstimationBudget(force=True))
    assert rev is not None and rev.estimator == "least_squares", rev.estimator
    proposed = set(rev.candidates.estimation.params)
    assert "least_squares" in proposed and not proposed & {"sea", "sea_fresh"}, proposed
    # (to the low-pass's edge before the window's end: that transient is fitted in the next window)
    assert rev.posterior is not None and rev.posterior.t_s == pytest.approx(t[-1] - SeaEstimator().edge_s, abs=2.5)
    # the calm water it was scored in: no wind (the measured true wind is the sensors' noise), no current
    assert rev.environment.wind_speed_mps is not None and rev.environment.wind_speed_mps < 0.5
    assert math.hypot(*rev.environment.current_ne_mps) < 0.05
    force = damping_force_error(rev.params, sim.true_params(), X[:, 3:])
    assert force[0] < 0.05 and force[1] < 0.1, force


def test_constant_speed_flags_unexcited_parameters_and_keeps_them():
    """Straight ahead at one speed: no accelerations, no turns, one speed (where extra damping and a
    steady force are the same thing). The estimator says that nothing is determined and leaves
    every parameter where it was instead of drifting it (unchecked, noise pulled the masses to
    a tenth of their value)."""
    route = Route(((0.0, 0.0), (5000.0, 0.0)), (5.0,))
    sim, t, X, U = sail(
        SimulatedVesselConfig(seed=4, disturbances="off", route=route, fouling=FoulingSchedule(steps=((0.0, 0.3),))),
        200,
    )
    rev = run_pass(tw.TwinRevision.initial(sim.nominal), t[200:], X[200:], U[200:], route=route, force=True)
    assert set(rev.uncertainty.not_excited) == set(PARAM_NAMES)
    assert rev.uncertainty.excited_now == () and rev.pending is None
    assert np.allclose(rev.params.to_vector(), sim.nominal.to_vector(), rtol=0.02)
    # a turning, accelerating window of the same hull does determine them (test_one_pass_corrects_fouling)


def test_drift_triggers_estimation_on_the_data_after_it():
    cfg = SimulatedVesselConfig(seed=6, disturbances="off", fouling=FoulingSchedule(steps=((150.0, 0.3),)))
    sim, t, X, U = sail(cfg, 400)
    before = t < 150
    first = run_pass(tw.TwinRevision.initial(sim.nominal), t[before], X[before], U[before], route=sim.route)
    # on clean-hull data the true (nominal) model stays: no fit to the noise beats it by 20%
    assert first.estimator == "nominal" and not first.drift_detected and first.reference_error_m is not None
    recent = TelemetryWindow(t[(t >= 210) & (t <= 330)], X[(t >= 210) & (t <= 330)], U[(t >= 210) & (t <= 330)])
    stale_now = prediction_errors(first.params, recent, tw.TwinConfig(), keys=("model_m",))["model_m"]
    assert stale_now > 2.0 * first.reference_error_m + 3.0  # what the pass sees as drift
    # not due for a scheduled estimation, but drift starts one, on the data since its onset only
    no_schedule = tw.TwinConfig(estimation_interval_s=1e9, validation_s=60.0)
    upto = t <= 330
    rev = run_pass(first, t[upto], X[upto], U[upto], route=sim.route, config=no_schedule)
    assert rev.drift_detected and rev.pending is not None and rev.estimator == "nominal"
    assert rev.window_start_t_s == pytest.approx(210.0, abs=0.5)
    assert rev.candidates.estimation.window_s == pytest.approx(120.0, abs=0.5)
    # while it waits, drift does not start another estimation
    wait = t <= 350
    waiting = run_pass(rev, t[wait], X[wait], U[wait], route=sim.route, config=no_schedule)
    assert waiting.pending == rev.pending
    # a minute later the proposal has predicted the new data: published, drift cleared
    final = run_pass(waiting, t, X, U, route=sim.route, config=no_schedule)
    assert final.estimator in ("least_squares", "sea") and not final.drift_detected
    assert final.prediction_error.model_m < 0.3 * stale_now
    force = damping_force_error(final.params, sim.true_params(), X[t >= 210, 3:])
    assert force[0] < 0.05 and force[1] < 0.1, force


def test_windows_gaps_rates_and_nearest_leg():
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0, 12.0])
    assert contiguous_tail(t, 5.0) == 3 and contiguous_tail(t, 10.0) == 0
    t50 = np.arange(0.0, 10.0, 0.02)
    w = decimate(TelemetryWindow(t50, np.zeros((t50.size, 6)), np.zeros((t50.size, 2))), 5.0)
    assert np.allclose(np.diff(w.t_s), 0.2)
    w1 = resample_1hz(TelemetryWindow(t50, np.zeros((t50.size, 6)), np.zeros((t50.size, 2))))
    assert np.allclose(w1.t_s, np.arange(0.0, 10.0))
    route = Route(((0.0, 0.0), (100.0, 0.0), (100.0, 100.0)), (3.0, 3.0))
    assert nearest_leg(route, (50.0, 3.0)) == 0 and nearest_leg(route, (97.0, 60.0)) == 1


def test_predict_plan_and_rollout(mpc, fouled):
    sim, t, X, _U = fouled
    rev = tw.TwinRevision.initial(sim.nominal)
    p = tw.predict(mpc, rev, X[-1], float(t[-1]), sim.route, 10)
    assert p.states.shape == (11, 6) and p.inputs.shape == (10, 2) and p.solves == 1 and p.solver_failures == 0
    assert np.allclose(p.states[0], X[-1]) and np.allclose(np.diff(p.t_s), 1.0)
    long = tw.predict(mpc, rev, X[-1], float(t[-1]), None, 30)  # no route: hold heading and speed
    assert long.states.shape == (31, 6) and long.solves == 30
    heading_change = abs(math.remainder(long.states[-1, 2] - X[-1, 2], 2 * math.pi))
    assert heading_change < math.radians(10.0)
    assert abs(long.states[-1, 3] - X[-1, 3]) < 0.5
    # the input model is stated: the NMPC's inputs, never the vessel's own
    assert "following the route" in p.to_dict()["input_model"] and "holding" in long.to_dict()["input_model"]
    with pytest.raises(ValueError):
        tw.predict(mpc, rev, X[-1], 0.0, None, 0)


@pytest.mark.parametrize("rate_hz", [1.0, 50.0])
def test_telemetry_rates(rate_hz):
    sim, t, X, U = sail(
        SimulatedVesselConfig(
            seed=7, rate_hz=rate_hz, disturbances="off", fouling=FoulingSchedule(steps=((0.0, 0.3),))
        ),
        300,
    )
    _first, rev = estimate_then_validate(sim, t, X, U)
    force = damping_force_error(rev.params, sim.true_params(), X[:, 3:])
    assert rev.estimator in ("least_squares", "sea") and force[0] < 0.05 and force[1] < 0.08, force
    assert set(rev.uncertainty.identified) == set(PARAM_NAMES)


def test_decimating_a_two_sample_window_keeps_both_samples():
    """A backlog's first window may hold two samples 0.1 s apart: decimated to 5 Hz it stays a window."""
    w = TelemetryWindow([0.0, 0.1], np.zeros((2, 6)), np.zeros((2, 2)))
    assert decimate(w, 5.0).t_s.tolist() == [0.0, 0.1]
    w10 = TelemetryWindow(np.arange(10) * 0.1, np.zeros((10, 6)), np.zeros((10, 2)))
    assert np.allclose(decimate(w10, 5.0).t_s, [0.0, 0.2, 0.4, 0.6, 0.8])


# --- selection at sea: better replay by replay ----------------------------------------------------


def _estimation(replays: dict[str, list[float]], at_sea: bool = True) -> tw.steps.Estimation:
    from twin_core.identification.estimate import Estimate

    arrays = {k: np.asarray(v, float) for k, v in replays.items()}
    hull = VesselParams.telemetron()
    proposals = {k: Estimate(hull, np.zeros(14), np.zeros(14, bool)) for k in arrays if k != "published"}
    scores = {k: float(np.mean(v)) for k, v in arrays.items()}
    return tw.steps.Estimation(proposals, scores, {}, 300.0, "model_m", {}, at_sea, replays=arrays)


def test_at_sea_a_proposal_wins_when_better_replay_by_replay():
    cfg = tw.TwinConfig()  # 30 s replays every 10 s: three overlap, n_eff = n / 3
    floor = [20.0, 35.0, 12.0, 28.0, 40.0, 18.0, 25.0, 31.0, 15.0]
    # 1.5 m better on every replay (3% of the mean): significant although far under 20%
    steady = [e - 1.5 for e in floor]
    # 2 m better on average, but +-12 m from replay to replay: noise
    noisy = [e + d for e, d in zip(floor, [-14, 10, -12, 11, -13, 9, -12, 10, -7], strict=True)]
    assert np.mean(noisy) == pytest.approx(np.mean(floor) - 2.0)
    est = _estimation({"published": floor, "sea_fresh": steady, "least_squares": noisy})
    assert tw.steps.significantly_better(np.asarray(steady), np.asarray(floor), cfg)
    assert not tw.steps.significantly_better(np.asarray(noisy), np.asarray(floor), cfg)
    assert tw.steps.select(est, cfg) == "sea_fresh"
    # by hand: differences of noisy: mean -2, sd 11.5, se = 11.5 / sqrt(9 / 3) = 6.6 -> t = -0.3
    diff = np.asarray(noisy) - np.asarray(floor)
    assert np.mean(diff) / (np.std(diff, ddof=1) / math.sqrt(3.0)) == pytest.approx(-0.30, abs=0.02)
    # nothing better: nothing published; worse on every replay: not either
    assert tw.steps.select(_estimation({"published": floor, "sea_fresh": noisy}), cfg) is None
    worse = [e + 1.0 for e in floor]
    assert tw.steps.select(_estimation({"published": floor, "sea_fresh": worse}), cfg) is None
    # the continued joint estimate too is published only when it is better replay by replay: as
    # good within the noise is not enough (a fit whose arrival cost carried a false confidence on
    # was published that way), better on every replay is
    assert tw.steps.select(_estimation({"published": floor, "sea": noisy}), cfg) is None
    assert tw.steps.select(_estimation({"published": floor, "sea": worse}), cfg) is None
    assert tw.steps.select(_estimation({"published": floor, "sea": steady}), cfg) == "sea"
    # in calm water the 20% bar, as before: the steady 3% is not enough
    assert tw.steps.select(_estimation({"published": floor, "sea_fresh": steady}, at_sea=False), cfg) is None
    assert tw.steps.select(_estimation({"published": floor, "ls": [0.5 * e for e in floor]}, False), cfg) == "ls"


def test_names_are_enums_stored_as_their_strings():
    """The proposals' names and the models' sources are StrEnums: a revision's JSON holds their
    strings, read back as the enums; a name no version wrote makes no valid revision (ValueError)."""
    import json

    from twin_core.twin.state import PUBLISHED, Candidates, EstimationRecord, ModelSource, Proposal, ProposalName

    assert {p: p.source for p in ProposalName} == {
        "least_squares": "least_squares",
        "least_squares_from_registered": "least_squares",
        "drl": "drl",
        "sea": "sea",
        "sea_fresh": "sea",
    }
    hull = VesselParams.telemetron()
    record = EstimationRecord(
        "model_m",
        {PUBLISHED: 2.0, ProposalName.SEA_FRESH: 1.0},
        300.0,
        {ProposalName.DRL: "ValueError: no route"},
        {ProposalName.SEA_FRESH: hull},
        {ProposalName.SEA_FRESH: 2},
    )
    rev = dataclasses.replace(
        tw.TwinRevision.initial(hull),
        estimator=ModelSource.SEA,
        candidates=Candidates(record),
        pending=Proposal(hull, ProposalName.SEA_FRESH.source, None, 10.0, 1.0),
    )
    body = json.dumps(rev.to_dict())
    assert '"estimator": "sea"' in body and '"scores_m": {"published": 2.0, "sea_fresh": 1.0}' in body
    assert '"errors": {"drl": "ValueError: no route"}' in body and '"source": "sea"' in body
    again = tw.TwinRevision.from_dict(json.loads(body))
    assert again.estimator is ModelSource.SEA and again.pending.source is ModelSource.SEA
    assert [type(k) for k in again.candidates.estimation.params] == [ProposalName]
    assert json.dumps(again.to_dict()) == body
    with pytest.raises(ValueError, match="kalman"):
        tw.TwinRevision.from_dict({**json.loads(body), "estimator": "kalman"})


def test_a_prediction_with_weights_that_stop_the_sqp_is_solved_by_the_retry(mpc, fouled):
    """The naive tuning (Q = R = W = I) stops the exact-Hessian SQP without a QP after its first
    solve; the prediction's solves are retried (counted), none fails, and the boat sails on."""
    from twin_core.rl.tunings import tuning

    sim, t, X, _U = fouled
    rev = dataclasses.replace(tw.TwinRevision.initial(sim.nominal), weights=tuning("naive"))
    p = tw.predict(mpc, rev, X[-1], float(t[-1]), sim.route, 30)
    assert p.solves == 30 and p.solver_failures == 0 and p.solver_retries >= 10, p.to_dict()["solver_retries"]
    assert p.to_dict()["solver_retries"] == p.solver_retries
    speed = np.hypot(*np.diff(p.states[:, :2], axis=0).T)
    assert np.all(speed > 1.0)  # m per 1 s step: it does not drift to a stop


# --- vessels that do not report their actuators ------------------------------------------------
@pytest.fixture(scope="module")
def no_inputs():
    """5 minutes at 10 Hz of a 30% fouled hull in the light preset's current and wind, with a
    two-axis log and an anemometer, whose samples carry no tau_u / tau_r."""
    cfg = SimulatedVesselConfig(seed=5, fouling=FoulingSchedule(steps=((0.0, 0.3),)), reports_inputs=False)
    sim = SimulatedVessel(cfg)
    samples = []
    for _ in range(300):
        samples += sim.step()
    t, X, U = samples_to_arrays(samples)
    return sim, TelemetryWindow(t, X, U, sensors=samples_to_sensors(samples))


def _passes(window: TelemetryWindow, every_s: float = 60.0) -> tw.TwinRevision:
    rev = tw.TwinRevision.initial(VesselParams.telemetron())
    for end_s in np.arange(every_s, window.span_s + 1e-9, every_s):
        nxt = tw.update(rev, window.take(np.flatnonzero(window.t_s <= window.t_s[0] + end_s)))
        rev = nxt if nxt is not None else rev
    return rev


def test_without_actuator_data_the_hull_stands_and_the_log_measures_the_current(no_inputs):
    _sim, window = no_inputs
    assert np.all(np.isnan(window.inputs)) and not window.identifiable.any()
    rev = _passes(window)
    assert rev.params == VesselParams.telemetron() and rev.estimator == "nominal"  # never from such samples
    assert rev.last_estimation_t_s is None and rev.prediction_error.position_m is None
    assert rev.knowledge is not None and rev.knowledge.known == {"hull": False, "current": True, "wind": True}
    assert "does not report its actuators" in rev.knowledge.how["hull"]
    assert "holding the heading and speed" in rev.knowledge.inputs
    # the current: SOG/COG minus STW/heading, averaged over the last 60 s
    last = window.t_s >= window.t_s[-1] - 60.0
    psi, st = window.states[last, 2], window.states[last]
    du, dv = st[:, 3] - window.sensor("u_w")[last], st[:, 4] - window.sensor("v_w")[last]
    measured = np.array([np.mean(np.cos(psi) * du - np.sin(psi) * dv), np.mean(np.sin(psi) * du + np.cos(psi) * dv)])
    assert np.hypot(*measured) > 0.1  # (the light preset has a current to measure)
    assert np.linalg.norm(np.asarray(rev.environment.current_ne_mps) - measured) <= 0.05
    assert rev.environment.has_wind  # the true wind from the anemometer
    # the same revision as JSON and back
    assert tw.TwinRevision.from_dict(rev.to_dict()).knowledge == rev.knowledge
    # nothing new: no revision, also when an estimation is forced (there is nothing to estimate from)
    seen = window.take(np.flatnonzero(window.t_s <= rev.t_s))
    assert tw.update(rev, seen, budget=tw.EstimationBudget(force=True)) is None


def test_the_hull_is_identified_only_from_samples_with_inputs_and_a_measured_heading(fouled):
    _sim, t, X, U = fouled
    full = TelemetryWindow(t, X, U)
    assert tw.steps.knowledge_of(full, full, tw.TwinConfig(), routed=True).known["hull"]
    # the first half without inputs: the hull is read from the second half only
    half = U.copy()
    half[: len(t) // 2] = np.nan
    window = TelemetryWindow(t, X, half)
    tail_window = identifiable_tail(window)
    assert tail_window is not None and tail_window.t_s[0] == t[len(t) // 2]
    # the latest sample without inputs: nothing of the hull
    assert identifiable_tail(TelemetryWindow(t, X, np.vstack([U[:-1], [np.nan, np.nan]]))) is None
    # a heading taken from the course over ground: tracked, not identified
    flagged = TelemetryWindow(t, X, U, heading_from_cog=np.ones(len(t), bool))
    rev = tw.update(tw.TwinRevision.initial(VesselParams.telemetron()), flagged, budget=tw.EstimationBudget(force=True))
    assert rev is not None and rev.params == VesselParams.telemetron() and rev.last_estimation_t_s is None
    assert not rev.knowledge.known["hull"] and "course over ground" in rev.knowledge.how["hull"]
    assert not rev.knowledge.known["wind"] and not rev.knowledge.known["current"]
    # the column layout: a 14-column array carries the flag, 1.0 set and NaN not
    rows = np.full((3, 14), np.nan)
    rows[:, 0], rows[:, 1:7] = [0.0, 1.0, 2.0], 0.0
    rows[1, 13] = 1.0
    assert TelemetryWindow.from_samples(rows).heading_from_cog.tolist() == [False, True, False]
    assert TelemetryWindow.from_samples(rows[:, :13]).heading_from_cog is None
