"""POST /v1/vessels/{id}/simulate against a real uvicorn on loopback: a what-if from the latest
sample, through a read-only token, equal to twin_core.whatif.simulate with the revision's model
and environment as the service serves them (JSON both ways), with lat/lon per state."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from tests.e2e.helpers import head, history, register
from twin_core.environment import Environment
from twin_core.vessel import VesselParams
from twin_core.whatif import simulate

pytestmark = pytest.mark.slow


def test_a_what_if_from_the_latest_sample(service_factory):
    svc = service_factory()
    gw = register(svc, "wi", origin={"lat": 63.44, "lon": 10.38})
    batch = [
        {"t": 0.1 * k, "x": 0.5 * k, "y": 0.0, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
        for k in range(50)
    ]
    r = httpx.post(f"{svc.url}/v1/vessels/wi/telemetry", json={"samples": batch}, headers=head(gw), timeout=30.0)
    assert r.status_code == 202, r.text
    reader = httpx.post(f"{svc.url}/v1/tokens", json={"vessel_id": "wi"}, headers=head(svc.admin_token)).json()
    inputs = [[3625.0, 0.0], [6000.0, 500.0], [6000.0, -500.0]]
    body = {"inputs": inputs, "dt": 2.0, "wind": {"speed_mps": 6.0, "from_rad": 1.0}}
    r = httpx.post(f"{svc.url}/v1/vessels/wi/simulate", json=body, headers=head(reader["token"]), timeout=30.0)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["sample_t"] == pytest.approx(4.9) and out["t"] == [0.0, 2.0, 4.0, 6.0]
    assert out["states"][0] == pytest.approx([24.5, 0.0, 0.0, 5.0, 0.0, 0.0])
    assert out["environment"]["wind"] == {"speed_mps": 6.0, "from_rad": 1.0}
    assert len(out["geodetic"]) == 4 and out["geodetic"][0][0] == pytest.approx(63.44 + 24.5 / 111_400.0, abs=1e-5)
    revision = next(h for h in history(svc, "wi") if h["revision"] == out["revision"])
    want = simulate(
        VesselParams.from_grouped(revision["params"]),
        Environment.from_dict(out["environment"]),
        np.array(out["states"][0]),
        np.array(inputs),
        2.0,
    )
    assert out["states"] == want.states.tolist()  # to the last digit, through JSON both ways
    refused = httpx.post(
        f"{svc.url}/v1/vessels/wi/simulate", json={**body, "dt": 9.0}, headers=head(reader["token"]), timeout=30.0
    )
    assert refused.status_code == 422 and refused.json()["field"] == "dt"
