"""Properties of the telemetry validation layer (service.api.schemas.telemetry.Sample, TelemetryBatch, LIMITS)
and of service.api.errors.format_loc, without a server: what is inside the limits validates (heading
and wind angle wrapped), what is outside fails naming ``samples[i].<field>`` (the optional sensor
fields too), t must increase and may not run ahead of ``max_t``, and no input makes the parser
raise anything but a ValidationError."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from service.api.errors import format_loc, name_error
from service.api.schemas.common import LIMITS
from service.api.schemas.telemetry import Sample, TelemetryBatch

FIELDS = ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")  # a sample with its position as x/y
REQUIRED = FIELDS[:7]  # tau_u and tau_r may be left out (a vessel that does not report its actuators)
GEO = ("lat", "lon")  # the position instead as latitude/longitude
SENSORS = ("u_w", "v_w", "wind_speed_mps", "wind_angle_rad")  # optional: a speed log, an anemometer
FLAGS = ("heading_from_cog",)  # a bool, False unless given
assert set(FIELDS) | set(GEO) | set(SENSORS) == set(LIMITS)
assert set(LIMITS) | set(FLAGS) == set(Sample.model_fields)
POSITION = ("x", "y")  # required as a pair (or lat/lon instead): a check across fields names them
TWO_PI = 2.0 * math.pi
#: the one float whose heading wraps to +pi instead of into [-pi, pi): see test_heading_just_below_minus_pi
BELOW_MINUS_PI = math.nextafter(-math.pi, -math.inf)
#: format_loc drops these words wherever they stand in a location: see test_format_loc_keeps_a_key_named_like_a_source
SOURCES = ("body", "query", "path", "header")

# no example database (no .hypothesis/ folder in the checkout); modest numbers of examples
PROPS = settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def in_range(name: str) -> st.SearchStrategy[float]:
    lo, hi = LIMITS[name]
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


valid_sample = st.fixed_dictionaries({name: in_range(name) for name in FIELDS})
valid_sensors = st.fixed_dictionaries({name: in_range(name) for name in SENSORS})


def out_of_range(name: str) -> st.SearchStrategy:
    """Values that the field ``name`` must refuse: outside LIMITS, not finite, not a number."""
    lo, hi = LIMITS[name]
    return st.one_of(
        st.floats(min_value=hi, exclude_min=True, allow_infinity=False, allow_nan=False),
        st.floats(max_value=lo, exclude_max=True, allow_infinity=False, allow_nan=False).filter(lambda v: v < lo),
        st.integers(min_value=math.floor(hi) + 1, max_value=10**30),
        st.integers(min_value=-(10**30), max_value=math.ceil(lo) - 1),
        st.integers(min_value=10**309, max_value=10**320),  # beyond a double: parsed as inf
        st.sampled_from([math.nan, math.inf, -math.inf]),
        st.text(max_size=20),  # "12.5" included: the schema is strict
        st.booleans(),
        st.none(),
        st.lists(st.floats(lo, hi), max_size=2),
    )


def increasing_ts(min_size: int = 1, max_size: int = 30) -> st.SearchStrategy[list[float]]:
    lo, hi = LIMITS["t"]
    return st.lists(
        st.floats(lo, hi, allow_nan=False), min_size=min_size, max_size=max_size, unique_by=lambda v: v + 0.0
    ).map(sorted)  # +0.0: -0.0 and 0.0 are the same t


def good(t: float) -> dict:
    return {"t": t, "x": 1.0, "y": -1.0, "psi": 0.25, "u": 4.0, "v": 0.0, "r": 0.0, "tau_u": 1000.0, "tau_r": 0.0}


def good_with_sensors(t: float) -> dict:
    return {**good(t), "u_w": 3.9, "v_w": -0.1, "wind_speed_mps": 6.0, "wind_angle_rad": 0.5}


def as_json(samples: list[dict], **top) -> str:
    return json.dumps({"samples": samples, **top}, allow_nan=True)


def batch_error(text: str | bytes, context: dict | None = None) -> list[dict]:
    with pytest.raises(ValidationError) as exc:
        TelemetryBatch.model_validate_json(text, context=context)
    return exc.value.errors(include_url=False)


def model_error_message(errors: list[dict]) -> str:
    """The message of an error of TelemetryBatch's model validator (which has no location)."""
    assert len(errors) == 1, errors
    (e,) = errors
    assert e["type"] == "value_error" and e["loc"] == (), e
    assert e["msg"].startswith("Value error, "), e
    return e["msg"][len("Value error, ") :]


def heading_ok(psi_in: float, psi_out: float) -> bool:
    """psi_out in [-pi, pi) and equal to psi_in modulo 2 pi within 1e-12."""
    return -math.pi <= psi_out < math.pi and abs(math.remainder(psi_out - psi_in, TWO_PI)) <= 1e-12


# --- inside the limits ------------------------------------------------------------------------
@PROPS
@given(valid_sample)
@example({**good(0.0), "psi": TWO_PI}).via("the limits of psi")
@example({**good(0.0), "psi": -TWO_PI}).via("the limits of psi")
@example({**good(0.0), "psi": math.pi}).via("pi wraps to -pi")
@example({**good(0.0), "psi": -math.pi}).via("-pi stays")
@example({**good(0.0), "psi": math.nextafter(math.pi, 0.0)}).via("just below pi")
@example({name: LIMITS[name][0] for name in FIELDS}).via("every lower limit")
@example({name: LIMITS[name][1] for name in FIELDS}).via("every upper limit")
def test_values_inside_limits_validate_heading_wrapped(d: dict):
    for s in (Sample.model_validate(d), Sample.model_validate_json(json.dumps(d))):
        out = s.model_dump(exclude_none=True, exclude=set(FLAGS))
        assert set(out) == set(FIELDS) and s.heading_from_cog is False
        if d["psi"] != BELOW_MINUS_PI:  # the one known exception, pinned by test_heading_just_below_minus_pi
            assert heading_ok(d["psi"], out["psi"]), (d["psi"], out["psi"])
        assert {k: v for k, v in out.items() if k != "psi"} == {k: v for k, v in d.items() if k != "psi"}
        # wrapping a wrapped heading keeps it (what GET .../telemetry does when it re-validates)
        assert Sample.model_validate(out).psi == pytest.approx(out["psi"], abs=1e-12)


@PROPS
@given(valid_sample, st.floats(*LIMITS["lat"]), st.floats(*LIMITS["lon"]))
def test_lat_lon_instead_of_x_y_validates(d: dict, lat: float, lon: float):
    geo = {**{k: v for k, v in d.items() if k not in POSITION}, "lat": lat, "lon": lon}
    s = Sample.model_validate_json(json.dumps(geo))
    assert (s.x, s.y, s.lat, s.lon) == (None, None, lat, lon)
    for extra in ({"x": d["x"]}, {"y": d["y"]}, {"x": d["x"], "y": d["y"]}):  # never both kinds
        with pytest.raises(ValidationError, match="not both"):
            Sample.model_validate_json(json.dumps({**geo, **extra}))


def test_heading_just_below_minus_pi():
    psi = Sample.model_validate({**good(1.0), "psi": BELOW_MINUS_PI}).psi
    assert heading_ok(BELOW_MINUS_PI, psi), psi


@PROPS
@given(valid_sample, valid_sensors)
@example(good(0.0), {name: LIMITS[name][0] for name in SENSORS}).via("every lower limit")
@example(good(0.0), {name: LIMITS[name][1] for name in SENSORS}).via("every upper limit")
@example(good(0.0), {"u_w": 0.0, "v_w": 0.0, "wind_speed_mps": 0.0, "wind_angle_rad": math.pi}).via("pi wraps")
def test_sensor_fields_inside_limits_validate_wind_angle_wrapped(d: dict, sensors: dict):
    s = Sample.model_validate_json(json.dumps({**d, **sensors}))
    out = s.model_dump(exclude_none=True, exclude=set(FLAGS))
    assert set(out) == set(FIELDS) | set(SENSORS)
    assert {k: out[k] for k in ("u_w", "v_w", "wind_speed_mps")} == {
        k: sensors[k] for k in ("u_w", "v_w", "wind_speed_mps")
    }
    if sensors["wind_angle_rad"] != BELOW_MINUS_PI:
        assert heading_ok(sensors["wind_angle_rad"], out["wind_angle_rad"]), out
    # each sensor is optional: the log alone, the single-axis log, the anemometer alone
    for keep in (("u_w",), ("u_w", "v_w"), ("wind_speed_mps", "wind_angle_rad"), ()):
        s = Sample.model_validate_json(json.dumps({**d, **{k: sensors[k] for k in keep}}))
        assert set(s.model_dump(exclude_none=True, exclude=set(FLAGS))) == set(FIELDS) | set(keep)


@pytest.mark.parametrize(
    ("given_", "missing"),
    [(("v_w",), "u_w"), (("wind_speed_mps",), "wind_angle_rad"), (("wind_angle_rad",), "wind_speed_mps")],
)
def test_a_sensor_field_without_its_pair_is_refused_naming_the_missing_one(given_, missing):
    sample = {**good(1.0), **{k: good_with_sensors(1.0)[k] for k in given_}}
    errors = batch_error(as_json([good(0.5), sample]))
    assert [(e["loc"], e["type"]) for e in errors] == [(("samples", 1), "value_error")]
    field, reason = name_error({**errors[0], "loc": ("body", *errors[0]["loc"])})
    assert field == f"samples[1].{missing}" and reason.startswith("Field required"), (field, reason)


# --- one field outside its limits -------------------------------------------------------------
@st.composite
def batch_with_one_bad_field(draw):
    n = draw(st.integers(1, 6))
    i = draw(st.integers(0, n - 1))
    name = draw(st.sampled_from(FIELDS + SENSORS))
    bad = draw(out_of_range(name))
    samples = [good_with_sensors(float(k + 1)) for k in range(n)]
    samples[i][name] = bad
    return samples, i, name, bad


@PROPS
@given(batch_with_one_bad_field())
@example(([{**good(1.0), "u": "12.5"}], 0, "u", "12.5")).via("a number as a string")
@example(([good(1.0), {**good(2.0), "psi": 7.0}], 1, "psi", 7.0)).via("psi beyond 2 pi")
@example(([good(1.0), {**good(2.0), "t": -0.5}], 1, "t", -0.5)).via("negative t")
@example(([{**good_with_sensors(1.0), "wind_speed_mps": -0.1}], 0, "wind_speed_mps", -0.1)).via("negative wind")
@example(([{**good_with_sensors(1.0), "wind_angle_rad": 6.3}], 0, "wind_angle_rad", 6.3)).via("beyond 2 pi")
@example(([{**good_with_sensors(1.0), "v_w": None}], 0, "v_w", None)).via("null")
@example(([{**good_with_sensors(1.0), "u_w": math.nan}], 0, "u_w", math.nan)).via("NaN")
def test_one_bad_field_is_named(case):
    samples, i, name, bad = case
    errors = batch_error(as_json(samples))
    assert len(errors) == 1, errors
    assert errors[0]["loc"] == ("samples", i, name), (errors, bad)
    assert format_loc(("body", *errors[0]["loc"])) == f"samples[{i}].{name}"
    # and one sample alone, as a Sample
    with pytest.raises(ValidationError) as exc:
        Sample.model_validate_json(json.dumps(samples[i], allow_nan=True))
    assert [e["loc"] for e in exc.value.errors()] == [(name,)]


@PROPS
@given(st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, n - 1), st.sampled_from(REQUIRED))))
def test_missing_field_is_named(case):
    n, i, name = case
    samples = [good(float(k + 1)) for k in range(n)]
    del samples[i][name]
    errors = batch_error(as_json(samples))
    if name in POSITION:  # the sample's position check names the field at the start of its message
        assert [(e["loc"], e["type"]) for e in errors] == [(("samples", i), "value_error")]
    else:
        assert [(e["loc"], e["type"]) for e in errors] == [(("samples", i, name), "missing")]
    field, reason = name_error({**errors[0], "loc": ("body", *errors[0]["loc"])})
    assert field == f"samples[{i}].{name}"
    assert "Field required" in reason


@pytest.mark.parametrize("left_out", [("tau_u",), ("tau_r",), ("tau_u", "tau_r")])
def test_the_inputs_may_be_left_out_but_not_null(left_out):
    sample = {k: v for k, v in good(1.0).items() if k not in left_out}
    s = Sample.model_validate_json(json.dumps(sample))
    assert all(getattr(s, k) is None for k in left_out)
    errors = batch_error(as_json([good(0.5), {**good(1.0), left_out[0]: None}]))
    assert [e["loc"] for e in errors] == [("samples", 1, left_out[0])]


@pytest.mark.parametrize("value", [1, 0, "true", None, 1.0])
def test_heading_from_cog_is_a_bool(value):
    assert Sample.model_validate_json(json.dumps({**good(1.0), "heading_from_cog": True})).heading_from_cog is True
    errors = batch_error(as_json([{**good(1.0), "heading_from_cog": value}]))
    assert [e["loc"] for e in errors] == [("samples", 0, "heading_from_cog")]


@PROPS
@given(
    st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, n - 1))),
    st.text(min_size=1, max_size=12).filter(lambda k: k not in FIELDS + GEO + SENSORS + FLAGS + SOURCES),
    st.none() | st.floats(allow_nan=False) | st.text(max_size=5),
)
def test_extra_field_is_named(case, key, value):
    n, i = case
    samples = [good(float(k + 1)) for k in range(n)]
    samples[i][key] = value
    errors = batch_error(as_json(samples))
    assert [(e["loc"], e["type"]) for e in errors] == [(("samples", i, key), "extra_forbidden")]
    assert format_loc(("body", *errors[0]["loc"])) == f"samples[{i}].{key}"


# --- the order of t ---------------------------------------------------------------------------
@PROPS
@given(increasing_ts())
def test_strictly_increasing_t_validates(ts):
    b = TelemetryBatch.model_validate_json(as_json([good(t) for t in ts]))
    assert [s.t for s in b.samples] == ts


@st.composite
def ts_with_a_non_increasing_pair(draw):
    ts = draw(increasing_ts(min_size=2))
    j = draw(st.integers(1, len(ts) - 1))
    ts[j] = draw(st.sampled_from([ts[j - 1]]) | st.floats(LIMITS["t"][0], ts[j - 1], allow_nan=False))
    if draw(st.booleans()):  # and anything after it
        ts[j + 1 :] = draw(
            st.lists(st.floats(*LIMITS["t"], allow_nan=False), min_size=len(ts) - j - 1, max_size=len(ts) - j - 1)
        )
    return ts


@PROPS
@given(ts_with_a_non_increasing_pair())
@example([1.0, 1.0]).via("a duplicate")
@example([0.0, -0.0]).via("-0.0 is 0.0")
@example([5.0, 4.0, 3.0]).via("decreasing")
def test_non_increasing_t_fails_naming_the_first_offender(ts):
    first = next(k for k in range(1, len(ts)) if not ts[k] > ts[k - 1])
    msg = model_error_message(batch_error(as_json([good(t) for t in ts])))
    assert msg.startswith(f"samples[{first}].t: t must increase strictly"), msg


# --- t ahead of the service's clock (context max_t) -------------------------------------------
@PROPS
@given(increasing_ts(), st.data())
def test_t_beyond_max_t_fails_naming_the_first_sample_beyond(ts, data):
    max_t = data.draw(
        st.floats(-1.0, ts[-1], exclude_max=True, allow_nan=False).filter(lambda m: m < ts[-1]), label="max_t"
    )
    first = next(k for k in range(len(ts)) if ts[k] > max_t)
    msg = model_error_message(batch_error(as_json([good(t) for t in ts]), context={"max_t": max_t}))
    assert msg.startswith(f"samples[{first}].t: {ts[first]} is in the future"), msg


@PROPS
@given(increasing_ts(), st.data())
def test_t_up_to_max_t_validates(ts, data):
    max_t = data.draw(st.floats(ts[-1], 2.0e10, allow_nan=False), label="max_t")
    b = TelemetryBatch.model_validate_json(as_json([good(t) for t in ts]), context={"max_t": max_t})
    assert [s.t for s in b.samples] == ts


@PROPS
@given(ts_with_a_non_increasing_pair(), st.floats(0.0, 1.0e10))
def test_order_is_checked_before_the_clock(ts, max_t):
    first = next(k for k in range(1, len(ts)) if not ts[k] > ts[k - 1])
    msg = model_error_message(batch_error(as_json([good(t) for t in ts]), context={"max_t": max_t}))
    assert msg.startswith(f"samples[{first}].t: t must increase strictly"), msg


# --- format_loc -------------------------------------------------------------------------------
identifier = st.from_regex(r"\A[a-z_][a-z0-9_]{0,10}\Z").filter(lambda k: k not in SOURCES)


@PROPS
@given(identifier, st.lists(st.integers(0, 10**6) | identifier, max_size=4), st.sampled_from(["body", "query", "path"]))
def test_format_loc(head, rest, where):
    expected = head + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in rest)
    assert format_loc((where, head, *rest)) == expected
    assert format_loc((head, *rest)) == expected


@pytest.mark.parametrize("key", SOURCES)
def test_format_loc_keeps_a_key_named_like_a_source(key):
    errors = batch_error(as_json([{**good(1.0), key: 1.0}]))
    assert errors[0]["loc"] == ("samples", 0, key)
    assert format_loc(("body", *errors[0]["loc"])) == f"samples[0].{key}"


def test_format_loc_of_the_whole_body():
    assert format_loc(("body",)) == "body"
    assert format_loc(()) == "body"
    assert format_loc(("body", "samples")) == "samples"
    assert format_loc(("body", "samples", 3, "u")) == "samples[3].u"


# --- nothing but ValidationError, whatever the bytes ------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=30,
)

# near-valid: a "samples" list of objects with mostly the right keys and arbitrary JSON values
near_valid_sample = st.dictionaries(
    st.sampled_from(FIELDS + GEO + SENSORS) | st.text(max_size=5),
    st.floats() | st.integers() | json_values,
    max_size=15,
)
near_valid = st.fixed_dictionaries(
    {
        "samples": st.lists(
            near_valid_sample | valid_sample | st.builds(lambda a, b: {**a, **b}, valid_sample, valid_sensors),
            max_size=6,
        )
    },
    optional={"extra": json_values},
)


@st.composite
def mutated_valid_text(draw):
    text = as_json([good(float(k)) for k in range(1, draw(st.integers(1, 4)) + 1)])
    for _ in range(draw(st.integers(1, 4))):
        pos = draw(st.integers(0, len(text)))
        cut = draw(st.integers(0, 3))
        text = text[:pos] + draw(st.text(max_size=3)) + text[pos + cut :]
    return text


def parse_or_validation_error(raw: str | bytes, context: dict | None) -> None:
    try:
        b = TelemetryBatch.model_validate_json(raw, context=context)
    except ValidationError:
        return
    # whatever passed is a batch by the rules
    assert b.samples and all(b.samples[k].t > b.samples[k - 1].t for k in range(1, len(b.samples)))
    assert all(-math.pi <= s.psi <= math.pi for s in b.samples)
    # and has one whole position each: x and y, or lat and lon
    assert all((s.x is None) == (s.y is None) != (s.lat is None) == (s.lon is None) for s in b.samples)
    # and its sensor fields by the rules: v_w only with u_w, the wind whole, its angle wrapped
    assert all(s.v_w is None or s.u_w is not None for s in b.samples)
    assert all((s.wind_speed_mps is None) == (s.wind_angle_rad is None) for s in b.samples)
    assert all(s.wind_angle_rad is None or -math.pi <= s.wind_angle_rad <= math.pi for s in b.samples)


@settings(PROPS, max_examples=200)
@given(
    st.one_of(
        st.text(),
        st.binary(),
        json_values.map(lambda v: json.dumps(v, allow_nan=True)),
        near_valid.map(lambda v: json.dumps(v, allow_nan=True)),
        mutated_valid_text(),
    ),
    st.sampled_from([None, {}, {"max_t": 5.0}, {"max_t": 2.0e9}]),
)
@example(b"\xff\xfe\x00", None)
@example('{"samples": ' + "[" * 10_000, None)
@example('{"samples": [' + "{}," * 1000 + "{}]}", {"max_t": 1.0})
@example("[]", None)
@example("null", None)
@example('{"samples": [{"t": 1e999}]}', None)
def test_arbitrary_input_raises_only_validation_error(raw, context):
    parse_or_validation_error(raw, context)
