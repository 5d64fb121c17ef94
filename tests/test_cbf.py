"""The CBF-QP comparator: the barrier's derivatives, the fast path against cvxpy, the HOCBF
condition in closed loop, forced failures, and the documented loss of authority."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from closed_loop import Spy, crossing_run
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.conformance import default_scenario
from avo_verify.guidance import StraightLine
from avo_verify.model import step_rover
from avo_verify.registry import load_controller
from avo_verify.scenario import resolve_scenario
from avo_verify.simulator import simulate
from comparators.cbf import CBFQP, QPData, hocbf_terms

# The HOCBF guarantee is for continuous time; the command is held over dt = 1 s, short
# against 1/a1 = 1/a2 = 20 s, and the separation is the continuous minimum between samples.
# The margin that leaves is measured in micrometres; 1 mm is a loose bound that a filter which
# does not act (the straight line hits the obstacle: 0 m) fails by metres.
SEP_TOL = 1e-3


def _hocbf_residual(rover, obst, tau, v, c, cs, a1, a2):
    """``h'' + (a1 + a2) h' + a1 a2 h`` written out from the model, independently of the
    module (m^2/s^2), for one rover state and obstacle rows ``(M, 4)``."""
    x, y, psi = rover
    out = []
    for ox, oy, ovx, ovy in obst:
        rx, ry = x - ox, y - oy
        wx, wy = v * math.cos(psi) - ovx, v * math.sin(psi) - ovy
        h = rx * rx + ry * ry - cs * cs
        hd = 2 * (rx * wx + ry * wy)
        psidot = c * (tau - psi)
        # d/dt of w = v e(psi) is v psi' e_perp(psi)
        hdd = 2 * (wx * wx + wy * wy) + 2 * (
            rx * (-v * math.sin(psi) * psidot) + ry * (v * math.cos(psi) * psidot)
        )
        out.append(hdd + (a1 + a2) * hd + a1 * a2 * h)
    return np.array(out)


def test_registered_and_dpp():
    ctrl = load_controller("cbf")
    assert isinstance(ctrl, CBFQP)
    assert ctrl.qp(3).problem.is_dcp(dpp=True)
    assert ctrl.describe()["a1_per_s"] == 0.05


@given(
    st.floats(-20, 20),
    st.floats(-20, 20),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 0.05),
    st.floats(-math.pi, math.pi),
)
def test_barrier_derivatives_match_the_simulated_motion(x, y, psi, dtau, vo, ho):
    """``h'`` and ``h''`` from hocbf_terms against central differences of ``h`` along the
    exact model (rover under a held command, obstacle at constant velocity)."""
    v, c, cs, a1, a2 = 0.0444, 0.5, 5.0, 0.3, 0.7
    rover = np.array([x, y, psi])
    obst = np.array([[1.0, -2.0, vo * math.cos(ho), vo * math.sin(ho)]])
    tau = psi + dtau
    A, B = hocbf_terms(rover, obst, v, c, cs, a1, a2)

    def h(t):
        p = (
            rover
            if t == 0.0
            else step_rover(rover, tau, speed=v, c=c, omega_max=np.inf, dt=t).state
        )
        o = obst[0, :2] + obst[0, 2:] * t
        return float(np.sum((p[:2] - o) ** 2) - cs * cs)

    e = 0.002
    h0, h1, h2, h3 = (h(k * e) for k in range(4))
    # one-sided differences, both O(e^2): h' and h'' at t = 0 (forward in time only)
    hd = (-11 * h0 + 18 * h1 - 9 * h2 + 2 * h3) / (6 * e)
    hdd = (2 * h0 - 5 * h1 + 4 * h2 - h3) / (e * e)
    residual = hdd + (a1 + a2) * hd + a1 * a2 * h0
    assert A[0] * tau + B[0] == pytest.approx(residual, abs=1e-4)
    assert A[0] * tau + B[0] == pytest.approx(
        _hocbf_residual(rover, obst, tau, v, c, cs, a1, a2)[0], abs=1e-12
    )


def _instances():
    finite = {"allow_nan": False, "allow_infinity": False}
    return st.builds(
        lambda a, b, nom, lo, width: QPData(np.array(a), np.array(b), nom, lo, lo + width),
        st.lists(st.floats(-2, 2, **finite), min_size=3, max_size=3),
        st.lists(st.floats(-2, 2, **finite), min_size=3, max_size=3),
        st.floats(-4, 4, **finite),
        st.floats(-3.5, 0.0, **finite),
        st.floats(0.1, 2 * math.pi, **finite),
    )


@given(_instances())
def test_fast_path_matches_cvxpy_on_random_qps(d):
    cbf = CBFQP()
    cbf.reset(1)
    tau_fast, slack_fast, status = cbf.solve_fast(d, 0)
    tau_ref, slack_ref, ref_status = cbf.solve_reference(d)
    assert status == "Solved" and ref_status == "optimal"
    assert tau_fast == pytest.approx(tau_ref, abs=1e-6)
    np.testing.assert_allclose(slack_fast, slack_ref, atol=1e-6)
    # and a second instance through the same (updated) solver
    d2 = replace(d, nominal=-d.nominal)
    tau2, _, _ = cbf.solve_fast(d2, 0)
    assert tau2 == pytest.approx(cbf.solve_reference(d2)[0], abs=1e-6)


@given(
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),
)
@settings(max_examples=20)
def test_fast_path_matches_cvxpy_on_encounter_qps(ox, oy, psi, dnom):
    """Instances as the controller builds them (M = 3, box psi +- pi)."""
    cbf = CBFQP()
    cbf.reset(1)
    rover = np.array([0.0, 0.0, psi])
    obst = np.array([[ox, oy, 0.02, -0.01], [ox + 3, oy - 4, -0.02, 0.0], [6.0, 1.0, 0.0, 0.02]])
    A, B = hocbf_terms(rover, obst, 0.0444, 0.5, 5.0, cbf.a1, cbf.a2)
    d = QPData(A, B, psi + dnom, psi - math.pi, psi + math.pi)
    assert cbf.solve_fast(d, 0)[0] == pytest.approx(cbf.solve_reference(d)[0], abs=1e-6)


def test_free_space_reaches_goal_with_the_nominal_law():
    scen = resolve_scenario("crossing").with_obstacles(())
    res = simulate(scen, CBFQP(), record=True)
    ref = simulate(scen, StraightLine(), record=True)
    m = res.episode_metrics(0)
    assert m["reached_goal"] and m["slack_steps"] == 0 and m["solver_failures"] == 0
    assert m["mode_switches"] == 0
    np.testing.assert_allclose(res.trajectory.rover, ref.trajectory.rover, atol=1e-6)


def test_keeps_the_safety_distance_against_a_crossing_obstacle():
    _, m = crossing_run(CBFQP(), SEP_TOL)
    assert m["slack_steps"] == 0 and m["solver_failures"] == 0
    assert m["mode_switches"] >= 2


@pytest.mark.parametrize("name", ["crossing", "paper", "converging"])
def test_hocbf_condition_holds_whenever_no_slack_was_used(name):
    cbf = CBFQP()
    rec = Spy(cbf)
    scen = resolve_scenario(name)
    simulate(scen, rec)
    v, c, cs = scen.rover.speed, scen.rover.c, scen.safety.min_separation
    checked, tight = 0, 0
    for obs, out in rec.steps:
        if out.info["slack_used"][0] or not obs.active[0]:
            continue
        assert not out.info["solver_failed"][0]
        r = _hocbf_residual(obs.rover[0], obs.obstacles[0], out.tau[0], v, c, cs, cbf.a1, cbf.a2)
        assert r.min() >= -1e-6, f"HOCBF violated by {r.min():.3g} at t = {obs.t}"
        checked += 1
        tight += bool(r.min() < 1e-4)
    assert checked > 500
    assert tight > 20  # the condition was binding on many steps: the check is not vacuous


def test_head_on_alignment_leaves_the_naive_filter_no_authority_and_uses_slack():
    """Documented weakness of ``cbf-naive``: with the heading along the line to the obstacle,
    the tau coefficient vanishes; in the exactly aligned overtaking encounter the filter relies
    on slack, every such step is counted, and the safety distance is violated."""
    rover = np.array([0.0, 0.0, 0.0])
    A, _ = hocbf_terms(rover, np.array([[12.0, 0.0, 0.012, 0.0]]), 0.0444, 0.5, 5.0, 0.05, 0.05)
    assert A[0] == 0.0
    scen = resolve_scenario("overtaking")
    m = simulate(scen, CBFQP(deadlock_bias=0.0)).episode_metrics(0)
    assert m["slack_steps"] > 100
    assert m["min_separation"] < scen.safety.min_separation


def test_forced_failures_are_counted_and_fall_back_to_the_nominal_law():
    scen = replace(default_scenario(), sim=replace(default_scenario().sim, t_max=25.0))
    res = simulate(scen, CBFQP(max_iter=1), record=True)
    ref = simulate(scen, StraightLine(), record=True)
    m = res.episode_metrics(0)
    assert m["steps"] == 25
    assert m["solver_failures"] == 25 and m["fallback_steps"] == 25
    assert m["slack_steps"] == 0
    # the fallback is the nominal input, the LOS law: the straight line's trajectory
    np.testing.assert_allclose(res.trajectory.tau[0, :25], ref.trajectory.tau[0, :25], atol=1e-12)
    assert (res.trajectory.mode[0, :25] == 0).all()
