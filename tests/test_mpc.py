"""The MPC comparator: free space, one crossing obstacle, its own plan, forced failures, the
SQP solver (the default) against IPOPT, and the branch of the applied command (the stall)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from closed_loop import Spy, crossing_run
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from avo_verify.conformance import _observation as conformance_observation
from avo_verify.conformance import default_scenario
from avo_verify.geometry import wrap_angle
from avo_verify.guidance import los_heading
from avo_verify.model import step_rover
from avo_verify.registry import available, load_controller
from avo_verify.scenario import Obstacle, resolve_scenario
from avo_verify.simulator import Batch, simulate
from comparators.mpc import MPC, NLP, rollout

# The MPC imposes the separation at the prediction instants, inflated by the inter-sample
# margin l^2 / 4 (l = (v + v_o) dt = 0.072 m) that keeps the chord between two instants outside
# C_s. What remains is the rover's arc against its chord (sagitta v dt |dpsi| / 8 < 1 mm),
# IPOPT's tolerance and the model's Simpson error (1e-6 m): 1 mm bounds them all, while a
# controller that does not avoid misses by metres (the straight line hits the obstacle: 0 m).
SEP_TOL = 1e-3


def _short(scenario, seconds):
    return replace(scenario, sim=replace(scenario.sim, t_max=seconds))


def test_registered_and_constructible_without_arguments():
    ctrl = load_controller("mpc")
    assert isinstance(ctrl, MPC)
    desc = ctrl.describe()
    assert desc["horizon_steps"] == 20 and desc["max_iter"] == 100
    assert "sqpmethod" in desc["solver"]  # the SQP is the default (module docstring)
    assert "ipopt" in MPC(solver="ipopt").describe()["solver"]


@pytest.mark.parametrize(
    ("name", "solver", "risk"),
    [("mpc-ipopt", "ipopt", None), ("mpc-cc", "sqp", 0.01), ("mpc-cc-ipopt", "ipopt", 0.01)],
)
def test_the_solver_variants_are_registered(name, solver, risk):
    """``tests/test_conformance.py`` runs ``check_controller`` on every registered name."""
    assert name in available()
    ctrl = load_controller(name)
    assert ctrl.name == name and ctrl.settings["solver"] == solver and ctrl.risk_level == risk
    assert ("ipopt" in ctrl.describe()["solver"]) == (solver == "ipopt")


@pytest.mark.slow
def test_zero_covariance_mpc_cc_ipopt_equals_mpc_ipopt():
    """The IPOPT pair, as ``tests/test_variants.py`` holds the default (SQP) pair: bit for
    bit."""
    s = resolve_scenario("crossing")
    a = simulate(s, load_controller("mpc-cc-ipopt"), record=True)
    b = simulate(s, load_controller("mpc-ipopt"), record=True)
    np.testing.assert_array_equal(a.trajectory.tau, b.trajectory.tau)
    assert a.episode_metrics(0)["min_separation"] == b.episode_metrics(0)["min_separation"]


def test_free_space_reaches_goal_on_the_straight_line():
    scen = resolve_scenario("crossing").with_obstacles(())
    mpc = MPC()
    res = simulate(scen, mpc, record=True)
    m = res.episode_metrics(0)
    assert m["reached_goal"]
    assert m["solver_failures"] == 0 and m["fallback_steps"] == 0
    # nothing to avoid: the straight line to the goal, within a millimetre
    assert m["path_efficiency"] > 0.9999
    assert np.abs(res.trajectory.rover[0, res.trajectory.active[0], 1]).max() < 1e-3


@pytest.mark.slow
def test_keeps_the_safety_distance_against_a_crossing_obstacle():
    res, m = crossing_run(MPC(), SEP_TOL, record=True)
    assert m["solver_failures"] == 0
    assert m["slack_steps"] == 0
    # without the inter-sample margin the sampled constraint lets the continuous distance dip
    # inside C_s between samples (by about 0.1 mm here)
    scen = resolve_scenario("crossing")
    bare = simulate(scen, MPC(intersample_margin=False)).episode_metrics(0)
    assert bare["min_separation"] < scen.safety.min_separation < m["min_separation"]
    # it did avoid: the rover left the straight line and went back to it
    assert (res.trajectory.mode[0] == 1).any() and m["mode_switches"] >= 2


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
@given(st.floats(0.0, 1.0), st.floats(-0.6, 0.6), st.floats(-40.0, 40.0), st.booleans())
@settings(max_examples=8, deadline=None)
def test_successful_plans_satisfy_their_own_constraints(solver, shift_x, shift_y, heading, bounded):
    """Every plan the solver (SQP or IPOPT) reports as solved meets the NLP's constraints,
    recomputed here."""
    base = default_scenario()
    o0 = base.obstacles[0]
    obstacles = (
        replace(
            o0,
            position=(o0.position[0] + shift_x, o0.position[1] + shift_y),
            heading_deg=o0.heading_deg + heading,
        ),
        *base.obstacles[1:],
    )
    omega = 0.03 if bounded else None
    scen = _short(base.with_obstacles(obstacles), 12.0)
    scen = replace(scen, rover=replace(scen.rover, omega_max=omega))
    mpc = MPC(solver=solver)
    plans = []

    def see(obs, out):
        if not out.info["solver_failed"][0]:
            plans.append((obs.rover[0].copy(), obs.obstacles[0].copy(), mpc.last_plan(0)))

    simulate(scen, Spy(mpc, see))
    assert plans, "no successful solve at all"
    cs = scen.safety.min_separation
    for state, est, plan in plans:
        assert plan.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        # the SQP's slack is primal-feasible (active set); IPOPT's interior point may end
        # 1e-8 below its bound
        n = len(plan.tau)
        # the plan starts at the observed state and follows the MPC's model ...
        np.testing.assert_allclose(plan.positions[0], state[:2])
        pos, psi = rollout(state, plan.tau, scen.rover.speed, scen.rover.c, plan.step)
        np.testing.assert_allclose(plan.positions, pos, atol=1e-12)
        # ... which is the exact model to well under a millimetre over the horizon
        s = state.copy()
        for k in range(n):
            s = step_rover(
                s, plan.tau[k], speed=scen.rover.speed, c=scen.rover.c, omega_max=np.inf, dt=1.0
            ).state
            assert np.abs(s[:2] - plan.positions[k + 1]).max() < 1e-3
        # bounds
        assert np.all(plan.slack >= -1e-8)
        assert np.all(np.abs(plan.tau - state[2]) <= np.pi + 1e-8)
        if bounded:
            assert np.all(np.abs(np.diff(psi)) <= omega * plan.step + 1e-7)
        # soft separation at every prediction instant, obstacles at constant velocity
        t = plan.t[1:, None]
        ox = est[None, :, 0] + est[None, :, 2] * t
        oy = est[None, :, 1] + est[None, :, 3] * t
        d2 = (pos[1:, None, 0] - ox) ** 2 + (pos[1:, None, 1] - oy) ** 2
        # with the inter-sample margin: chord l = (v + |v_o|) h between two instants
        chord = (scen.rover.speed + np.hypot(est[:, 2], est[:, 3])) * plan.step
        np.testing.assert_allclose(plan.margins, chord**2 / 4)
        assert np.all(d2 >= cs**2 + chord[None, :] ** 2 / 4 - plan.slack[:, None] - 1e-6)


FAILING = {
    # every SQP stops at its iteration limit before the KKT test passes
    "sqp-max-iter-0": {"solver": "sqp", "max_iter": 0, "warm_max_iter": 0},
    # every QP of the SQP fails: qpOASES runs out of working-set recalculations
    "qp-fails": {"solver": "sqp", "qpsol_options": {"nWSR": 1}},
    "ipopt-max-iter-1": {"solver": "ipopt", "max_iter": 1},
}


@pytest.mark.parametrize("case", sorted(FAILING))
def test_forced_failures_are_counted_and_fall_back_to_los(case, capfd):
    scen = _short(default_scenario(), 15.0)
    mpc = MPC(cold_retry=False, **FAILING[case])
    res = simulate(scen, mpc, record=True)
    m = res.episode_metrics(0)
    assert m["steps"] == 15  # the episode went on
    assert m["solver_failures"] == 15 and m["fallback_steps"] == 15
    # never a successful plan: the fallback is the LOS heading
    assert mpc.last_plan(0) is None
    tr = res.trajectory
    los = los_heading(tr.rover[0, :15], np.broadcast_to(scen.goal.position, (15, 2)))
    np.testing.assert_allclose(wrap_angle(tr.tau[0, :15] - los), 0.0, atol=1e-12)
    # qpOASES prints its banner and its QP errors to the C stdout: silenced
    assert "qpOASES" not in capfd.readouterr().out


@pytest.mark.parametrize("case", ["sqp-max-iter-0", "qp-fails"])
def test_a_failed_sqp_is_retried_with_ipopt(case):
    """The cold retry of a failed SQP is IPOPT (warm from the same guess, then cold): the
    step is not a failure, and the info says it was retried."""
    scen = _short(default_scenario(), 15.0)
    mpc = MPC(**FAILING[case])
    flags = []
    spy = Spy(mpc, lambda obs, out: flags.append(bool(out.info["cold_retry"][0])))
    m = simulate(scen, spy).episode_metrics(0)
    assert m["solver_failures"] == 0 and m["fallback_steps"] == 0
    assert len(flags) == 15 and flags[0]  # the first (cold) step always needs IPOPT
    if case == "sqp-max-iter-0":  # no SQP can succeed: every step is IPOPT's
        assert all(flags)
    else:  # one working-set change suffices once the warm start carries IPOPT's active set
        assert not all(flags)
    assert mpc.last_plan(0).status == "Solve_Succeeded"  # IPOPT's plan


@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
def test_failure_after_success_follows_the_shifted_last_plan(solver):
    """From t = 5 s on, every solve fails for real: the cached solvers (and the episode's
    copies) are replaced by ones with an iteration limit of 0 (the warm start is never already
    optimal here)."""
    scen = _short(default_scenario(), 30.0)
    mpc = MPC(solver=solver, cold_retry=False)
    taus, flags = [], []

    class Breaker:
        name = "breaker"

        def reset(self, n, seed=None):
            mpc.reset(n, seed)

        def describe(self):
            return {}

        def act(self, obs):
            if obs.t == 5.0:  # from now on every solve fails
                mpc._nlps[obs.n_obstacles] = NLP(
                    obs.n_obstacles,
                    mpc.horizon,
                    {**mpc.settings, "max_iter": 0, "warm_max_iter": 0, "ipopt_max_iter": 0},
                )
                for own in mpc._episode_nlps:  # the episodes' copies are made from it anew
                    own.clear()
            out = mpc.act(obs)
            taus.append(float(out.tau[0]))
            flags.append((bool(out.info["solver_failed"][0]), bool(out.info["fallback"][0])))
            return out

    res = simulate(scen, Breaker(), record=True)
    m = res.episode_metrics(0)
    assert m["steps"] == 30
    assert m["solver_failures"] == 25 and m["fallback_steps"] == 25
    assert all(f == (False, False) for f in flags[:5])
    assert all(f == (True, True) for f in flags[5:])
    plan = mpc.last_plan(0)  # the solve at t = 4 s, the last that succeeded
    np.testing.assert_allclose(plan.positions[0], res.trajectory.rover[0, 4, :2])
    # ages 1..19 replay the plan's later commands, then the plan has run out: LOS heading
    for k in range(5, 4 + 20):
        assert taus[k] == pytest.approx(plan.tau[k - 4], abs=1e-12)
    tr = res.trajectory
    for k in range(24, 30):
        los = los_heading(tr.rover[0, k], np.asarray(scen.goal.position))
        assert wrap_angle(taus[k] - los) == pytest.approx(0.0, abs=1e-12)


@given(
    st.floats(-10.0, 10.0),
    st.lists(st.floats(-np.pi, np.pi), min_size=1, max_size=20),
)
def test_rollout_is_the_exact_model_to_simpson_accuracy(psi0, offsets):
    """The prediction model against the simulator's exact step: heading exact, position to
    the Simpson error bound (6e-5 m per step for a pi heading jump)."""
    state = np.array([1.0, -2.0, psi0])
    tau = psi0 + np.asarray(offsets)
    pos, psi = rollout(state, tau, 0.0444, 0.5, 1.0)
    s = state
    for k in range(len(tau)):
        s = step_rover(s, tau[k], speed=0.0444, c=0.5, omega_max=np.inf, dt=1.0).state
        assert psi[k + 1] == pytest.approx(s[2], abs=1e-12)
        assert np.abs(pos[k + 1] - s[:2]).max() < 1e-4 * (k + 1)


def _observation(scen, visible):
    """The scenario's first observation, NaN where not visible (the conformance checker's)."""
    b = Batch.from_scenarios([scen])
    return conformance_observation(b, 0.0, b.rover0, b.obstacles0, visible, np.ones(1, dtype=bool))


def test_invisible_obstacles_do_not_constrain_the_plan():
    """Obstacles without an estimate (NaN rows) are ignored: the command is the one with no
    obstacle in reach, although the hidden ones are within the safety distance's reach."""
    scen = default_scenario()
    far = scen.with_obstacles(
        (Obstacle(position=(40.0, 40.0), heading_deg=0.0, speed=0.0, radius=1.0),)
    )
    ref = MPC()
    ref.reset(1)
    tau_far = ref.act(_observation(far, np.ones((1, 1), dtype=bool))).tau[0]
    seen = MPC()
    seen.reset(1)
    tau_seen = seen.act(_observation(scen, np.ones((1, 3), dtype=bool))).tau[0]
    assert abs(tau_seen - tau_far) > 0.1  # the obstacles matter when visible
    mpc = MPC()
    mpc.reset(1)
    obs = _observation(scen, np.zeros((1, 3), dtype=bool))
    out = mpc.act(obs)
    assert not out.info["solver_failed"][0]
    assert out.tau[0] == pytest.approx(tau_far, abs=1e-6)


# SQP against IPOPT at a converged optimum. The SQP stops when the KKT residuals are below
# sqp_tol = 1e-6 (IPOPT: tol = 1e-8); in the weakest direction of the cost (the rate term,
# weight 0.01 m / rad^2) a stationarity error of 1e-6 moves a command by about 1e-4 rad, and a
# planned position by at most 1e-4 rad * 0.9 m of travel. The bounds below are ten times
# those: 1e-3 rad, 1e-4 m (a tenth of SEP_TOL). The cost: each of the 20 slacks (weight 1e3
# per m^2) may differ by the primal tolerance 1e-6 m^2 where the separation binds, 0.02 m in
# all (IPOPT's slacks also end 1e-8 below their bound: 2e-4 m). Measured on 38 random problems
# (numpy seed 5): at most 5.5e-5 rad, 1.5e-6 m, 2e-4 m; Hypothesis found a slack case at 3e-3
# m. A solver that stopped early, or solved another NLP (other weights, margin or bounds),
# misses these bounds by orders of magnitude.
TAU_TOL, POS_TOL, COST_TOL = 1e-3, 1e-4, 0.02


@given(
    st.sampled_from([-1.0, 1.0]),
    st.lists(
        st.tuples(
            st.floats(5.3, 6.5), st.floats(0.2, 1.4), st.floats(0.0, 0.04), st.floats(-180, 180)
        ),
        min_size=1,
        max_size=3,
    ),
    st.lists(st.floats(-0.05, 0.05), min_size=20, max_size=20),
    st.booleans(),
)
@pytest.mark.slow
@settings(max_examples=6, deadline=None)
def test_sqp_converges_to_the_ipopt_optimum(side, obstacles, kick, bounded):
    """Random problems: 1 to 3 obstacles 5.3 to 6.5 m away (C_s = 5 m) on one side of the LOS,
    moving at up to 0.04 m/s, with or without the turn-rate bound. IPOPT solves cold (the
    reference optimum x*); the SQP starts from x* with every command kicked by up to 0.05 rad
    (a perturbed plan, as after a shift under noise) and must return to x*."""
    scen = default_scenario().with_obstacles(
        tuple(
            Obstacle(
                position=(r * np.cos(side * a), r * np.sin(side * a)),
                heading_deg=hd,
                speed=v,
                radius=1.0,
            )
            for r, a, v, hd in obstacles
        )
    )
    if bounded:
        scen = replace(scen, rover=replace(scen.rover, omega_max=0.03))
    obs = _observation(scen, np.ones((1, len(obstacles)), dtype=bool))
    los = float(los_heading(obs.rover, obs.goal)[0])
    ref, sqp = MPC(solver="ipopt"), MPC(solver="sqp")
    prob = ref.problem(obs, 0, los, obs.dt)
    ok, sol, x_star, _ = MPC._solve(ref.nlp(len(obstacles)).cold, prob, ref._guess(los, 0.0), False)
    assume(ok)  # no reference where cold IPOPT fails (2 of 40 draws, at its iteration limit)
    x0 = x_star.copy()
    x0[:20] += np.asarray(kick)
    ok, sol2, x, stats = MPC._solve(sqp.nlp(len(obstacles)).cold, prob, {"x0": x0}, True)
    assert ok and stats["return_status"] == "Solve_Succeeded"
    assert np.abs(x[:20] - x_star[:20]).max() < TAU_TOL
    state, v, c = obs.rover[0], float(obs.speed[0]), float(obs.c[0])
    p_star, _ = rollout(state, x_star[:20], v, c, obs.dt)
    p, _ = rollout(state, x[:20], v, c, obs.dt)
    assert np.abs(p - p_star).max() < POS_TOL
    assert float(sol2["f"]) == pytest.approx(float(sol["f"]), abs=COST_TOL)
    # the SQP's slack is primal feasible; IPOPT's may end 1e-8 below its bound
    assert x[20:].min() >= -1e-12 and x_star[20:].min() >= -1e-7


# The stall (module docstring): a full turn sits on the bound psi -/+ pi of the commands, and
# the branch choice of unwrap_near turned a planned right turn of pi into a left turn of pi
# (and back on the next step), so the heading swung +/-1.24 rad and the rover drove away from
# the goal. It needs a wound heading (|psi| of tens of rad: psi - pi rounds), as after the
# noisy encounters of the paper campaign; before the fix both solvers stalled in these cases
# (measured: each drove 400 s without reaching a goal 10 m away that 217 s reach).
@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
@pytest.mark.parametrize(("psi", "rel_deg"), [(-35.9706, -170.0), (-36.5, 110.0), (-35.0, 170.0)])
def test_a_wound_heading_with_the_goal_behind_reaches_the_goal(solver, psi, rel_deg):
    base = resolve_scenario("crossing").with_obstacles(())
    bearing = psi + np.radians(rel_deg)
    scen = replace(
        base,
        goal=replace(base.goal, position=(10.0 * np.cos(bearing), 10.0 * np.sin(bearing))),
        rover=replace(base.rover, heading_deg=float(np.degrees(psi))),
        sim=replace(base.sim, t_max=400.0),
    )
    m = simulate(scen, MPC(solver=solver)).episode_metrics(0)
    assert m["reached_goal"] and m["solver_failures"] == 0
    # 10 m at 0.044 m/s is 225 s, less the goal radius: a turn of at most a few tens of s
    assert m["steps"] < 240


@pytest.mark.slow
@given(st.floats(-60.0, 60.0), st.floats(120.0, 240.0), st.sampled_from(["sqp", "ipopt"]))
@settings(max_examples=20, deadline=None)
def test_the_applied_command_turns_the_way_its_plan_turns(psi, rel_deg, solver):
    """Free space, any heading branch, the goal behind: the command applied is the plan's first
    command on the plan's branch, up to the rounding of unwrap_near (a command on the bound
    psi -/+ pi must not be moved to psi +/- pi, 2 pi away)."""
    scen = resolve_scenario("crossing").with_obstacles(())
    b = Batch.from_scenarios([scen])
    bearing = psi + np.radians(rel_deg)
    state = np.array([[0.0, 0.0, psi]])
    b.goal[0] = (10.0 * np.cos(bearing), 10.0 * np.sin(bearing))
    obs = conformance_observation(
        b, 0.0, state, np.zeros((1, 0, 4)), np.zeros((1, 0), dtype=bool), np.ones(1, bool)
    )
    mpc = MPC(solver=solver)
    mpc.reset(1)
    out = mpc.act(obs)
    plan = mpc.last_plan(0)
    assert out.tau[0] == pytest.approx(plan.tau[0], abs=1e-12)
    assert abs(out.tau[0] - psi) <= np.pi + 1e-6  # the tau range (IPOPT may relax it 1e-6)
    # and the plan does turn towards the goal: its heading after the horizon points there
    err = wrap_angle(plan.headings[-1] - los_heading(plan.positions[-1:], b.goal)[0])
    assert abs(err) < 0.1


@pytest.mark.slow
def test_an_episode_gives_the_same_numbers_alone_and_in_a_batch():
    # qpOASES hot-starts each QP from its solver object's last one: with the objects shared
    # by a batch, episodes 1 and 2 here moved by 1e-15 rad in 120 steps
    from avo_verify.sensing import NoiseConfig, NoisySensor

    s = resolve_scenario("paper")

    def taus(idx):
        batch = Batch.from_scenarios([s] * len(idx))
        batch = replace(batch, n_steps=np.full(len(idx), 120, dtype=np.int64))
        sensor = NoisySensor(NoiseConfig(position_sigma=0.5), 4)
        r = simulate(batch, load_controller("mpc"), sensor=sensor, seeds=np.array(idx), record=True)
        return r.trajectory.tau

    together = taus([0, 1, 2])
    for i in range(3):
        np.testing.assert_array_equal(together[i], taus([i])[0], err_msg=f"episode {i}")
