"""clients.service_client: the HTTP the clients send and how they read the answers, against a real HTTP
server on loopback (tests/clients/http_stub.py): batching, retries, refusals, tokens, pages."""

from __future__ import annotations

import asyncio
import socket
from types import SimpleNamespace

import httpx
import pytest

from clients import service_client
from clients.constants import MAX_TELEMETRY_PAGE
from clients.service_client import AsyncServiceClient, RetryPolicy, ServiceClient, ServiceError, batches
from tests.clients.http_stub import Reply, Request, StubServer

FAST = RetryPolicy(attempts=5, backoff_s=0.001, max_backoff_s=0.01)


def samples(n: int) -> list[dict[str, float]]:
    return [{"t": float(k), "x": 0.0, "y": 0.0, "psi": 0.0, "u": 1.0, "v": 0.0, "r": 0.0} for k in range(n)]


def ack_all_but_one(request: Request) -> Reply:
    """Telemetry: the first sample of each batch already stored, the rest new."""
    batch = request.body["samples"]
    return Reply(202, {"accepted": len(batch) - 1, "duplicates": 1, "last_t": batch[-1]["t"]})


def scripted(*replies: Reply) -> tuple[list[Reply], object]:
    """An ``answer`` that gives ``replies`` in turn (the last one from then on)."""
    queue = list(replies)

    def answer(_request: Request) -> Reply:
        return queue.pop(0) if len(queue) > 1 else queue[0]

    return queue, answer


# --- batching -------------------------------------------------------------------------------------
def test_post_telemetry_splits_into_batches_and_sums_the_acknowledgements():
    with StubServer(ack_all_but_one) as server, ServiceClient(server.url, "tok-1", batch_size=1000) as client:
        total = client.post_telemetry("v-1", samples(2500))
        assert total == {"accepted": 2497, "duplicates": 3, "last_t": 2499.0}
        assert server.paths() == ["POST /v1/vessels/v-1/telemetry"] * 3
        assert [len(r.body["samples"]) for r in server.requests] == [1000, 1000, 500]
        assert [r.body["samples"][0]["t"] for r in server.requests] == [0.0, 1000.0, 2000.0]
        first = server.requests[0]
        assert first.headers["authorization"] == "Bearer tok-1"
        assert first.headers["content-type"] == "application/json"
        assert first.body["samples"][3] == samples(4)[3]  # sent as given
        assert client.post_telemetry("v-1", []) == {"accepted": 0, "duplicates": 0, "last_t": None}
        assert len(server.requests) == 3  # no samples, no request


def test_batches_and_batch_size_limits():
    assert [len(b) for b in batches(samples(7), 3)] == [3, 3, 1]
    assert list(batches([], 3)) == []
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        ServiceClient("http://127.0.0.1:9", batch_size=0)


def test_async_client_batches_and_retries_like_the_sync_one():
    _queue, answer = scripted(Reply(503, {"message": "store: busy"}), Reply(202, None))

    def service(request: Request) -> Reply:
        reply = answer(request)
        return reply if reply.status != 202 else ack_all_but_one(request)

    async def post(url: str) -> dict:
        async with AsyncServiceClient(url, "tok-2", batch_size=40, retry=FAST) as client:
            return await client.post_telemetry("v-2", samples(100))

    with StubServer(service) as server:
        total = asyncio.run(post(server.url))
    assert total == {"accepted": 97, "duplicates": 3, "last_t": 99.0}
    # the first request was refused with a 503 and sent again
    assert [len(r.body["samples"]) for r in server.requests] == [40, 40, 40, 20]
    assert server.requests[0].body == server.requests[1].body
    assert all(r.headers["authorization"] == "Bearer tok-2" for r in server.requests)


# --- refusals -------------------------------------------------------------------------------------
def test_a_refusal_is_a_service_error_naming_status_message_and_field_and_is_not_retried():
    body = {"detail": [], "message": "samples[3].t: t must increase strictly", "field": "samples[3].t"}
    with StubServer(lambda _r: Reply(422, body)) as server, ServiceClient(server.url, retry=FAST) as client:
        with pytest.raises(ServiceError) as err:
            client.post_telemetry("v-1", samples(5))
        assert len(server.requests) == 1
    e = err.value
    assert (e.status, e.message, e.field, e.body) == (
        422,
        "samples[3].t: t must increase strictly",
        "samples[3].t",
        body,
    )
    assert str(e) == "422: samples[3].t: t must increase strictly"


def test_refusals_without_a_message_or_json():
    not_found = StubServer(lambda _r: Reply(404, {"detail": "Not Found"}))
    with not_found as server, ServiceClient(server.url) as client, pytest.raises(ServiceError) as err:
        client.get_vessel("nobody")
    assert (err.value.status, err.value.message, err.value.field) == (404, "Not Found", None)
    one_try = RetryPolicy(attempts=1)
    with StubServer(lambda _r: Reply(500, "boom")) as server, ServiceClient(server.url, retry=one_try) as client:
        with pytest.raises(ServiceError) as err:
            client.healthz()
        assert len(server.requests) == 1
    assert (err.value.status, err.value.message, err.value.body) == (500, "boom", None)


# --- retries --------------------------------------------------------------------------------------
def test_5xx_and_429_are_retried_until_an_answer():
    _q, answer = scripted(Reply(503), Reply(502), Reply(429), Reply(500), Reply(200, {"status": "ok"}))
    with StubServer(answer) as server, ServiceClient(server.url, retry=FAST) as client:
        assert client.healthz() == {"status": "ok"}
        assert len(server.requests) == 5


def test_retries_run_out_with_the_last_answer():
    policy = RetryPolicy(attempts=3, backoff_s=0.001)
    with StubServer(lambda _r: Reply(503, {"message": "store: locked"})) as server:
        with ServiceClient(server.url, retry=policy) as client, pytest.raises(ServiceError, match="503: store: locked"):
            client.get_vessel("v-1")
        assert len(server.requests) == 3


def test_retry_after_is_the_wait_before_the_next_try_capped_at_max_backoff(monkeypatch):
    """After a 429 the client sleeps what its Retry-After says (with no backoff of its own it would
    not wait at all), at most ``max_backoff_s``, then tries again: the sleeps it asks for are
    recorded (not timed) and the stub server sees the second try."""
    slept: list[float] = []
    monkeypatch.setattr(service_client, "time", SimpleNamespace(sleep=slept.append))
    _q, answer = scripted(Reply(429, headers={"Retry-After": "0.3"}), Reply(200, {"status": "ok"}))
    no_backoff = RetryPolicy(attempts=2, backoff_s=0.0, max_backoff_s=5.0)
    with StubServer(answer) as server, ServiceClient(server.url, retry=no_backoff) as client:
        assert client.healthz() == {"status": "ok"}
        assert server.paths() == ["GET /healthz"] * 2
    assert slept == [0.3]
    _q, answer = scripted(Reply(429, headers={"Retry-After": "30"}), Reply(200, {"status": "ok"}))
    capped = RetryPolicy(attempts=2, backoff_s=0.0, max_backoff_s=0.05)
    with StubServer(answer) as server, ServiceClient(server.url, retry=capped) as client:
        assert client.healthz() == {"status": "ok"}
        assert server.paths() == ["GET /healthz"] * 2
    assert slept == [0.3, 0.05]


def test_dropped_connections_are_retried_and_an_absent_service_raises():
    _q, answer = scripted(Reply(drop=True), Reply(drop=True), Reply(200, {"status": "ok"}))
    with StubServer(answer) as server, ServiceClient(server.url, retry=FAST) as client:
        assert client.healthz() == {"status": "ok"}
        assert len(server.requests) == 3
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once the socket is closed
    absent = ServiceClient(f"http://127.0.0.1:{port}", retry=RetryPolicy(attempts=3, backoff_s=0.001))
    with absent as client, pytest.raises(httpx.ConnectError):
        client.healthz()


def test_retry_policy_delays():
    policy = RetryPolicy(attempts=5, backoff_s=0.2, max_backoff_s=1.0)
    for attempt, base in ((0, 0.2), (1, 0.4), (2, 0.8), (3, 1.0), (9, 1.0)):
        delays = [policy.delay(attempt, None) for _ in range(200)]
        assert all(0.5 * base <= d < 1.5 * base for d in delays)
        assert max(delays) - min(delays) > 0.2 * base  # jittered
    answer = httpx.Response(429, headers={"Retry-After": "0.7"})
    assert policy.delay(0, answer) == 0.7
    assert policy.delay(0, httpx.Response(429, headers={"Retry-After": "120"})) == 1.0
    assert 0.1 <= policy.delay(0, httpx.Response(429, headers={"Retry-After": "soon"})) < 0.3
    assert policy.should_retry(0, None) and policy.should_retry(3, httpx.Response(503))
    assert not policy.should_retry(4, httpx.Response(503)) and not policy.should_retry(4, None)
    assert not policy.should_retry(0, httpx.Response(404)) and not policy.should_retry(0, httpx.Response(200))
    with pytest.raises(ValueError, match="attempts must be >= 1"):
        RetryPolicy(attempts=0)


# --- endpoints ------------------------------------------------------------------------------------
def test_requests_of_the_endpoints():
    def service(request: Request) -> Reply:
        if request.path.endswith("/twin"):
            if request.headers.get("if-none-match") == '"7"':
                return Reply(304)
            return Reply(200, {"revision": 8})
        if request.method == "DELETE":
            return Reply(204)
        if request.path.endswith("/targets"):
            return Reply(202, {"accepted": 1, "stale": 0, "active": 1})
        if request.path == "/metrics":
            return Reply(200, "asv_twin_up 1\n")
        if request.path == "/v1/vessels" and request.method == "POST":
            return Reply(201, {"vessel_id": request.body["vessel_id"], "gateway_token": "gw"})
        return Reply(200, {"ok": True})

    with StubServer(service) as server, ServiceClient(server.url, "admin") as client:
        assert client.register("v-9", name="nine", origin=(63, 10)) == {"vessel_id": "v-9", "gateway_token": "gw"}
        assert server.requests[-1].body == {
            "vessel_id": "v-9",
            "model": "telemetron",
            "name": "nine",
            "origin": {"lat": 63.0, "lon": 10.0},
        }
        client.put_route("v-9", [(0, 0), (100, 50)], [3])
        assert server.requests[-1].method == "PUT" and server.requests[-1].body == {
            "waypoints": [[0.0, 0.0], [100.0, 50.0]],
            "speeds": [3.0],
        }
        client.set_origin("v-9", 63, 10.5)
        assert server.paths()[-1] == "PUT /v1/vessels/v-9/origin" and server.requests[-1].body == {
            "lat": 63.0,
            "lon": 10.5,
        }
        assert client.get_twin("v-9", etag="7") is None
        assert server.requests[-1].headers["if-none-match"] == '"7"'
        assert client.get_twin("v-9") == {"revision": 8} and "if-none-match" not in server.requests[-1].headers
        assert client.delete_vessel("v-9") is None
        assert client.metrics() == "asv_twin_up 1\n"
        client.get_telemetry("v-9", since=5.0)
        assert server.requests[-1].query == {"since": "5.0", "limit": "1000"}
        client.get_prediction("v-9", horizon=30)
        assert server.requests[-1].query == {"horizon": "30"}
        assert client.post_targets("v-9", ({"target_id": "1"},)) == {"accepted": 1, "stale": 0, "active": 1}
        assert server.requests[-1].body == {"targets": [{"target_id": "1"}]}
        with pytest.raises(ServiceError, match="200"):  # a 200 where the endpoint answers 202 is not success
            client.post_telemetry("v-9", samples(1))


def test_all_telemetry_follows_the_pages():
    def pages(request: Request) -> Reply:
        since = float(request.query.get("since", "-1"))
        items = [{"t": t} for t in (0.0, 1.0, 2.0, 3.0, 4.0) if t > since][:2]
        return Reply(200, {"items": items, "next_since": items[-1]["t"] if len(items) == 2 else None})

    with StubServer(pages) as server, ServiceClient(server.url) as client:
        assert [s["t"] for s in client.all_telemetry("v-1")] == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert [r.query.get("since") for r in server.requests] == [None, "1.0", "3.0"]
        assert {r.query["limit"] for r in server.requests} == {str(MAX_TELEMETRY_PAGE)}


def test_with_token_keeps_the_settings_and_sends_the_new_token():
    policy = RetryPolicy(attempts=2, backoff_s=0.001)
    with StubServer(lambda _r: Reply(200, {"status": "ok"})) as server:
        with ServiceClient(server.url, "admin", timeout_s=7.0, retry=policy, batch_size=5) as admin:
            with admin.with_token("vessel-token") as vessel:
                assert (vessel.retry, vessel.batch_size, vessel.timeout_s) == (policy, 5, 7.0)
                vessel.healthz()
            admin.healthz()
        assert [r.headers["authorization"] for r in server.requests] == ["Bearer vessel-token", "Bearer admin"]
        with ServiceClient(server.url) as anonymous:
            anonymous.healthz()
        assert "authorization" not in server.requests[-1].headers
