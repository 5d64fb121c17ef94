"""Geometry: CPA conventions, invariances, analytic cases, angles, the LOS frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.geometry import (
    cpa,
    from_los_frame,
    los_frame,
    segment_closest,
    unwrap_near,
    wrap_angle,
    wrap_angle_xy,
)

coord = st.floats(-1e3, 1e3, allow_nan=False)
speed = st.floats(-10, 10, allow_nan=False)
vec = st.tuples(coord, coord)
vel = st.tuples(speed, speed)
angle = st.floats(-math.pi, math.pi)


def rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_head_on_convention():
    # obstacle 10 m ahead on +x, closing at 1 m/s: CPA in 10 s at distance 0
    t, d = cpa(np.array([10.0, 0.0]), np.array([-1.0, 0.0]))
    assert t == pytest.approx(10.0)
    assert d == pytest.approx(0.0, abs=1e-12)


def test_separating_case_has_negative_tcpa_and_current_distance():
    t, d = cpa(np.array([10.0, 3.0]), np.array([1.0, 0.0]))
    assert t == pytest.approx(-10.0)
    assert d == pytest.approx(math.hypot(10.0, 3.0))


def test_zero_relative_velocity():
    t, d = cpa(np.array([3.0, 4.0]), np.zeros(2))
    assert t == 0.0
    assert d == pytest.approx(5.0)


def test_crossing_at_known_geometry():
    # rover at origin moving +x at 1 m/s; obstacle at (20, -15) moving +y at 0.5 m/s
    D = np.array([20.0, -15.0])
    V = np.array([0.0, 0.5]) - np.array([1.0, 0.0])
    t, d = cpa(D, V)
    # |D + V t|^2 = (20 - t)^2 + (-15 + 0.5 t)^2, minimised at t = (20 + 7.5) / 1.25 = 22
    assert t == pytest.approx(22.0)
    assert d == pytest.approx(math.hypot(20 - 22, -15 + 11))


def test_any_leading_shape_and_broadcasting():
    rng = np.random.default_rng(0)
    D = rng.normal(size=(4, 3, 2))
    V = rng.normal(size=(3, 2))
    t, d = cpa(D, V)
    assert t.shape == d.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            ti, di = cpa(D[i, j], V[j])
            assert t[i, j] == ti and d[i, j] == di


def test_rejects_wrong_trailing_dimension():
    with pytest.raises(ValueError):
        cpa(np.zeros((3, 3)), np.zeros((3, 3)))


@given(vec, vel, vec, vel, vec, angle)
def test_cpa_invariant_under_translation_and_rotation(pr, vr, po, vo, shift, theta):
    pr, vr, po, vo, shift = map(np.asarray, (pr, vr, po, vo, shift))
    t0, d0 = cpa(po - pr, vo - vr)
    R = rot(theta)
    t1, d1 = cpa(R @ (po + shift) - R @ (pr + shift), R @ vo - R @ vr)
    scale = 1.0 + float(np.abs(po - pr).max())
    assert d1 == pytest.approx(d0, rel=1e-9, abs=1e-9 * scale)
    if float(np.dot(vo - vr, vo - vr)) > 1e-6:
        assert t1 == pytest.approx(t0, rel=1e-7, abs=1e-7 * scale)


@given(vec, vel)
def test_dcpa_never_above_current_distance_when_approaching(D, V):
    D, V = np.asarray(D), np.asarray(V)
    t, d = cpa(D, V)
    if t >= 0:
        assert d <= math.hypot(*D) * (1 + 1e-12) + 1e-12


@given(vec, vel)
def test_dcpa_is_the_minimum_over_future_times(D, V):
    D, V = np.asarray(D), np.asarray(V)
    t, d = cpa(D, V)
    ts = np.linspace(0, max(2 * abs(float(t)), 1.0), 201)
    sampled = np.hypot(*(D[None] + V[None] * ts[:, None]).T)
    assert d <= sampled.min() * (1 + 1e-9) + 1e-9


def test_segment_closest_finds_a_pass_between_samples():
    # relative position goes from (-1, 0.5) to (1, 0.5): closest 0.5 at the middle
    s, d = segment_closest(np.array([-1.0, 0.5]), np.array([1.0, 0.5]))
    assert s == pytest.approx(0.5)
    assert d == pytest.approx(0.5)
    # both ends far, the endpoints alone would say 1.118
    assert d < math.hypot(1.0, 0.5)


@given(vec, vec)
def test_segment_closest_bounded_by_endpoints(a, b):
    a, b = np.asarray(a), np.asarray(b)
    s, d = segment_closest(a, b)
    assert 0.0 <= s <= 1.0
    assert d <= min(math.hypot(*a), math.hypot(*b)) + 1e-9
    pts = a[None] + (b - a)[None] * np.linspace(0, 1, 101)[:, None]
    assert d <= np.hypot(*pts.T).min() + 1e-9


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_equivalence(a):
    w = float(wrap_angle(a))
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


_EDGES = [math.pi * k + d for k in (-3, -1, 1, 3) for d in (-1e-15, 0.0, 1e-15)]


@given(st.floats(-1e4, 1e4) | st.sampled_from([*_EDGES, -0.0, 0.0, math.nan]))
def test_wrap_angle_xy_gives_numpys_bits(a):
    # the kernel skips fmod inside [-pi, pi): it must still be numpy's floored remainder
    want = float(wrap_angle(a))
    got = float(wrap_angle_xy(a))
    assert (math.isnan(want) and math.isnan(got)) or got.hex() == want.hex()


@given(st.floats(-100, 100), st.floats(-100, 100))
def test_unwrap_near_picks_the_nearest_branch(a, ref):
    u = float(unwrap_near(a, ref))
    assert abs(u - ref) <= math.pi + 1e-9
    k = (u - a) / (2 * math.pi)
    assert k == pytest.approx(round(k), abs=1e-7)


def test_unwrap_across_pi():
    # desired heading just across the +-pi cut from a heading of 3.1 rad
    assert float(unwrap_near(-3.1, 3.1)) == pytest.approx(2 * math.pi - 3.1)
    # heading that has turned twice around: the branch follows it
    assert float(unwrap_near(0.1, 4 * math.pi)) == pytest.approx(4 * math.pi + 0.1)


@given(vec, vec, st.lists(vec, min_size=1, max_size=5))
def test_los_frame_puts_goal_on_x_axis_and_inverts(origin, target, pts):
    origin, target = np.asarray(origin), np.asarray(target)
    if math.dist(origin, target) < 1e-6:
        return
    P = np.asarray(pts)
    local, axis = los_frame(np.vstack([P, target]), origin, target)
    assert local[-1, 1] == pytest.approx(0.0, abs=1e-6)
    assert local[-1, 0] == pytest.approx(math.dist(origin, target), rel=1e-9)
    # distances preserved, round trip exact
    np.testing.assert_allclose(
        np.hypot(*local[:-1].T), np.hypot(*(P - origin).T), rtol=1e-9, atol=1e-9
    )
    back = from_los_frame(local, origin, axis)
    np.testing.assert_allclose(back[:-1], P, rtol=1e-9, atol=1e-7)
