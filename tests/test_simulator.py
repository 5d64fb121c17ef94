"""The batched simulator: continuous separation, goal entry, metrics, batch == singles."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenarios import origin_scenario

from avo_verify.controller import ControlOutput
from avo_verify.guidance import StraightLine
from avo_verify.registry import load_controller
from avo_verify.scenario import Obstacle, SimSettings, resolve_scenario
from avo_verify.simulator import (
    METRIC_NAMES,
    WALL_METRIC_NAMES,
    Batch,
    ControllerError,
    simulate,
)


def make(obstacles=(), *, dt=1.0, t_max=100.0, speed=1.0, goal=(50.0, 0.0), heading=0.0):
    kw = {"min_separation": 2.0, "heading_deg": heading, "dt": dt, "t_max": t_max}
    return origin_scenario(goal, speed, 0.5, obstacles=obstacles, **kw)


def test_head_on_pass_between_samples_is_exact():
    # the obstacle passes 1 m beside the rover's line, closing at 3 m/s; with dt = 20/9 s the
    # closest approach (t = 10/3 s) falls midway between two samples, which both see 3.48 m
    s = make([Obstacle((10.0, 1.0), 180.0, 2.0, 0.25)], dt=20.0 / 9.0, t_max=8.0)
    r = simulate(s, StraightLine(), record=True)
    assert r.metrics["min_separation"][0] == pytest.approx(1.0, abs=1e-12)
    assert r.metrics["min_separation_time"][0] == pytest.approx(10.0 / 3.0, abs=1e-12)
    sampled = np.hypot(*(r.trajectory.obstacles[0, :, 0, :2] - r.trajectory.rover[0, :, :2]).T)
    assert sampled.min() > 3.0


def test_collided_and_violated_use_their_own_thresholds():
    s = make([Obstacle((10.0, 1.0), 180.0, 2.0, 0.25)], dt=20.0 / 9.0, t_max=8.0)
    r = simulate(s, StraightLine())
    # distance 1 m: above the radii sum 0.75 m (no collision), below C_s = 2 m (violated)
    assert not r.metrics["collided"][0]
    assert r.metrics["violated"][0]
    s2 = replace(s, obstacles=(Obstacle((10.0, 0.5), 180.0, 2.0, 0.25),))
    r2 = simulate(s2, StraightLine())
    assert r2.metrics["collided"][0]


def test_goal_entry_time_and_path_length_on_a_straight_line():
    s = make(speed=2.0, goal=(21.0, 0.0), dt=1.0)
    r = simulate(s, StraightLine())
    m = r.metrics
    # enters the 0.5 m goal circle at x = 20.5, t = 10.25 s, in the middle of a step
    assert m["reached_goal"][0]
    assert m["time_to_goal"][0] == pytest.approx(10.25)
    assert m["path_length"][0] == pytest.approx(20.5)
    assert m["path_efficiency"][0] == pytest.approx(1.0)
    assert m["steps"][0] == 11
    assert m["goal_distance_min"][0] == pytest.approx(0.0, abs=1e-9)


def test_timeout_is_not_reached():
    s = make(speed=1.0, goal=(1000.0, 0.0), t_max=10.0)
    m = simulate(s, StraightLine()).metrics
    assert not m["reached_goal"][0]
    assert math.isnan(m["time_to_goal"][0]) and math.isnan(m["path_efficiency"][0])
    assert m["steps"][0] == 10
    assert m["path_length"][0] == pytest.approx(10.0)


def test_turning_metrics_are_computed_not_constant():
    behind = make(goal=(-20.0, 0.0), heading=0.0, t_max=200.0)
    ahead = make(goal=(20.0, 0.0), heading=0.0, t_max=200.0)
    mb = simulate(behind, StraightLine()).metrics
    ma = simulate(ahead, StraightLine()).metrics
    assert ma["control_effort"][0] == pytest.approx(0.0, abs=1e-20)
    assert ma["max_turn_rate"][0] == 0.0
    assert mb["control_effort"][0] > 0.1 and mb["max_turn_rate"][0] > 0.5
    assert mb["path_efficiency"][0] < ma["path_efficiency"][0]


def test_metrics_have_every_contract_name():
    r = simulate(resolve_scenario("paper"), load_controller("avo"))
    for k in METRIC_NAMES:
        assert r.metrics[k].shape == (1,)
    em = r.episode_metrics(0)
    assert set(em) == set(METRIC_NAMES + WALL_METRIC_NAMES)
    assert all(k.endswith("_wall") for k in WALL_METRIC_NAMES)
    assert not any(k.endswith("_wall") for k in METRIC_NAMES)


obstacle_st = st.builds(
    Obstacle,
    position=st.tuples(st.floats(5, 60), st.floats(-30, 30)),
    heading_deg=st.floats(-180, 180),
    speed=st.floats(0, 0.08),
    radius=st.floats(0.2, 2.0),
)


@given(
    st.lists(st.lists(obstacle_st, min_size=2, max_size=2), min_size=2, max_size=5),
    st.sampled_from(["avo", "avo-paper", "straight", "vo"]),
)
def test_batch_equals_single_episode_runs(obstacle_sets, method):
    base = resolve_scenario("paper")
    scs = [replace(base, obstacles=tuple(o), sim=SimSettings(1.0, 300.0)) for o in obstacle_sets]
    batch = simulate(Batch.from_scenarios(scs), load_controller(method))
    for b, s in enumerate(scs):
        single = simulate(s, load_controller(method))
        for k in METRIC_NAMES:
            np.testing.assert_array_equal(batch.metrics[k][b], single.metrics[k][0], err_msg=k)


def test_recorded_trajectory_agrees_with_metrics():
    r = simulate(resolve_scenario("crossing"), load_controller("avo"), record=True)
    tr = r.trajectory
    k = np.flatnonzero(tr.active[0])
    chords = np.hypot(*np.diff(tr.rover[0, k, :2], axis=0).T)
    # the path length is the sum of chords up to the goal entry inside the last step
    assert r.metrics["path_length"][0] <= chords.sum() + 1e-9
    assert r.metrics["path_length"][0] >= chords[:-1].sum() - 1e-9
    sampled = np.hypot(*(tr.obstacles[0, k, 0, :2] - tr.rover[0, k, :2]).T).min()
    assert r.metrics["min_separation"][0] <= sampled + 1e-12
    assert r.metrics["mode_switches"][0] == int((np.diff(tr.mode[0, k[:-1]]) != 0).sum())


class _Bad:
    name = "bad"

    def __init__(self, tau):
        self._tau = tau

    def reset(self, n, seed=None):
        pass

    def act(self, obs):
        return ControlOutput(tau=self._tau(obs), mode=np.zeros(obs.n_episodes, dtype=np.int8))


@pytest.mark.parametrize(
    ("tau", "match"),
    [
        (lambda obs: np.full(obs.n_episodes, np.nan), "non-finite"),
        (lambda obs: np.zeros(obs.n_episodes + 1), "shape"),
        (lambda obs: 1 / 0, "ZeroDivisionError"),
    ],
)
def test_bad_controller_output_is_reported(tau, match):
    with pytest.raises(ControllerError, match=match):
        simulate(make(), _Bad(tau))


def test_controller_cannot_mutate_the_observation():
    class Mutator(_Bad):
        def act(self, obs):
            obs.rover[:, 0] = 0.0
            return super().act(obs)

    with pytest.raises(ControllerError, match="read-only"):
        simulate(make(), Mutator(lambda obs: np.zeros(obs.n_episodes)))


@settings(max_examples=40, deadline=None)
@given(
    x=st.lists(st.floats(0.0, 1e4), min_size=1, max_size=300),
    steps=st.lists(st.integers(0, 300), min_size=1, max_size=40),
)
def test_wall_time_quantiles_are_numpys_percentiles_of_each_prefix(x, steps):
    from avo_verify.simulator import _compute_time_metrics

    xs = np.asarray(x)
    n = np.minimum(np.asarray(steps, dtype=np.int64), xs.size)
    got = _compute_time_metrics(xs, n)
    for j, k in enumerate(n):
        want = np.percentile(xs[:k], [50.0, 99.0]) if k else (np.nan, np.nan)
        np.testing.assert_allclose(
            [got["step_compute_us_median_wall"][j], got["step_compute_us_p99_wall"][j]],
            want,
            rtol=1e-12,
        )
