"""The one TOML validator: typed getters, unknown and missing keys, and the error format."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.campaign import PerturbConfig, SpecError
from avo_verify.errors import InputError
from avo_verify.scenario import ScenarioError
from avo_verify.sensing import NoiseConfig
from avo_verify.tomlspec import MAX_MAGNITUDE, Table, read_toml


def test_input_error_names_source_key_and_reason():
    e = InputError("f.toml", "rover.speed", "must be > 0 m/s, got -1")
    assert str(e) == "f.toml: rover.speed: must be > 0 m/s, got -1"
    assert (e.source, e.key, e.reason) == ("f.toml", "rover.speed", "must be > 0 m/s, got -1")
    assert str(InputError("f.toml", "", "not valid TOML")) == "f.toml: not valid TOML"
    assert issubclass(ScenarioError, InputError) and issubclass(SpecError, InputError)


def test_unknown_and_missing_keys_are_named_with_their_path():
    root = Table({"a": {"x": 1, "y": 2}}, "s.toml", allowed=["a"])
    with pytest.raises(InputError) as err:
        root.table("a", allowed=["x"])
    assert str(err.value) == "s.toml: a.y: unknown key (allowed: x)"
    with pytest.raises(InputError, match=r"^s\.toml: a\.z: missing required key$"):
        root.table("a", required=["z"])
    with pytest.raises(InputError, match=r"^s\.toml: \[b\]: missing required table$"):
        root.table("b")
    assert len(root.table("b", optional=True)) == 0
    with pytest.raises(InputError, match=r"^s\.toml: \[a\]: expected a table, got int$"):
        Table({"a": 3}, "s.toml").table("a")


def test_typed_getters_refuse_what_a_careless_parser_would_take():
    t = Table({"flag": True, "n": 3, "x": float("nan"), "p": [1.0], "s": "", "l": ["a", "a"]}, "f")
    with pytest.raises(InputError, match="expected an integer, got bool"):
        t.integer("flag", 0, 10)  # TOML true is not 1
    with pytest.raises(InputError, match=r"must be in \[4, 10\], got 3"):
        t.integer("n", 4, 10)
    with pytest.raises(InputError, match="must be finite"):
        t.number("x")
    with pytest.raises(InputError, match="expected a number, got bool"):
        t.number("flag")
    with pytest.raises(InputError, match=r"p: expected \[x, y\]"):
        t.point("p")
    with pytest.raises(InputError, match="expected a name"):
        t.string("s", nonempty=True, what="a name")
    with pytest.raises(InputError, match=r"l\[1\]: name 'a' listed twice"):
        t.string_list("l")
    assert t.integer("missing", 0, 1, default=1) == 1 and t.number("n") == 3.0


@given(
    v=st.floats(allow_nan=False, allow_infinity=False),
    lo=st.floats(-1e3, 1e3),
    width=st.floats(0.0, 1e3),
    lo_open=st.booleans(),
    hi_open=st.booleans(),
)
def test_number_accepts_exactly_the_interval(v, lo, width, lo_open, hi_open):
    hi = lo + width
    inside = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    t = Table({"v": v}, "f")
    try:
        got = t.number("v", lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
    except InputError as exc:
        assert not inside
        assert exc.key == "v"
        if abs(v) > MAX_MAGNITUDE:  # refused whatever the interval
            assert exc.reason.startswith("magnitude above")
        else:
            assert exc.reason.startswith("must be in ")
            assert exc.reason[len("must be in ")] == ("(" if lo_open else "[")
    else:
        assert inside and got == v


sigmas = st.floats(0.0, 10.0)


@given(
    st.builds(
        NoiseConfig,
        position_sigma=sigmas,
        range_sigma=sigmas,
        bearing_sigma_deg=sigmas,
        detection_range=st.one_of(st.just(math.inf), st.floats(0.1, 1e3)),
        detection_probability=st.floats(0.0, 1.0),
        accel_sigma=sigmas,
        init_velocity_sigma=st.floats(0.01, 10.0),
    )
)
def test_noise_reads_back_what_to_dict_writes(noise):
    assert NoiseConfig.from_table(Table(noise.to_dict(), "f", "noise")) == noise


@pytest.mark.parametrize(
    ("key", "value", "reason"),
    [
        ("position_sigma", -0.1, "a standard deviation must be >= 0, got -0.1"),
        ("detection_probability", 1.5, "a probability must be in [0, 1], got 1.5"),
        ("detection_range", 0.0, "must be > 0 m (or inf), got 0.0"),
        ("init_velocity_sigma", 0, "must be > 0 m/s, got 0"),
        ("loudness", 1.0, "unknown key (allowed: position_sigma, "),
    ],
)
def test_noise_table_errors(key, value, reason):
    with pytest.raises(SpecError) as err:
        NoiseConfig.from_table(Table({key: value}, "c.toml", "noise", error=SpecError))
    assert err.value.key == f"noise.{key}" and err.value.reason.startswith(reason)


def test_perturb_table_is_parsed_once_with_the_same_rules():
    p = PerturbConfig.from_table(Table({"rover_position_sigma": 2}, "c.toml", "perturb"))
    assert p == PerturbConfig(rover_position_sigma=2.0) and not p.is_zero
    with pytest.raises(InputError, match=r"perturb\.wind: unknown key"):
        PerturbConfig.from_table(Table({"wind": 1.0}, "c.toml", "perturb"))


def test_read_toml_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(SpecError, match=r"bad\.toml: not UTF-8"):
        read_toml(bad, SpecError)
    good = tmp_path / "good.toml"
    good.write_text("a = 1\n")
    assert read_toml(good) == ({"a": 1}, "a = 1\n")
