"""AVO's compiled decision: every build of it decides bit for bit what its Python source does.

The decision (``decide_one``, compiled without reference counting) is inlined into the
refcount-free loops of ``decide_batch`` and of the fused episode kernel, and here, as a
second build, into an ordinary refcounting kernel (which gets the refcounts back); the
reference is the same Python functions run by the interpreter
(:func:`avo_decisions.decide_interpreted`). They are compared on every step of every built-in
scenario, closed loop, for every AVO variant (perfect and noisy sensing), and on
Hypothesis-drawn encounters that reach the corners (receding and static obstacles, ties,
held sides, hidden obstacles). Equality is exact, NaN included: one ulp of a heading is a
different trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
from avo_decisions import (
    decide_interpreted,
    first_difference,
    record,
    replay,
    variants,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from avo_verify import adaptive_vo
from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario
from avo_verify.simulator import Batch

VARIANTS = variants()
NOISY = ("avo", "avo-ua", "avo-paper")


def _row_loop(one):
    """An ordinary (refcounting) kernel that calls ``one`` (``decide_one``) row by row with
    ``decide_batch``'s arguments: a second build of the decision, with refcounts."""

    @njit(nogil=True, error_model="numpy")
    def loop(ins, outs):  # pragma: no cover - compiled
        scratch = np.empty((4, ins[3].shape[1]))
        for b in range(ins[0].shape[0]):
            one(b, ins, outs, scratch)

    return loop


_called_from_a_refcounting_kernel = _row_loop(adaptive_vo.decide_one)


def _switches(call) -> bool:
    ins, outs = call
    return bool((outs["mode"] != ins[12]).any())


def _all_builds_agree(calls, interpreted: bool) -> None:
    recorded = [outs for _, outs in calls]
    compiled = replay(calls, adaptive_vo.decide_batch)
    assert first_difference(compiled, recorded) is None, "decide_batch"
    called = replay(calls, _called_from_a_refcounting_kernel)
    assert first_difference(called, recorded) is None, "decide_one in a refcounting kernel"
    if interpreted:  # the interpreter is slow: every switch (the side is chosen there) and
        # every 10th other step
        some = [c for k, c in enumerate(calls) if k % 10 == 0 or _switches(c)]
        slow = replay(some, decide_interpreted)
        assert first_difference(slow, [outs for _, outs in some]) is None, "interpreted"


@pytest.mark.slow
@pytest.mark.parametrize("scenario", BUILTIN_SCENARIOS)
def test_builds_agree_on_every_step_of_the_builtins(scenario):
    batch = Batch.from_scenarios([resolve_scenario(scenario)])
    steps = 0
    for name, factory in VARIANTS.items():
        for noisy in (False, True) if name in NOISY else (False,):
            now = record(batch, factory, noisy)
            # the recording is of the compiled batch kernel; every other build replays it;
            # the interpreter replays the registered variants
            _all_builds_agree(now["calls"], interpreted=name in NOISY)
            steps += len(now["calls"])
    assert steps > 1000  # the scenarios ran, and the avoidance branches with them


@pytest.mark.slow
def test_the_builtins_exercise_avoidance_and_both_sides():
    # a replay that never reached avoidance or one side would prove little
    modes, sides = set(), set()
    for scenario in BUILTIN_SCENARIOS:
        calls = record(Batch.from_scenarios([resolve_scenario(scenario)]), VARIANTS["avo"])["calls"]
        for _, outs in calls:
            modes.update(outs["mode"].tolist())
            sides.update(outs["side"].tolist())
    assert modes == {0, 1} and sides == {-1.0, 0.0, 1.0}


def _coords(lo: float, hi: float):
    # round numbers make exact ties (symmetric encounters) likely
    return st.one_of(st.integers(int(lo), int(hi)).map(float), st.floats(lo, hi))


@st.composite
def encounters(draw):
    """A batch of decision inputs: rover, goal, obstacles, masks, margins, history, options."""
    b = draw(st.integers(1, 6))
    m = draw(st.integers(1, 5))
    xy = st.tuples(_coords(-60.0, 60.0), _coords(-60.0, 60.0))
    vel = st.one_of(st.just((0.0, 0.0)), st.tuples(_coords(-1.0, 1.0), _coords(-1.0, 1.0)))
    rover = np.array([[*draw(xy), draw(st.floats(-7.0, 7.0))] for _ in range(b)])
    goal = np.array([draw(st.one_of(xy, st.just(tuple(rover[k, :2])))) for k in range(b)])
    obstacles = np.array([[[*draw(xy), *draw(vel)] for _ in range(m)] for _ in range(b)])
    visible = np.array([[draw(st.booleans()) for _ in range(m)] for _ in range(b)])
    obstacles[~visible] = np.nan  # what a sensor without an estimate gives
    margin = np.array(
        [[draw(st.sampled_from([0.0, 0.0, 0.7, 2.3])) for _ in range(m)] for _ in range(b)]
    )
    codes = np.array(
        [draw(st.integers(0, len(v) - 1)) for v in adaptive_vo._CHOICES.values()],
        dtype=np.int64,
    )
    speed = np.array([draw(st.sampled_from([0.0444, 0.1, 1.0])) for _ in range(b)])
    d_safe = np.array([draw(st.sampled_from([2.0, 5.0, 12.0])) for _ in range(b)])
    prev_mode = np.array([draw(st.integers(0, 1)) for _ in range(b)], dtype=np.int8)
    prev_side = np.array([draw(st.sampled_from([-1.0, 0.0, 1.0])) for _ in range(b)])
    risk_p = (10.0, 25.0, 120.0, 240.0, 10.0, 25.0)
    threshold = draw(st.sampled_from([0.0, 0.35, 0.9]))
    ins = (rover, speed, goal, obstacles, visible, d_safe, margin, risk_p, threshold, codes)
    ins += (draw(st.booleans()), prev_side, prev_mode)
    outs = {
        "psi_des": np.full(b, np.nan),
        "mode": np.full(b, -7, dtype=np.int8),
        "side": np.full(b, np.nan),
        "out_i": np.full((b, 2), -7, dtype=np.int64),
        "out_f": np.full((b, 5), np.nan),
        "inside": np.zeros((b, m), dtype=np.bool_),
        "tcpa": np.full((b, m), np.nan),
        "dcpa": np.full((b, m), np.nan),
        "dist": np.full((b, m), np.nan),
    }
    return ins, outs


@pytest.mark.slow
@settings(max_examples=150)
@given(encounters())
def test_builds_agree_on_drawn_encounters(call):
    compiled = replay([call], adaptive_vo.decide_batch)
    assert set(compiled[0]["mode"].tolist()) <= {0, 1}
    for build in (_called_from_a_refcounting_kernel, decide_interpreted):
        assert first_difference(replay([call], build), compiled) is None
