"""The MPC's shortcut: skip the multi-start where every plan needs slack; same numbers."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

import comparators.mpc as mpc_module
from avo_verify.campaign import parse_spec
from avo_verify.campaign.episodes import episode_scenario
from avo_verify.registry import load_controller
from avo_verify.sensing import NoisySensor
from avo_verify.simulator import METRIC_NAMES, Batch, simulate
from avo_verify.tomlspec import SpecDocument
from comparators.mpc_nlp import rollout, slack_unavoidable
from reports.compare import build_compare_spec

N = 20
TOL = 1e-6


def params(rover, obstacles, cs=5.0, v=0.0444, c=0.5, h=1.0, tight=0.0, visible=None):
    m = len(obstacles)
    vis = np.ones(m) if visible is None else np.asarray(visible, dtype=float)
    return np.concatenate(
        [rover, [50.0, 0.0, cs, v, c, h], np.ravel(obstacles), vis, np.full(N * m, tight)]
    )


def forced_slack(p, m, tau):
    """The largest slack the NLP's separation constraints force on the plan ``tau``."""
    x, y, psi, _, _, cs, v, c, h = p[:9]
    pos, _ = rollout(np.array([x, y, psi]), tau, v, c, h)
    est = p[9 : 9 + 4 * m].reshape(m, 4)
    act = p[9 + 4 * m : 9 + 5 * m] > 0.5
    tight = p[9 + 5 * m :].reshape(N, m)
    worst = -np.inf
    for k in range(1, N + 1):
        for i in range(m):
            if not act[i]:
                continue
            q = est[i, :2] + est[i, 2:] * k * h
            chord = (v + np.hypot(*est[i, 2:])) * h
            need = (cs + tight[k - 1, i]) ** 2 + chord**2 / 4 - np.sum((pos[k] - q) ** 2)
            worst = max(worst, need)
    return worst


def test_an_obstacle_on_the_rover_forces_slack_and_a_far_one_does_not():
    rover = [0.0, 0.0, 0.0]
    assert slack_unavoidable(params(rover, [[1.0, 0.0, 0.0, 0.0]]), 1, N, True, TOL)
    assert not slack_unavoidable(params(rover, [[30.0, 0.0, 0.0, 0.0]]), 1, N, True, TOL)
    # invisible: its constraint is inactive
    hidden = params(rover, [[1.0, 0.0, 0.0, 0.0]], visible=[0.0])
    assert not slack_unavoidable(hidden, 1, N, True, TOL)
    # just outside C_s now, but coming straight at the rover: forced later in the horizon
    coming = params(rover, [[5.5, 0.0, -0.1, 0.0]])
    assert slack_unavoidable(coming, 1, N, True, TOL)


@settings(max_examples=150, deadline=None)
@given(
    ox=st.floats(-8.0, 8.0),
    oy=st.floats(-8.0, 8.0),
    vx=st.floats(-0.1, 0.1),
    vy=st.floats(-0.1, 0.1),
    tight=st.floats(0.0, 2.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_where_slack_is_called_unavoidable_no_plan_avoids_it(ox, oy, vx, vy, tight, seed):
    p = params([0.0, 0.0, 0.3], [[ox, oy, vx, vy]], tight=tight)
    if not slack_unavoidable(p, 1, N, True, TOL):
        return
    rng = np.random.default_rng(seed)
    for tau in (
        np.full(N, 0.3),
        0.3 + rng.uniform(-np.pi, np.pi, N),
        np.full(N, 0.3 + np.pi),  # turning away as hard as possible
        np.full(N, 0.3 + np.arctan2(-oy, -ox)),  # heading straight away from it
    ):
        assert forced_slack(p, 1, tau) > TOL


@pytest.mark.slow
def test_the_shortcut_changes_no_number(monkeypatch):
    doc, base = build_compare_spec("paper", methods=["mpc-cc"])
    plan = parse_spec(SpecDocument(doc, "t", base, tomli_w.dumps(doc))).plan()
    batch = Batch.from_scenarios([episode_scenario(plan, 1)])
    runs = []
    for skip in (True, False):
        if not skip:
            monkeypatch.setattr(mpc_module, "slack_unavoidable", lambda *a: False)
        res = simulate(batch, load_controller("mpc-cc"), sensor=NoisySensor(plan.noise, 0),
                       seeds=np.array([1]))  # fmt: skip
        runs.append(res.metrics)
    assert runs[0]["slack_steps"][0] > 0  # the shortcut had steps to act on
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(runs[0][k], runs[1][k], err_msg=k)
