"""Hypothesis strategies: every corner case is generated, tagged and really is what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import find, given, settings
from hypothesis import strategies as st

import properties.strategies as strategies_module
from avo_verify.geometry import wrap_angle
from avo_verify.registry import load_controller
from avo_verify.simulator import Batch, simulate
from properties.families import get_family
from properties.strategies import (
    BETWEEN_SAMPLES,
    COINCIDENT,
    CORNER_CASES,
    DROPOUTS,
    FASTER_OBSTACLE,
    HEADING_PI,
    PERFECT,
    ZERO_RELATIVE_VELOCITY,
    Case,
    case_sensor,
    cases,
    corner_tags,
    family_cases,
    noise_configs,
    scenarios,
    simulate_case,
)

_FOUND: dict[str, Case] = {}


def find_corner(tag: str) -> Case:
    """The simplest case with a corner tag, under the ci profile's example budget (a bare
    ``settings()`` inherits it) and without the example database."""
    _FOUND[tag] = find(cases(), lambda c: tag in c.tags, settings=settings(database=None))
    return _FOUND[tag]


def found(tag: str) -> Case:
    """:func:`find_corner`, reusing a case found earlier in this process."""
    return _FOUND[tag] if tag in _FOUND else find_corner(tag)


@pytest.fixture
def events(monkeypatch) -> list[str]:
    """Every ``hypothesis.event`` the strategies emit."""
    seen: list[str] = []
    monkeypatch.setattr(strategies_module, "event", seen.append)
    return seen


@pytest.mark.parametrize("tag", CORNER_CASES)
def test_every_corner_case_is_generated_and_reported(tag, events) -> None:
    case = find_corner(tag)  # drawn here, with the event recorder in place
    assert tag in corner_tags(case.scenario, case.noise)  # the tag is a fact, not a label
    assert f"corner: {tag}" in events


def test_events_match_the_tags(events) -> None:
    seen_tags: list[frozenset[str]] = []

    @given(cases())
    def collect(case: Case) -> None:
        seen_tags.append(case.tags)

    collect()
    reported = {e.removeprefix("corner: ") for e in events}
    drawn = set().union(*seen_tags)
    assert drawn <= reported and drawn  # each drawn tag was reported
    assert reported - drawn <= {"none"} | set(CORNER_CASES)


def _straight_result(case: Case, record: bool = True):
    return simulate_case(case, load_controller("straight"), record=record)


def test_corner_cases_are_what_they_claim() -> None:
    found_ = {tag: found(tag) for tag in CORNER_CASES}
    r = found_[ZERO_RELATIVE_VELOCITY].scenario
    rv = (r.rover.speed * math.cos(r.rover.heading), r.rover.speed * math.sin(r.rover.heading))
    assert any(o.velocity == rv for o in r.obstacles)
    f = found_[FASTER_OBSTACLE].scenario
    assert max(o.speed for o in f.obstacles) > f.rover.speed
    h = found_[HEADING_PI].scenario
    los = math.atan2(h.goal.position[1], h.goal.position[0])
    assert abs(float(wrap_angle(h.rover.heading - los))) == math.pi
    c = found_[COINCIDENT].scenario
    states = [(o.position, o.velocity) for o in c.obstacles]
    assert len(set(states)) < len(states)
    # between samples: the continuous minimum is below every sampled distance
    b = found_[BETWEEN_SAMPLES]
    res = _straight_result(b)
    traj = res.trajectory
    d = np.hypot(*(traj.obstacles[0, ..., :2] - traj.rover[0, :, None, :2]).transpose(2, 0, 1))
    sampled = d[traj.active[0]].min()
    assert res.metrics["min_separation"][0] < sampled - 1e-6
    # dropouts: the controller does not always see the truth (missed, or coasting tracks)
    dz = found_[DROPOUTS]
    assert dz.noise.detection_probability < 1.0 and dz.scenario.n_obstacles >= 1
    res = _straight_result(dz)
    est, true = res.trajectory.estimates[0, :-1], res.trajectory.obstacles[0, :-1]
    assert not np.array_equal(est, true)
    perfect = _straight_result(Case(dz.scenario))
    assert np.array_equal(perfect.trajectory.estimates[0, :-1], true)


@settings(max_examples=15)
@given(scenarios())
def test_scratch_scenarios_are_valid_and_batchable(sc) -> None:
    assert 15.0 <= math.hypot(*sc.goal.position) <= 40.0 + 1e-9
    assert sc.n_obstacles <= 4
    for o in sc.obstacles:
        assert math.dist(o.position, sc.rover.position) >= o.radius + sc.rover.radius
    assert Batch.from_scenarios([sc, sc]).size == 2


@settings(max_examples=10)
@given(st.sampled_from(["swarm", "converging", "crossing-wide"]), st.data())
def test_family_cases_stay_in_the_family(name, data) -> None:
    fam = get_family(name)
    case = data.draw(family_cases(name))
    assert case.family == name and len(case.params) == fam.dim
    assert np.all(fam.lows <= case.params) and np.all(case.params <= fam.highs)
    full = fam.scenario(case.params)
    assert 1 <= case.scenario.n_obstacles <= fam.n_obstacles
    assert set(case.scenario.obstacles) <= set(full.obstacles)  # a subset of the family's
    assert case.scenario.rover == full.rover and case.scenario.goal == full.goal


@settings(max_examples=8)
@given(family_cases("head-on-fast", noise=noise_configs()))
def test_noisy_cases_replay_identically_alone_and_in_a_batch(case) -> None:
    """Per-episode noise streams: a case gives the same numbers alone and in any batch."""
    other = Case(case.scenario, case.noise, case.noise_seed + 1)
    alone = simulate_case(case, load_controller("avo"))
    batch = Batch.from_scenarios([other.scenario, case.scenario, other.scenario])
    together = simulate(
        batch,
        load_controller("avo"),
        sensor=case_sensor(case.noise),
        seeds=np.array([other.noise_seed, case.noise_seed, other.noise_seed + 5]),
    )
    for key in ("min_separation", "goal_distance_min", "mode_switches", "path_length"):
        assert alone.metrics[key][0] == together.metrics[key][1], key


def test_perfect_sensing_is_the_default_and_cases_validate_arguments() -> None:
    case = find(family_cases("crossing"), lambda c: True, settings=settings(database=None))
    assert case.noise == PERFECT and corner_tags(case.scenario) == case.tags - {DROPOUTS}
    with pytest.raises(ValueError):
        cases(max_obstacles=1)
    with pytest.raises(ValueError):
        cases(corner_weight=1.5)
