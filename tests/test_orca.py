"""The ORCA comparator: RVO2 velocities to headings, the adapter, closed-loop behaviour."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from closed_loop import crossing_run
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.controller import Observation
from avo_verify.guidance import los_heading
from avo_verify.registry import load_controller
from avo_verify.scenario import Obstacle, resolve_scenario
from avo_verify.simulator import Batch, simulate
from comparators.orca import HIDDEN, ORCA, velocity_to_heading

# ORCA's constraints are imposed on velocities once per step; RVO2 computes in single
# precision. In the crossing encounter the rover, the faster body, ends on the C_s circle to
# within micrometres; 1 mm is a loose bound that a non-avoiding rover (0 m) fails by metres.
SEP_TOL = 1e-3
V, VO = 0.044444444444444446, 0.02777777777777778


def _observation(scen, psi=None, visible=None, speed=None):
    """The scenario's first observation, built by hand (NaN rows where not visible)."""
    b = Batch.from_scenarios([scen])
    rover = b.rover0.copy()
    if psi is not None:
        rover[0, 2] = psi
    m = b.n_obstacles
    vis = np.ones((1, m), dtype=bool) if visible is None else np.asarray(visible).reshape(1, m)
    return Observation(
        t=0.0,
        dt=b.dt,
        rover=rover,
        goal=b.goal.copy(),
        goal_radius=b.goal_radius.copy(),
        obstacles=np.where(vis[..., None], b.obstacles0, np.nan),
        covariances=np.zeros((1, m, 4, 4)),
        visible=vis,
        obstacle_radii=b.obstacle_radii.copy(),
        rover_radius=b.rover_radius.copy(),
        speed=b.speed.copy() if speed is None else np.array([speed]),
        c=b.c.copy(),
        omega_max=b.omega_max.copy(),
        safety_distance=b.safety_distance.copy(),
        active=np.ones(1, dtype=bool),
    )


def _head_on():
    return resolve_scenario("head-on").with_obstacles(
        (Obstacle(position=(8.0, 0.3), heading_deg=180.0, speed=VO, radius=1.0),)
    )


@pytest.mark.parametrize(
    ("vx", "vy", "psi", "expected"),
    [
        (1.0, 0.0, 0.0, 0.0),
        (0.0, 2.0, 0.0, math.pi / 2),
        # exactly opposite: unwrap_near's tie rule takes the branch below the heading
        (-1.0, 1e-30, 0.0, -math.pi),
        (-1.0, -1e-30, 0.0, -math.pi),
        (0.0, 1.0, 6 * math.pi + 0.1, 6 * math.pi + math.pi / 2),
        (1.0, -1.0, -4 * math.pi, -4 * math.pi - math.pi / 4),
        (-1.0, -0.1, 3.0, math.atan2(-0.1, -1.0) + 2 * math.pi),
        # -pi/2 is 3.34 rad behind 1.77 rad; its branch 3 pi/2 is 2.94 rad ahead
        (0.0, -1.0, 0.5 * math.pi + 0.2, 1.5 * math.pi),
        # RVO2's answer for the head-on configuration of _head_on (recorded from pyrvo 0.4.3)
        (0.03162586688995361, -0.017261741682887077, 0.0, -0.49962129427938407),
    ],
)
def test_velocity_to_heading_known_values(vx, vy, psi, expected):
    assert float(velocity_to_heading(vx, vy, psi)) == pytest.approx(expected, abs=1e-12)


@given(
    st.floats(-1.0, 1.0).filter(lambda u: abs(u) > 1e-6),
    st.floats(-1.0, 1.0),
    st.floats(-50.0, 50.0),
)
def test_velocity_to_heading_points_along_the_velocity_near_psi(vx, vy, psi):
    h = float(velocity_to_heading(vx, vy, psi))
    n = math.hypot(vx, vy)
    assert math.cos(h) == pytest.approx(vx / n, abs=1e-9)
    assert math.sin(h) == pytest.approx(vy / n, abs=1e-9)
    assert abs(h - psi) <= math.pi + 1e-9


def test_adapter_commands_the_direction_of_rvo2s_velocity():
    """A hand-built RVO2 run of the same bodies gives the velocity; the adapter's command is
    its direction on the branch of the (wound-up) current heading."""
    import pyrvo

    scen = _head_on()
    cs = scen.safety.min_separation
    sim = pyrvo.RVOSimulator(1.0, 60.0, 1, 240.0, 240.0, cs / 2, V, pyrvo.Vector2(0.0, 0.0))
    sim.add_agent((0.0, 0.0))
    sim.add_agent((8.0, 0.3))
    sim.set_agent_radius(1, cs / 2)
    sim.set_agent_velocity(0, (V, 0.0))
    sim.set_agent_pref_velocity(0, (V, 0.0))
    sim.set_agent_velocity(1, (-VO, 0.0))
    sim.set_agent_pref_velocity(1, (-VO, 0.0))
    sim.set_agent_max_speed(1, VO)
    sim.do_step()
    vx, vy = sim.get_agent_velocity(0).to_tuple()
    assert vy < 0.0 and math.hypot(vx, vy) < V  # it turns right and slows down

    orca = ORCA()
    orca.reset(1)
    psi = 6 * math.pi  # three turns wound up: same direction as 0
    out = orca.act(_observation(scen, psi=psi))
    assert out.tau[0] == pytest.approx(psi + math.atan2(vy, vx), abs=1e-6)
    assert out.mode[0] == 1 and not out.info["fallback"][0]
    # RVO2's combined radius of the pair is the safety distance
    rvo = orca._sims[0]
    assert rvo.get_agent_radius(0) + rvo.get_agent_radius(1) == pytest.approx(cs)


def test_invisible_obstacles_are_hidden_from_rvo2():
    scen = _head_on()
    orca = ORCA()
    orca.reset(1)
    obs = _observation(scen, visible=[False])
    out = orca.act(obs)
    los = los_heading(obs.rover, obs.goal)[0]
    assert out.tau[0] == pytest.approx(los, abs=1e-7)
    assert out.mode[0] == 0
    assert orca._sims[0].get_agent_position(1).to_tuple()[0] > HIDDEN / 2


def test_zero_velocity_keeps_the_los_heading_and_is_flagged():
    scen = _head_on()
    orca = ORCA()
    orca.reset(1)
    obs = _observation(scen, psi=0.3, speed=0.0)  # a rover that cannot move: no direction
    out = orca.act(obs)
    assert out.info["fallback"][0]
    assert out.tau[0] == pytest.approx(los_heading(obs.rover, obs.goal)[0], abs=1e-12)


def test_free_space_reaches_goal_on_the_los():
    scen = resolve_scenario("goal-behind").with_obstacles(())
    res = simulate(scen, load_controller("orca"), record=True)
    m = res.episode_metrics(0)
    assert m["reached_goal"] and m["fallback_steps"] == 0
    tr = res.trajectory
    run = np.flatnonzero(np.isfinite(tr.tau[0]))
    los = los_heading(tr.rover[0, run], np.broadcast_to(scen.goal.position, (run.size, 2)))
    # the preferred velocity is feasible: RVO2 returns it (single precision)
    assert np.abs(np.angle(np.exp(1j * (tr.tau[0, run] - los)))).max() < 1e-6
    assert (tr.mode[0, run] == 0).all()


def test_keeps_the_safety_distance_against_a_crossing_obstacle():
    res, _ = crossing_run(ORCA(), SEP_TOL, record=True)
    assert (res.trajectory.mode[0] == 1).any()


def test_non_reciprocal_obstacles_are_under_avoided():
    """Documented weakness: RVO2 lets the rover take half of the avoidance; the overtaken
    obstacle does not take the other half, so the rover passes inside C_s (by centimetres
    here, not metres). A radius split that does not sum to C_s would change both numbers."""
    scen = resolve_scenario("overtaking")
    m = simulate(scen, ORCA()).episode_metrics(0)
    assert scen.safety.min_separation - 0.5 < m["min_separation"] < scen.safety.min_separation
    wider = simulate(scen, ORCA(rover_share=0.5, time_horizon=60.0)).episode_metrics(0)
    assert wider["reached_goal"]


def test_one_simulator_per_episode_and_batch_rows_independent():
    scen = resolve_scenario("crossing")
    batch = Batch.repeat(scen, 2)
    moved = batch.obstacles0.copy()
    moved[1, 0, :2] = (200.0, 200.0)  # episode 1: the obstacle far away
    batch = replace(batch, obstacles0=moved, n_steps=np.full(2, 600))
    orca = ORCA()
    res = simulate(batch, orca, record=True)
    assert len(orca._sims) == 2 and orca._sims[0] is not orca._sims[1]
    alone = simulate(replace(Batch.repeat(scen, 1), n_steps=np.full(1, 600)), ORCA(), record=True)
    np.testing.assert_array_equal(res.trajectory.tau[0], alone.trajectory.tau[0])
    assert (res.trajectory.mode[1, :600] == 0).all()
