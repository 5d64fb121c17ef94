"""The braking rover's exact step (:mod:`avo_verify.unicycle`) against an ODE solver."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from avo_verify.model import rover_step_xy
from avo_verify.unicycle import speed_profile, unicycle_step_xy


def _reference(x, y, psi0, tau, v0, u, amax, vmax, c, omega, dt):
    """The model integrated by DOP853 (rtol 1e-12) on the pieces where its right-hand side is
    smooth: before and after the speed reaches its target, at and off the turn-rate bound."""
    target = min(max(u, 0.0), vmax)
    a = 0.0 if target == v0 else math.copysign(amax, target - v0)
    ta = min(abs(target - v0) / amax, dt) if a else 0.0
    e0 = abs(psi0 - tau)
    t1 = (e0 - omega / c) / omega if math.isfinite(omega) and c * e0 > omega else 0.0
    cuts = sorted({0.0, dt, *(t for t in (ta, t1) if 0.0 < t < dt)})

    def rhs(s, z, acc):
        rate = max(-omega, min(omega, c * (tau - z[2])))
        return [z[3] * math.cos(z[2]), z[3] * math.sin(z[2]), rate, acc]

    z = np.array([x, y, psi0, v0])
    for lo, hi in itertools.pairwise(cuts):
        acc = a if hi <= ta else 0.0
        sol = solve_ivp(rhs, (lo, hi), z, method="DOP853", rtol=1e-12, atol=1e-15, args=(acc,))
        z = sol.y[:, -1]
    return z


@settings(max_examples=80, deadline=None)
@given(
    psi0=st.floats(-3.0, 3.0),
    tau=st.floats(-3.0, 3.0),
    v0=st.floats(0.0, 1.0),
    u=st.floats(-0.5, 1.5),
    amax=st.floats(0.01, 2.0),
    c=st.floats(0.1, 3.0),
    omega=st.sampled_from([math.inf, 0.3, 1.0]),
    dt=st.floats(0.05, 2.0),
)
def test_step_matches_the_ode_solver(psi0, tau, v0, u, amax, c, omega, dt):
    vmax = 1.0
    got = unicycle_step_xy(1.0, -2.0, psi0, tau, v0, u, amax, vmax, c, omega, dt)
    ref = _reference(1.0, -2.0, psi0, tau, v0, u, amax, vmax, c, omega, dt)
    assert got[0] == pytest.approx(ref[0], abs=1e-9)
    assert got[1] == pytest.approx(ref[1], abs=1e-9)
    assert got[2] == pytest.approx(ref[2], abs=1e-9)
    assert got[3] == pytest.approx(ref[3], abs=1e-12)
    assert 0.0 <= got[3] <= vmax
    assert abs(got[3] - v0) <= amax * dt * (1 + 1e-12)


@given(
    psi0=st.floats(-3.0, 3.0),
    tau=st.floats(-3.0, 3.0),
    v0=st.floats(0.01, 1.0),
    c=st.floats(0.1, 3.0),
    dt=st.floats(0.05, 2.0),
)
def test_constant_speed_is_the_papers_step_bit_for_bit(psi0, tau, v0, c, dt):
    got = unicycle_step_xy(0.5, 0.25, psi0, tau, v0, v0, 0.2, 1.0, c, math.inf, dt)
    want = rover_step_xy(0.5, 0.25, psi0, tau, v0, c, math.inf, dt)
    assert got[:3] == want[:3] and got[3] == v0 and got[4:] == want[3:]


def test_braking_straight_is_the_closed_form():
    """Heading held at the command: x1 = v0 t_a - a t_a^2 / 2 + v1 (dt - t_a)."""
    for v0, u, amax, dt in ((0.04, 0.0, 0.01, 1.0), (0.04, 0.0, 0.1, 1.0), (0.0, 0.05, 0.02, 2.0)):
        a, ta, v1 = speed_profile(v0, u, amax, 0.05, dt)
        x1, y1, psi1, vend, _, _ = unicycle_step_xy(0.0, 0.0, 0.0, 0.0, v0, u, amax, 0.05, 0.5,
                                                    math.inf, dt)  # fmt: skip
        want = v0 * ta + 0.5 * a * ta * ta + v1 * (dt - ta)
        assert x1 == pytest.approx(want, rel=1e-14)
        assert y1 == 0.0 and psi1 == 0.0 and vend == v1
    assert speed_profile(0.04, 0.0, 0.01, 0.05, 1.0) == (-0.01, 1.0, 0.03)
    assert speed_profile(0.04, 9.0, 0.01, 0.05, 1.0) == (0.01, 1.0, 0.05)  # capped at max
    assert speed_profile(0.01, -1.0, 0.1, 0.05, 1.0) == pytest.approx((-0.1, 0.1, 0.0))  # stops
