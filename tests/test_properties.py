"""Named properties and STL properties over simulated trajectories.

The robustness of an STL property built on the extracted signals is checked against an
independent RTAMT evaluation of the same formula on the same signals; the named properties are
checked against the metrics they must equal exactly and against their sampled STL
counterparts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rtamt_oracle import rtamt_robustness

from avo_verify.registry import load_controller
from avo_verify.runner import basic_properties
from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario
from avo_verify.simulator import Batch, simulate
from properties.families import get_family
from properties.properties import (
    PROPERTY_NAMES,
    SIGNALS,
    AllOf,
    AnyOf,
    BoundedTurnRate,
    MinSeparation,
    NoChattering,
    Property,
    PropertyError,
    ReachGoal,
    STLProperty,
    available_properties,
    chattering_clusters,
    get_property,
    trajectory_signals,
)
from properties.stl import Signal, always, eventually

SEP, GOAL, TURN = Signal("separation_margin"), Signal("goal_margin"), Signal("turn_rate")
FORMULAS = {
    "safe_reach": always(SEP >= 0.0) & eventually(GOAL >= 0.0),
    "bounded_window": always(Signal("clearance") >= 0.0, (0.0, 30.0))
    | eventually(Signal("goal_distance") <= 45.0, (5.0, 60.0)),
    "turn_or_far": always((TURN <= 0.3) | (Signal("separation") >= 12.0)),
    "heading_speed": eventually(
        (Signal("heading_error") <= 0.05) & (Signal("speed") >= 0.4), (0.0, 20.0)
    ),
}


def _batch(family: str, xs: list[list[float]]):
    fam = get_family(family)
    return Batch.from_scenarios([fam.scenario(x) for x in xs])


# --------------------------------------------------------------------------------------
# STL properties against RTAMT
# --------------------------------------------------------------------------------------


@settings(max_examples=6)
@given(
    st.lists(
        st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
        min_size=2,
        max_size=3,
    ),
    st.sampled_from(["straight", "avo", "vo"]),
)
def test_stl_property_equals_rtamt_on_simulated_episodes(points, method) -> None:
    fam = get_family("head-on-fast")
    batch = Batch.from_scenarios([fam.scenario(fam.from_unit(p)) for p in points])
    result = simulate(batch, load_controller(method), record=True)
    signals, t, valid = trajectory_signals(result)
    assert set(signals) == set(SIGNALS)
    for name, formula in FORMULAS.items():
        ours = STLProperty(name, formula).robustness(result)
        assert ours.shape == (batch.size,)
        for b in range(batch.size):
            n = int(valid[b].sum())
            assert valid[b, :n].all() and not valid[b, n:].any()  # a prefix
            cut = {k: v[b, :n] for k, v in signals.items()}
            theirs = float(rtamt_robustness(formula, cut, t[:n])[0])
            assert math.isclose(ours[b], theirs, rel_tol=0, abs_tol=1e-9), (name, b)


def test_signals_are_the_true_geometry() -> None:
    """Separation, goal distance and turn rate recomputed by hand from the trajectory."""
    result = simulate(resolve_scenario("crossing"), load_controller("avo"), record=True)
    signals, _, valid = trajectory_signals(result)
    traj = result.trajectory
    k = int(np.flatnonzero(valid[0])[-1]) // 2
    x, y, psi = traj.rover[0, k]
    ox, oy = traj.obstacles[0, k, 0, :2]
    assert signals["separation"][0, k] == pytest.approx(math.hypot(ox - x, oy - y), abs=1e-12)
    assert signals["separation_margin"][0, k] == pytest.approx(
        math.hypot(ox - x, oy - y) - 5.0, abs=1e-12
    )
    assert signals["goal_distance"][0, k] == pytest.approx(math.hypot(50 - x, -y), abs=1e-12)
    c = result.batch.c[0]
    assert signals["turn_rate"][0, k] == pytest.approx(c * abs(traj.tau[0, k] - psi), abs=1e-12)
    # the largest sampled heading rate is the simulator's max_turn_rate (the start-of-step
    # rate is the maximum of an exponential step)
    assert signals["turn_rate"][0][valid[0]].max() == pytest.approx(
        result.metrics["max_turn_rate"][0], rel=1e-12
    )
    assert signals["speed"][0, k] == pytest.approx(result.batch.speed[0], rel=1e-3)


# --------------------------------------------------------------------------------------
# Named properties
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["straight", "avo"])
def test_named_properties_equal_the_runner_exactly(method) -> None:
    scenarios = [resolve_scenario(n) for n in BUILTIN_SCENARIOS if n != "swarm"]
    by_m: dict[int, list] = {}
    for s in scenarios:
        by_m.setdefault(s.n_obstacles, []).append(s)
    for group in by_m.values():
        result = simulate(Batch.from_scenarios(group), load_controller(method))
        rob = {
            n: get_property(n).robustness(result)
            for n in ("min_separation", "no_collision", "reach_goal")
        }
        for b in range(len(group)):
            ref = basic_properties(result, b)
            for name, r in rob.items():
                assert r[b] == ref[name]["robustness"], (name, b)  # bit for bit
            assert rob["min_separation"][b] == (
                result.metrics["min_separation"][b] - group[b].safety.min_separation
            )


def test_named_min_separation_is_continuous_and_stl_separation_is_sampled() -> None:
    """A fast head-on pass whose closest approach is mid-step: the sampled STL property
    overestimates the separation, the named property does not."""
    from avo_verify.scenario import Obstacle

    sc = resolve_scenario("head-on")
    v = sc.rover.speed
    # an obstacle at 30 v closes 1.38 m per step; the pass is 1 m to the side at t = 40.5 s,
    # and the samples on either side see sqrt(1 + 0.69^2) = 1.21 m
    closing = v + 30 * v
    obs = Obstacle(position=(closing * 40.5, 1.0), heading_deg=180.0, speed=30 * v, radius=0.2)
    sc = sc.with_obstacles((obs,))
    result = simulate(sc, load_controller("straight"), record=True)
    named = MinSeparation().robustness(result)[0]
    sampled = STLProperty("s", always(SEP >= 0.0)).robustness(result)[0]
    assert named == pytest.approx(1.0 - 5.0, abs=1e-6)
    assert sampled == pytest.approx(math.hypot(1.0, closing / 2) - 5.0, abs=1e-3)
    assert sampled > named + 0.2  # the samples both miss the closest point


def test_bounded_turn_rate() -> None:
    result = simulate(resolve_scenario("goal-behind"), load_controller("straight"), record=True)
    # turning around from heading 0 to the goal behind: c |tau - psi| = 0.5 * pi at t = 0
    rate = result.metrics["max_turn_rate"][0]
    assert rate == pytest.approx(0.5 * math.pi, rel=1e-9)
    assert BoundedTurnRate(2.0).robustness(result)[0] == pytest.approx(2.0 - rate)
    assert get_property("bounded_turn_rate:0.25").robustness(result)[0] == pytest.approx(
        0.25 - rate
    )
    assert not get_property("bounded_turn_rate").holds(result)[0]
    stl = STLProperty("turn", always(TURN <= 2.0)).robustness(result)[0]
    assert stl == pytest.approx(2.0 - rate, abs=1e-12)


def test_chattering_clusters_and_encounters() -> None:
    t = np.arange(12) * 10.0  # s
    mode = np.array([[0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, -1], [0, 1, 0, 1, 0, 1, 0, 0, 0, 0, 1, 0]])
    clusters = chattering_clusters(mode, t, settle_time=30.0)
    # switches at t = 10 and 50 are 40 s apart: two encounters of one switch each
    assert clusters[0] == [1, 1]
    # 10, 20, 30, 40, 50, 60 s: one encounter of 6; then 100, 110 s: one of 2
    assert clusters[1] == [6, 2]
    assert chattering_clusters(mode, t, settle_time=50.0)[0] == [2]


@pytest.mark.parametrize(("method", "chatters"), [("avo", False), ("avo-paper", True)])
def test_no_chattering_on_the_head_on_scenario(method, chatters) -> None:
    result = simulate(resolve_scenario("head-on"), load_controller(method), record=True)
    prop = NoChattering()
    rob = prop.robustness(result)[0]
    sizes = chattering_clusters(result.trajectory.mode, result.trajectory.t, prop.settle_time)[0]
    assert sum(sizes) == result.metrics["mode_switches"][0]  # every switch in one encounter
    assert rob == 2 - max(sizes, default=0)
    assert (rob < 0) == chatters


def test_composition_and_registry() -> None:
    batch = _batch("head-on", [[10.0, 0.0, 1.0], [30.0, 8.0, 0.5]])
    result = simulate(batch, load_controller("straight"), record=True)
    a, b = MinSeparation(), ReachGoal()
    ra, rb = a.robustness(result), b.robustness(result)
    assert np.array_equal((a & b).robustness(result), np.minimum(ra, rb))
    assert np.array_equal((a | b).robustness(result), np.maximum(ra, rb))
    assert np.array_equal((~a).robustness(result), -ra)
    both = get_property("safe_and_reach")
    assert isinstance(both, AllOf) and np.array_equal(both.robustness(result), np.minimum(ra, rb))
    assert isinstance(a | b, AnyOf) and (a & b).name == "(min_separation & reach_goal)"
    assert ra[0] < 0 < ra[1]  # on collision course / passing 8 m to the side
    for name in PROPERTY_NAMES:
        assert name in available_properties()
        assert isinstance(get_property(name), Property)
    loaded = get_property("properties.properties:MinSeparation")
    assert np.array_equal(loaded.robustness(result), ra)


@pytest.mark.parametrize(
    "spec",
    [
        "nope",
        "min_separation:3",
        "bounded_turn_rate:x",
        "bounded_turn_rate:-1",
        "no_such_module_xyz:prop",
        "properties.properties:SIGNALS",
    ],
)
def test_bad_property_specs(spec) -> None:
    with pytest.raises(PropertyError):
        get_property(spec)


def test_stl_property_rejects_unknown_signals_and_needs_a_trajectory() -> None:
    with pytest.raises(PropertyError, match="unknown signals"):
        STLProperty("bad", always(Signal("altitude") >= 0.0))
    result = simulate(resolve_scenario("head-on"), load_controller("straight"))
    with pytest.raises(PropertyError, match="record=True"):
        STLProperty("ok", always(SEP >= 0.0)).robustness(result)
