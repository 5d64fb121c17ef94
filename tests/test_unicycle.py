"""The braking rover: its exact step against an ODE solver, the schema, the simulator and the
braking ``cbf``."""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from avo_verify.conformance import ConformanceError, check_controller
from avo_verify.controller import ControlOutput, Observation
from avo_verify.model import rover_step_xy
from avo_verify.registry import load_controller
from avo_verify.scenario import (
    ScenarioError,
    dumps_scenario,
    load_scenario,
    parse_scenario,
    resolve_scenario,
)
from avo_verify.simulator import METRIC_NAMES, ControllerError, simulate
from avo_verify.unicycle import speed_profile, unicycle_step_xy
from comparators.cbf import CBFQP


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


# --------------------------------------------------------------------------- in the simulator


def _braking(scenario, max_speed=0.05, accel_max=0.01):
    return replace(
        scenario,
        rover=replace(scenario.rover, model="unicycle", max_speed=max_speed, accel_max=accel_max),
    )


class Braker:
    """The LOS law and a speed command ``u`` (m/s): the smallest controller that brakes."""

    def __init__(self, u: float = 0.0, bad: str = "") -> None:
        self.name, self.u, self.bad = "braker", u, bad
        self.inner = load_controller("straight")

    def describe(self) -> dict:
        return {"method": "braker", "speed_command_m_s": self.u}

    def reset(self, n_episodes: int, seed=None) -> None:
        self.inner.reset(n_episodes, seed)

    def act(self, obs: Observation) -> ControlOutput:
        out = self.inner.act(obs)
        speed = np.full(obs.n_episodes, self.u)
        if self.bad == "shape":
            speed = speed[:-1]
        elif self.bad == "nan":
            speed[:] = np.nan
        return ControlOutput(out.tau, out.mode, out.info, speed=speed)


FACTORIES = {
    "avo": lambda: load_controller("avo"),
    "vo": lambda: load_controller("vo"),
    "straight": lambda: load_controller("straight"),
    "cbf-brake-none": lambda: CBFQP(brake="none"),
}


@pytest.mark.parametrize("method", sorted(FACTORIES))
@pytest.mark.parametrize("name", ["head-on", "crossing"])
def test_without_a_speed_command_the_unicycle_is_the_papers_rover_bit_for_bit(method, name):
    """Controllers that command no speed keep it: every metric equals the constant-speed
    rover's (which runs advance, the braking one its mirror advance_unicycle)."""
    s = resolve_scenario(name)
    a = simulate(s, FACTORIES[method]())
    b = simulate(_braking(s), FACTORIES[method]())
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)


def test_a_braking_rover_stops_where_the_closed_form_says():
    """Commanded to stop on head-on's straight line: it covers v0^2 / (2 a) and stands; the
    obstacle, which does not react, then runs into it (braking alone cannot avoid it)."""
    s = _braking(resolve_scenario("head-on"))
    res = simulate(s, Braker(0.0), record=True)
    v0, a = s.rover.speed, s.rover.accel_max
    assert res.metrics["path_length"][0] == pytest.approx(v0 * v0 / (2 * a), rel=1e-12)
    tr = res.trajectory
    assert tr is not None
    assert tr.rover[0, -1, 0] == pytest.approx(v0 * v0 / (2 * a), rel=1e-12)
    assert (tr.rover[0, :, 1] == 0.0).all()
    assert not res.metrics["reached_goal"][0] and res.metrics["collided"][0]
    # speeding up to max_speed: the goal 50 m away, 0.5 m radius, reached at the closed form
    fast = simulate(s, Braker(1.0))
    vmax = s.rover.max_speed
    ta = (vmax - v0) / a
    ramp = v0 * ta + 0.5 * a * ta * ta
    assert fast.metrics["time_to_goal"][0] == pytest.approx(ta + (49.5 - ramp) / vmax, rel=1e-9)


def test_check_controller_covers_the_braking_rover():
    s = _braking(resolve_scenario("crossing"))
    check_controller(lambda: Braker(0.02), scenario=s, steps=6, n_episodes=3)
    check_controller(lambda: load_controller("avo"), scenario=s, steps=6, n_episodes=3)
    with pytest.raises(ConformanceError, match=r"speed has shape \(2,\), expected \(3,\)"):
        check_controller(lambda: Braker(0.02, bad="shape"), scenario=s, steps=3, n_episodes=3)
    with pytest.raises(ConformanceError, match="non-finite speed"):
        check_controller(lambda: Braker(0.02, bad="nan"), scenario=s, steps=3, n_episodes=3)
    with pytest.raises(ControllerError, match="non-finite speed"):
        simulate(s, Braker(0.02, bad="nan"))


# --------------------------------------------------------------------------- schema

GOOD = """[rover]
position = [0.0, 0.0]
heading_deg = 0.0
speed = 0.04
c = 0.5
radius = 1.0
model = "unicycle"
max_speed = 0.05
accel_max = 0.01
[goal]
position = [30.0, 0.0]
radius = 0.5
[safety]
min_separation = 3.0
[sim]
dt = 1.0
t_max = 20.0
"""

BAD = [
    ('model = "unicycle"', 'model = "tank"', "rover.model", "must be one of"),
    ('model = "unicycle"', "model = 3", "rover.model", "expected a string"),
    ('model = "unicycle"', 'model = "constant-speed"', "rover.max_speed", "only with"),
    ("accel_max = 0.01\n", "", "rover.accel_max", "missing required key"),
    ("accel_max = 0.01", "accel_max = 0.0", "rover.accel_max", "> 0"),
    ("max_speed = 0.05", "max_speed = -1.0", "rover.max_speed", "> 0"),
    ("max_speed = 0.05", "max_speed = 2e12", "rover.max_speed", "magnitude"),
    ("accel_max = 0.01", "accel_max = 1e-310", "rover.accel_max", "subnormal"),
    ("max_speed = 0.05", "max_speed = 0.03", "rover.speed", "rover.max_speed"),
    ("max_speed = 0.05", 'max_speed = "fast"', "rover.max_speed", "expected a number"),
]


@pytest.mark.parametrize(("old", "new", "key", "reason"), BAD, ids=[b[2] + ":" + b[3] for b in BAD])
def test_every_braking_key_has_its_bad_input_error(tmp_path, old, new, key, reason):
    p = tmp_path / "s.toml"
    assert old in GOOD
    p.write_text(GOOD.replace(old, new), encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert err.value.key == key and reason in str(err.value) and str(p) in str(err.value)


def test_bad_braking_file_exits_2_and_a_good_one_round_trips(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("accel_max = 0.01", "accel_max = -2.0"), encoding="utf-8")
    r = subprocess.run(
        [sys.executable, "-m", "avo_verify.cli", "run", str(p), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
        check=False,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{p}: rover.accel_max: must be > 0 m/s^2" in r.stderr
    s = parse_scenario(tomllib.loads(GOOD), "<g>")
    assert s.rover.model == "unicycle" and s.rover.accel_max == 0.01
    assert parse_scenario(tomllib.loads(dumps_scenario(s)), "<g>") == s
    plain = parse_scenario(
        tomllib.loads(GOOD.split('model = "unicycle"')[0] + GOOD.split("accel_max = 0.01\n")[1]),
        "<p>",
    )
    assert "model" not in dumps_scenario(plain)  # the paper's files are unchanged


# --------------------------------------------------------------------------- the braking cbf


def _offset(res, s) -> float:
    """Largest distance (m) of the rover from the start-goal line (both on y = 0 here)."""
    tr = res.trajectory
    return float(np.abs(tr.rover[0, tr.active[0], 1]).max())


def test_braking_cbf_keeps_cs_head_on_and_brakes_instead_of_swerving_when_overtaking():
    """``cbf`` on the unicycle (``brake = "after"``) keeps C_s in head-on; with
    ``brake = "first"`` it keeps C_s in overtaking by slowing behind the obstacle, off the
    line by less than a fifth of the constant-speed filter's swerve."""
    head = resolve_scenario("head-on")
    res = simulate(_braking(head, head.rover.speed, 0.002), CBFQP(), record=True)
    assert res.metrics["min_separation"][0] >= head.safety.min_separation
    assert res.metrics["reached_goal"][0]
    over = resolve_scenario("overtaking")
    const = simulate(over, CBFQP(brake="none"), record=True)
    brake = simulate(_braking(over, over.rover.speed, 0.002), CBFQP(brake="first"), record=True)
    assert const.metrics["min_separation"][0] >= over.safety.min_separation
    assert brake.metrics["min_separation"][0] >= over.safety.min_separation
    assert brake.metrics["reached_goal"][0] and brake.metrics["slack_steps"][0] == 0
    assert _offset(brake, over) < _offset(const, over) / 5
    assert const.metrics["time_to_goal"][0] < brake.metrics["time_to_goal"][0]  # the price


def test_brake_option_changes_nothing_on_the_papers_rover():
    s = resolve_scenario("head-on")
    ref = simulate(s, CBFQP(brake="none"))
    for brake in ("after", "first"):
        got = simulate(s, CBFQP(brake=brake))
        for k in METRIC_NAMES:
            np.testing.assert_array_equal(ref.metrics[k], got.metrics[k], err_msg=k)
    with pytest.raises(ValueError, match="brake must be"):
        CBFQP(brake="sometimes")


def test_braking_cbf_passes_check_controller():
    s = _braking(resolve_scenario("head-on"), resolve_scenario("head-on").rover.speed, 0.002)
    check_controller(lambda: CBFQP(brake="first"), scenario=s, steps=5, n_episodes=3)


PLUGIN = """from comparators.cbf import CBFQP


class BrakeFirst(CBFQP):
    def __init__(self) -> None:
        super().__init__(brake="first", name="cbf-brake-first")


class NoBrake(CBFQP):
    def __init__(self) -> None:
        super().__init__(brake="none", name="cbf-no-brake")
"""


@pytest.mark.slow
def test_compare_runs_braking_and_constant_speed_cbf_on_a_braking_rover(tmp_path):
    """End to end: ``compare`` on a scenario whose rover can brake, the filter braking and at
    constant speed side by side in one report."""
    (tmp_path / "brakes.py").write_text(PLUGIN, encoding="utf-8")
    over = resolve_scenario("overtaking")
    s = _braking(replace(over, name="overtaking-braking"), over.rover.speed, 0.002)
    (tmp_path / "s.toml").write_text(dumps_scenario(s), encoding="utf-8")
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, "-m", "avo_verify.cli", "compare", str(tmp_path / "s.toml"),
         "--methods", "brakes:NoBrake,brakes:BrakeFirst", "--episodes", "2",
         "--out", str(tmp_path / "cmp")],
        capture_output=True, text=True, cwd=root, check=False,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(tmp_path)])},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    report = (tmp_path / "cmp" / "report.md").read_text(encoding="utf-8")
    assert "brakes:NoBrake" in report and "brakes:BrakeFirst" in report


@pytest.mark.parametrize("accel_max", [2.3e-308, 1e12])
@pytest.mark.parametrize("max_speed", [0.0444444444444444446, 1e12])
@pytest.mark.parametrize("u", [0.0, 1e12, -1e12])
def test_extreme_accepted_braking_rovers_run_to_finite_states(accel_max, max_speed, u):
    s = _braking(resolve_scenario("crossing"), max_speed, accel_max)
    res = simulate(replace(s, sim=replace(s.sim, t_max=5.0)), Braker(u), record=True)
    assert res.trajectory is not None and np.isfinite(res.trajectory.rover).all()
    assert np.isfinite(res.metrics["path_length"]).all()
