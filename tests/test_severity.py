"""The severity metrics against closed forms: two straight lines with a lateral offset.

The rover drives along the x axis at ``v`` (a goal straight ahead: :class:`StraightLine` never
turns), an obstacle comes the other way at ``u`` on the line ``y = h``. The relative position
is ``(x0 - (u + v) t, h)``: the minimum separation is ``h``, the relative speed ``u + v``, the
time inside ``C_s`` is ``2 sqrt(C_s^2 - h^2) / (u + v)`` and, from the state at step ``k``,
the time to collision is ``(x0 - (u + v) k dt - sqrt(R^2 - h^2)) / (u + v)`` when ``h < R``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scenarios import origin_scenario

from avo_verify.advance import inside_interval, time_to_collision, union_length
from avo_verify.guidance import StraightLine
from avo_verify.registry import load_controller
from avo_verify.scenario import Obstacle, resolve_scenario
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import Batch, simulate
from avo_verify.tracks import Track

SEVERITY = ("violation_depth", "time_inside_cs", "cpa_relative_speed", "ttc_min")
RADIUS = 0.5  # rover and obstacle: R = 1 m


def head_on(x0, h, u, v, cs, dt=1.0, extra=()):
    obstacles = [Obstacle((x0, h), 180.0, u, RADIUS), *extra]
    goal = (v * 4.0 * x0 / (u + v) + 50.0, 0.0)  # far beyond the encounter
    t_max = dt * math.ceil(3.0 * x0 / (u + v) / dt)
    return origin_scenario(
        goal, v, RADIUS, min_separation=cs, t_max=t_max, dt=dt, obstacles=obstacles
    )


def closed_form(x0, h, u, v, cs, dt, steps):
    w = u + v
    depth = max(cs - h, 0.0)
    inside = 2.0 * math.sqrt(cs * cs - h * h) / w if h < cs else 0.0
    ttc = math.nan
    if h < 2 * RADIUS:
        half = math.sqrt((2 * RADIUS) ** 2 - h * h)
        taus = []
        for k in range(steps):
            gap = x0 - w * k * dt  # x of the relative position at step k
            if abs(gap) <= half:
                taus.append(0.0)
            elif gap > half:
                taus.append((gap - half) / w)
        ttc = min(taus) if taus else math.nan
    return {"violation_depth": depth, "time_inside_cs": inside, "cpa_relative_speed": w,
            "ttc_min": ttc}  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    x0=st.floats(10.0, 60.0),
    h=st.floats(0.0, 6.0),
    u=st.floats(0.1, 2.0),
    v=st.floats(0.1, 2.0),
    cs=st.floats(1.5, 5.0),
    dt=st.sampled_from([0.25, 1.0, 20.0 / 9.0]),
    fused=st.booleans(),
)
def test_head_on_with_lateral_offset_matches_the_closed_form(x0, h, u, v, cs, dt, fused):
    assume(abs(h - 2 * RADIUS) > 1e-6 and abs(h - cs) > 1e-6)  # no tangency: a rounding's call
    s = head_on(x0, h, u, v, cs, dt)
    m = simulate(s, StraightLine(), fused=fused).metrics
    want = closed_form(x0, h, u, v, cs, dt, int(m["steps"][0]))
    assert m["min_separation"][0] == pytest.approx(h, abs=1e-9)
    assert bool(m["violated"][0]) == (h < cs)
    for key in SEVERITY:
        got = float(m[key][0])
        if math.isnan(want[key]):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(want[key], rel=1e-9, abs=1e-9), key


def test_a_graze_and_a_hit_differ_in_every_severity_column():
    graze = simulate(head_on(30.0, 4.9, 1.0, 1.0, 5.0), StraightLine()).metrics
    hit = simulate(head_on(30.0, 0.0, 1.0, 1.0, 5.0), StraightLine()).metrics
    assert graze["violated"][0] and hit["violated"][0]
    assert graze["violation_depth"][0] == pytest.approx(0.1)
    assert hit["violation_depth"][0] == pytest.approx(5.0)
    assert hit["time_inside_cs"][0] == pytest.approx(5.0)  # 2 * 5 m at 2 m/s
    assert graze["time_inside_cs"][0] < 1.0
    assert math.isnan(graze["ttc_min"][0])  # 4.9 m beside: never within R = 1 m
    assert hit["ttc_min"][0] == 0.0  # a step starts inside R


def test_two_overlapping_circles_count_their_time_once():
    # two obstacles on the same line 1 m apart: inside C_s of either from the first entry to
    # the last exit, (2 * 5 + 1) m of relative path at 2 m/s
    second = Obstacle((31.0, 0.0), 180.0, 1.0, RADIUS)
    m = simulate(head_on(30.0, 0.0, 1.0, 1.0, 5.0, extra=(second,)), StraightLine()).metrics
    assert m["time_inside_cs"][0] == pytest.approx(11.0 / 2.0)
    far = Obstacle((60.0, 0.0), 180.0, 1.0, RADIUS)  # disjoint: the times add
    m2 = simulate(head_on(30.0, 0.0, 1.0, 1.0, 5.0, extra=(far,)), StraightLine()).metrics
    assert m2["time_inside_cs"][0] == pytest.approx(10.0)


def test_a_recorded_track_gives_the_constant_velocity_numbers():
    # the same head-on obstacle as a recorded track (sampled every 0.7 s): the track path's
    # pieces and split steps must give the same four numbers
    x0, h, u, v, cs = 30.9, 0.8, 1.0, 1.0, 5.0
    ts = np.arange(0.0, 40.0, 0.7)
    track = Track(id=1, t=tuple(ts), xy=tuple((x0 - u * t, h) for t in ts), radius=RADIUS)
    cv = simulate(head_on(x0, h, u, v, cs), StraightLine()).metrics
    s = origin_scenario((150.0, 0.0), v, RADIUS, min_separation=cs, t_max=39.0, tracks=(track,))
    tr = simulate(s, StraightLine()).metrics
    for key in SEVERITY:
        assert tr[key][0] == pytest.approx(cv[key][0], rel=1e-9, abs=1e-9), key
    assert tr["ttc_min"][0] == pytest.approx(0.15) and tr["time_inside_cs"][0] > 4.9


@settings(max_examples=200, deadline=None)
@given(
    d=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    g=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    r=st.floats(0.1, 10.0),
)
def test_inside_interval_agrees_with_a_dense_evaluation(d, g, r):
    lo, hi = inside_interval(d[0], d[1], g[0], g[1], r)
    s = np.linspace(0.0, 1.0, 2001)
    dist = np.hypot(d[0] + g[0] * s, d[1] + g[1] * s)
    inside = dist < r
    if lo >= hi:
        assert not (dist < r - 1e-6).any()
    else:
        assert (dist[(s > lo + 1e-6) & (s < hi - 1e-6)] < r + 1e-9).all()
        assert not (dist[(s < lo - 1e-6) | (s > hi + 1e-6)] < r - 1e-9).any()
        assert inside.any() or hi - lo < 1e-3


@settings(max_examples=200, deadline=None)
@given(
    p=st.tuples(st.floats(-30, 30), st.floats(-30, 30)),
    w=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    r=st.floats(0.1, 5.0),
)
def test_time_to_collision_is_the_first_touch(p, w, r):
    tau = time_to_collision(p[0], p[1], w[0], w[1], r)
    if math.hypot(*p) <= r:
        assert tau == 0.0
    elif math.isinf(tau):
        # never closer than r: the closest approach of the ray stays outside
        vv = w[0] ** 2 + w[1] ** 2
        t = max(-(p[0] * w[0] + p[1] * w[1]) / vv, 0.0) if vv > 0 else 0.0
        assert math.hypot(p[0] + w[0] * t, p[1] + w[1] * t) >= r * (1 - 1e-9)
    else:
        assert math.hypot(p[0] + w[0] * tau, p[1] + w[1] * tau) == pytest.approx(r, rel=1e-7)
        before = np.linspace(0.0, tau, 200)[:-1]
        assert (np.hypot(p[0] + w[0] * before, p[1] + w[1] * before) > r * (1 - 1e-9)).all()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(0, 5)), max_size=8))
def test_union_length_is_the_measure_of_the_union(rows):
    buf = np.array([[a, a + w] for a, w in rows], dtype=float).reshape(-1, 2)
    grid = np.linspace(-10.0, 15.0, 25001)
    covered = np.zeros(grid.shape, dtype=bool)
    for a, b in buf:
        covered |= (grid >= a) & (grid < b)
    got = union_length(buf.copy(), buf.shape[0])
    assert got == pytest.approx(covered.sum() * (grid[1] - grid[0]), abs=2e-3 * (len(rows) + 1))


def test_the_two_loops_agree_on_the_severity_columns_under_noise():
    s = resolve_scenario("paper")
    batch = Batch.repeat(s, 3)
    out = {}
    for fused in (True, False):
        sensor = NoisySensor(NoiseConfig(position_sigma=0.5, detection_range=40.0))
        out[fused] = simulate(
            batch, load_controller("avo"), sensor=sensor, seeds=np.arange(3), fused=fused
        ).metrics
    for key in SEVERITY:
        np.testing.assert_array_equal(out[True][key], out[False][key])
    assert (out[True]["cpa_relative_speed"] > 0).all()
