"""AVO: the circle rules, the switch, the paper variant, and closed-loop properties."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scenarios import origin_scenario

from avo_verify.adaptive_vo import AdaptiveVO, AdaptiveVOParams, adaptive_circle, paper_variant
from avo_verify.guidance import StraightLine
from avo_verify.scenario import Obstacle, resolve_scenario
from avo_verify.simulator import simulate

CS = 5.0


def circle(obstacles, *, velocity=(1.0, 0.0), params=None, goal=(100.0, 0.0)):
    obs = np.asarray(obstacles, dtype=float)[None]
    return adaptive_circle(
        np.zeros((1, 2)),
        np.asarray([velocity], dtype=float),
        np.asarray([goal], dtype=float),
        obs,
        np.ones(obs.shape[:2], dtype=bool),
        np.array([CS]),
        params or AdaptiveVOParams(),
    )


@pytest.mark.slow
def test_rule1_close_obstacle_is_inside():
    c = circle([[3.0, 3.0, 1.0, 0.0]])  # 4.24 m away, moving with the rover: DCPA = 4.24
    assert c.inside[0, 0] and c.count[0] == 1


def test_rule3_dcpa_versus_the_papers_literal_point():
    # a head-on obstacle 40 m ahead: DCPA = 0, but its CPA point is 20 m from the rover now
    obs = [[40.0, 0.0, -1.0, 0.0]]
    assert circle(obs).inside[0, 0]
    assert not circle(obs, params=AdaptiveVOParams.paper()).inside[0, 0]


def test_rule2_transitive_versus_once():
    # obstacle 0 on a collision course; 1 and 2 a chain at 1.8 C_s spacing, far off the path
    obs = [
        [40.0, 0.0, -1.0, 0.0],
        [40.0, 9.0, 0.0, 1.0],
        [40.0, 18.0, 0.0, 1.0],
    ]
    trans = circle(obs)
    once = circle(obs, params=replace(AdaptiveVOParams(), rule2="once"))
    assert list(trans.inside[0]) == [True, True, True]
    assert list(once.inside[0]) == [True, True, False]
    # H grows with the chain: |y| of the farthest inside obstacle + C_s
    assert trans.radius[0] >= 18.0 + CS
    assert once.radius[0] >= 9.0 + CS


def test_rule4_predicted_position_at_tcpa_d():
    # d: head-on at 40 m, TCPA_d = 20 s, meeting at x = 20. Obstacle 1 sits still at (20, 4):
    # 4 m from where the rover will be at TCPA_d, 20.4 m from where it is now. With the
    # DCPA reading of rule 3, rule 4 adds nothing (a position within d_safe at a future time
    # means DCPA < d_safe), so isolate it under the literal rule 3.
    obs = [[40.0, 0.0, -1.0, 0.0], [20.0, 4.0, 0.0, 0.0]]
    literal3 = replace(AdaptiveVOParams(), rule3="point")
    assert list(circle(obs, params=literal3).inside[0]) == [True, True]
    current = replace(literal3, rule4="current")
    assert list(circle(obs, params=current).inside[0]) == [False, False]
    # and under the default rule 3 both are inside anyway
    assert list(circle(obs).inside[0]) == [True, True]


def test_radius_and_centre_for_a_single_head_on_obstacle():
    c = circle([[40.0, 0.0, -1.0, 0.0]])
    # CPA at t = 20 s, obstacle then at x = 20: x_mc = 20, H = 0 + C_s, W = |40 - 20| + C_s
    assert c.danger[0] == 0
    assert c.center_x[0] == pytest.approx(20.0)
    assert c.cpa_y[0] == pytest.approx(0.0)
    assert c.radius[0] == pytest.approx(20.0 + CS)
    assert c.d_s[0] == pytest.approx(20.0)


def test_no_visible_obstacle_gives_an_empty_circle():
    c = adaptive_circle(
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.array([[10.0, 0.0]]),
        np.full((1, 2, 4), np.nan),
        np.zeros((1, 2), dtype=bool),
        np.array([CS]),
    )
    assert c.count[0] == 0 and c.danger[0] == -1 and c.radius[0] == 0.0


def test_invalid_option_is_rejected():
    with pytest.raises(ValueError, match="rule3"):
        AdaptiveVOParams(rule3="nearest")


def test_paper_variant_is_a_different_reading():
    a, p = AdaptiveVO().describe(), paper_variant().describe()
    differing = {k for k in a if a[k] != p[k]} - {"variant"}
    assert {"rule3", "rule2", "rule4", "cone_angle", "hold_side", "assess_velocity"} <= differing


def free_space(goal, heading_deg, **kw):
    obstacles = kw.get("obstacles", ())
    limits = {"min_separation": CS, "t_max": 3000.0}
    return origin_scenario(
        goal, 0.0444, 1.5, heading_deg=heading_deg, obstacles=obstacles, **limits
    )


@pytest.mark.slow
@given(st.floats(-math.pi, math.pi), st.floats(5.0, 60.0), st.floats(-180.0, 180.0))
def test_avo_without_obstacles_equals_straight(bearing, dist, heading):
    s = free_space((dist * math.cos(bearing), dist * math.sin(bearing)), heading)
    a = simulate(s, AdaptiveVO(), record=True)
    b = simulate(s, StraightLine(), record=True)
    np.testing.assert_array_equal(a.trajectory.rover, b.trajectory.rover)
    np.testing.assert_array_equal(a.trajectory.tau, b.trajectory.tau)
    assert a.metrics["mode_switches"][0] == 0


def test_avo_with_only_distant_obstacles_equals_straight():
    far = (Obstacle((0.0, 500.0), 90.0, 0.03, 1.0),)
    s = free_space((40.0, 0.0), 0.0, obstacles=far)
    a = simulate(s, AdaptiveVO(), record=True)
    b = simulate(s, StraightLine(), record=True)
    np.testing.assert_array_equal(a.trajectory.rover, b.trajectory.rover)


@given(
    st.one_of(st.sampled_from([math.pi, -math.pi, 0.0]), st.floats(-math.pi, math.pi)),
    st.sampled_from([0.0, 1e-9, -1e-9]),
)
@pytest.mark.slow
def test_goal_behind_turns_once_never_spins(heading, offset):
    # the goal is exactly (or within round-off of) straight behind the rover
    bearing = heading + math.pi + offset
    s = free_space((30 * math.cos(bearing), 30 * math.sin(bearing)), math.degrees(heading))
    r = simulate(s, AdaptiveVO(), record=True)
    k = np.flatnonzero(r.trajectory.active[0])
    psi = r.trajectory.rover[0, k, 2]
    assert r.metrics["reached_goal"][0]
    # one half turn: total variation of the heading about pi, and it ends about pi away
    assert np.abs(np.diff(psi)).sum() <= math.pi + 0.2
    assert abs(psi[-1] - psi[0]) == pytest.approx(math.pi, abs=0.2)


@pytest.mark.parametrize("name", ["paper", "head-on", "crossing", "overtaking", "goal-behind"])
def test_avo_keeps_the_safety_distance_on_builtins(name):
    s = resolve_scenario(name)
    m = simulate(s, AdaptiveVO()).metrics
    assert m["reached_goal"][0]
    assert m["min_separation"][0] >= s.safety.min_separation
    # the side is held: no chattering between the modes
    assert m["mode_switches"][0] <= 12


def test_straight_really_collides_on_the_paper_scenario():
    # the reconstruction puts obstacles on collision courses: avoidance is needed there
    m = simulate(resolve_scenario("paper"), StraightLine()).metrics
    assert m["collided"][0]


def test_avo_is_deterministic_and_batch_independent():
    s = resolve_scenario("swarm")
    one = simulate(s, AdaptiveVO()).metrics["min_separation"]
    from avo_verify.simulator import Batch

    many = simulate(Batch.repeat(s, 3), AdaptiveVO()).metrics["min_separation"]
    assert np.all(many == one[0])


def _compare_episode(episode: int):
    """Episode ``episode`` of ``avo-verify compare paper`` (seed 0, 0.5 m noise): its scenario
    and sensor, as the campaign runs them."""
    import tomli_w

    from avo_verify.campaign import parse_spec
    from avo_verify.campaign.episodes import episode_scenario
    from avo_verify.sensing import NoisySensor
    from avo_verify.tomlspec import SpecDocument
    from reports.compare import build_compare_spec

    doc, base = build_compare_spec("paper", methods=["avo-ua"], noise_sigma=0.5, seed=0)
    spec = parse_spec(SpecDocument(doc, "compare", base, tomli_w.dumps(doc)))
    plan = spec.plan()
    return episode_scenario(plan, episode), NoisySensor(plan.noise, plan.seed)


@pytest.mark.parametrize("fused", [True, False])
def test_avo_ua_reaches_the_goal_where_a_stale_track_made_it_circle(fused):
    # episode 9 of the paper comparison at 0.5 m noise: uncapped, the coasted track of an
    # obstacle out of the detection range grows a margin of tens of metres, the circle holds
    # rover and goal, and avo-ua circles the goal at 6 m until t_max (160 m driven)
    from avo_verify.adaptive_vo import uncertainty_aware

    scenario, _ = _compare_episode(9)
    runs = {}
    for cap in (None, 1.0):
        _, sensor = _compare_episode(9)
        ctl = uncertainty_aware(max_margin_ratio=cap)
        runs[cap] = simulate(scenario, ctl, sensor=sensor, seeds=np.array([9]), fused=fused).metrics
    assert not runs[None]["reached_goal"][0]  # the failure this test guards against
    assert runs[None]["goal_distance_min"][0] > 5.0
    assert runs[1.0]["reached_goal"][0]
    assert not runs[1.0]["violated"][0]


def test_the_margin_cap_binds_only_beyond_it():
    from avo_verify.adaptive_vo import uncertainty_aware

    with pytest.raises(ValueError, match="max_margin_ratio"):
        uncertainty_aware(max_margin_ratio=-1.0)
    assert uncertainty_aware().describe()["max_margin_ratio"] == 1.0
    assert "literal" in uncertainty_aware(max_margin_ratio=None).describe()["margin_cap"]
    # a cap far above every margin changes nothing, bit for bit
    scenario, _ = _compare_episode(3)
    out = []
    for cap in (None, 1e6):
        _, sensor = _compare_episode(3)
        m = simulate(
            scenario, uncertainty_aware(max_margin_ratio=cap), sensor=sensor, seeds=np.array([3])
        ).metrics
        out.append((m["time_to_goal"][0], m["min_separation"][0], m["path_length"][0]))
    assert out[0] == out[1]
