"""Risk assessment (paper eqs. 11-13)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.risk import RiskParams, risk_flag, risk_index, risk_membership


def test_membership_breakpoints():
    z = np.array([-1.0, 0.0, 10.0, 13.75, 17.5, 21.25, 25.0, 25.0001, 100.0])
    f = risk_membership(z, 10.0, 25.0)
    np.testing.assert_allclose(f, [1, 1, 1, 1 - 2 * 0.25**2, 0.5, 2 * 0.25**2, 0, 0, 0])


@given(st.floats(0, 50), st.floats(0, 50))
def test_membership_is_monotone_non_increasing(a, b):
    lo, hi = sorted((a, b))
    f = risk_membership(np.array([lo, hi]), 10.0, 25.0)
    assert f[0] >= f[1]
    assert 0.0 <= f[1] <= f[0] <= 1.0


def test_membership_is_continuous_at_the_midpoint():
    eps = 1e-9
    f = risk_membership(np.array([17.5 - eps, 17.5 + eps]), 10.0, 25.0)
    assert abs(f[0] - f[1]) < 1e-8


def test_risk_index_paper_parameters():
    p = RiskParams()
    assert p.threshold == 0.35 and p.tcpa == (120.0, 240.0)
    # on a collision course 1 min away at 8 m: every term is 1
    assert risk_index(np.array([0.0]), np.array([60.0]), np.array([8.0]))[0] == pytest.approx(1.0)
    # the same but receding: F(TCPA) = 0
    assert risk_index(np.array([8.0]), np.array([-60.0]), np.array([8.0]))[0] == pytest.approx(
        2 / 3
    )
    # far and late: 0
    assert risk_index(np.array([30.0]), np.array([500.0]), np.array([40.0]))[0] == 0.0


def test_flag_threshold_is_inclusive():
    assert list(risk_flag(np.array([0.3499, 0.35, 0.9]))) == [False, True, True]
