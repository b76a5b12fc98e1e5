"""Hostile and broken input against a real service (uvicorn on loopback, through httpx): one test
per row. Every refusal is checked for its status, for a ``message`` of the form
``"<field>: <reason>"`` that names the field at fault (and the ``field`` key), and for having
stored nothing; after the refusal the same vessel still takes a good batch."""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import httpx
import pytest

from service.api.schemas.common import LIMITS

FIELDS = ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")
MAX_BODY = 8 * 1024 * 1024  # Settings.max_body_bytes (default)
_ids = itertools.count()


@pytest.fixture(scope="module")
def service(module_service_factory):
    return module_service_factory(env={"ASV_TWIN_RATE_LIMIT_PER_S": "0"})


@pytest.fixture(scope="module")
def client(service) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=service.url, timeout=60.0) as c:
        yield c


@pytest.fixture(scope="module")
def admin_headers(service) -> dict[str, str]:
    return {"Authorization": f"Bearer {service.admin_token}"}


@dataclass
class Vessel:
    vessel_id: str
    headers: dict[str, str]  # the gateway token's

    @property
    def telemetry(self) -> str:
        return f"/v1/vessels/{self.vessel_id}/telemetry"


@pytest.fixture()
def vessel(client, admin_headers) -> Vessel:
    """A fresh vessel for each test (so that 'nothing stored' is 'telemetry_count == 0')."""
    vid = f"hostile-{next(_ids)}"
    r = client.post("/v1/vessels", json={"vessel_id": vid}, headers=admin_headers)
    assert r.status_code == 201, r.text
    return Vessel(vid, {"Authorization": f"Bearer {r.json()['gateway_token']}"})


def sample(t: float, **over) -> dict:
    s = {"t": t, "x": 12.0, "y": -2.0, "psi": 0.5, "u": 5.0, "v": 0.1, "r": 0.01, "tau_u": 3000.0, "tau_r": 20.0}
    s.update(over)
    return s


def good_samples(n: int = 3, t0: float = 1.0) -> list[dict]:
    return [sample(t0 + i) for i in range(n)]


def batch(samples: list[dict], **top) -> bytes:
    return json.dumps({"samples": samples, **top}, allow_nan=True).encode()


def count(client, admin_headers, vessel_id: str) -> int:
    r = client.get(f"/v1/vessels/{vessel_id}", headers=admin_headers)
    assert r.status_code == 200, r.text
    return r.json()["telemetry_count"]


def fleet(client, admin_headers) -> dict[str, int]:
    r = client.get("/v1/vessels", headers=admin_headers)
    assert r.status_code == 200, r.text
    return {v["vessel_id"]: v["telemetry_count"] for v in r.json()}


def post_json(client, vessel: Vessel, content, headers: dict[str, str] | None = None) -> httpx.Response:
    return client.post(
        vessel.telemetry,
        content=content,
        headers={**vessel.headers, "Content-Type": "application/json", **(headers or {})},
    )


def assert_refused(r: httpx.Response, status: int, field: str, *, contains: str | None = None) -> dict:
    """``status``, and a message ``"<field>: <reason>"`` with ``field`` in the body (also for the
    whole-batch checks, t order and t in the future: they name the sample)."""
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) >= {"detail", "message", "field"}, body
    msg = body["message"]
    assert body["field"] == field, body
    assert msg.startswith(f"{field}: "), body
    if contains is not None:
        assert contains in body["message"], body
    return body


def assert_still_takes_good_batch(client, admin_headers, vessel: Vessel, before: int = 0) -> None:
    good = good_samples(3, t0=1000.0)
    r = post_json(client, vessel, batch(good))
    assert r.status_code == 202, r.text
    assert r.json() == {"accepted": 3, "duplicates": 0, "last_t": 1002.0}
    assert count(client, admin_headers, vessel.vessel_id) == before + 3


# --- rows: one bad batch each ------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    body: Callable[[], bytes]
    status: int
    field: str
    contains: str | None = None


def _with(i: int, **over) -> Callable[[], bytes]:
    """Three good samples, sample ``i`` changed."""

    def make() -> bytes:
        s = good_samples(3)
        s[i].update(over)
        return batch(s)

    return make


def _without(i: int, name: str) -> Callable[[], bytes]:
    def make() -> bytes:
        s = good_samples(3)
        del s[i][name]
        return batch(s)

    return make


def _ts(*ts: float) -> Callable[[], bytes]:
    return lambda: batch([sample(t) for t in ts])


def _raw_u(literal: str) -> Callable[[], bytes]:
    """Sample 0 with the JSON text ``literal`` as its u (numbers json.dumps cannot write)."""

    def make() -> bytes:
        text = batch(good_samples(2)).decode()
        return text.replace('"u": 5.0', f'"u": {literal}', 1).encode()

    return make


ROWS: list = []
for _name in FIELDS:
    for _label, _value in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)):
        ROWS.append(
            pytest.param(
                Row(_with(1, **{_name: _value}), 422, f"samples[1].{_name}", contains="finite number"),
                id=f"{_label}-{_name}",
            )
        )
ROWS += [
    pytest.param(Row(_raw_u("1e999"), 422, "samples[0].u", contains="finite number"), id="1e999-overflows-to-inf"),
    pytest.param(Row(_raw_u("1" + "0" * 400), 422, "samples[0].u", contains="finite number"), id="400-digit-integer"),
]
for _name in ("t", "u", "psi", "tau_r"):
    ROWS.append(
        pytest.param(
            Row(_with(0, **{_name: "12.5"}), 422, f"samples[0].{_name}", contains="valid number"),
            id=f"string-for-number-{_name}",
        )
    )
ROWS += [
    pytest.param(Row(_with(2, x=True), 422, "samples[2].x", contains="valid number"), id="bool-for-number"),
    pytest.param(Row(_with(2, y=None), 422, "samples[2].y", contains="valid number"), id="null-for-number"),
    pytest.param(Row(_with(2, r=[0.1]), 422, "samples[2].r", contains="valid number"), id="list-for-number"),
]
for _name in FIELDS[:7]:  # (tau_u and tau_r may be left out: a vessel that does not report them)
    ROWS.append(
        pytest.param(
            Row(_without(2, _name), 422, f"samples[2].{_name}", contains="Field required"), id=f"missing-{_name}"
        )
    )
for _name in ("tau_u", "tau_r"):  # but not null
    ROWS.append(
        pytest.param(
            Row(_with(2, **{_name: None}), 422, f"samples[2].{_name}", contains="valid number"), id=f"null-{_name}"
        )
    )
ROWS.append(
    pytest.param(
        Row(_with(1, heading_from_cog="yes"), 422, "samples[1].heading_from_cog", contains="valid boolean"),
        id="string-for-flag",
    )
)
ROWS += [
    pytest.param(
        Row(_with(1, speed_kn=9.7), 422, "samples[1].speed_kn", contains="Extra inputs are not permitted"),
        id="extra-field-in-sample",
    ),
    pytest.param(
        Row(lambda: batch(good_samples(2), vessel="v-1"), 422, "vessel", contains="Extra inputs are not permitted"),
        id="extra-top-level-key",
    ),
    # t
    pytest.param(Row(_ts(-1.0, 1.0, 2.0), 422, "samples[0].t", contains="greater than or equal to 0"), id="negative-t"),
    pytest.param(Row(_ts(1.0, 2.0, 1.5, 3.0), 422, "samples[2].t", contains="increase strictly"), id="t-decreasing"),
    pytest.param(
        Row(_ts(1.0, 2.0, 2.0, 3.0), 422, "samples[2].t", contains="increase strictly"), id="t-duplicate-in-batch"
    ),
    pytest.param(Row(_ts(3.0, 2.0, 1.0), 422, "samples[1].t", contains="increase strictly"), id="t-reversed"),
    pytest.param(
        Row(lambda: _ts(time.time() - 1.0, time.time() + 10 * 86400)(), 422, "samples[1].t", contains="future"),
        id="t-ten-days-in-the-future",
    ),
    pytest.param(
        Row(lambda: _ts(time.time() + 7200.0)(), 422, "samples[0].t", contains="future"), id="t-two-hours-in-the-future"
    ),
    pytest.param(Row(_ts(1.0, 2.0e10), 422, "samples[1].t", contains="less than or equal to"), id="t-beyond-limit"),
    # physical ranges (service.api.schemas.common.LIMITS)
    pytest.param(
        Row(_with(0, u=80.0), 422, "samples[0].u", contains=f"less than or equal to {LIMITS['u'][1]:g}"), id="u-80-mps"
    ),
    pytest.param(Row(_with(1, v=-40.0), 422, "samples[1].v", contains="greater than or equal to"), id="v-minus-40-mps"),
    pytest.param(Row(_with(2, r=10.0), 422, "samples[2].r", contains="less than or equal to"), id="r-10-radps"),
    pytest.param(
        Row(_with(0, tau_u=5.0e6), 422, "samples[0].tau_u", contains="less than or equal to"), id="tau_u-5e6-N"
    ),
    pytest.param(
        Row(_with(0, tau_r=-5.0e6), 422, "samples[0].tau_r", contains="greater than or equal to"),
        id="tau_r-minus-5e6-Nm",
    ),
    pytest.param(Row(_with(0, x=2.0e7), 422, "samples[0].x", contains="less than or equal to"), id="x-2e7-m"),
    pytest.param(Row(_with(0, u=-11.0), 422, "samples[0].u", contains="greater than or equal to"), id="u-minus-11-mps"),
    # heading beyond [-2 pi, 2 pi]
    pytest.param(Row(_with(0, psi=7.0), 422, "samples[0].psi", contains="less than or equal to"), id="psi-7"),
    pytest.param(Row(_with(0, psi=-7.0), 422, "samples[0].psi", contains="greater than or equal to"), id="psi-minus-7"),
    # shape of the batch
    pytest.param(Row(lambda: b'{"samples": []}', 422, "samples", contains="at least 1 item"), id="empty-batch"),
    pytest.param(Row(lambda: b"{}", 422, "samples", contains="Field required"), id="empty-object"),
    pytest.param(Row(lambda: b'{"samples": null}', 422, "samples"), id="samples-null"),
    pytest.param(Row(lambda: b'{"samples": {"t": 1.0}}', 422, "samples", contains="valid array"), id="samples-object"),
    pytest.param(
        Row(lambda: batch(good_samples(10_001)), 413, "samples", contains="at most 10000"), id="10001-samples"
    ),
    # not JSON, or not a JSON object
    pytest.param(Row(lambda: b'{"samples": [', 422, "body", contains="body: Invalid JSON"), id="truncated-json"),
    pytest.param(
        Row(lambda: batch(good_samples(2)) + b" trailing", 422, "body", contains="Invalid JSON"), id="trailing-garbage"
    ),
    pytest.param(Row(lambda: b"", 422, "body", contains="Invalid JSON"), id="empty-body"),
    pytest.param(Row(lambda: b"\xff\xfe{\x00", 422, "body", contains="Invalid JSON"), id="not-utf8"),
    pytest.param(
        Row(lambda: b'{"samples": ' + b"[" * 100_000, 422, "body", contains="recursion limit"), id="nested-100000-deep"
    ),
    pytest.param(
        Row(lambda: json.dumps(good_samples(2)).encode(), 422, "body", contains="Input should be an object"),
        id="json-array",
    ),
    pytest.param(Row(lambda: b"42", 422, "body", contains="Input should be an object"), id="bare-number"),
    pytest.param(Row(lambda: b'"samples"', 422, "body", contains="Input should be an object"), id="bare-string"),
]


def _geo(i: int, drop: tuple[str, ...] = ("x", "y"), **over) -> Callable[[], bytes]:
    """Three good samples, sample ``i`` with ``drop`` removed and ``over`` set (lat/lon)."""

    def make() -> bytes:
        s = good_samples(3)
        for name in drop:
            del s[i][name]
        s[i].update(over)
        return batch(s)

    return make


# lat/lon instead of x/y (the vessels of these tests have no origin)
ROWS += [
    pytest.param(
        Row(_geo(1, lat=91.0, lon=10.0), 422, "samples[1].lat", contains="less than or equal to 90"), id="lat-91"
    ),
    pytest.param(
        Row(_geo(1, lat=63.0, lon=-180.5), 422, "samples[1].lon", contains="greater than or equal to -180"),
        id="lon-minus-180.5",
    ),
    pytest.param(Row(_geo(2, lat=63.0), 422, "samples[2].lon", contains="Field required"), id="lat-without-lon"),
    pytest.param(Row(_geo(0, drop=("x",), lon=10.0), 422, "samples[0].lon", contains="not both"), id="y-and-lon"),
    pytest.param(
        Row(_geo(0, drop=(), lat=63.0, lon=10.0), 422, "samples[0].lat", contains="not both"), id="x-y-and-lat-lon"
    ),
    pytest.param(Row(_geo(0, drop=("x", "y")), 422, "samples[0].x", contains="Field required"), id="no-position"),
    pytest.param(Row(_geo(0, lat=math.nan, lon=10.0), 422, "samples[0].lat", contains="finite number"), id="nan-lat"),
    pytest.param(Row(_geo(2, lat=None, lon=10.0), 422, "samples[2].lat", contains="valid number"), id="null-lat"),
    pytest.param(
        Row(_geo(2, lat=63.0, lon=10.0), 422, "samples[2].lat", contains="has no origin"), id="lat-lon-without-origin"
    ),
]


@pytest.mark.parametrize("row", ROWS)
def test_bad_batch_refused_named_and_nothing_stored(client, admin_headers, vessel, row: Row):
    r = post_json(client, vessel, row.body())
    assert_refused(r, row.status, row.field, contains=row.contains)
    assert count(client, admin_headers, vessel.vessel_id) == 0
    assert_still_takes_good_batch(client, admin_headers, vessel)


def test_every_bad_row_in_turn_then_a_good_batch_counts(client, admin_headers, vessel):
    """One vessel gets every bad batch above, one after the other: nothing is stored, and the
    good batch afterwards is accepted whole."""
    for param in ROWS:
        row = param.values[0]
        r = post_json(client, vessel, row.body())
        assert_refused(r, row.status, row.field, contains=row.contains)
    assert count(client, admin_headers, vessel.vessel_id) == 0
    assert_still_takes_good_batch(client, admin_headers, vessel)


def test_unix_time_t_is_accepted(client, admin_headers, vessel):
    now = time.time()
    r = post_json(client, vessel, batch([sample(now - 1.0), sample(now)]))
    assert r.status_code == 202, r.text
    assert r.json()["accepted"] == 2 and r.json()["last_t"] == pytest.approx(now)
    assert count(client, admin_headers, vessel.vessel_id) == 2


def test_t_within_the_clock_skew_is_accepted(client, admin_headers, vessel):
    r = post_json(client, vessel, batch([sample(time.time() + 3000.0)]))  # skew allowed: 3600 s
    assert r.status_code == 202, r.text
    assert count(client, admin_headers, vessel.vessel_id) == 1


def test_limits_themselves_are_accepted(client, admin_headers, vessel):
    lo = {k: LIMITS[k][0] for k in FIELDS if k != "t"}
    hi = {k: LIMITS[k][1] for k in FIELDS if k != "t"}
    r = post_json(client, vessel, batch([sample(0.0, **lo), sample(1.0, **hi)]))
    assert r.status_code == 202, r.text
    assert count(client, admin_headers, vessel.vessel_id) == 2


@pytest.mark.parametrize(
    "psi",
    [3.5, -4.0, 2.0 * math.pi, -2.0 * math.pi, math.pi, -math.pi, 6.0, -6.0],
    ids=["3.5", "-4.0", "2pi", "-2pi", "pi", "-pi", "6.0", "-6.0"],
)
def test_heading_within_two_pi_is_wrapped(client, admin_headers, vessel, psi: float):
    r = post_json(client, vessel, batch([sample(1.0, psi=psi)]))
    assert r.status_code == 202, r.text
    r = client.get(vessel.telemetry, headers=admin_headers)
    assert r.status_code == 200, r.text
    (item,) = r.json()["items"]
    wrapped = math.remainder(psi, 2.0 * math.pi)  # in [-pi, pi]; the service's interval is [-pi, pi)
    if wrapped >= math.pi - 1e-12:
        wrapped -= 2.0 * math.pi
    assert -math.pi <= item["psi"] < math.pi
    assert item["psi"] == pytest.approx(wrapped, abs=1e-9)
    assert {k: item[k] for k in FIELDS if k != "psi"} == {k: v for k, v in sample(1.0).items() if k != "psi"}


# --- body size --------------------------------------------------------------------------------
def test_50_mb_body_refused_on_content_length(client, admin_headers, vessel):
    body = b'{"samples": [' + b" " * 50_000_000 + batch(good_samples(1))[len(b'{"samples": [') :]
    r = post_json(client, vessel, body)
    assert r.request.headers["content-length"] == str(len(body))
    assert_refused(r, 413, "body", contains=f"limit {MAX_BODY} bytes")
    assert count(client, admin_headers, vessel.vessel_id) == 0
    assert_still_takes_good_batch(client, admin_headers, vessel)  # the same connection, still usable


def test_50_mb_body_refused_without_a_token(client, vessel):
    """The declared length is refused before anything else (no token read, nothing buffered)."""
    r = client.post(
        vessel.telemetry, content=b"{" + b" " * 50_000_000 + b"}", headers={"Content-Type": "application/json"}
    )
    assert_refused(r, 413, "body")


def test_chunked_body_over_the_limit_refused(client, admin_headers, vessel):
    def chunks() -> Iterator[bytes]:
        yield b'{"samples": ['
        for _ in range(90):  # 9 MB of whitespace, in 100 kB chunks
            yield b" " * 100_000
        yield batch(good_samples(1))[len(b'{"samples": [') :]

    r = post_json(client, vessel, chunks())
    assert "content-length" not in r.request.headers
    assert r.request.headers["transfer-encoding"] == "chunked"
    assert_refused(r, 413, "body", contains=f"limit {MAX_BODY} bytes")
    assert count(client, admin_headers, vessel.vessel_id) == 0
    assert_still_takes_good_batch(client, admin_headers, vessel)


def test_chunked_body_under_the_limit_accepted(client, admin_headers, vessel):
    def chunks() -> Iterator[bytes]:
        text = batch(good_samples(5))
        for i in range(0, len(text), 50):
            yield text[i : i + 50]

    r = post_json(client, vessel, chunks())
    assert r.status_code == 202, r.text
    assert count(client, admin_headers, vessel.vessel_id) == 5


# --- content type -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "content_type",
    ["text/plain", "application/x-www-form-urlencoded", None, "application/jsonx", "multipart/form-data; boundary=x"],
    ids=["text-plain", "form-urlencoded", "none", "application-jsonx", "multipart"],
)
def test_wrong_content_type_415(client, admin_headers, vessel, content_type):
    headers = dict(vessel.headers)
    if content_type is not None:
        headers["Content-Type"] = content_type
    r = client.post(vessel.telemetry, content=batch(good_samples(2)), headers=headers)
    if content_type is None:
        assert "content-type" not in r.request.headers
    body = assert_refused(r, 415, "content-type")
    assert body["message"].startswith("content-type:")
    assert count(client, admin_headers, vessel.vessel_id) == 0
    assert_still_takes_good_batch(client, admin_headers, vessel)


def test_json_content_type_with_charset_accepted(client, admin_headers, vessel):
    r = client.post(
        vessel.telemetry,
        content=batch(good_samples(2)),
        headers={**vessel.headers, "Content-Type": "Application/JSON; charset=utf-8"},
    )
    assert r.status_code == 202, r.text
    assert count(client, admin_headers, vessel.vessel_id) == 2


# --- vessels that do not exist or cannot exist ------------------------------------------------
def test_telemetry_for_unknown_vessel_404(client, admin_headers):
    before = fleet(client, admin_headers)
    r = client.post(
        "/v1/vessels/nobody-here/telemetry",
        content=batch(good_samples(2)),
        headers={**admin_headers, "Content-Type": "application/json"},
    )
    assert_refused(r, 404, "vessel_id", contains="not registered")
    assert client.get("/v1/vessels/nobody-here", headers=admin_headers).status_code == 404
    assert fleet(client, admin_headers) == before


@pytest.mark.parametrize(
    "vessel_id",
    ["../etc", "a/b", "ü-boat", "x" * 65, "", "-lead-dash", "sp ace", "a\x00b"],
    ids=["dotdot-etc", "slash", "unicode", "65-chars", "empty", "leading-dash", "space", "nul"],
)
def test_register_bad_vessel_id_422(client, admin_headers, vessel_id):
    before = fleet(client, admin_headers)
    r = client.post("/v1/vessels", json={"vessel_id": vessel_id}, headers=admin_headers)
    assert_refused(r, 422, "vessel_id", contains="should match pattern")
    assert fleet(client, admin_headers) == before


@pytest.mark.parametrize(
    "body",
    [{"vessel_id": 42}, {"vessel_id": None}, {}, {"vessel_id": "ok-1", "colour": "red"}],
    ids=["int-id", "null-id", "no-id", "extra-key"],
)
def test_register_malformed_body_422(client, admin_headers, body):
    before = fleet(client, admin_headers)
    r = client.post("/v1/vessels", json=body, headers=admin_headers)
    assert_refused(r, 422, "colour" if "colour" in body else "vessel_id")
    assert fleet(client, admin_headers) == before


X300 = "x" * 300

#: (method, path, status, field): ids that are not vessel ids, as a path segment
PATH_ROWS = [
    pytest.param("GET", "/v1/vessels/%C3%BC-boat/twin", 422, "vessel_id", id="GET-unicode-twin"),
    pytest.param("GET", "/v1/vessels/%C3%BC-boat/telemetry", 422, "vessel_id", id="GET-unicode-telemetry"),
    pytest.param("POST", "/v1/vessels/%C3%BC-boat/telemetry", 422, "vessel_id", id="POST-unicode-telemetry"),
    pytest.param("GET", "/v1/vessels/%C3%BC-boat", 422, "vessel_id", id="GET-unicode-vessel"),
    # there is no POST .../twin route: the router says 405 before any id is looked at
    pytest.param("POST", "/v1/vessels/%C3%BC-boat/twin", 405, "path", id="POST-unicode-twin-405"),
    pytest.param("GET", f"/v1/vessels/{X300}/twin", 422, "vessel_id", id="GET-300-chars-twin"),
    pytest.param("GET", f"/v1/vessels/{X300}/telemetry", 422, "vessel_id", id="GET-300-chars-telemetry"),
    pytest.param("POST", f"/v1/vessels/{X300}/telemetry", 422, "vessel_id", id="POST-300-chars-telemetry"),
    pytest.param("GET", "/v1/vessels/-dash/twin", 422, "vessel_id", id="GET-leading-dash-twin"),
    # %2F is decoded before routing: these match no route at all (404, field "path")
    pytest.param("GET", "/v1/vessels/a%2Fb/twin", 404, "path", id="GET-encoded-slash-twin"),
    pytest.param("POST", "/v1/vessels/a%2Fb/telemetry", 404, "path", id="POST-encoded-slash-telemetry"),
    pytest.param("GET", "/v1/vessels/..%2F..%2Fetc/twin", 404, "path", id="GET-encoded-dotdot-twin"),
    pytest.param("POST", "/v1/vessels/..%2F..%2Fetc/telemetry", 404, "path", id="POST-encoded-dotdot-telemetry"),
]


@pytest.mark.parametrize(("method", "path", "status", "field"), PATH_ROWS)
def test_bad_vessel_id_in_path(client, admin_headers, method, path, status, field):
    before = fleet(client, admin_headers)
    content = batch(good_samples(2)) if method == "POST" else None
    r = client.request(
        method,
        path,
        content=content,
        headers={**admin_headers, **({"Content-Type": "application/json"} if content else {})},
    )
    body = assert_refused(r, status, field)
    if field == "path":
        assert "is not an endpoint" in body["message"] and "cannot hold '/'" in body["message"]
    else:
        assert "should match pattern" in body["message"]
    assert fleet(client, admin_headers) == before


def test_gateway_token_cannot_write_another_vessel(client, admin_headers, vessel):
    """Not a validation row, but the same shape: another vessel's gateway token is refused (403)
    and stores nothing in either vessel."""
    other = f"hostile-other-{next(_ids)}"
    assert client.post("/v1/vessels", json={"vessel_id": other}, headers=admin_headers).status_code == 201
    r = client.post(
        f"/v1/vessels/{other}/telemetry",
        content=batch(good_samples(2)),
        headers={**vessel.headers, "Content-Type": "application/json"},
    )
    assert_refused(r, 403, "authorization")
    assert count(client, admin_headers, other) == 0 and count(client, admin_headers, vessel.vessel_id) == 0
