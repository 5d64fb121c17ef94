"""Reactive agents (``[[agents]]``): blind agents are obstacles, ORCA agents yield as RVO2
does, social force against its closed form, every key's bad input, the schema round trip."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import mpmath
import numpy as np
import pyrvo
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.agents import (
    POLICY_PARAMS,
    Agent,
    AgentStepper,
    preferred_velocity,
    social_force_velocity,
)
from avo_verify.registry import load_controller
from avo_verify.scenario import (
    Obstacle,
    ScenarioError,
    dumps_scenario,
    load_scenario,
    parse_scenario,
    resolve_scenario,
)
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import METRIC_NAMES, Batch, simulate

ROOT = Path(__file__).resolve().parents[1]


def _agent(policy: str, **kw) -> Agent:
    defaults = dict(POLICY_PARAMS[policy])
    defaults.update({k: v for k, v in kw.items() if k in defaults})
    base = dict(
        position=(48.0, 0.0),
        goal=(-1000.0, 0.0),
        preferred_speed=0.02777777777777778,
        max_speed=0.04,
        radius=1.0,
        sees_rover=False,
    )
    base.update({k: v for k, v in kw.items() if k not in defaults})
    return Agent(policy=policy, params=tuple(defaults.items()), **base)


# --------------------------------------------------------------------------- blind = obstacle


def _same(a, b) -> None:
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
    np.testing.assert_array_equal(
        a.metrics["per_obstacle_min_separation"], b.metrics["per_obstacle_min_separation"]
    )


@pytest.mark.parametrize("policy", ["constant-velocity", "social-force", "orca"])
@pytest.mark.parametrize("method", ["avo", "vo"])
def test_blind_agent_gives_the_obstacles_numbers_bit_for_bit(policy, method):
    """head-on's obstacle (heading 180 deg, 0.0278 m/s) as a blind agent walking west: the
    same metrics and the same true trajectory, bit for bit (perfect and noisy sensors)."""
    base = resolve_scenario("head-on")
    assert base.obstacles[0] == Obstacle((48.0, 0.0), 180.0, 0.02777777777777778, 1.0)
    agent_scene = replace(base, obstacles=(), agents=(_agent(policy),))
    ctrl = lambda: load_controller(method)  # noqa: E731
    ref = simulate(base, ctrl(), record=True)
    got = simulate(agent_scene, ctrl(), record=True)
    _same(ref, got)
    assert ref.trajectory is not None and got.trajectory is not None
    np.testing.assert_array_equal(ref.trajectory.obstacles, got.trajectory.obstacles)
    np.testing.assert_array_equal(ref.trajectory.rover, got.trajectory.rover)
    assert ref.metrics["min_separation"][0] < base.safety.min_separation + 10  # they meet
    # the fused loop (obstacle) and the step loop (agent) agree too, under seeded noise
    seeds = np.arange(3)
    noise = NoiseConfig(position_sigma=0.5, accel_sigma=0.001)
    fused = simulate(Batch.repeat(base, 3), ctrl(), sensor=NoisySensor(noise), seeds=seeds)
    stepped = simulate(Batch.repeat(agent_scene, 3), ctrl(), sensor=NoisySensor(noise), seeds=seeds)
    _same(fused, stepped)


# --------------------------------------------------------------------------- ORCA head-on


def _orca_line_velocity(pa, va, pref, ra, vmax, pb, vb, rb, tau):
    """RVO2's new velocity of agent a against one body b, in float64 (van den Berg et al.,
    "Reciprocal n-body collision avoidance", 2011, sec. 5: the ORCA half-plane through
    ``v_a + u / 2`` with normal ``u``, then the velocity nearest ``pref`` in it and in the
    speed disc)."""
    p = np.subtract(pb, pa)
    v = np.subtract(va, vb)
    r = ra + rb
    dist2 = p @ p
    assert dist2 > r * r  # not colliding: the only case the test uses
    w = v - p / tau
    w2 = w @ w
    dot1 = w @ p
    if dot1 < 0 and dot1 * dot1 > r * r * w2:  # cut-off circle
        wl = math.sqrt(w2)
        unit = w / wl
        direction = np.array([unit[1], -unit[0]])
        u = (r / tau - wl) * unit
    else:  # legs
        leg = math.sqrt(dist2 - r * r)
        if p[0] * w[1] - p[1] * w[0] > 0:
            direction = np.array([p[0] * leg - p[1] * r, p[0] * r + p[1] * leg]) / dist2
        else:
            direction = -np.array([p[0] * leg + p[1] * r, -p[0] * r + p[1] * leg]) / dist2
        u = (v @ direction) * direction - v
    point = np.asarray(va) + 0.5 * u
    pref = np.asarray(pref, dtype=float)

    def det(a, b):
        return a[0] * b[1] - a[1] * b[0]

    if det(direction, point - pref) <= 0:  # pref admissible
        return pref
    # nearest point of the line to pref, inside the speed disc
    t = direction @ (pref - point)
    dp = direction @ point
    disc = dp * dp + vmax * vmax - point @ point
    assert disc >= 0
    t = min(max(t, -dp - math.sqrt(disc)), -dp + math.sqrt(disc))
    return point + t * direction


def _head_on(sees: bool):
    base = resolve_scenario("head-on")
    agent = _agent(
        "orca", position=(15.0, 1.0), goal=(-1000.0, 1.0), sees_rover=sees, preferred_speed=0.03
    )
    return replace(base, obstacles=(), agents=(agent,))


def test_orca_agent_yields_to_the_rover_as_rvo2_turns_it():
    """Head-on, 1 m to the rover's left, the rover going straight: the ORCA agent's velocity at
    every step is RVO2's (a fresh two-body pyrvo step from the same states, to the bit), its
    first one is the closed-form ORCA half-plane's, it turns away (north, +y) and passes
    farther than the blind agent, which keeps its line."""
    scene = _head_on(True)
    res = simulate(scene, load_controller("straight"), record=True)
    blind = simulate(_head_on(False), load_controller("straight"))
    tr = res.trajectory
    assert tr is not None
    a = scene.agents[0]
    v, rr = scene.rover.speed, scene.rover.radius
    th = a.param("time_horizon")
    # closed form of the first step
    first = _orca_line_velocity(
        a.position, a.velocity, (-0.03, 0.0), a.radius, a.max_speed, (0.0, 0.0), (v, 0.0), rr, th
    )
    np.testing.assert_allclose(tr.obstacles[0, 0, 0, 2:], first, rtol=0, atol=1e-7)
    assert first[1] > 0.0  # north, away from the rover
    # every step against a direct two-body pyrvo step from the recorded states
    n = int(res.metrics["steps"][0])
    for k in range(1, n, 97):
        sim = pyrvo.RVOSimulator(1.0, 60.0, 10, th, th, a.radius, a.max_speed, pyrvo.Vector2(0, 0))
        px, py = (float(u) for u in tr.obstacles[0, k, 0, :2])  # the state at step k
        sim.add_agent((px, py))
        sim.set_agent_velocity(0, tuple(float(u) for u in tr.obstacles[0, k - 1, 0, 2:]))
        sim.set_agent_pref_velocity(0, preferred_velocity(px, py, *a.goal, 0.03, 1.0))
        rx, ry, psi = (float(u) for u in tr.rover[0, k])
        sim.add_agent((rx, ry))
        sim.set_agent_radius(1, rr)
        sim.set_agent_max_speed(1, v)
        rv = (v * math.cos(psi), v * math.sin(psi))
        sim.set_agent_velocity(1, rv)
        sim.set_agent_pref_velocity(1, rv)
        sim.do_step()
        assert sim.get_agent_velocity(0).to_tuple() == tuple(tr.obstacles[0, k, 0, 2:])
    ys = tr.obstacles[0, : n + 1, 0, 1]
    assert ys.max() > 1.0 + 0.5  # it stepped aside by more than half a metre
    assert res.metrics["min_separation"][0] > blind.metrics["min_separation"][0] + 0.5
    assert blind.metrics["collided"][0]  # the blind one walks into the straight rover
    assert not res.metrics["collided"][0]


def test_orca_rover_and_orca_agent_both_turn_as_in_a_pure_rvo2_run():
    """The rover driven by the ``orca`` comparator against the ORCA agent: both sides turn the
    way a pure two-agent RVO2 run of the same bodies turns them (agent north, rover south)."""
    scene = _head_on(True)
    res = simulate(scene, load_controller("orca"), record=True)
    tr = res.trajectory
    assert tr is not None
    sim = pyrvo.RVOSimulator(1.0, 60.0, 10, 240.0, 240.0, 1.0, 0.04, pyrvo.Vector2(0, 0))
    sim.add_agent((15.0, 1.0))
    sim.add_agent((0.0, 0.0))
    sim.set_agent_radius(1, scene.rover.radius)
    sim.set_agent_max_speed(1, scene.rover.speed)
    ay, ry = [], []
    for _ in range(1500):
        ax_, ay_ = sim.get_agent_position(0).to_tuple()
        sim.set_agent_pref_velocity(0, preferred_velocity(ax_, ay_, -1000.0, 1.0, 0.03, 1.0))
        rx_, ry_ = sim.get_agent_position(1).to_tuple()
        sim.set_agent_pref_velocity(1, preferred_velocity(rx_, ry_, 50.0, 0.0, 0.0444, 1.0))
        sim.do_step()
        ay.append(sim.get_agent_position(0).to_tuple()[1])
        ry.append(sim.get_agent_position(1).to_tuple()[1])
    pure_agent, pure_rover = (
        np.sign(max(ay, key=lambda y: abs(y - 1.0)) - 1.0),
        np.sign(min(ry, key=lambda y: -abs(y))),
    )
    n = int(res.metrics["steps"][0])
    agent_dev = tr.obstacles[0, : n + 1, 0, 1] - 1.0
    rover_dev = tr.rover[0, : n + 1, 1]
    assert pure_agent == 1.0 and pure_rover == -1.0
    assert np.sign(agent_dev[np.argmax(np.abs(agent_dev))]) == pure_agent
    assert np.sign(rover_dev[np.argmax(np.abs(rover_dev))]) == pure_rover


# --------------------------------------------------------------------------- social force


@settings(max_examples=60, deadline=None)
@given(
    ox=st.floats(-5, 5),
    oy=st.floats(-5, 5),
    vx=st.floats(-0.05, 0.05),
    vy=st.floats(-0.05, 0.05),
    A=st.floats(0.0, 5.0),
    B=st.floats(0.05, 2.0),
    lam=st.floats(0.0, 1.0),
    tau=st.floats(0.1, 3.0),
    dt=st.floats(0.05, 2.0),
)
def test_social_force_single_repulsion_matches_its_closed_form(ox, oy, vx, vy, A, B, lam, tau, dt):
    """One body repels: ``v(dt) = v* + (v - v*) e^(-dt/tau)``, ``v* = v0 + tau A
    exp((r_i + r_j - d) / B) n w(phi)``, ``w = lam + (1 - lam)(1 + cos phi) / 2``, in 50
    digits (speed cap far above)."""
    if math.hypot(ox, oy) < 0.2 or math.hypot(vx, vy) < 1e-3:
        return
    p, v, v0 = (0.0, 0.0), (vx, vy), (0.03, 0.0)
    got = social_force_velocity(p, v, v0, 0.5, [(ox, oy, 0.3)], A, B, lam, tau, dt, 1e9)
    mp = mpmath.mp
    mp.dps = 50
    d = mpmath.sqrt(mpmath.mpf(ox) ** 2 + mpmath.mpf(oy) ** 2)
    n = (-mpmath.mpf(ox) / d, -mpmath.mpf(oy) / d)
    sp = mpmath.sqrt(mpmath.mpf(vx) ** 2 + mpmath.mpf(vy) ** 2)
    cos_phi = -(n[0] * vx + n[1] * vy) / sp
    w = lam + (1 - mpmath.mpf(lam)) * (1 + cos_phi) / 2
    f = A * mpmath.exp((mpmath.mpf(0.8) - d) / B) * w
    for i in range(2):
        star = v0[i] + tau * f * n[i]
        want = star + (v[i] - star) * mpmath.exp(-mpmath.mpf(dt) / tau)
        assert got[i] == pytest.approx(float(want), rel=1e-12, abs=1e-15)


def test_social_force_directions_and_stability():
    """Pushed away from the body; the weight is 1 ahead and lambda behind; a velocity equal to
    v* is a fixed point; any dt (even >> tau) contracts towards v* without overshoot."""
    ahead = social_force_velocity((0, 0), (0.03, 0), (0.03, 0), 0.5, [(1.0, 0, 0.5)],
                                  2.1, 0.3, 0.25, 0.5, 1e-9, 1e9)  # fmt: skip
    behind = social_force_velocity((0, 0), (0.03, 0), (0.03, 0), 0.5, [(-1.0, 0, 0.5)],
                                   2.1, 0.3, 0.25, 0.5, 1e-9, 1e9)  # fmt: skip
    assert ahead[0] < 0.03 < behind[0]  # pushed back / forward
    ratio = (behind[0] - 0.03) / (0.03 - ahead[0])
    assert ratio == pytest.approx(0.25, rel=1e-6)  # lambda: the weight of what is behind
    f = 2.1 * math.exp((1.0 - 2.0) / 0.3)
    star = (0.0, 0.5 * f)  # v0 = 0, a body 2 m south, isotropic (lambda = 1), tau = 0.5 s
    same = social_force_velocity((0, 0), star, (0, 0), 0.5, [(0, -2.0, 0.5)],
                                 2.1, 0.3, 1.0, 0.5, 10.0, 1e9)  # fmt: skip
    assert same == pytest.approx(star, rel=1e-13)
    for dt in (0.1, 1.0, 10.0):
        v1 = social_force_velocity((0, 0), (0.0, -0.2), (0, 0), 0.5, [(0, -2.0, 0.5)],
                                   2.1, 0.3, 1.0, 0.5, dt, 1e9)  # fmt: skip
        assert -0.2 < v1[1] < star[1] + 1e-15
    capped = social_force_velocity((0, 0), (0, 0), (0.03, 0), 0.5, [(0, -0.9, 0.5)],
                                   2.1, 0.3, 0.5, 0.5, 1.0, 0.04)  # fmt: skip
    assert math.hypot(*capped) == pytest.approx(0.04, rel=1e-14)


def test_social_force_agent_in_the_simulator_takes_the_formula_step():
    """The first step of a social-force agent that sees the rover beside its path: the
    velocity the simulator records is the formula's from the initial true states."""
    base = resolve_scenario("head-on")
    a = _agent("social-force", position=(3.0, 2.0), goal=(3.0, 100.0), sees_rover=True)
    scene = replace(base, obstacles=(), agents=(a,))
    tr = simulate(scene, load_controller("straight"), record=True).trajectory
    assert tr is not None
    want = social_force_velocity(
        a.position, a.velocity, preferred_velocity(3.0, 2.0, 3.0, 100.0, a.preferred_speed, 1.0),
        a.radius, [(0.0, 0.0, scene.rover.radius)], 2.1, 0.3, 0.5, 0.5, 1.0, a.max_speed,
    )  # fmt: skip
    assert tuple(tr.obstacles[0, 0, 0, 2:]) == want
    assert want[1] > a.velocity[1]  # pushed north, away from the rover
    # a stepper with no agent rows active leaves velocities alone
    rows = tr.obstacles[:, 0].copy()
    AgentStepper(scene.agents, 0).decide(
        1.0, tr.rover[:, 0], np.array([0.04]), np.array([1.5]), rows, np.array([False])
    )
    np.testing.assert_array_equal(rows, tr.obstacles[:, 0])


# --------------------------------------------------------------------------- schema

GOOD = """name = "a"
[rover]
position = [0.0, 0.0]
heading_deg = 0.0
speed = 0.05
c = 0.5
radius = 1.0
[goal]
position = [30.0, 0.0]
radius = 0.5
[safety]
min_separation = 3.0
[sim]
dt = 1.0
t_max = 20.0
[[agents]]
policy = "orca"
position = [20.0, 0.5]
goal = [-10.0, 0.5]
preferred_speed = 0.03
max_speed = 0.04
radius = 1.0
sees_rover = true
neighbor_dist = 30.0
max_neighbors = 5
time_horizon = 100.0
time_horizon_obst = 50.0
[[agents]]
policy = "social-force"
position = [10.0, 5.0]
goal = [10.0, -10.0]
preferred_speed = 0.02
max_speed = 0.03
radius = 0.5
A = 2.0
B = 0.4
lambda = 0.3
tau = 0.6
"""


def _bad(old: str, new: str, nth: int = 0) -> str:
    parts = GOOD.split(old)
    assert len(parts) > nth + 1, old
    return old.join(parts[: nth + 1]) + new + old.join(parts[nth + 1 :])


PREF, THO = "preferred_speed = 0.03", "time_horizon_obst = 50.0"
BAD = [
    (_bad('policy = "orca"', 'policy = "boids"'), "agents[0].policy", "must be one of"),
    (_bad('policy = "orca"\n', ""), "agents[0].policy", "missing required key"),
    (_bad("[20.0, 0.5]", "[20.0]"), "agents[0].position", "expected [x, y]"),
    (_bad("[20.0, 0.5]", "[0.5, 0.5]"), "agents[0].position", "overlaps the rover"),
    (_bad("[20.0, 0.5]", "[2e12, 0.5]"), "agents[0].position[0]", "magnitude"),
    (_bad("goal = [-10.0, 0.5]\n", ""), "agents[0].goal", "missing required key"),
    (_bad("[-10.0, 0.5]", '["w", 0.5]'), "agents[0].goal[0]", "expected a number"),
    (_bad(PREF, "preferred_speed = -0.03"), "agents[0].preferred_speed", ">= 0"),
    (_bad(PREF, "preferred_speed = 0.05"), "agents[0].preferred_speed", "max_speed"),
    (_bad(PREF, "preferred_speed = 1e-310"), "agents[0].preferred_speed", "subnormal"),
    (_bad("max_speed = 0.04", "max_speed = 0.0"), "agents[0].max_speed", "> 0"),
    (_bad("max_speed = 0.04", "max_speed = inf"), "agents[0].max_speed", "finite"),
    (_bad("radius = 1.0\nsees", "radius = -1.0\nsees"), "agents[0].radius", ">= 0"),
    (_bad("sees_rover = true", "sees_rover = 1"), "agents[0].sees_rover", "true or false"),
    (_bad("neighbor_dist = 30.0", "neighbor_dist = 0.0"), "agents[0].neighbor_dist", "> 0"),
    (_bad("max_neighbors = 5", "max_neighbors = 0"), "agents[0].max_neighbors", "must be in"),
    (_bad("max_neighbors = 5", "max_neighbors = 2.5"), "agents[0].max_neighbors", "integer"),
    (_bad("time_horizon = 100.0", "time_horizon = -1.0"), "agents[0].time_horizon", "> 0"),
    (_bad(THO, "time_horizon_obst = 0"), "agents[0].time_horizon_obst", "> 0"),
    (_bad("A = 2.0", "A = -2.0"), "agents[1].A", ">= 0"),
    (_bad("B = 0.4", "B = 0.0"), "agents[1].B", "> 0"),
    (_bad("lambda = 0.3", "lambda = 1.5"), "agents[1].lambda", "must be in [0, 1]"),
    (_bad("lambda = 0.3", "lambda = 1e-320"), "agents[1].lambda", "subnormal"),
    (_bad("tau = 0.6", 'tau = "slow"'), "agents[1].tau", "expected a number"),
    (_bad("A = 2.0", "A = 2e13"), "agents[1].A", "magnitude"),
    (_bad("time_horizon = 100.0", "A = 2.0"), "agents[0].A", "unknown key for policy 'orca'"),
    (_bad("A = 2.0", "neighbor_dist = 2.0"), "agents[1].neighbor_dist", "unknown key"),
    ("agents = 3\n" + GOOD.split("[[agents]]")[0], "agents", "expected an array of tables"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "key", "reason"), BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_every_agent_key_has_its_bad_input_error(tmp_path, text, key, reason):
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert err.value.key == key
    assert reason in str(err.value)
    assert str(p) in str(err.value)


def test_bad_agent_file_exits_2_naming_file_key_reason(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(_bad("lambda = 0.3", "lambda = 2.0"), encoding="utf-8")
    r = subprocess.run(
        [sys.executable, "-m", "avo_verify.cli", "run", str(p), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert r.returncode == 2
    assert f"{p}: agents[1].lambda: must be in [0, 1]" in r.stderr
    assert "Traceback" not in r.stderr


def test_good_file_runs_and_metrics_json_records_policies(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD, encoding="utf-8")
    s = load_scenario(p)
    assert [a.policy for a in s.agents] == ["orca", "social-force"]
    assert s.n_obstacles == 2 and s.agents[0].param("max_neighbors") == 5
    from avo_verify.cli import main

    assert main(["run", str(p), "--method", "avo", "--out", str(tmp_path / "o")]) in (0, 1)
    assert (tmp_path / "o" / "fig4_paths.png").stat().st_size > 0  # figures label agents
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    agents = doc["scenario"]["agents"]
    assert agents[0]["policy"] == "orca" and agents[0]["time_horizon_obst"] == 50.0
    assert agents[1] == {
        "policy": "social-force", "position": [10.0, 5.0], "goal": [10.0, -10.0],
        "preferred_speed": 0.02, "max_speed": 0.03, "radius": 0.5, "sees_rover": True,
        "A": 2.0, "B": 0.4, "lambda": 0.3, "tau": 0.6,
    }  # fmt: skip


def fl(lo: float, hi: float):
    return st.floats(lo, hi, allow_subnormal=False)


finite = fl(-1e3, 1e3)


@st.composite
def agent_tables(draw):
    policy = draw(st.sampled_from(["orca", "social-force", "constant-velocity"]))
    vmax = draw(fl(1e-3, 10.0))
    table = {
        "policy": policy,
        "position": [draw(fl(5.0, 1e3)), draw(finite)],
        "goal": [draw(finite), draw(finite)],
        "preferred_speed": draw(st.sampled_from([0.0, 0.5, 1.0])) * vmax,
        "max_speed": vmax,
        "radius": draw(fl(0.0, 3.0)),
    }
    if draw(st.booleans()):
        table["sees_rover"] = draw(st.booleans())
    for k in POLICY_PARAMS[policy]:
        if draw(st.booleans()):
            table[k] = {
                "max_neighbors": draw(st.integers(1, 50)),
                "lambda": draw(fl(0.0, 1.0)),
                "A": draw(fl(0.0, 10.0)),
            }.get(k, draw(fl(0.01, 500.0)))
    return table


@settings(max_examples=25, deadline=None)
@given(st.lists(agent_tables(), min_size=1, max_size=3))
def test_schema_round_trip_and_every_accepted_file_runs(tables):
    doc = tomllib.loads(GOOD.split("[[agents]]")[0])
    doc["agents"] = tables
    doc["sim"]["t_max"] = 3.0
    s = parse_scenario(doc, "<h>")
    assert parse_scenario(tomllib.loads(dumps_scenario(s)), "<h>") == s
    res = simulate(s, load_controller("avo"), record=True)
    assert res.trajectory is not None
    obs = res.trajectory.obstacles[0]
    assert np.isfinite(obs).all()
    speeds = np.hypot(obs[:, :, 2], obs[:, :, 3])
    caps = np.array([a.max_speed for a in s.agents])
    assert (speeds <= caps * (1 + 1e-6) + 1e-12).all()  # never above max_speed


def test_agents_sit_between_obstacles_and_tracks():
    """``crowd``'s recorded tracks with a blind agent, against the same tracks with the
    equivalent obstacle (the straight rover's path does not depend on them): every row's
    minimum separation is the same, bit for bit, in the same order."""
    crowd = resolve_scenario("crowd")
    agent = _agent("constant-velocity", position=(6.0, 3.0), goal=(6.0, -1000.0),
                   preferred_speed=0.5, max_speed=1.0, radius=0.3)  # fmt: skip
    with_agent = replace(crowd, agents=(agent,))
    with_obstacle = replace(crowd, obstacles=(Obstacle((6.0, 3.0), -90.0, 0.5, 0.3),))
    a = simulate(with_agent, load_controller("straight"))
    b = simulate(with_obstacle, load_controller("straight"))
    assert a.batch.n_agents == 1 and a.batch.n_tracks == len(crowd.tracks) > 0
    _same(a, b)
    assert np.isfinite(a.metrics["per_obstacle_min_separation"][0, 0])


EXTREMES = {
    "social-force": [
        {"A": 1e12, "B": 2.3e-308, "tau": 2.3e-308},
        {"A": 0.0, "B": 1e12, "tau": 1e12},
        {"A": 1e-300, "B": 1e-300, "tau": 0.5},
        {"A": 1e12, "B": 1.0, "tau": 1e12},
    ],
    "orca": [
        {"time_horizon": 2.3e-308, "neighbor_dist": 1e12, "max_neighbors": 1},
        {"time_horizon": 1e12, "neighbor_dist": 2.3e-308, "max_neighbors": 100000},
        {"time_horizon": 1e12, "time_horizon_obst": 1e-300, "neighbor_dist": 1e12},
    ],
}


@pytest.mark.parametrize(
    ("policy", "params"), [(p, q) for p, qs in EXTREMES.items() for q in qs], ids=str
)
@pytest.mark.parametrize("speed", [0.0, 1e12])
def test_extreme_accepted_agents_run_to_finite_states(policy, params, speed):
    """Two agents 1e-9 m apart, with the schema's extreme magnitudes: the run finishes with
    finite states (no overflow, no NaN) and no agent above its max_speed."""
    doc = tomllib.loads(GOOD.split("[[agents]]")[0])
    doc["sim"]["t_max"] = 3.0
    doc["agents"] = [
        {"policy": policy, "position": [10.0, 1e-9 * j], "goal": [-1e12, 1e12],
         "preferred_speed": speed, "max_speed": 1e12, "radius": 0.5, **params}
        for j in range(2)
    ]  # fmt: skip
    s = parse_scenario(doc, "<x>")
    res = simulate(s, load_controller("avo"), record=True)
    assert res.trajectory is not None
    obs = res.trajectory.obstacles
    assert np.isfinite(obs).all()
    assert (np.hypot(obs[..., 2], obs[..., 3]) <= 1e12 * (1 + 1e-9)).all()


def test_a_batch_of_episodes_with_other_agent_positions_and_goals_gives_each_its_numbers():
    """Episodes of one batch may differ in their agents' starts and goals: each episode of
    the batch gives the numbers it gives alone, bit for bit (every policy)."""
    base = _head_on(True)
    a = base.agents[0]
    sf = _agent("social-force", position=(20.0, -4.0), goal=(20.0, 100.0), sees_rover=True)
    one = replace(base, agents=(a, sf))
    two = replace(
        base,
        agents=(
            replace(a, position=(25.0, -1.0), goal=(-100.0, 3.0)),
            replace(sf, position=(18.0, -6.0), goal=(30.0, 100.0)),
        ),
    )
    batch = simulate(Batch.from_scenarios([one, two]), load_controller("avo"))
    for b, s in enumerate((one, two)):
        alone = simulate(s, load_controller("avo"))
        for k in METRIC_NAMES:
            np.testing.assert_array_equal(batch.metrics[k][b], alone.metrics[k][0], err_msg=k)
    assert batch.metrics["min_separation"][0] != batch.metrics["min_separation"][1]
    with pytest.raises(ValueError, match="share their agents"):
        Batch.from_scenarios([one, replace(two, agents=(replace(a, radius=2.0), sf))])
