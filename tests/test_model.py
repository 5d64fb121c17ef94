"""The rover model: the exact heading update and the position integrator against RK4."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.model import KMH, heading_profile, step_obstacles, step_rover


def rk4_reference(x, y, psi, tau, v, c, omega, dt, n=4000):
    """Fine RK4 of eq. (1) with the turn-rate bound as a saturation of psi'."""

    def f(s):
        rate = c * (tau - s[2])
        rate = max(-omega, min(omega, rate))
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), rate])

    s = np.array([x, y, psi], dtype=float)
    h = dt / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def test_paper_speeds_in_si():
    assert 0.16 * KMH == pytest.approx(0.0444, abs=1e-4)
    assert 0.1 * KMH == pytest.approx(0.0278, abs=1e-4)


@given(
    st.floats(-4, 4),
    st.floats(-4, 4),
    st.floats(0.05, 3.0),
    st.floats(0.1, 2.0),
)
def test_exact_heading_update(psi0, tau, c, dt):
    r = step_rover(np.array([0.0, 0.0, psi0]), tau, speed=1.0, c=c, omega_max=np.inf, dt=dt)
    assert r.state[2] == pytest.approx(tau + (psi0 - tau) * math.exp(-c * dt), abs=1e-12)


@given(
    st.floats(-3.5, 3.5),
    st.floats(-3.5, 3.5),
    st.floats(0.05, 2.0),
    st.floats(0.01, 2.0),
    st.floats(0.2, 2.0),
    st.one_of(st.just(math.inf), st.floats(0.05, 1.0)),
)
@pytest.mark.slow
def test_integrator_matches_fine_rk4(psi0, tau, v, c, dt, omega):
    ref = rk4_reference(1.0, -2.0, psi0, tau, v, c, omega, dt)
    r = step_rover(np.array([1.0, -2.0, psi0]), tau, speed=v, c=c, omega_max=omega, dt=dt)
    # RK4 with 4000 substeps is accurate to ~1e-12 away from the saturation kink and to
    # O(h^2) across it; 1e-8 m separates a correct integrator from any first-order one.
    np.testing.assert_allclose(r.state, ref, atol=1e-8, rtol=0)


def test_turn_rate_bound_is_respected_and_reported():
    r = step_rover(np.array([0.0, 0.0, 0.0]), math.pi, speed=1.0, c=1.0, omega_max=0.2, dt=1.0)
    assert r.state[2] == pytest.approx(0.2)
    assert r.max_turn_rate == pytest.approx(0.2)
    assert r.turn_effort == pytest.approx(0.2**2 * 1.0)


@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(0.05, 2.0),
    st.floats(0.1, 2.0),
    st.one_of(st.just(math.inf), st.floats(0.05, 1.0)),
)
@pytest.mark.slow
def test_effort_and_rate_match_the_heading_profile(psi0, tau, c, dt, omega):
    r = step_rover(np.array([0.0, 0.0, psi0]), tau, speed=1.0, c=c, omega_max=omega, dt=dt)
    s = np.linspace(0.0, dt, 20001)
    _, rate = heading_profile(psi0, tau, c, omega, s)
    assert r.max_turn_rate == pytest.approx(np.abs(rate).max(), rel=1e-9, abs=1e-12)
    # trapezoid of psi'^2 on a fine grid; the saturation kink limits it to ~1e-7
    numeric = float(np.sum((rate[1:] ** 2 + rate[:-1] ** 2) / 2) * (s[1] - s[0]))
    assert r.turn_effort == pytest.approx(numeric, rel=1e-5, abs=1e-9)


def test_straight_motion_is_exact():
    r = step_rover(np.array([0.0, 0.0, 0.3]), 0.3, speed=2.0, c=0.5, omega_max=np.inf, dt=1.5)
    np.testing.assert_allclose(r.state, [3 * math.cos(0.3), 3 * math.sin(0.3), 0.3], atol=1e-14)


def test_batched_equals_one_at_a_time():
    rng = np.random.default_rng(1)
    states = rng.normal(size=(5, 3))
    tau = rng.normal(size=5)
    omega = np.array([np.inf, 0.1, 0.5, np.inf, 0.05])
    r = step_rover(states, tau, speed=0.5, c=0.7, omega_max=omega, dt=1.0)
    for i in range(5):
        ri = step_rover(states[i], tau[i], speed=0.5, c=0.7, omega_max=omega[i], dt=1.0)
        np.testing.assert_array_equal(r.state[i], ri.state)


def test_obstacles_move_at_constant_velocity():
    o = np.array([[[1.0, 2.0, 0.5, -0.25]]])
    o2 = step_obstacles(o, 4.0)
    np.testing.assert_allclose(o2, [[[3.0, 1.0, 0.5, -0.25]]])
    assert o[0, 0, 0] == 1.0  # input not mutated


@given(
    st.floats(-4, 4),
    st.one_of(st.floats(-0.5, 0.5), st.floats(-3, 3)),
    st.floats(0.01, 3.0),
    st.floats(0.05, 2.0),
)
def test_position_equals_adaptive_quadrature_of_the_exact_heading(psi0, err, c, dt):
    # both integration branches (series for |e0| <= 0.5 rad, Gauss-Legendre above) against
    # scipy's adaptive quadrature of the closed-form heading psi(s) = tau + e0 exp(-c s)
    from scipy.integrate import quad

    tau = psi0 - err
    r = step_rover(np.array([0.0, 0.0, psi0]), tau, speed=1.0, c=c, omega_max=np.inf, dt=dt)

    def psi(s):
        return tau + err * math.exp(-c * s)

    ix = quad(lambda s: math.cos(psi(s)), 0, dt, epsabs=1e-14, epsrel=1e-13)[0]
    iy = quad(lambda s: math.sin(psi(s)), 0, dt, epsabs=1e-14, epsrel=1e-13)[0]
    assert r.state[0] == pytest.approx(ix, abs=1e-12)
    assert r.state[1] == pytest.approx(iy, abs=1e-12)


@settings(max_examples=400, deadline=None)
@given(
    st.floats(-4.0, 4.0),
    st.floats(1e-12, 0.5) | st.floats(-0.5, -1e-12) | st.just(0.0) | st.floats(-1e-3, 1e-3),
    st.floats(0.05, 2.0),
    st.floats(0.1, 2.0),
)
def test_series_stop_changes_no_bit(psi0, e0, c, dt):
    # the series stops at the first term under a quarter ulp of both partial sums; summing
    # every term (threshold 0: never stop) must give the same bits
    from avo_verify import model

    args = (1.5, -2.0, psi0, psi0 - e0, 0.0444, c, math.inf, dt)
    stopped = model.rover_step_xy(*args)
    saved = model._QUARTER_ULP
    model._QUARTER_ULP = 0.0
    try:
        full = model.rover_step_xy.py_func(*args)
    finally:
        model._QUARTER_ULP = saved
    assert [float(v).hex() for v in stopped] == [float(v).hex() for v in full]
