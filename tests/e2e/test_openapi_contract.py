"""Schemathesis against the service's own /openapi.json (a real server): whatever it generates
from the schema, valid or not, no response is a 5xx, and every response's status code, content
type, headers and body match what the schema declares."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def contract_service(module_service_factory):
    svc = module_service_factory(
        env={"ASV_TWIN_RATE_LIMIT_PER_S": "0", "ASV_TWIN_AUTH_FAILURES_PER_S": "0"}, name="contract"
    )
    # vessels for the generated ids to find now and then, one with telemetry (predictions run)
    import httpx

    head = {"Authorization": f"Bearer {svc.admin_token}"}
    for vid in ("a", "0", "contract-1"):
        httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": vid}, headers=head).raise_for_status()
    samples = [
        {"t": float(t), "x": 5.0 * t, "y": 0.0, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
        for t in range(30)
    ]
    httpx.post(f"{svc.url}/v1/vessels/a/telemetry", json={"samples": samples}, headers=head).raise_for_status()
    return svc


def _check_every_operation(service, headers: dict[str, str] | None, modes, max_examples: int) -> int:
    """Each operation of the schema, ``max_examples`` generated cases per generation mode, sent to
    the server and checked. (Hypothesis directly: schemathesis' pytest plugin does not load under
    pytest 9.) Returns the number of requests sent."""
    from hypothesis import given
    from hypothesis.errors import Unsatisfiable

    api = schemathesis.openapi.from_url(f"{service.url}/openapi.json")
    sent = 0
    for result in api.get_all_operations():
        operation = result.ok()
        for mode in modes:

            @given(case=operation.as_strategy(generation_mode=mode))
            @settings(max_examples=max_examples, deadline=None, suppress_health_check=list(HealthCheck), database=None)
            def run(case) -> None:
                nonlocal sent
                sent += 1
                case.call_and_validate(base_url=service.url, checks=CHECKS, headers=headers)

            try:
                run()
            except Unsatisfiable:
                # nothing to negate (an operation without parameters or body)
                assert mode != modes[0], operation.label
    return sent


def test_generated_requests_get_declared_responses(contract_service):
    from schemathesis import GenerationMode

    sent = _check_every_operation(
        contract_service,
        {"Authorization": f"Bearer {contract_service.admin_token}"},
        (GenerationMode.POSITIVE, GenerationMode.NEGATIVE),
        25,
    )
    assert sent > 300


def test_generated_requests_without_a_token(contract_service):
    from schemathesis import GenerationMode

    assert _check_every_operation(contract_service, None, (GenerationMode.POSITIVE,), 5) > 50
