"""The stream router in process: refusals as close codes (4000 + the HTTP status), the stored
revisions on ``{"since": n}``, and a new revision and its prediction as they are published (also
from telemetry with the optional sensor fields)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import anyio
import pytest
from starlette.testclient import WebSocketTestSession
from starlette.websockets import WebSocketDisconnect

from tests.service.conftest import ADMIN, STORES, Api, samples
from tests.support import wait_until

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)


def receive(ws: WebSocketTestSession, timeout_s: float = 30.0) -> Any:
    """The next message (JSON), or a failure after ``timeout_s``: the test client's own receive
    waits forever, so this reads its session's stream itself (a private attribute of Starlette's
    WebSocketTestSession)."""

    async def next_message() -> Any:
        with anyio.fail_after(timeout_s):
            return await ws._send_rx.receive()

    message = ws.portal.call(next_message)
    ws._raise_on_close(message)
    return json.loads(message["text"])


def close_code(api: Api, path: str, headers: dict[str, str] | None = None) -> tuple[int, str]:
    with api.client.websocket_connect(path, headers=headers or {}) as ws, pytest.raises(WebSocketDisconnect) as exc:
        receive(ws)
    return exc.value.code, exc.value.reason


def test_refusals_are_close_codes(make_api):
    api = make_api(auth_failures_per_s=0.001, auth_failures_burst=1)
    gw = api.register("a")
    assert close_code(api, "/v1/vessels/a/stream?token=bad") == (4401, "authorization: missing or invalid bearer token")
    assert close_code(api, "/v1/vessels/a/stream?token=bad")[0] == 4429  # past the failed-token limit
    assert close_code(api, f"/v1/vessels/b/stream?token={gw}") == (
        4403,
        "authorization: this token is not for vessel 'b'",
    )
    assert close_code(api, f"/v1/vessels/b/stream?token={ADMIN}") == (4404, "vessel_id: vessel 'b' is not registered")
    code, reason = close_code(api, f"/v1/vessels/-b/stream?token={ADMIN}")
    assert code == 4422 and reason.startswith("vessel_id: ")


def test_since_replays_the_stored_revisions(api: Api):
    api.register("s")
    with api.client.websocket_connect("/v1/vessels/s/stream", headers=api.auth()) as ws:
        ws.send_text('{"since": 0}')
        msg = receive(ws)
        assert msg["type"] == "twin" and msg["revision"] == 1 and msg["t_s"] is None
        assert msg["params"]["m11"] == 3980.0 and msg["disturbance_estimate"] == [0.0, 0.0, 0.0]
        assert set(msg) == {
            "type",
            "revision",
            "updated_at",
            "t_s",
            "position",
            "last_estimation_t_s",
            "params",
            "estimator",
            "uncertainty",
            "disturbance_estimate",
            "prediction_error",
            "drift_detected",
            "estimator_errors",
            "environment",
            "knowledge",
        }
        for bad in ("nope", '{"since": -1}', '{"since": "1"}', "[1]"):
            ws.send_text(bad)
            assert receive(ws) == {"type": "error", "message": 'send {"since": <revision number>}'}, bad
        ws.send_text('{"since": 1}')  # nothing after 1: no message; the next is the error of this one
        ws.send_text("x")
        assert receive(ws)["type"] == "error"


def test_a_new_revision_and_its_prediction_are_pushed(make_api: Callable[..., Api]):
    api = make_api(update_interval_s=60.0)  # 30 s posted at once within one interval: one pass, no backlog
    gw = api.register("live", origin={"lat": 0.0, "lon": 0.0})
    with api.client.websocket_connect(f"/v1/vessels/live/stream?token={gw}") as ws:
        wait_until(lambda: api.services.hub.clients() == 1, 10, "the client subscribed")
        api.telemetry("live", samples(300), token=gw)
        twin = receive(ws, 60)
        assert twin["type"] == "twin" and twin["revision"] == 2 and twin["t_s"] == pytest.approx(29.9)
        assert twin["position"]["x"] == pytest.approx(149.5) and twin["position"]["lat"] > 0.0
        prediction = receive(ws, 60)
        assert prediction["type"] == "prediction" and prediction["revision"] == 2
        assert len(prediction["t"]) == 11 and prediction["t"][0] == pytest.approx(29.9)  # 10 steps of 1 s
        assert prediction["states"][0][:2] == pytest.approx([149.5, 0.0])
        assert len(prediction["geodetic"]) == 11
    wait_until(lambda: api.services.hub.clients() == 0, 10, "the client unsubscribed")


def test_telemetry_with_sensor_fields_makes_revisions_as_before(make_api: Callable[..., Api]):
    """The pass reads the (n, 13) window (a two-axis log, and the anemometer on every other
    sample: NaN between) and publishes; the stream's ``position`` is the last sample's t, x, y, psi
    (the stream carries no samples, so no sensor fields)."""
    api = make_api(update_interval_s=60.0)  # 30 s posted at once within one interval: one pass, no backlog
    gw = api.register("sensors")
    batch = samples(300)
    for k, s in enumerate(batch):
        s.update(u_w=4.8, v_w=-0.1)
        if k % 2 == 0:
            s.update(wind_speed_mps=5.0, wind_angle_rad=0.0)  # the apparent wind of 5 m/s ahead in calm air
    with api.client.websocket_connect(f"/v1/vessels/sensors/stream?token={gw}") as ws:
        wait_until(lambda: api.services.hub.clients() == 1, 10, "the client subscribed")
        assert api.telemetry("sensors", batch, token=gw).status_code == 202
        twin = receive(ws, 60)
        assert twin["type"] == "twin" and twin["revision"] == 2 and twin["t_s"] == pytest.approx(29.9)
        assert twin["position"] == {"t": pytest.approx(29.9), "x": pytest.approx(149.5), "y": 0.0, "psi": 0.0}
        assert receive(ws, 60)["type"] == "prediction"
