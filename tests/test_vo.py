"""Classic velocity obstacles and vo-single."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.scenario import resolve_scenario
from avo_verify.simulator import simulate
from avo_verify.velocity_obstacle import ttc_xy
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


_COORD = st.floats(-50, 50) | st.sampled_from([0.0, -0.0, 1.0, -1.0])


@given(_COORD, _COORD, st.floats(-3, 3) | st.just(0.0), st.floats(-3, 3) | st.just(0.0),
       st.floats(0.5, 10) | st.just(1.0))  # fmt: skip
def test_the_compiled_time_to_collision_gives_numpys_bits(dx, dy, ux, uy, r):
    # the controller and the fused loop decide with ttc_xy; the vectorised form is the spec
    want = float(time_to_collision(np.array([dx, dy]), np.array([ux, uy]), r))
    assert ttc_xy(dx, dy, ux, uy, r).hex() == want.hex()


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


def _full_grid_choice(obs, ctrl):
    """The vectorised form of the search (every heading against every cone, then the first
    admissible in grid order, else the latest first collision): the oracle of the compiled
    search, which stops at the first admissible heading."""
    from avo_verify.guidance import los_heading

    heads = los_heading(obs.rover, obs.goal)[:, None] + ctrl._offsets[None, :]
    v = obs.speed[:, None, None] * np.stack([np.cos(heads), np.sin(heads)], axis=-1)
    D = obs.obstacles[:, None, :, :2] - obs.rover[:, None, None, :2]
    u = v[:, :, None, :] - obs.obstacles[:, None, :, 2:4]
    radius = obs.safety_distance[:, None] + ctrl.margin(obs)
    ttc = time_to_collision(D, u, radius[:, None, :])
    ttc = np.where(obs.visible[:, None, :], ttc, np.inf)
    if ctrl.single:
        keep = np.arange(obs.n_obstacles)[None, :] == np.argmin(ttc[:, 0, :], axis=1)[:, None]
        ttc = np.where(keep[:, None, :], ttc, np.inf)
    first = ttc.min(axis=2, initial=np.inf)
    ok = first > ctrl.time_horizon
    return np.where(ok.any(axis=1), np.argmax(ok, axis=1), np.argmax(first, axis=1)), ok.any(1)


_OBSTACLE = st.tuples(
    st.floats(-30, 30),
    st.floats(-30, 30),
    st.floats(-0.1, 0.1),
    st.floats(-0.1, 0.1),
    st.booleans(),
)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(_OBSTACLE, min_size=1, max_size=5),
    st.floats(-3.2, 3.2),
    st.sampled_from([VelocityObstacle(), single_cone(), VelocityObstacle(time_horizon=30.0)]),
)
def test_the_search_stops_where_the_full_grid_would_choose(obstacles, psi, ctrl):
    from avo_verify.controller import Observation

    m = len(obstacles)
    est = np.array([[o[:4] for o in obstacles]])
    visible = np.array([[o[4] for o in obstacles]])
    est[~visible] = np.nan
    obs = Observation(
        t=0.0, dt=1.0, rover=np.array([[0.0, 0.0, psi]]), obstacles=est,
        covariances=np.zeros((1, m, 4, 4)), visible=visible, active=np.ones(1, dtype=bool),
        goal=np.array([[40.0, 5.0]]), speed=np.array([0.0444]), c=np.array([0.5]),
        omega_max=np.array([np.inf]), safety_distance=np.array([5.0]),
        goal_radius=np.array([1.0]), obstacle_radii=np.ones((1, m)), rover_radius=np.array([1.0]),
    )  # fmt: skip
    want, admissible = _full_grid_choice(obs, ctrl)
    out = ctrl.act(obs)
    mode = np.where(want == 0, 0, 1)
    np.testing.assert_array_equal(out.mode, mode)
    np.testing.assert_array_equal(out.info["no_admissible"], ~admissible)
    # the command is the chosen heading on the branch nearest the current one
    heading = np.arctan2(5.0, 40.0) + ctrl._offsets[want[0]]
    turn = (heading - psi + np.pi) % (2 * np.pi) - np.pi
    assert out.tau[0] == pytest.approx(psi + turn, abs=1e-12)
