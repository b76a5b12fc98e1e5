"""service.store.repositories.Store on a real SQLite file: vessels, telemetry (idempotent, paged,
the pass window, the optional sensor fields, a store of the previous version), revisions, targets
(the newest report of each, stale counting), tokens, the origin move; every row comes back as a
typed record of service.store.records."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy.exc import IntegrityError

from service.store.errors import UnknownVessel
from service.store.records import (
    IngestBatch,
    IngestResult,
    ReadTokenRecord,
    RevisionRecord,
    StoredSample,
    TargetReport,
    VesselRecord,
)
from service.store.repositories import Store
from twin_core.geodesy import Origin
from twin_core.telemetry import SAMPLE_COLUMNS, TelemetryWindow
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

PARAMS = VesselParams.telemetron().to_dict()


def register(repo: Store, vessel_id: str, origin: Origin | None = None) -> VesselRecord:
    initial = TwinRevision.initial(VesselParams.telemetron())
    return repo.vessels.create(vessel_id, None, "telemetron", PARAMS, f"hash-{vessel_id}", initial, origin)


def rows(*ts: float) -> list[tuple[float, ...]]:
    """Samples at ``ts``: x = 2 t, y = -t, the rest fixed."""
    return [(t, 2.0 * t, -t, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0) for t in ts]


def target(target_id: str, t: float, x: float = 0.0) -> TargetReport:
    return TargetReport(target_id, t, x, 0.0, 1.0, 0.0, 10.0, None)


def test_vessels_create_get_list_delete(repo: Store):
    v = register(repo, "b", Origin(63.4, 10.4))
    assert v == VesselRecord("b", None, "telemetron", PARAMS, None, v.created_at, Origin(63.4, 10.4))
    assert repo.vessels.get("b") == v  # the same record from the store
    register(repo, "a")
    assert [r.vessel_id for r in repo.vessels.list()] == ["a", "b"]
    assert repo.vessels.get("c") is None
    with pytest.raises(IntegrityError):
        register(repo, "a")
    repo.telemetry.insert_many([IngestBatch("a", rows(1.0))])
    repo.targets.upsert("a", [target("t", 1.0)])
    repo.tokens.create_reader("0" * 32, "rh", "a", None)
    assert repo.vessels.delete("a") is True
    assert repo.vessels.get("a") is None and repo.telemetry.stats("a") == (0, None)
    assert repo.targets.list("a") == [] and repo.tokens.list_readers() == [] and repo.revisions.latest("a") is None
    assert repo.vessels.delete("a") is False


def test_telemetry_is_idempotent_and_counts_duplicates(repo: Store):
    register(repo, "v")
    register(repo, "w")
    assert repo.telemetry.insert_many([IngestBatch("v", rows(1.0, 2.0, 3.0))]) == [IngestResult(3, 0, 3.0)]
    out = repo.telemetry.insert_many(
        [IngestBatch("v", rows(2.0, 3.0, 4.0)), IngestBatch("w", rows(2.0)), IngestBatch("gone", rows(1.0))]
    )
    assert out[:2] == [IngestResult(1, 2, 4.0), IngestResult(1, 0, 2.0)]
    assert isinstance(out[2], UnknownVessel)  # fails alone: the other batches of the transaction are stored
    assert repo.telemetry.stats("v") == (4, 4.0) and repo.telemetry.stats("w") == (1, 2.0)
    # a duplicate keeps what was stored first
    repo.telemetry.insert_many([IngestBatch("v", [(1.0, 99.0, 99.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)])])
    assert repo.telemetry.page("v", None, 1.0, 10)[0].x == 2.0


def test_telemetry_pages_and_the_latest_sample(repo: Store):
    register(repo, "v")
    assert repo.telemetry.latest("v") is None
    repo.telemetry.insert_many([IngestBatch("v", rows(*[0.5 * k for k in range(10)]))])  # t = 0 .. 4.5
    page = repo.telemetry.page("v", None, None, 3)
    assert [s.t for s in page] == [0.0, 0.5, 1.0]
    assert page[1] == StoredSample(0.5, 1.0, -0.5, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0)
    assert [s.t for s in repo.telemetry.page("v", 1.0, 2.5, 100)] == [1.5, 2.0, 2.5]  # since < t <= until
    assert [s.t for s in repo.telemetry.page("v", 4.0, None, 100)] == [4.5]
    latest = repo.telemetry.latest("v")
    assert latest is not None and latest.t == 4.5 and latest.state == [9.0, -4.5, 0.1, 5.0, 0.0, 0.0]
    assert latest.to_dict() == {
        "t": 4.5,
        "x": 9.0,
        "y": -4.5,
        "psi": 0.1,
        "u": 5.0,
        "v": 0.0,
        "r": 0.0,
        "tau_u": 3000.0,
        "tau_r": 0.0,
        "u_w": None,
        "v_w": None,
        "wind_speed_mps": None,
        "wind_angle_rad": None,
        "heading_from_cog": False,
    }


def test_the_pass_window_is_an_array_of_the_samples_from_since(repo: Store):
    register(repo, "v")
    repo.telemetry.insert_many([IngestBatch("v", rows(3.0, 1.0, 2.0, 4.0))])  # stored by t whatever the order in
    window = repo.telemetry.window("v", since=2.0)
    assert window.shape == (3, 14) and window.dtype == np.float64
    assert window[:, 0].tolist() == [2.0, 3.0, 4.0] and window[:, 1].tolist() == [4.0, 6.0, 8.0]
    assert np.isnan(window[:, 9:]).all()  # no sensor fields, no flag: NaN
    assert repo.telemetry.window("v", since=10.0).shape == (0, 14)
    # until: t <= until (both bounds inclusive)
    assert repo.telemetry.window("v", since=2.0, until=3.0)[:, 0].tolist() == [2.0, 3.0]
    assert repo.telemetry.window("v", since=1.0, until=0.5).shape == (0, 14)


#: the sensor fields of three samples: a two-axis log and an anemometer, a single-axis log, none
SENSORS = [(4.8, -0.2, 7.5, -1.0), (4.9, None, None, None), (None, None, None, None)]


def test_sensor_fields_are_stored_paged_and_in_the_window_as_nan_where_absent(repo: Store):
    register(repo, "v")
    with_sensors = [(*r, *s) for r, s in zip(rows(1.0, 2.0, 3.0), SENSORS, strict=True)]
    assert repo.telemetry.insert_many([IngestBatch("v", with_sensors)]) == [IngestResult(3, 0, 3.0)]
    page = repo.telemetry.page("v", None, None, 10)
    assert page[0] == StoredSample(1.0, 2.0, -1.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0, 4.8, -0.2, 7.5, -1.0)
    assert (page[1].u_w, page[1].v_w, page[1].wind_speed_mps, page[1].wind_angle_rad) == (4.9, None, None, None)
    assert page[2] == StoredSample(3.0, 6.0, -3.0, 0.1, 5.0, 0.0, 0.0, 3000.0, 0.0)
    assert list(page[0].to_dict()) == list(SAMPLE_COLUMNS)
    assert page[0].to_dict()["wind_angle_rad"] == -1.0 and page[1].to_dict()["v_w"] is None
    latest = repo.telemetry.latest("v")
    assert latest is not None and latest.u_w is None
    window = repo.telemetry.window("v", since=0.0)
    assert window.shape == (3, 14)
    assert window[0, 9:13].tolist() == [4.8, -0.2, 7.5, -1.0]
    assert window[1, 9] == 4.9 and np.isnan(window[1, 10:]).all() and np.isnan(window[2, 9:]).all()
    tw = TelemetryWindow.from_samples(window)  # what the worker's pass builds of it
    assert tw.sensors is not None and tw.sensor("u_w")[:2].tolist() == [4.8, 4.9] and not tw.has_log
    # a duplicate t keeps what was stored first, sensors included
    assert repo.telemetry.insert_many([IngestBatch("v", [(*rows(1.0)[0], 1.0, 1.0, 1.0, 1.0)])]) == [
        IngestResult(0, 1, 1.0)
    ]
    assert repo.telemetry.page("v", None, 1.0, 10)[0].u_w == 4.8


def test_revisions_are_numbered_per_vessel(repo: Store):
    register(repo, "v")
    first = repo.revisions.latest("v")
    assert isinstance(first, RevisionRecord) and first.revision == 1 and first.t_s is None
    assert first.twin.estimator == "nominal" and first.twin.disturbance_estimate.tolist() == [0.0, 0.0, 0.0]
    assert first.twin.params == VesselParams.telemetron() and first.position is None
    twin = TwinRevision.initial(VesselParams.telemetron())
    position = {"t": 9.5, "x": 1.0, "y": 2.0, "psi": 0.0, "origin": None}
    body = {**twin.to_dict(), "t_s": 9.5, "position": position}
    number, updated_at = repo.revisions.add("v", body, 9.5)
    assert number == 2 and updated_at >= first.updated_at
    assert repo.revisions.add("v", body, 19.5)[0] == 3
    assert repo.revisions.add("gone", body, 1.0) is None
    latest = repo.revisions.latest("v")
    assert latest is not None and (latest.revision, latest.t_s, latest.position) == (3, 19.5, position)
    assert latest.twin.t_s == 9.5  # the body's own t_s, as stored
    assert repo.revisions.latest_number("v") == 3 and repo.revisions.latest_number("gone") is None
    assert [r.revision for r in repo.revisions.history("v", None, 10)] == [1, 2, 3]
    assert [r.revision for r in repo.revisions.history("v", 1, 1)] == [2]
    assert repo.revisions.history("v", 3, 10) == []


def test_targets_keep_the_newest_report_of_each(repo: Store):
    register(repo, "v")
    assert repo.targets.upsert("v", [target("a", 5.0), target("b", 5.0)]) == (2, 0)
    # a older (stale); b newer twice in the request (the first superseded: stale); c new
    accepted_stale = repo.targets.upsert(
        "v", [target("a", 4.0, x=9.0), target("b", 6.0), target("b", 7.0, x=7.0), target("c", 1.0)]
    )
    assert accepted_stale == (2, 2)
    assert repo.targets.list("v") == [target("a", 5.0), target("b", 7.0, x=7.0), target("c", 1.0)]
    assert repo.targets.upsert("v", [target("a", 5.0)]) == (0, 1)  # the same t: stale
    assert repo.targets.delete_before("v", 5.0) == 1  # c (t = 1) goes; a (t = 5) stays
    assert [t.target_id for t in repo.targets.list("v")] == ["a", "b"]
    with pytest.raises(IntegrityError):
        repo.targets.upsert("gone", [target("a", 1.0)])


def test_tokens(repo: Store):
    register(repo, "v")
    assert repo.tokens.owner("hash-v") == ("gateway", "v")
    assert repo.tokens.owner("nope") is None
    assert repo.tokens.set_gateway("v", "hash-new") is True and repo.tokens.set_gateway("gone", "h") is False
    assert repo.tokens.owner("hash-v") is None and repo.tokens.owner("hash-new") == ("gateway", "v")
    one = repo.tokens.create_reader("1" * 32, "rh1", "v", "one")
    fleet = repo.tokens.create_reader("2" * 32, "rh2", None, None)
    assert one == ReadTokenRecord("1" * 32, "rh1", "v", "one", one.created_at)
    assert repo.tokens.list_readers() == [one, fleet]
    assert repo.tokens.owner("rh1") == ("reader", "v") and repo.tokens.owner("rh2") == ("reader", None)
    assert one.to_out() == {"token_id": "1" * 32, "vessel_id": "v", "label": "one", "created_at": one.created_at}
    assert repo.tokens.delete_reader("1" * 32) == "rh1" and repo.tokens.delete_reader("1" * 32) is None
    assert repo.tokens.owner("rh1") is None


def test_an_origin_move_re_expresses_what_is_stored(repo: Store):
    register(repo, "v")
    repo.telemetry.insert_many([IngestBatch("v", rows(1.0, 2.0))])  # (x, y) = (2, -1), (4, -2)
    repo.targets.upsert("v", [target("a", 1.0, x=10.0)])
    repo.vessels.set_route("v", {"waypoints": [[0.0, 0.0], [100.0, 0.0]], "speeds": [2.0]})

    def shift(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x - 100.0, y + 5.0

    assert repo.vessels.set_origin("v", Origin(1.0, 2.0), None) is True  # a first origin: nothing moves
    assert [(s.x, s.y) for s in repo.telemetry.page("v", None, None, 10)] == [(2.0, -1.0), (4.0, -2.0)]
    assert repo.vessels.set_origin("v", Origin(1.5, 2.0), shift) is True
    assert [(s.x, s.y) for s in repo.telemetry.page("v", None, None, 10)] == [(-98.0, 4.0), (-96.0, 3.0)]
    assert [(t.x, t.y) for t in repo.targets.list("v")] == [(-90.0, 5.0)]
    v = repo.vessels.get("v")
    assert v is not None and v.origin == Origin(1.5, 2.0) and v.origin_dict == {"lat": 1.5, "lon": 2.0}
    assert v.route == {"waypoints": [[-100.0, 5.0], [0.0, 5.0]], "speeds": [2.0]}
    assert repo.vessels.set_origin("gone", Origin(0.0, 0.0), shift) is False
