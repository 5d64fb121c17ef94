"""The interval primitives and the rover-step enclosure of ``properties.certify`` against
python-flint's arbitrary-precision balls (``arb``, ``acb.integral``), on drawn inputs with the
edges (endpoints, zero, multiples of pi/2, the branch cut) included.

An enclosure ``[lo, hi]`` passes when the exact value's ball lies inside it, for the
endpoints and for points drawn inside the interval, and when the float64 value the simulator
computes (libm through numba, numpy here) lies inside it too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

flint = pytest.importorskip("flint")
from flint import acb, arb, ctx  # noqa: E402

from avo_verify.model import rover_step_xy  # noqa: E402
from properties.certify import interval as iv  # noqa: E402
from properties.certify.dynamics import (  # noqa: E402
    RoverStep,
    segment_distance_lower,
    unwrap_near,
    wrap_angle,
)
from properties.certify.interval import Iv  # noqa: E402

ctx.prec = 200


def _inside(ball: arb, lo: float, hi: float) -> bool:
    """The exact value (an ``arb`` ball, radius ~1e-60 relative at 200 bits) is not certainly
    outside ``[lo, hi]``: a violation of even 1e-40 would be detected."""
    assert ball.rad() < 1e-40 * (1.0 + abs(float(ball.mid())))
    return not bool(ball < arb(lo)) and not bool(ball > arb(hi))


finite = st.floats(-50.0, 50.0, allow_nan=False, allow_subnormal=True)
EDGES = [0.0, -0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, 2 * math.pi, 1e-300, -1e-300]
edgy = st.one_of(finite, st.sampled_from(EDGES))


def _interval(a: float, w: float) -> Iv:
    return Iv.of(np.array([a]), np.array([a + abs(w)]))


def _points(x: Iv, u: list[float]) -> list[float]:
    lo, hi = float(x.lo[0]), float(x.hi[0])
    return [lo, hi, *(lo + (hi - lo) * t for t in u)]


UNIT = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=4)


@settings(max_examples=300, deadline=None)
@given(a=edgy, w=st.one_of(st.just(0.0), st.floats(0.0, 7.0)), u=UNIT)
def test_sin_cos_enclose_arb(a, w, u):
    x = _interval(a, w)
    for name in ("sin", "cos"):
        r = getattr(iv, name)(x)
        lo, hi = float(r.lo[0]), float(r.hi[0])
        for p in _points(x, u):
            assert _inside(getattr(arb(p), name)(), lo, hi), (name, a, w, p, lo, hi)
            assert lo <= getattr(math, name)(p) <= hi


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-700.0, 700.0), w=st.floats(0.0, 5.0), u=UNIT)
def test_exp_encloses_arb(a, w, u):
    x = _interval(a, w)
    r = iv.exp(x)
    for p in _points(x, u):
        if math.isfinite(r.hi[0]):
            assert _inside(arb(p).exp(), float(r.lo[0]), float(r.hi[0]))
            assert r.lo[0] <= math.exp(p) <= r.hi[0]


@settings(max_examples=200, deadline=None)
@given(a=st.floats(0.0, 1e6), w=st.floats(0.0, 10.0), u=UNIT)
def test_sqrt_encloses_arb(a, w, u):
    x = _interval(a, w)
    r = iv.sqrt(x)
    for p in _points(x, u):
        assert _inside(arb(p).sqrt(), float(r.lo[0]), float(r.hi[0]))


@settings(max_examples=300, deadline=None)
@given(x0=edgy, y0=edgy, wx=st.floats(0.0, 3.0), wy=st.floats(0.0, 3.0), u=UNIT, v=UNIT)
def test_atan2_and_hypot_enclose_arb(x0, y0, wx, wy, u, v):
    X, Y = _interval(x0, wx), _interval(y0, wy)
    r, ok = iv.atan2(Y, X)
    h = iv.sqrt(X.sqr() + Y.sqr())
    for px in _points(X, u):
        for py in _points(Y, v):
            if ok[0] or (px, py) != (0.0, 0.0):
                exact = arb.atan2(arb(py), arb(px))
                assert _inside(exact, float(r.lo[0]), float(r.hi[0])), (px, py, r, ok)
                assert r.lo[0] <= math.atan2(py, px) <= r.hi[0]
            hyp = (arb(px) ** 2 + arb(py) ** 2).sqrt()
            assert _inside(hyp, float(h.lo[0]), float(h.hi[0]))
            assert h.lo[0] <= math.hypot(px, py) <= h.hi[0]


def test_atan2_flags_the_branch_cut_and_the_origin():
    _, ok = iv.atan2(
        Iv.of([-0.1, 0.0, 0.5], [0.1, 0.0, 0.6]), Iv.of([-3.0, 0.0, -1.0], [-2.0, 0.0, 1.0])
    )
    assert list(ok) == [False, False, True]


@settings(max_examples=300, deadline=None)
@given(a=st.floats(-40.0, 40.0), w=st.floats(0.0, 1.0), b=st.floats(-40.0, 40.0), u=UNIT)
def test_wrap_and_unwrap_enclose_the_float_kernel(a, w, b, u):
    from avo_verify.geometry import wrap_angle_xy

    x = _interval(a, w)
    r, ok = wrap_angle(x)
    ref = Iv.point(b, (1,))
    t, ok2 = unwrap_near(x, ref)
    for p in _points(x, u):
        if ok[0]:
            assert r.lo[0] <= wrap_angle_xy(p) <= r.hi[0]
        if ok2[0]:
            assert t.lo[0] <= b + wrap_angle_xy(p - b) <= t.hi[0]


def _integral(tau: float, e1: float, c: float, dt: float, trig: str) -> acb:
    def f(s, analytic):
        arg = acb(tau) + acb(e1) * (-acb(c) * s).exp()
        return arg.cos() if trig == "cos" else arg.sin()

    return acb.integral(f, 0, dt)


@settings(max_examples=80, deadline=None)
@given(
    tau=st.floats(-4.0, 4.0),
    e1=st.one_of(st.floats(-0.5, 0.5), st.floats(-3.5, 3.5), st.sampled_from([0.0, 0.5, -0.5])),
    c=st.floats(0.05, 2.0),
    dt=st.sampled_from([0.1, 0.5, 1.0, 2.0]),
    v=st.floats(0.01, 2.0),
)
def test_rover_step_encloses_the_exact_integral_and_the_float_step(tau, e1, c, dt, v):
    psi0 = tau + e1
    step = RoverStep(c, dt)
    P = lambda z: Iv.point(z, (1,))  # noqa: E731
    x1, y1, p1 = step(P(0.0), P(0.0), P(psi0), P(tau), P(v))
    e_exact = arb(psi0) - arb(tau)  # the float psi0 - tau differs from e1 by round-off
    ix = _integral(tau, float(psi0 - tau), c, dt, "cos").real
    iy = _integral(tau, float(psi0 - tau), c, dt, "sin").real
    assert _inside(arb(v) * ix, float(x1.lo[0]), float(x1.hi[0]))
    assert _inside(arb(v) * iy, float(y1.lo[0]), float(y1.hi[0]))
    q = (-arb(c) * arb(dt)).exp()
    assert _inside(arb(tau) + e_exact * q, float(p1.lo[0]), float(p1.hi[0]))
    fx, fy, fp, _, _ = rover_step_xy(0.0, 0.0, psi0, tau, v, c, math.inf, dt)
    assert x1.lo[0] <= fx <= x1.hi[0]
    assert y1.lo[0] <= fy <= y1.hi[0]
    assert p1.lo[0] <= fp <= p1.hi[0]
    # and it is tight: round-off where the simulator sums the series, the quadrature's
    # remainder bound above 0.5 rad
    width = float(x1.hi[0] - x1.lo[0])
    assert width < (1e-10 if abs(psi0 - tau) <= 0.5 else 1e-4) * v * dt + 1e-13


@settings(max_examples=40, deadline=None)
@given(
    tau=st.floats(-2.0, 2.0),
    e1=st.floats(-1.0, 1.0),
    w=st.floats(1e-6, 0.05),
    u=st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2),
)
def test_rover_step_over_interval_headings_encloses_every_float_step(tau, e1, w, u):
    step = RoverStep(0.5, 1.0)
    T, E = _interval(tau, w), _interval(tau + e1, w)
    x1, y1, p1 = step(Iv.point(3.0, (1,)), Iv.point(-2.0, (1,)), E, T, Iv.point(0.3, (1,)))
    for a in (0.0, 1.0, u[0]):
        for b in (0.0, 1.0, u[1]):
            t = float(T.lo[0] + (T.hi[0] - T.lo[0]) * a)
            p = float(E.lo[0] + (E.hi[0] - E.lo[0]) * b)
            fx, fy, fp, _, _ = rover_step_xy(3.0, -2.0, p, t, 0.3, 0.5, math.inf, 1.0)
            assert x1.lo[0] <= fx <= x1.hi[0] and y1.lo[0] <= fy <= y1.hi[0]
            assert p1.lo[0] <= fp <= p1.hi[0]


@settings(max_examples=200, deadline=None)
@given(
    d0=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    d1=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    w=st.floats(0.0, 0.5),
    u=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
)
def test_segment_distance_lower_is_below_the_simulators_distance(d0, d1, w, u):
    from avo_verify.geometry import segment_closest_xy

    box = [_interval(z, w) for z in (*d0, *d1)]
    lower = segment_distance_lower(*box)[0]
    pts = [float(b.lo[0] + (b.hi[0] - b.lo[0]) * t) for b, t in zip(box, u, strict=True)]
    _, dist = segment_closest_xy(*pts)
    assert lower <= dist
    # exact at a point box (no widening beyond round-off and the piecewise hull)
    if w == 0.0:
        ex = segment_closest_xy(*d0, *d1)[1]
        assert lower >= ex - 0.5 * math.hypot(d1[0] - d0[0], d1[1] - d0[1]) / 4 - 1e-12
