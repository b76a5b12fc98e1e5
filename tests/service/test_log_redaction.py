"""service.api.log_redaction: what a log record may not carry (tokens in queries, headers,
subprotocols, the service's token formats, a chosen admin token) is redacted, idempotently, with
the record's shape kept (uvicorn's access formatter unpacks its arguments)."""

from __future__ import annotations

import io
import logging

import pytest
from uvicorn.logging import AccessFormatter

from service.api.log_redaction import REDACTED, RedactSecrets, install, redact, uvicorn_log_config

GW = "gw_" + "A1b2C3d4E5f6G7h8I9j0K1l2M3n4O5p6Q7r8S9t0U1v"


@pytest.mark.parametrize(
    ("text", "clean"),
    [
        ("GET /v1/vessels/a/twin?token=abc123 HTTP/1.1", f"GET /v1/vessels/a/twin?token={REDACTED} HTTP/1.1"),
        ("/x?a=1&token=abc&b=2", f"/x?a=1&token={REDACTED}&b=2"),
        ("/x?access_token=abc", f"/x?access_token={REDACTED}"),
        ("/x?TOKEN=abc", f"/x?TOKEN={REDACTED}"),
        ("Authorization: Bearer abc.def-ghi", f"Authorization: Bearer {REDACTED}"),
        ("sec-websocket-protocol: asv-twin, bearer.abc_def", f"sec-websocket-protocol: asv-twin, bearer.{REDACTED}"),
        ("[(b'authorization', b'Basic dXNlcjpwYXNz')]", f"[(b'authorization', b'{REDACTED}')]"),
        ("{'Sec-WebSocket-Protocol': 'x, y'}", f"{{'Sec-WebSocket-Protocol': '{REDACTED}'}}"),
        (f"token {GW} rotated", f"token gw_{REDACTED} rotated"),
        ("ro_short stays", "ro_short stays"),  # (not a token's length)
        ("GET /v1/vessels/a/tokens HTTP/1.1", "GET /v1/vessels/a/tokens HTTP/1.1"),  # (no value: nothing)
    ],
)
def test_redact(text: str, clean: str) -> None:
    assert redact(text) == clean
    assert redact(clean) == clean  # (idempotent: the filter may see a record twice)


def test_literal_secrets_are_redacted_and_short_ones_ignored() -> None:
    f = RedactSecrets(["my-own-admin-secret", "short"])
    assert f.secrets == ("my-own-admin-secret",)
    record = logging.LogRecord("x", logging.INFO, __file__, 1, "admin %s said short", ("my-own-admin-secret",), None)
    assert f.filter(record) and record.getMessage() == f"admin {REDACTED} said short"


def test_an_access_record_keeps_its_shape_for_uvicorns_formatter() -> None:
    args = ("127.0.0.1:5555", "GET", f"/v1/vessels/a/twin?token={GW}", "1.1", 200)
    record = logging.LogRecord("uvicorn.access", logging.INFO, __file__, 1, '%s - "%s %s HTTP/%s" %d', args, None)
    assert RedactSecrets().filter(record)
    assert record.args == ("127.0.0.1:5555", "GET", f"/v1/vessels/a/twin?token={REDACTED}", "1.1", 200)
    line = AccessFormatter('%(client_addr)s - "%(request_line)s" %(status_code)s', use_colors=False).format(record)
    assert line == f'127.0.0.1:5555 - "GET /v1/vessels/a/twin?token={REDACTED} HTTP/1.1" 200 OK'


def test_a_traceback_is_redacted_too() -> None:
    try:
        raise ValueError(f"cannot fetch /x?token={GW}")
    except ValueError as exc:
        record = logging.LogRecord("x", logging.ERROR, __file__, 1, "failed", (), (type(exc), exc, exc.__traceback__))
    RedactSecrets().filter(record)
    assert record.exc_text is not None and GW not in record.exc_text and f"token={REDACTED}" in record.exc_text


def test_install_reaches_every_logger_through_the_handlers() -> None:
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        install(["chosen-admin-token"])
        install(["chosen-admin-token"])  # (again: one filter, not two)
        assert sum(isinstance(f, RedactSecrets) for f in handler.filters) == 1
        logging.getLogger("asv_twin.somewhere").warning("asked with chosen-admin-token and %s", GW)
    finally:
        root.removeHandler(handler)
    assert stream.getvalue() == f"asked with {REDACTED} and gw_{REDACTED}\n"


def test_serves_log_config_filters_every_handler() -> None:
    config = uvicorn_log_config()
    assert config["filters"]["redact_secrets"] == {"()": RedactSecrets}
    assert config["handlers"] and all("redact_secrets" in h["filters"] for h in config["handlers"].values())
