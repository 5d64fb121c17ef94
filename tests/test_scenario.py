"""Scenario files: schema, lossless round trip, built-ins, and every kind of bad file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scenario_text import edit, scenario_toml

from avo_verify.scenario import (
    BUILTIN_SCENARIOS,
    Goal,
    Obstacle,
    Rover,
    Safety,
    Scenario,
    ScenarioError,
    SimSettings,
    dumps_scenario,
    load_scenario,
    resolve_scenario,
    save_scenario,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

GOOD = "\n" + scenario_toml("t", goal=(50.0, 0.0), t_max=100.0, speed=0.05, goal_radius=0.5,
                            min_separation=5.0, obstacles=[(20.0, 5.0, -90.0, 0.02)])  # fmt: skip


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_good_file_parses(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.name == "t"
    assert s.rover.speed == 0.05
    assert s.obstacles[0].velocity == pytest.approx((0.0, -0.02))
    assert s.sim.n_steps == 100


@pytest.mark.parametrize(
    ("mutation", "key", "reason"),
    [
        (edit("c = 0.5", "c = 0.5\ncolour = 1"), "rover.colour", "unknown key"),
        (lambda t: "extra = 3\n" + t, "extra", "unknown key"),
        (edit("speed = 0.05", 'speed = "fast"'), "rover.speed", "expected a number"),
        (edit("speed = 0.05", "speed = true"), "rover.speed", "expected a number"),
        (edit("speed = 0.02", "speed = -0.02"), "obstacles[0].speed", ">= 0"),
        (edit("radius = 0.5", "radius = -0.5"), "goal.radius", "> 0"),
        (edit("radius = 1.0\n[goal]", "radius = -1.0\n[goal]"), "rover.radius", ">= 0"),
        (edit("[sim]\ndt = 1.0\nt_max = 100.0\n", ""), "[sim]", "missing required table"),
        (edit("min_separation = 5.0", "min_separation = nan"), "safety.min_separation", "finite"),
        (edit("dt = 1.0", "dt = 0.0"), "sim.dt", ">= 1e-06 s"),
        (edit("dt = 1.0", "dt = -1.0"), "sim.dt", ">= 1e-06 s"),
        (edit("[20.0, 5.0]", "[1.0, 0.5]"), "obstacles[0].position", "overlaps the rover"),
        (edit("[20.0, 5.0]", "[20.0]"), "obstacles[0].position", "expected [x, y]"),
        (edit("heading_deg = 0.0\n", ""), "rover.heading_deg", "missing required key"),
        (edit("c = 0.5", "c = 0.0"), "rover.c", "> 0"),
        (edit("t_max = 100.0", "t_max = inf"), "sim.t_max", "finite"),
    ],
)
def test_bad_values_name_file_key_and_reason(tmp_path, mutation, key, reason):
    p = write(tmp_path, mutation(GOOD))
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert str(p) in msg
    assert err.value.key == key
    assert reason in msg


def test_not_toml(tmp_path):
    p = write(tmp_path, "this is [not toml")
    with pytest.raises(ScenarioError, match="not valid TOML") as err:
        load_scenario(p)
    assert str(p) in str(err.value)


def test_missing_file_and_unknown_name():
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario("/nonexistent/x.toml")
    with pytest.raises(ScenarioError, match="not a built-in scenario"):
        resolve_scenario("no-such-scenario")


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_builtins_load_and_round_trip(name, tmp_path):
    s = resolve_scenario(name)
    assert s.name == name and s.description
    p = tmp_path / f"{name}.toml"
    save_scenario(s, p)
    assert load_scenario(p) == s


def test_paper_example_is_the_builtin_and_marked_reconstructed():
    shipped = load_scenario(EXAMPLES / "paper.toml")
    assert shipped == resolve_scenario("paper")
    assert "RECONSTRUCTED" in shipped.description
    assert shipped.rover.position == (0.0, 0.0) and shipped.goal.position == (50.0, 0.0)
    assert shipped.rover.speed == pytest.approx(0.16 / 3.6)
    assert all(o.speed == pytest.approx(0.1 / 3.6) for o in shipped.obstacles)
    assert shipped.n_obstacles == 3


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-3, 1e3, allow_nan=False)
heading = st.floats(-3600, 3600)  # the schema's range: ten turns


@st.composite
def scenarios(draw):
    rover = Rover(
        position=(draw(finite), draw(finite)),
        heading_deg=draw(heading),
        speed=draw(positive),
        c=draw(positive),
        radius=draw(st.floats(0, 10)),
        omega_max=draw(st.one_of(st.none(), positive)),
    )
    obstacles = []
    for _ in range(draw(st.integers(0, 4))):
        r = draw(st.floats(0, 5))
        ang = draw(st.floats(0, 2 * math.pi))
        dist = rover.radius + r + draw(st.floats(0.01, 100))
        pos = (rover.position[0] + dist * math.cos(ang), rover.position[1] + dist * math.sin(ang))
        obstacles.append(Obstacle(pos, draw(heading), draw(st.floats(0, 100)), r))
    dt = draw(positive)
    return Scenario(
        rover=rover,
        goal=Goal((draw(finite), draw(finite)), draw(positive)),
        safety=Safety(draw(st.floats(0, 100))),
        sim=SimSettings(dt, dt * draw(st.integers(1, 1000))),
        obstacles=tuple(obstacles),
        name=draw(st.text(max_size=20)),
        description=draw(st.text(max_size=40)),
    )


@given(scenarios())
def test_save_load_is_lossless(s):
    import tomllib

    from avo_verify.scenario import parse_scenario

    text = dumps_scenario(s)
    back = parse_scenario(tomllib.loads(text), "<round-trip>")
    assert back == s
