"""The ops router and what every route shares, in process: /healthz without a token, /metrics
for the admin and fleet readers (counting what was done), the OpenAPI document's security, paths
that are no endpoint, and the two rate limits (429 with Retry-After)."""

from __future__ import annotations

import pytest

from tests.service.conftest import STORES, Api, refused, samples

#: every test here runs on SQLite and on PostgreSQL
pytestmark = pytest.mark.parametrize("store", STORES, indirect=True)


def metric(text: str, line_start: str) -> float:
    return sum(float(x.rsplit(" ", 1)[1]) for x in text.splitlines() if x.startswith(line_start))


def test_healthz_needs_no_token(api: Api):
    r = api.get("/healthz", token=None)
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_metrics_count_what_happened(api: Api):
    gw = api.register("m")
    api.telemetry("m", samples(7), token=gw)
    api.telemetry("m", samples(3), token=gw)  # duplicates
    refused(api.telemetry("m", [samples(1)[0] | {"u": 99.0}], token=gw), 422, "samples[0].u")
    api.get("/v1/vessels/m", token="wrong")
    r = api.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"] == "text/plain; version=0.0.4; charset=utf-8"
    text = r.text
    assert metric(text, "asv_twin_samples_ingested_total") == 7
    assert metric(text, "asv_twin_samples_duplicate_total") == 3
    assert metric(text, "asv_twin_batches_rejected_total") == 1
    assert metric(text, "asv_twin_auth_failures_total") == 1
    assert metric(text, "asv_twin_vessels") == 1
    assert (
        metric(
            text, 'asv_twin_http_requests_total{method="POST",route="/v1/vessels/{vessel_id}/telemetry",status="202"}'
        )
        == 2
    )
    assert "# TYPE asv_twin_worker_delay_seconds histogram" in text
    refused(api.get("/metrics", token=gw), 403, "authorization")
    refused(api.get("/metrics", token=None), 401, "authorization")


def test_openapi_declares_the_bearer_scheme_except_for_healthz(api: Api):
    doc = api.get("/openapi.json", token=None).json()
    assert doc["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    assert "security" not in doc["paths"]["/healthz"]["get"]
    twin = doc["paths"]["/v1/vessels/{vessel_id}/twin"]["get"]
    assert twin["security"] == [{"bearer": []}]
    assert all(p["name"].lower() != "authorization" for p in twin.get("parameters", []))
    body = doc["paths"]["/v1/vessels/{vessel_id}/telemetry"]["post"]["requestBody"]
    assert body["required"] is True and "Sample" in doc["components"]["schemas"]


def test_a_path_that_is_no_endpoint_names_the_path(api: Api):
    refused(api.get("/v1/vessels/a/b/twin"), 404, "path")
    r = api.client.patch("/v1/vessels/a", headers=api.auth())
    refused(r, 405, "path")


def test_the_token_rate_limit_answers_429_with_retry_after(make_api):
    api = make_api(rate_limit_per_s=0.01, rate_limit_burst=3)
    gw = api.register("r")  # (the admin's bucket: 1 of its 3)
    for _ in range(3):
        assert api.get("/v1/vessels/r", token=gw).status_code == 200
    r = api.get("/v1/vessels/r", token=gw)
    refused(r, 429, "authorization")
    assert 1 <= int(r.headers["retry-after"]) <= 100  # 1 request at 0.01/s (exactly: test_ratelimit.py)
    assert api.get("/v1/vessels/r").status_code == 200  # the admin's own bucket has 1 left
    assert metric(api.get("/metrics").text, 'asv_twin_rate_limited_total{kind="token"}') == 1


def test_failed_authentication_is_limited_per_client(make_api):
    api = make_api(auth_failures_per_s=0.01, auth_failures_burst=2)
    api.register("f")
    for _ in range(2):
        refused(api.get("/v1/vessels/f", token="bad"), 401, "authorization")
    r = api.get("/v1/vessels/f", token="bad")
    refused(r, 429, "authorization")
    assert 1 <= int(r.headers["retry-after"]) <= 100
    assert api.get("/v1/vessels/f").status_code == 200  # a valid token still passes
