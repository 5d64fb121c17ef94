"""Classic velocity obstacles and vo-single."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.scenario import resolve_scenario
from avo_verify.simulator import simulate
from comparators.vo import VelocityObstacle, single_cone, time_to_collision


def test_time_to_collision_analytic():
    D = np.array([10.0, 0.0])
    assert time_to_collision(D, np.array([1.0, 0.0]), 2.0) == pytest.approx(8.0)
    assert time_to_collision(D, np.array([-1.0, 0.0]), 2.0) == math.inf  # opening
    assert time_to_collision(D, np.array([0.0, 1.0]), 2.0) == math.inf  # passes at 10 m
    assert (
        time_to_collision(np.array([1.0, 0.0]), np.array([1.0, 0.0]), 2.0) == 0.0
    )  # inside, closing
    assert time_to_collision(np.array([1.0, 0.0]), np.array([-1.0, 0.0]), 2.0) == math.inf


@given(
    st.floats(-50, 50), st.floats(-50, 50), st.floats(-3, 3), st.floats(-3, 3), st.floats(0.5, 10)
)
def test_time_to_collision_is_the_first_entry(dx, dy, ux, uy, r):
    D, u = np.array([dx, dy]), np.array([ux, uy])
    t = float(time_to_collision(D, u, r))
    if math.hypot(dx, dy) <= r:
        return
    if math.isfinite(t):
        assert math.hypot(*(D - u * t)) == pytest.approx(r, rel=1e-6, abs=1e-6)
        ts = np.linspace(0, t, 50)[:-1]
        assert (np.hypot(*(D[None] - u[None] * ts[:, None]).T) >= r - 1e-9).all()
    else:
        ts = np.linspace(0, 1000, 2001)
        assert (np.hypot(*(D[None] - u[None] * ts[:, None]).T) >= r - 1e-6).all()


@pytest.mark.parametrize("name", ["crossing", "head-on", "paper", "converging"])
def test_vo_keeps_the_safety_distance(name):
    s = resolve_scenario(name)
    m = simulate(s, VelocityObstacle()).metrics
    assert m["reached_goal"][0]
    # the cone is exact for the commanded velocity; the rover's heading lag (1/c = 2 s) and
    # the 2-degree grid cost at most millimetres at these speeds
    assert m["min_separation"][0] >= s.safety.min_separation - 0.01


def test_vo_single_equals_vo_with_one_obstacle():
    s = resolve_scenario("crossing")
    a = simulate(s, VelocityObstacle(), record=True).trajectory
    b = simulate(s, single_cone(), record=True).trajectory
    np.testing.assert_array_equal(a.rover, b.rover)


def test_vo_single_ignores_the_other_cones():
    # converging: avoiding only the most dangerous cone walks into another one
    s = resolve_scenario("converging")
    single = simulate(s, single_cone()).metrics["min_separation"][0]
    full = simulate(s, VelocityObstacle()).metrics["min_separation"][0]
    assert single < s.safety.min_separation <= full + 0.01


def test_free_space_heads_for_the_goal():
    s = replace(resolve_scenario("crossing"), obstacles=())
    m = simulate(s, VelocityObstacle()).metrics
    assert m["reached_goal"][0] and m["mode_switches"][0] == 0
    assert m["path_efficiency"][0] == pytest.approx(1.0, abs=1e-9)
