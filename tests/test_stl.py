"""Tests of the native STL robustness engine (properties.stl).

Oracles: RTAMT 0.4.10's discrete-time offline monitor (differential, whole robustness
signal), a brute-force reference written straight from the definitions below (for what
RTAMT cannot express: valid masks with holes, intervals that are not multiples of dt,
``until`` over ``[a, inf)``, one-sample traces), hand-computed traces, and algebraic laws.

RTAMT disagreement found and pinned (``test_rtamt_crashes_on_one_sample_trace``): on a
one-sample trace rtamt 0.4.10 raises ``UnboundLocalError`` (``duration`` is only bound
inside the loop over consecutive timestamps in
``AbstractDiscreteTimeOfflineInterpreter.evaluate``), so the differential tests draw
``T >= 2`` and the one-sample semantics is checked by hand and against the reference.
Apart from that, RTAMT and this engine agree exactly (bit for bit) on every drawn case.
"""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from rtamt_oracle import rtamt_robustness

import properties
from properties import stl
from properties.stl import (
    Always,
    And,
    Eventually,
    Formula,
    Implies,
    Not,
    Or,
    Predicate,
    Signal,
    Until,
    always,
    eventually,
    until,
)

INF = math.inf
DTS = (1.0, 0.5, 0.25, 0.2, 0.1)  # s
NAME_SETS = (("x", "y"), ("x", "y", "z"))
OPS = (">=", "<=", ">", "<")

# Mix small integers (ties, exact zero robustness) with arbitrary moderate floats.
VALUES = st.one_of(
    st.integers(-5, 5).map(float),
    st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False),
)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def in_window(delta: float, interval: tuple[float, float] | None) -> bool:
    a, b = (0.0, INF) if interval is None else interval
    tol = 1e-9 * max(1.0, abs(delta))
    return a - tol <= delta <= b + tol


def ref_rob(f: Formula, sig: dict[str, np.ndarray], t: np.ndarray, valid: np.ndarray) -> list:
    """Brute-force robustness of a single trace, straight from the definitions."""
    T = len(t)
    if isinstance(f, Predicate):
        x = sig[f.signal]
        c = f.threshold
        return [x[k] - c if f.op in (">=", ">") else c - x[k] for k in range(T)]
    if isinstance(f, Not):
        return [-v for v in ref_rob(f.phi, sig, t, valid)]
    if isinstance(f, And | Or):
        parts = [ref_rob(o, sig, t, valid) for o in f.operands]
        agg = min if isinstance(f, And) else max
        return [agg(p[k] for p in parts) for k in range(T)]
    if isinstance(f, Implies):
        lhs, rhs = ref_rob(f.lhs, sig, t, valid), ref_rob(f.rhs, sig, t, valid)
        return [max(-a, b) for a, b in zip(lhs, rhs, strict=True)]
    if isinstance(f, Always | Eventually):
        phi = ref_rob(f.phi, sig, t, valid)
        agg, empty = (min, INF) if isinstance(f, Always) else (max, -INF)
        return [
            agg(
                (phi[j] for j in range(k, T) if valid[j] and in_window(t[j] - t[k], f.interval)),
                default=empty,
            )
            for k in range(T)
        ]
    if isinstance(f, Until):
        phi, psi = ref_rob(f.lhs, sig, t, valid), ref_rob(f.rhs, sig, t, valid)
        out = []
        for k in range(T):
            best = -INF
            for j in range(k, T):
                if valid[j] and in_window(t[j] - t[k], f.interval):
                    before = min((phi[m] for m in range(k, j) if valid[m]), default=INF)
                    best = max(best, min(psi[j], before))
            out.append(best)
        return out
    raise TypeError(f)


def assert_same(actual: np.ndarray, expected: np.ndarray, atol: float = 1e-9) -> None:
    """Equal within atol (``atol=0``: bit for bit); infinities must match in position and
    sign."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape
    np.testing.assert_array_equal(np.isposinf(actual), np.isposinf(expected))
    np.testing.assert_array_equal(np.isneginf(actual), np.isneginf(expected))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=atol)


# --------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------


def _sec(k: int, dt: float) -> float:
    """k samples of dt as a clean decimal (0.3, not 0.30000000000000004)."""
    return float(f"{k * dt:.12g}")


def interval_st(dt: float, open_end: bool, multiples: bool) -> st.SearchStrategy:
    if multiples:
        bound = st.integers(0, 10).map(lambda k: _sec(k, dt))
    else:  # arbitrary bounds with two decimals (no ambiguity at the grid points)
        bound = st.integers(0, 400).map(lambda k: k / 100)
    bounded = st.tuples(bound, bound).map(lambda ab: (min(ab), max(ab)))
    options = [st.none(), bounded]
    if open_end:
        options.append(bound.map(lambda a: (a, INF)))
    return st.one_of(*options)


def formula_st(
    dt: float, names: tuple[str, ...], depth: int, rtamt_ok: bool = True, multiples: bool = True
) -> st.SearchStrategy:
    """Random formula trees of depth <= depth over the given signals."""
    leaf = st.builds(Predicate, st.sampled_from(names), st.sampled_from(OPS), VALUES)
    if depth == 0:
        return leaf
    sub = formula_st(dt, names, depth - 1, rtamt_ok, multiples)
    iv = interval_st(dt, open_end=True, multiples=multiples)
    # RTAMT's until is unbounded or bounded: no [a, inf) there.
    until_iv = interval_st(dt, open_end=not rtamt_ok, multiples=multiples)
    return st.one_of(
        leaf,
        st.builds(Not, sub),
        st.builds(And, sub, sub),
        st.builds(Or, sub, sub),
        st.builds(Implies, sub, sub),
        st.builds(Always, sub, iv),
        st.builds(Eventually, sub, iv),
        st.builds(Until, sub, sub, until_iv),
    )


@st.composite
def scenarios(
    draw: st.DrawFn, min_T: int = 2, max_T: int = 40, rtamt_ok: bool = True, multiples: bool = True
) -> tuple[Formula, dict[str, np.ndarray], np.ndarray]:
    dt = draw(st.sampled_from(DTS))
    names = draw(st.sampled_from(NAME_SETS))
    formula = draw(formula_st(dt, names, 3, rtamt_ok, multiples))
    T = draw(st.integers(min_T, max_T))
    sig = {n: draw(arrays(np.float64, T, elements=VALUES)) for n in names}
    return formula, sig, np.arange(T) * dt


# --------------------------------------------------------------------------------------
# Differential tests
# --------------------------------------------------------------------------------------


@given(scenarios())
def test_matches_rtamt_on_every_sample(case) -> None:
    formula, sig, t = case
    ours = formula.robustness(sig, t)
    theirs = rtamt_robustness(formula, sig, t)
    assert_same(ours, theirs, atol=0.0)  # bit for bit
    assert_same(formula.evaluate(sig, t), theirs[0], atol=0.0)


@given(scenarios(), st.data())
def test_valid_prefix_equals_rtamt_on_truncated_trace(case, data) -> None:
    formula, sig, t = case
    n = data.draw(st.integers(2, len(t)), label="n_valid")
    valid = np.arange(len(t)) < n
    ours = formula.robustness(sig, t, valid)
    theirs = rtamt_robustness(formula, {k: v[:n] for k, v in sig.items()}, t[:n])
    assert_same(ours[:n], theirs, atol=0.0)  # bit for bit


@given(scenarios(min_T=1, max_T=25, rtamt_ok=False, multiples=False), st.data())
def test_matches_bruteforce_reference_with_holes(case, data) -> None:
    """Arbitrary masks (holes too), non-multiple and [a, inf) intervals, T = 1."""
    formula, sig, t = case
    valid = data.draw(arrays(np.bool_, len(t)), label="valid")
    ours = formula.robustness(sig, t, valid)
    assert_same(ours, np.array(ref_rob(formula, sig, t, valid), dtype=float), atol=0)


# --------------------------------------------------------------------------------------
# RTAMT bug, pinned
# --------------------------------------------------------------------------------------


def test_rtamt_crashes_on_one_sample_trace() -> None:
    """rtamt 0.4.10 cannot evaluate a one-sample trace; ours returns the defined value.

    ``AbstractDiscreteTimeOfflineInterpreter.evaluate`` reads ``duration`` after a loop over
    consecutive timestamp pairs that never runs when T = 1. The robustness of a one-sample
    trace is still well defined: the window of ``always`` is that sample if it contains
    offset 0, empty otherwise. If this test fails because RTAMT got fixed, let the
    differential tests draw T = 1 too.
    """
    x = Signal("x")
    sig, t = {"x": np.array([2.0])}, np.array([0.0])
    with pytest.raises(UnboundLocalError):
        rtamt_robustness(always(x >= 0.5), sig, t, dt=1.0)
    np.testing.assert_array_equal(always(x >= 0.5).robustness(sig, t), [1.5])
    np.testing.assert_array_equal(eventually(x <= 0.5, (0, 3)).robustness(sig, t), [-1.5])
    np.testing.assert_array_equal(always(x >= 0.5, (1, 3)).robustness(sig, t), [INF])
    np.testing.assert_array_equal(eventually(x >= 0.5, (1, 3)).robustness(sig, t), [-INF])
    np.testing.assert_array_equal(until(x >= 9, x >= 0.5).robustness(sig, t), [1.5])


# --------------------------------------------------------------------------------------
# Hand-computed cases
# --------------------------------------------------------------------------------------

X5 = np.array([3.0, 1.0, 4.0, 1.0, 5.0])
T5 = np.arange(5) * 1.0
x = Signal("x")
y = Signal("y")


@pytest.mark.parametrize(
    ("formula", "expected"),
    [
        (x >= 2, [1, -1, 2, -1, 3]),
        (x < 2, [-1, 1, -2, 1, -3]),
        (~(x >= 2), [-1, 1, -2, 1, -3]),
        (always(x >= 2), [-1, -1, -1, -1, 3]),
        (eventually(x >= 2), [3, 3, 3, 3, 3]),
        (eventually(x <= 2), [1, 1, 1, 1, -3]),
        (always(x >= 2, (0, 1)), [-1, -1, -1, -1, 3]),
        (always(x >= 0, (1, 2)), [1, 1, 1, 5, INF]),
        (eventually(x >= 2, (1, 2)), [2, 2, 3, 3, -INF]),
        (eventually(x >= 2, (2, 2)), [2, -1, 3, -INF, -INF]),
        (always(x >= 2, (3, INF)), [-1, 3, INF, INF, INF]),
        (eventually(x >= 2, (7, 9)), [-INF] * 5),
        (always(eventually(x >= 2, (0, 1))), [1, 2, 2, 3, 3]),
        (until(x >= 0, x >= 4), [1, 1, 1, 1, 1]),
        (until(x >= 2, x >= 4), [-1, -1, 0, -1, 1]),
        (until(x >= 0, x >= 4.5, (0, 1)), [-1.5, -0.5, -0.5, 0.5, 0.5]),
        (until(x >= 0.5, x >= 4, (1, 2)), [0, 0, 0.5, 0.5, -INF]),
        ((x >= 2).implies(x >= 4), [-1, 1, 0, 1, 1]),
    ],
    ids=lambda v: v.to_rtamt() if isinstance(v, Formula) else None,
)
def test_hand_computed_trace(formula: Formula, expected: list[float]) -> None:
    np.testing.assert_array_equal(formula.robustness({"x": X5}, T5), expected)
    assert formula.evaluate({"x": X5}, T5) == expected[0]


def test_intervals_are_in_seconds() -> None:
    t = np.arange(5) * 0.5  # s
    # (0.5, 1.0) s is 1..2 samples at dt = 0.5 s; same values as (1, 2) at dt = 1 s
    np.testing.assert_array_equal(
        eventually(x >= 2, (0.5, 1.0)).robustness({"x": X5}, t), [2, 2, 3, 3, -INF]
    )
    # (0.3, 0.9) s contains only the sample 0.5 s ahead
    np.testing.assert_array_equal(
        eventually(x >= 2, (0.3, 0.9)).robustness({"x": X5}, t), [-1, 2, -1, 3, -INF]
    )
    # (0.6, 0.9) s contains no sample at all
    np.testing.assert_array_equal(always(x >= 2, (0.6, 0.9)).robustness({"x": X5}, t), [INF] * 5)
    # 0.3 / 0.1 = 2.9999999999999996 must count as 3 samples, 0.7 / 0.1 as 7
    t01 = np.arange(10) * 0.1
    sig = {"x": np.arange(10.0)}
    np.testing.assert_array_equal(
        eventually(x >= 0, (0.3, 0.3)).robustness(sig, t01)[:7], np.arange(3.0, 10.0)
    )
    np.testing.assert_array_equal(
        always(x >= 0, (0.3, 0.7)).robustness(sig, t01)[:3], [3.0, 4.0, 5.0]
    )
    # the time grid may start anywhere
    np.testing.assert_array_equal(
        eventually(x >= 2, (1, 2)).robustness({"x": X5}, T5 + 100.0), [2, 2, 3, 3, -INF]
    )


def test_valid_mask_ends_trace_and_empty_windows() -> None:
    valid = np.array([True, True, True, False, False])
    sig = {"x": np.array([3.0, 1.0, 4.0, np.nan, np.nan])}  # NaN padding after the end
    np.testing.assert_array_equal(always(x >= 2).robustness(sig, T5, valid)[:3], [-1, -1, 2])
    np.testing.assert_array_equal(
        eventually(x >= 2).robustness(sig, T5, valid), [2, 2, 2, -INF, -INF]
    )
    np.testing.assert_array_equal(always(x >= 2).robustness(sig, T5, valid)[3:], [INF, INF])
    np.testing.assert_array_equal(
        eventually(x >= 2, (1, 3)).robustness(sig, T5, valid)[:3], [2, 2, -INF]
    )
    np.testing.assert_array_equal(
        until(x >= 0, x >= 3.5).robustness(sig, T5, valid)[:3], [0.5, 0.5, 0.5]
    )
    # an episode with no valid sample: always is vacuously +inf, eventually is -inf
    none_valid = np.zeros(5, dtype=bool)
    assert always(x >= 2).evaluate({"x": X5}, T5, none_valid) == INF
    assert eventually(x >= 2).evaluate({"x": X5}, T5, none_valid) == -INF
    assert always(x >= 2).holds({"x": X5}, T5, none_valid)
    assert not eventually(x >= 2).holds({"x": X5}, T5, none_valid)
    # an all-True mask is the same as no mask
    f = always(eventually(x >= 2, (0, 1)) | (x <= 1.5))
    np.testing.assert_array_equal(
        f.robustness({"x": X5}, T5, np.ones(5, dtype=bool)), f.robustness({"x": X5}, T5)
    )


def test_boolean_semantics_by_hand() -> None:
    sig = {"x": X5}
    np.testing.assert_array_equal((x >= 1).satisfied(sig, T5), [True] * 5)
    np.testing.assert_array_equal((x > 1).satisfied(sig, T5), [True, False, True, False, True])
    np.testing.assert_array_equal(always(x >= 2, (1, 2)).satisfied(sig, T5), [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(eventually(x >= 5, (1, 2)).satisfied(sig, T5), [0, 0, 1, 1, 0])
    np.testing.assert_array_equal(until(x >= 2, x >= 4).satisfied(sig, T5), [0, 0, 1, 0, 1])
    # rhs may hold at the very sample where lhs first fails
    np.testing.assert_array_equal(until(x <= 2, x >= 4).satisfied(sig, T5), [0, 1, 1, 1, 1])
    np.testing.assert_array_equal(until(x <= 2, x >= 4).robustness(sig, T5), [-1, 0, 0, 1, 1])
    assert bool(until(x >= 0, x >= 5, (4, 4)).holds(sig, T5))
    assert not bool(until(x >= 0, x >= 5, (0, 3)).holds(sig, T5))


def test_evaluate_shapes_and_broadcasting() -> None:
    sig = {"x": np.stack([X5, X5 + 10.0]), "y": X5}  # (2, T) and (T,) broadcast together
    f = always(x >= 2) & eventually(y >= 4)
    rob = f.robustness(sig, T5)
    assert rob.shape == (2, 5)
    np.testing.assert_array_equal(f.evaluate(sig, T5), [-1.0, 1.0])
    assert f.evaluate({"x": X5, "y": X5}, T5).shape == ()
    assert f.holds(sig, T5).tolist() == [False, True]


def test_sliding_window_matches_naive_on_a_large_batch() -> None:
    rng = np.random.default_rng(1)
    sig = {"x": rng.normal(size=(64, 300))}
    t = np.arange(300) * 0.1
    lo, hi = 7, 57  # samples
    got = eventually(x >= 0, (lo * 0.1, hi * 0.1)).robustness(sig, t)
    padded = np.concatenate([sig["x"], np.full((64, hi), -INF)], axis=-1)
    windows = np.lib.stride_tricks.sliding_window_view(padded, hi - lo + 1, axis=-1)
    np.testing.assert_array_equal(got, windows[:, lo : lo + 300].max(axis=-1))


# --------------------------------------------------------------------------------------
# Vectorisation
# --------------------------------------------------------------------------------------


@given(scenarios(min_T=1, max_T=30, rtamt_ok=False), st.data())
def test_vectorised_over_episodes_equals_loop(case, data) -> None:
    formula, sig, t = case
    T = len(t)
    n_ep = data.draw(st.integers(1, 4), label="episodes")
    batch = {
        k: np.stack([data.draw(arrays(np.float64, T, elements=VALUES)) for _ in range(n_ep)])
        for k in sig
    }
    ends = data.draw(st.lists(st.integers(1, T), min_size=n_ep, max_size=n_ep), label="ends")
    valid = np.arange(T)[None, :] < np.array(ends)[:, None]
    rob = formula.robustness(batch, t, valid)
    sat = formula.satisfied(batch, t, valid)
    assert rob.shape == sat.shape == (n_ep, T)
    for e in range(n_ep):
        one = {k: v[e] for k, v in batch.items()}
        np.testing.assert_array_equal(rob[e], formula.robustness(one, t, valid[e]))
        np.testing.assert_array_equal(sat[e], formula.satisfied(one, t, valid[e]))
        n = ends[e]  # a prefix mask is the same as cutting the trace
        cut = {k: v[:n] for k, v in one.items()}
        np.testing.assert_array_equal(rob[e, :n], formula.robustness(cut, t[:n]))
    # a further leading axis is handled the same way
    stacked = {k: np.stack([v, v]) for k, v in batch.items()}
    np.testing.assert_array_equal(
        formula.evaluate(stacked, t, np.stack([valid, valid])), np.stack([rob[:, 0]] * 2)
    )


# --------------------------------------------------------------------------------------
# Semantic laws
# --------------------------------------------------------------------------------------


@pytest.mark.slow
@given(scenarios(min_T=1, max_T=30, rtamt_ok=False, multiples=False), st.data())
def test_robustness_sign_agrees_with_boolean_semantics(case, data) -> None:
    formula, sig, t = case
    valid = data.draw(arrays(np.bool_, len(t)), label="valid")
    rob = formula.robustness(sig, t, valid)
    sat = formula.satisfied(sig, t, valid)
    assert sat.dtype == np.bool_
    assert np.all(sat[rob > 0])
    assert not np.any(sat[rob < 0])


@given(scenarios(min_T=1, max_T=30, rtamt_ok=False), st.data())
def test_and_commutes_and_de_morgan_is_exact(case, data) -> None:
    a, sig, t = case
    b = data.draw(formula_st(0.5, ("x", "y", "z"), 2, rtamt_ok=False), label="b")
    # b may read a signal that a's trace lacks: give every name a value
    sig = {n: sig.get(n, np.linspace(-3.0, 3.0, len(t))) for n in ("x", "y", "z")}
    np.testing.assert_array_equal((a & b).robustness(sig, t), (b & a).robustness(sig, t))
    np.testing.assert_array_equal((~(a & b)).robustness(sig, t), (~a | ~b).robustness(sig, t))
    np.testing.assert_array_equal((~(a | b)).robustness(sig, t), (~a & ~b).robustness(sig, t))
    np.testing.assert_array_equal(a.implies(b).robustness(sig, t), (~a | b).robustness(sig, t))
    for iv in (None, (0.0, float(t[-1])), (float(t[-1]) / 2, INF)):
        np.testing.assert_array_equal(
            (~always(a, iv)).robustness(sig, t), eventually(~a, iv).robustness(sig, t)
        )
    np.testing.assert_array_equal((~~a).robustness(sig, t), a.robustness(sig, t))


# --------------------------------------------------------------------------------------
# RTAMT export and API
# --------------------------------------------------------------------------------------


def test_to_rtamt_text() -> None:
    sep, goal = Signal("sep"), Signal("goal")
    spec = always((sep >= 5.0) & eventually(goal <= 1.0, (0, 10)))
    assert spec.to_rtamt() == "always((sep >= 5.0) and eventually[0:10](goal <= 1.0))"
    assert spec.signals() == {"sep", "goal"}
    assert (~(sep < -0.00001)).to_rtamt() == "not(sep < -0.00001)"
    assert always(sep > 1e20, (0.5, INF)).to_rtamt() == (
        "always[0.5:0.5](always(sep > 100000000000000000000.0))"
    )
    assert (sep >= 1).implies(until(sep >= 0, goal <= 2, (1, 2.5))).to_rtamt() == (
        "(sep >= 1.0) implies ((sep >= 0.0) until[1:2.5] (goal <= 2.0))"
    )
    assert And(sep >= 1, goal >= 2, sep <= 3).to_rtamt() == (
        "(sep >= 1.0) and (goal >= 2.0) and (sep <= 3.0)"
    )
    with pytest.raises(ValueError, match="until"):
        until(sep >= 0, goal >= 0, (1, INF)).to_rtamt()
    for bad in ("time", "G", "always", "a.b", "2x"):
        with pytest.raises(ValueError, match="RTAMT"):
            (Signal(bad) >= 0).to_rtamt()


def test_api_errors_and_package_exports() -> None:
    assert properties.always is always and properties.Formula is Formula
    with pytest.raises(TypeError, match="truth value"):
        bool(x >= 1)
    with pytest.raises(TypeError):
        _ = 0 <= x <= 1  # chained comparison would silently drop a predicate
    with pytest.raises(ValueError, match="interval"):
        always(x >= 0, (2, 1))
    with pytest.raises(ValueError, match="interval"):
        eventually(x >= 0, (-1, 1))
    with pytest.raises(ValueError, match="finite"):
        _ = x >= INF
    with pytest.raises(ValueError, match="uniform"):
        always(x >= 0).robustness({"x": X5}, np.array([0.0, 1.0, 2.0, 4.0, 5.0]))
    with pytest.raises(KeyError, match="y"):
        (x >= 0).implies(y >= 0).robustness({"x": X5}, T5)
    with pytest.raises(ValueError, match="NaN"):
        (x >= 0).robustness({"x": np.array([1.0, np.nan, 0, 0, 0])}, T5)
    with pytest.raises(ValueError, match="last axis"):
        (x >= 0).robustness({"x": X5[:4]}, T5)
    with pytest.raises(TypeError, match="bool"):
        (x >= 0).robustness({"x": X5}, T5, np.ones(5))
    assert (x >= 1) == Predicate("x", ">=", 1.0)  # structural equality, hashable
    assert len({always(x >= 1), always(x >= 1)}) == 1


def test_module_docstring_example_runs() -> None:
    result = doctest.testmod(stl, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 5
    assert result.failed == 0
