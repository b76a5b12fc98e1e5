"""service.compute.passes on the jobs of service.compute.jobs, in this process (as a worker process runs them,
without the policies): a pass's result, its trail and position, a prediction, and that jobs and
results survive pickling (they cross the process boundary)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from service.compute import passes
from service.compute.jobs import PassJob, PassResult, PredictionJob
from twin_core.colav import TargetShip
from twin_core.geodesy import Origin
from twin_core.twin import TwinConfig, TwinRevision
from twin_core.vessel import VesselParams

M_PER_DEG_LAT = 110_574.3


def window(n: int = 300) -> np.ndarray:
    """``n`` samples at 10 Hz: 5 m/s north along x = 5 t, heading 0, 3 kN of surge force."""
    t = 0.1 * np.arange(n)
    return np.column_stack([t, 5.0 * t, 0 * t, 0 * t, 5.0 + 0 * t, 0 * t, 0 * t, 3000.0 + 0 * t, 0 * t])


def job(**over) -> PassJob:
    fields = {
        "vessel_id": "c",
        "previous": TwinRevision.initial(VesselParams.telemetron()),
        "samples": window(),
        "route": None,
        "registered": VesselParams.telemetron(),
        "config": TwinConfig(window_s=300.0, estimation_interval_s=60.0),
        "origin": Origin(0.0, 0.0),
        "targets": (TargetShip((400.0, 0.0), (0.0, 0.0), 10.0, "257"),),
    }
    return PassJob(**{**fields, **over})


def test_a_pass_makes_the_next_revision_with_its_position_trail_and_prediction():
    result = passes.twin_pass(job())
    assert isinstance(result, PassResult) and result.revision is not None
    assert result.revision.t_s == pytest.approx(29.9) and not result.estimated  # 30 s: no estimation (60 s)
    position = result.position
    assert position is not None and position["origin"] == {"lat": 0.0, "lon": 0.0}
    assert (position["t"], position["x"], position["y"], position["psi"]) == pytest.approx((29.9, 149.5, 0.0, 0.0))
    assert position["lat"] == pytest.approx(149.5 / M_PER_DEG_LAT, rel=1e-4)
    # the path since the previous revision (none: all of it) at about 1 Hz: every 10th sample
    assert len(result.trail) == 30 and result.trail[1] == pytest.approx([1.0, 5.0, 0.0])
    assert result.prediction is not None and result.prediction_error is None
    assert result.prediction.states.shape == (11, 6) and result.prediction.states[0, 0] == pytest.approx(149.5)
    assert result.solves == result.prediction.solves >= 1 and result.targets == job().targets
    body = result.body()
    assert body == {**result.revision.to_dict(), "position": position}


def test_a_pass_over_samples_without_inputs_tracks_and_says_what_it_cannot_know():
    samples = window(900)  # 90 s
    samples[:, 7:9] = np.nan  # a vessel that does not report its actuators: absent as stored
    result = passes.twin_pass(job(samples=samples, force_estimation=True))
    rev = result.revision
    assert rev is not None and rev.t_s == pytest.approx(89.9) and not result.estimated
    assert rev.params == VesselParams.telemetron() and rev.last_estimation_t_s is None
    assert rev.to_dict()["knowledge"]["hull"]["known"] is False
    assert rev.to_dict()["knowledge"]["prediction_inputs"].startswith("the NMPC on the twin's model holding")
    # the prediction still comes: from the NMPC, holding the heading and speed
    assert result.prediction is not None and result.prediction.states[0, 0] == pytest.approx(449.5)
    assert result.prediction.to_dict()["input_model"].startswith("the NMPC on the twin's model holding")


def test_nothing_new_is_no_revision():
    first = passes.twin_pass(job())
    again = passes.twin_pass(job(previous=first.revision))
    assert again.revision is None and again.position is None and again.trail == []
    with pytest.raises(ValueError):
        again.body()


def test_a_prediction_job():
    twin = TwinRevision.initial(VesselParams.telemetron())
    prediction = passes.prediction(PredictionJob("c", twin, (0.0, 0.0, 0.0, 5.0, 0.0, 0.0), 10.0, None, 4))
    assert prediction.t_s.tolist() == pytest.approx([10.0, 11.0, 12.0, 13.0, 14.0])
    assert prediction.states.shape == (5, 6) and prediction.inputs.shape == (4, 2)


def test_jobs_and_results_pickle():
    original = job()
    copy = pickle.loads(pickle.dumps(original))
    assert copy.vessel_id == "c" and copy.origin == original.origin and copy.targets == original.targets
    assert copy.previous.to_dict() == original.previous.to_dict() and np.array_equal(copy.samples, original.samples)
    result = passes.twin_pass(original)
    back = pickle.loads(pickle.dumps(result))
    assert back.body() == result.body() and back.trail == result.trail
    assert back.prediction is not None and np.array_equal(back.prediction.states, result.prediction.states)
