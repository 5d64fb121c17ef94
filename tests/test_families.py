"""Scenario families: boxes, determinism, geometry, and the receding negative control."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from adversaries import Chaser
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify import cli as core_cli
from avo_verify.registry import load_controller
from avo_verify.simulator import Batch, simulate
from properties.families import (
    FAMILIES,
    RECEDING_MARGIN,
    FamilyError,
    family_names,
    get_family,
)
from properties.properties import MinSeparation, NoCollision

REQUIRED = ("head-on", "crossing", "overtaking", "converging", "swarm", "goal-behind", "receding")


def unit_points(dim: int) -> st.SearchStrategy[list[float]]:
    return st.lists(st.floats(0.0, 1.0), min_size=dim, max_size=dim)


def test_the_required_families_exist_with_named_ranges() -> None:
    for name in REQUIRED:
        fam = get_family(name)
        assert fam.dim >= 3 and len(set(fam.names)) == fam.dim
        assert all(p.low < p.high and p.unit and p.doc for p in fam.params)
    assert get_family("receding").negative_control
    assert not any(get_family(n).negative_control for n in REQUIRED if n != "receding")
    assert list(FAMILIES) == family_names()
    with pytest.raises(FamilyError, match="unknown family"):
        get_family("no-such-family")


@settings(max_examples=25)
@given(st.sampled_from(sorted(FAMILIES)), st.data())
def test_every_point_of_every_box_is_a_valid_deterministic_scenario(name, data) -> None:
    fam = get_family(name)
    corner = data.draw(st.lists(st.sampled_from([0.0, 1.0]), min_size=fam.dim, max_size=fam.dim))
    points = [data.draw(unit_points(fam.dim)) for _ in range(2)] + [corner]
    scenarios = []
    for u in points:
        x = fam.from_unit(u)
        sc = fam.scenario(x)
        assert sc == fam.scenario(x)  # deterministic
        assert sc.n_obstacles == fam.n_obstacles and sc.sim.dt == fam.setup.dt
        assert sc.rover.speed == fam.setup.rover_speed
        assert np.allclose(fam.to_unit(x), np.clip(u, 0, 1))
        for o in sc.obstacles:  # validated: nothing overlaps the rover at t = 0
            assert math.dist(o.position, sc.rover.position) >= o.radius + sc.rover.radius
        scenarios.append(sc)
    assert Batch.from_scenarios(scenarios).size == 3  # one family, one batch


def test_points_outside_the_box_are_refused() -> None:
    fam = get_family("crossing")
    x = fam.center()
    x[0] = fam.params[0].high + 1.0
    with pytest.raises(FamilyError, match="outside"):
        fam.scenario(x)
    with pytest.raises(FamilyError):
        fam.scenario(fam.center()[:-1])
    with pytest.raises(FamilyError, match="missing"):
        fam.scenario({"angle": 90.0})
    assert fam.scenario(dict(zip(fam.names, fam.center(), strict=True))) == fam.scenario(
        fam.center()
    )


def test_variants_change_ranges_and_environment() -> None:
    fam = get_family("crossing").variant(name="c2", ranges={"timing": (0.0, 10.0)}, t_max=99.0)
    assert fam.name == "c2" and fam.params[3].high == 10.0 and fam.setup.t_max == 99.0
    assert fam.scenario(fam.center()).sim.t_max == 99.0
    with pytest.raises(FamilyError, match="no parameters"):
        get_family("crossing").variant(ranges={"nope": (0.0, 1.0)})
    # a receding variant whose box would break the impossibility proof is refused
    bad = get_family("receding").variant(name="r2", ranges={"ratio0": (0.5, 2.0)})
    with pytest.raises(FamilyError, match="ratio0"):
        bad.scenario(bad.lows)


def test_planted_geometry_head_on_crossing_converging() -> None:
    straight = load_controller("straight")
    # head-on on the centre line and crossing with zero timing offset: collision courses
    for name, x in (("head-on", [20.0, 0.0, 1.0]), ("crossing", [90.0, 0.6, 20.0, 0.0])):
        r = simulate(get_family(name).scenario(x), straight)
        assert r.metrics["min_separation"][0] < 0.05, name
    # offset 8 m head-on: the straight rover passes 8 m away
    r = simulate(get_family("head-on").scenario([20.0, 8.0, 1.0]), straight)
    assert r.metrics["min_separation"][0] == pytest.approx(8.0, abs=1e-6)
    # converging: the three closest approaches coincide in place and time
    fam = get_family("converging")
    sc = fam.scenario([25.0, 0.0, 90.0, 30.0, 1.0, 0.0])
    r = simulate(sc, straight, record=True)
    per = r.metrics["per_obstacle_min_separation"][0]
    assert np.all(per < 0.05)
    d = np.hypot(*(r.trajectory.obstacles[0, :, :, :2] - r.trajectory.rover[0, :, None, :2]).T)
    assert np.ptp(np.argmin(d, axis=1)) <= 1  # within one step of each other


def test_goal_behind_contains_the_exact_reversal() -> None:
    fam = get_family("goal-behind")
    x = fam.center()
    x[fam.names.index("goal_bearing")] = 180.0
    sc = fam.scenario(x)
    los = math.atan2(sc.goal.position[1], sc.goal.position[0])
    assert abs(los - sc.rover.heading) == pytest.approx(math.pi, abs=1e-12)


@pytest.mark.parametrize("family", ["receding", "receding-fast"])
def test_receding_can_never_be_violated_even_by_an_adversary(family) -> None:
    fam = get_family(family)
    rng = np.random.default_rng(20240)
    u = np.concatenate([rng.random((120, fam.dim)), rng.integers(0, 2, (8, fam.dim))])
    batch = Batch.from_scenarios(fam.scenarios(fam.from_unit(u)))
    for ctrl in (Chaser(), load_controller("straight"), load_controller("avo")):
        r = simulate(batch, ctrl)
        # the proof's bound: separation >= C_s + margin (up to round-off)
        assert MinSeparation().robustness(r).min() >= RECEDING_MARGIN - 1e-9, ctrl.name
        assert NoCollision().robustness(r).min() > 0.0
    # the bound is tight: an obstacle moving away exactly at the rover's speed, chased head
    # on from the start, keeps its initial distance
    x = np.array(
        [v if not n.startswith("ratio") else 1.0 for n, v in zip(fam.names, fam.lows, strict=True)]
    )
    x[fam.names.index("bearing0")] = 0.0
    r = simulate(fam.scenario(x), Chaser())
    assert r.metrics["per_obstacle_min_separation"][0, 0] == pytest.approx(
        fam.setup.safety + RECEDING_MARGIN, abs=1e-9
    )


def test_families_subcommand_lists_every_family_and_range(capsys) -> None:
    parser = core_cli.build_parser()
    args = parser.parse_args(["families"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    for fam in FAMILIES.values():
        assert f"{fam.name}:" in text
        for p in fam.params:
            assert f"{p.name}" in text and f"[{p.low:g}, {p.high:g}]" in text
    args = parser.parse_args(["families", "--json"])
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in doc] == list(FAMILIES)
    assert doc[0]["params"][0]["low"] == get_family(doc[0]["name"]).params[0].low
