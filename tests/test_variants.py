"""The uncertainty-aware variants and the competent / naive comparator pairs."""

from __future__ import annotations

import math
from statistics import NormalDist

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from avo_verify.adaptive_vo import AdaptiveVO, AdaptiveVOParams
from avo_verify.controller import Observation
from avo_verify.registry import available, load_controller
from avo_verify.risk import chance_margin, quantile
from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario
from avo_verify.simulator import simulate
from comparators.cbf import QPData
from comparators.cbf_cc import ChanceConstrainedCBF, cone_terms
from comparators.mpc import MPC
from comparators.orca import ORCA
from comparators.vo import time_to_collision
from properties.families import get_family

NEW = ["avo-ua", "vo-ua", "cbf-cc", "mpc-cc", "cbf-naive", "mpc-naive", "orca-full"]
UA = {"avo-ua": "avo", "vo-ua": "vo", "cbf-cc": "cbf", "mpc-cc": "mpc"}


def one_obstacle(
    obstacle: tuple[float, float, float, float], sigma_pos: float = 0.0, sigma_vel: float = 0.0
) -> Observation:
    """One episode at the origin, heading 0, waypoint (50, 0) m, C_s = 5 m, the paper's
    rover, one obstacle ``(x, y, vx, vy)`` with a diagonal covariance (m, m/s)."""
    cov = np.zeros((1, 1, 4, 4))
    cov[0, 0, 0, 0] = cov[0, 0, 1, 1] = sigma_pos**2
    cov[0, 0, 2, 2] = cov[0, 0, 3, 3] = sigma_vel**2
    one = np.ones(1)
    return Observation(
        t=0.0,
        dt=1.0,
        rover=np.array([[0.0, 0.0, 0.0]]),
        goal=np.array([[50.0, 0.0]]),
        goal_radius=0.5 * one,
        obstacles=np.array([[obstacle]], dtype=float),
        covariances=cov,
        visible=np.array([[True]]),
        obstacle_radii=one[:, None],
        rover_radius=1.5 * one,
        speed=0.044444444444444446 * one,
        c=0.5 * one,
        omega_max=np.full(1, np.inf),
        safety_distance=5.0 * one,
        active=np.array([True]),
    )


def _metrics(scenario, method: str) -> dict:
    m = simulate(scenario, load_controller(method)).episode_metrics(0)
    # wall-clock timings are the only fields allowed to differ between identical runs
    return {k: v for k, v in m.items() if "compute_us" not in k}


def test_every_new_name_is_registered():
    """``tests/test_conformance.py`` runs ``check_controller`` on every registered name."""
    assert set(NEW) <= set(available())


@pytest.mark.parametrize("name", ["avo-ua", "vo-ua", "cbf-cc", "mpc-cc"])
def test_risk_level_is_recorded_in_the_parameters(name):
    desc = load_controller(name).describe()
    assert desc["risk_level"] == 0.01


@pytest.mark.parametrize("variant", ["avo-ua", "vo-ua", "cbf-cc"])
@pytest.mark.parametrize("scenario", BUILTIN_SCENARIOS)
def test_zero_covariance_variant_equals_its_nominal_method(variant, scenario):
    s = resolve_scenario(scenario)
    assert _metrics(s, variant) == _metrics(s, UA[variant])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["head-on", "crossing"])
def test_zero_covariance_mpc_cc_equals_mpc(scenario):
    s = resolve_scenario(scenario)
    assert _metrics(s, "mpc-cc") == _metrics(s, "mpc")


@pytest.mark.parametrize("scenario", ["head-on", "overtaking"])
@pytest.mark.parametrize("method", ["cbf", "mpc"])
def test_competent_defaults_keep_cs_in_aligned_encounters(method, scenario):
    s = resolve_scenario(scenario)
    m = _metrics(s, method)
    assert m["min_separation"] >= s.safety.min_separation - 0.05
    assert m["reached_goal"]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["head-on", "overtaking"])
@pytest.mark.parametrize("method", ["cbf-naive", "mpc-naive"])
def test_naive_forms_still_collide_in_aligned_encounters(method, scenario):
    m = _metrics(resolve_scenario(scenario), method)
    assert m["collided"]
    assert m["slack_steps"] > 100


def _member(family: str, values: dict[str, float]):
    fam = get_family(family)
    x = dict(fam.values(fam.center()))
    x.update(values)
    return fam.scenario(x)


ALIGNED_MEMBERS = [
    ("head-on", {"offset": 0.0, "meet_x": 25.0, "speed_ratio": 0.6}),
    ("head-on", {"offset": 0.0, "meet_x": 35.0, "speed_ratio": 1.0}),
    ("head-on", {"offset": 0.0, "meet_x": 30.0, "speed_ratio": 0.3}),
    ("overtaking", {"offset": 0.0, "heading_dev": 0.0, "gap": 15.0, "speed_ratio": 0.3}),
    ("overtaking", {"offset": 0.0, "heading_dev": 0.0, "gap": 25.0, "speed_ratio": 0.6}),
]


@pytest.mark.parametrize(("family", "values"), ALIGNED_MEMBERS)
def test_cbf_keeps_cs_on_aligned_family_members(family, values):
    s = _member(family, values)
    m = _metrics(s, "cbf")
    assert m["min_separation"] >= s.safety.min_separation - 0.05
    assert m["reached_goal"]


@pytest.mark.slow
@pytest.mark.parametrize(("family", "values"), [ALIGNED_MEMBERS[0], ALIGNED_MEMBERS[3]])
def test_mpc_keeps_cs_on_aligned_family_members(family, values):
    s = _member(family, values)
    m = _metrics(s, "mpc")
    assert m["min_separation"] >= s.safety.min_separation - 0.05
    assert m["reached_goal"]


def test_cbf_naive_collides_on_the_exactly_aligned_overtaking_member():
    """The family's overtaking obstacle starts exactly on the line (y = 0); its head-on
    members start 1e-15 m off it (trigonometric round-off), enough for the naive filter to
    escape after a few slack steps, so only the overtaking member shows the deadlock."""
    m = _metrics(_member(*ALIGNED_MEMBERS[3]), "cbf-naive")
    assert m["collided"]
    assert m["slack_steps"] > 100


def test_quantile_is_the_normal_quantile():
    assert quantile(0.01) == pytest.approx(2.3263478740408408, abs=1e-12)
    assert quantile(0.5) == 0.0
    with pytest.raises(ValueError):
        quantile(0.0)


@given(
    sx=st.floats(0.0, 5.0),
    sy=st.floats(0.0, 5.0),
    ang=st.floats(-math.pi, math.pi),
    dist=st.floats(0.5, 50.0),
    delta=st.floats(1e-4, 0.4),
)
@settings(max_examples=100, deadline=None)
def test_chance_margin_is_the_quantile_of_the_position_error_along_the_los(
    sx, sy, ang, dist, delta
):
    rover = np.array([[1.0, -2.0, 0.3]])
    obs = np.array([[[1.0 + dist * math.cos(ang), -2.0 + dist * math.sin(ang), 0.1, 0.0]]])
    cov = np.zeros((1, 1, 4, 4))
    cov[0, 0, 0, 0], cov[0, 0, 1, 1] = sx * sx, sy * sy
    cov[0, 0, 2, 2] = 9.0  # velocity variance does not enter
    kappa = NormalDist().inv_cdf(1 - delta)
    got = chance_margin(rover, obs, cov, np.array([[True]]), kappa)[0, 0]
    sigma_los = math.sqrt((sx * math.cos(ang)) ** 2 + (sy * math.sin(ang)) ** 2)
    assert got == pytest.approx(kappa * sigma_los, rel=1e-9, abs=1e-12)
    assert chance_margin(rover, obs, cov, np.array([[False]]), kappa)[0, 0] == 0.0


def test_vo_ua_cone_is_wider_under_covariance():
    """One static obstacle off the LOS: with a 2 m position sigma the cone inflated by the
    margin blocks the LOS heading, which plain VO admits."""

    def obs(sigma: float) -> Observation:
        return one_obstacle((8.0, 6.0, 0.0, 0.0), sigma_pos=sigma)

    vo, ua = load_controller("vo"), load_controller("vo-ua")
    assert vo.act(obs(2.0)).mode[0] == 0  # 6 m off the line: the LOS clears 5 m
    assert ua.act(obs(2.0)).mode[0] == 1  # 5 + 2.33 * 2 m: it does not
    assert ua.act(obs(0.0)).mode[0] == 0


@given(
    A=st.lists(st.floats(-5, 5), min_size=2, max_size=2),
    B=st.lists(st.floats(-5, 5), min_size=2, max_size=2),
    la=st.lists(st.floats(-2, 2), min_size=8, max_size=8),
    lb=st.lists(st.floats(-2, 2), min_size=8, max_size=8),
    nom=st.floats(-1, 1),
)
@pytest.mark.slow
@settings(max_examples=40, deadline=None)
def test_cbf_cc_fast_path_solves_the_cvxpy_socp(A, B, la, lb, nom):
    cbf = ChanceConstrainedCBF()
    cbf.reset(1)
    d = QPData(
        np.array(A),
        np.array(B),
        nom,
        -2.0,
        2.0,
        LA=np.array(la).reshape(2, 4),
        LB=np.array(lb).reshape(2, 4),
    )
    try:
        t_ref, s_ref, st_ref = cbf.solve_reference(d)
    except cp.error.SolverError:  # Clarabel itself gives up on some degenerate cones
        st_ref = "failed"
    assume(st_ref == "optimal")
    t_fast, s_fast, st_fast = cbf.solve_fast(d, 0)
    assert st_fast in ("Solved", "AlmostSolved")
    tol = 1e-6 if st_fast == "Solved" else 1e-4
    assert t_fast == pytest.approx(t_ref, abs=tol)
    np.testing.assert_allclose(s_fast, s_ref, atol=10 * tol)
    # the cone holds at the solution
    lhs = np.linalg.norm(d.LA * t_fast + d.LB, axis=1)
    assert np.all(lhs <= d.A * t_fast + d.B + s_fast + 10 * tol)


def test_cbf_cc_cone_is_the_linearised_standard_deviation_of_the_condition():
    """Finite differences of the HOCBF condition in the obstacle state give the gradient that
    the cone's vectors carry (times kappa L^T)."""
    from comparators.cbf import hocbf_terms

    rover = np.array([[1.0, 2.0, 0.4]])
    ob = np.array([[[9.0, 4.0, -0.02, 0.01]]])
    speed, c, a1, a2, tau = np.array([0.044]), np.array([0.5]), 0.05, 0.05, 0.9
    cov = np.eye(4)[None, None]  # L = I: the vectors are kappa * gradients
    LA, LB = cone_terms(rover, ob, cov, speed, c, a1, a2, kappa=1.0)

    def psi2(o):
        a, b = hocbf_terms(rover, o, speed, c, 5.0, a1, a2)
        return float(a[0, 0] * tau + b[0, 0])

    grad = np.empty(4)
    for j in range(4):
        e = np.zeros((1, 1, 4))
        e[0, 0, j] = 1e-6
        grad[j] = (psi2(ob + e) - psi2(ob - e)) / 2e-6
    got = LA[0, 0] * tau + LB[0, 0]
    # eigh of I may return any orthonormal basis: compare norms and the quadratic form
    assert np.linalg.norm(got) == pytest.approx(np.linalg.norm(grad), rel=1e-5)


def test_mpc_cc_tightening_grows_along_the_horizon_with_the_velocity_covariance():
    mpc = MPC(risk_level=0.01)
    mpc.reset(1)
    o = one_obstacle((20.0, 0.0, -0.03, 0.0), sigma_pos=0.5, sigma_vel=0.01)
    t = mpc._tightening(o, 0, o.obstacles[0], o.visible[0], 0.0, 1.0, 1)
    k = np.arange(1, 21)
    expect = quantile(0.01) * np.sqrt(0.25 + k**2 * 1e-4)  # along x: P_xx + t^2 P_vxvx
    np.testing.assert_allclose(t[:, 0], expect, rtol=1e-12)
    assert not np.any(MPC()._tightening(o, 0, o.obstacles[0], o.visible[0], 0.0, 1.0, 1))


def test_orca_full_takes_the_whole_avoidance():
    """One RVO2 step against a non-reactive obstacle on a collision course: plain ORCA's new
    velocity still collides within the horizon (it takes half), orca-full's does not."""
    o = one_obstacle((12.0, 1.0, -0.02, 0.0))
    v = float(o.speed[0])
    D = o.obstacles[0, 0, :2] - o.rover[0, :2]
    ttc = {}
    for ctrl in (ORCA(), ORCA(full_responsibility=True, full_iterations=30)):
        ctrl.reset(1)
        sim = ctrl._simulator(o, 0)
        u = np.array(ctrl._orca_step(sim, o, 0, (v, 0.0), 0.0))
        if ctrl.full_responsibility:
            for _ in range(30):
                u = np.array(ctrl._orca_step(sim, o, 0, tuple(u), 0.0))
        ttc[ctrl.full_responsibility] = float(
            time_to_collision(D, u - o.obstacles[0, 0, 2:], np.array(5.0 - 1e-6))
        )
    assert ttc[False] < 240.0
    assert ttc[True] >= 240.0 * 0.99


def _first_heading(cone_angle: str, obstacle: tuple[float, float]) -> tuple[float, object]:
    """Desired heading (rad) of AVO's first step (no derivative term yet) for one static
    obstacle, and the circle it built."""
    o = one_obstacle((obstacle[0], obstacle[1], 0.0, 0.0))
    ctrl = AdaptiveVO(AdaptiveVOParams(cone_angle=cone_angle))
    ctrl.reset(1)
    out = ctrl.act(o)
    assert out.mode[0] == 1
    return float(out.tau[0]), ctrl.last_circle


@given(y=st.floats(0.5, 4.9), x=st.floats(8.0, 13.0))
def test_tangent_edge_touches_the_circle_as_constructed(x, y):
    """``tangent``: the edge line's distance to the circle's centre (x_mc, 0) equals R."""
    tau, c = _first_heading("tangent", (x, y))
    x_mc, R = float(c.center_x[0]), float(c.radius[0])
    if abs(x_mc) > R:
        assert abs(x_mc) * math.sin(abs(tau)) == pytest.approx(R, rel=1e-9)
    else:
        assert abs(tau) == pytest.approx(math.pi / 2)


def test_default_edge_is_narrower_than_the_tangent_and_cuts_the_circle():
    """A static obstacle at (12, 4.9) m. The default ``tangent-cpa``
    half-angle uses d_s = |CPA_d| and cuts 0.73 m into the circle; the tangent does not."""
    tau_cpa, c = _first_heading("tangent-cpa", (12.0, 4.9))
    tau_tan, _ = _first_heading("tangent", (12.0, 4.9))
    x_mc, R = float(c.center_x[0]), float(c.radius[0])
    assert math.degrees(abs(tau_cpa)) == pytest.approx(49.8, abs=0.05)
    assert math.degrees(abs(tau_tan)) == pytest.approx(55.6, abs=0.05)
    inside = R - abs(x_mc) * math.sin(abs(tau_cpa))
    assert inside == pytest.approx(0.73, abs=0.01)
