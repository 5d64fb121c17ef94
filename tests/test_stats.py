"""Tests for avo_verify.stats against scipy and closed-form values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats as sst

from avo_verify.stats import (
    SPRT,
    clopper_pearson,
    clopper_pearson_upper,
    holm,
    mcnemar_exact,
    required_episodes,
    sprt_decide,
    sprt_llr,
    sprt_thresholds,
    summarize_rate,
    wilcoxon_paired,
    wilson,
    zero_failure_upper_bound,
)

confidences = st.floats(0.5, 0.999)


@st.composite
def counts(draw, max_n: int = 5000):
    n = draw(st.integers(1, max_n))
    k = draw(st.integers(0, n))
    return k, n


# ---------------------------------------------------------------------------------------
# Binomial intervals
# ---------------------------------------------------------------------------------------


@given(kn=counts(max_n=2000), confidence=confidences)
def test_clopper_pearson_equals_scipy_binomtest_exact(kn, confidence):
    k, n = kn
    lo, hi = clopper_pearson(k, n, confidence)
    ci = sst.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    # scipy finds the same limits with brentq (xtol 2e-12).
    assert lo == pytest.approx(ci.low, abs=1e-10)
    assert hi == pytest.approx(ci.high, abs=1e-10)
    assert isinstance(lo, float) and isinstance(hi, float)


@pytest.mark.parametrize("n", [1, 2, 7, 100, 10_000])
@pytest.mark.parametrize("confidence", [0.8, 0.95, 0.99])
def test_clopper_pearson_closed_form_endpoints(n, confidence):
    a = 1.0 - confidence
    lo0, hi0 = clopper_pearson(0, n, confidence)
    assert lo0 == 0.0
    assert hi0 == pytest.approx(1.0 - (a / 2) ** (1.0 / n), rel=1e-12)
    lon, hin = clopper_pearson(n, n, confidence)
    assert hin == 1.0
    assert lon == pytest.approx((a / 2) ** (1.0 / n), rel=1e-12)


def test_clopper_pearson_known_value_and_vectorised():
    # k=3 of n=100 at 95 %: the textbook interval (0.00623, 0.08518).
    lo, hi = clopper_pearson(3, 100)
    assert lo == pytest.approx(0.0062299715, abs=1e-9)
    assert hi == pytest.approx(0.0851760530, abs=1e-9)
    k = np.array([0, 1, 5, 10])
    lo_v, hi_v = clopper_pearson(k, 10, 0.9)
    assert lo_v.shape == hi_v.shape == (4,)
    for i, ki in enumerate(k):
        lo_s, hi_s = clopper_pearson(int(ki), 10, 0.9)
        assert lo_v[i] == lo_s and hi_v[i] == hi_s


@given(kn=counts(max_n=2000), confidence=confidences)
def test_one_sided_upper_equals_scipy(kn, confidence):
    k, n = kn
    ub = clopper_pearson_upper(k, n, confidence)
    ci = sst.binomtest(k, n, alternative="less").proportion_ci(
        confidence_level=confidence, method="exact"
    )
    assert ub == pytest.approx(ci.high, abs=1e-10)


@given(kn=counts(max_n=5000), confidence=confidences)
def test_wilson_equals_scipy_binomtest_wilson(kn, confidence):
    k, n = kn
    lo, hi = wilson(k, n, confidence)
    ci = sst.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    assert lo == pytest.approx(ci.low, rel=1e-12, abs=1e-15)
    assert hi == pytest.approx(ci.high, rel=1e-12, abs=1e-15)


def test_wilson_known_value():
    # 0 of 10 at 95 %: upper bound z^2 / (n + z^2).
    z = sst.norm.ppf(0.975)
    lo, hi = wilson(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(z**2 / (10 + z**2), rel=1e-12)


@pytest.mark.parametrize("interval", [clopper_pearson, wilson])
@given(kn=counts(), confidence=confidences)
def test_interval_contains_point_estimate(interval, kn, confidence):
    k, n = kn
    lo, hi = interval(k, n, confidence)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if 0 < k < n:
        assert lo < k / n < hi


@pytest.mark.parametrize("interval", [clopper_pearson, wilson])
@given(kn=counts(), c1=confidences, c2=confidences)
def test_intervals_nest_as_confidence_grows(interval, kn, c1, c2):
    k, n = kn
    c_lo, c_hi = sorted((c1, c2))
    lo1, hi1 = interval(k, n, c_lo)
    lo2, hi2 = interval(k, n, c_hi)
    assert lo2 <= lo1 + 1e-15
    assert hi1 <= hi2 + 1e-15


@pytest.mark.parametrize("interval", [clopper_pearson, wilson])
@given(kn=counts(), confidence=confidences)
def test_interval_symmetry(interval, kn, confidence):
    k, n = kn
    lo, hi = interval(k, n, confidence)
    lo_c, hi_c = interval(n - k, n, confidence)
    assert lo == pytest.approx(1.0 - hi_c, abs=1e-12)
    assert hi == pytest.approx(1.0 - lo_c, abs=1e-12)


@pytest.mark.parametrize(
    "args",
    [(-1, 10), (11, 10), (0, 0), (1.5, 10), (True, 10)],
)
def test_interval_input_validation(args):
    with pytest.raises(ValueError):
        clopper_pearson(*args)
    with pytest.raises(ValueError):
        wilson(*args)


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5, -0.1])
def test_confidence_validation(confidence):
    with pytest.raises(ValueError):
        clopper_pearson(1, 10, confidence)
    with pytest.raises(ValueError):
        zero_failure_upper_bound(10, confidence)


# ---------------------------------------------------------------------------------------
# Zero-failure bound and sample size
# ---------------------------------------------------------------------------------------


@given(n=st.integers(100, 10**7))
def test_zero_failure_bound_is_rule_of_three(n):
    ub = zero_failure_upper_bound(n)
    assert abs(ub - 3.0 / n) <= 0.02 * (3.0 / n)


@given(n=st.integers(1, 10**6), confidence=confidences)
def test_zero_failure_bound_equals_one_sided_clopper_pearson(n, confidence):
    ub = zero_failure_upper_bound(n, confidence)
    assert ub == pytest.approx(1.0 - (1.0 - confidence) ** (1.0 / n), rel=1e-9)
    # Independent evaluation: the one-sided CP bound at k = 0 is Beta.ppf(c; 1, n).
    assert ub == pytest.approx(sst.beta.ppf(confidence, 1, n), rel=1e-10)
    assert ub == pytest.approx(clopper_pearson_upper(0, n, confidence), rel=1e-12)
    # At that rate, n clean episodes have probability exactly 1 - confidence.
    assert sst.binom.pmf(0, n, ub) == pytest.approx(1.0 - confidence, rel=1e-9)


def test_zero_failure_bound_values():
    assert zero_failure_upper_bound(1) == pytest.approx(0.95)
    assert zero_failure_upper_bound(300) == pytest.approx(0.009936081944, rel=1e-10)
    np.testing.assert_allclose(
        zero_failure_upper_bound(np.array([10, 100])), [1 - 0.05**0.1, 1 - 0.05**0.01]
    )


@pytest.mark.parametrize(
    ("p", "confidence", "expected"),
    [(0.01, 0.95, 299), (0.001, 0.95, 2995), (0.1, 0.9, 22), (0.05, 0.99, 90)],
)
def test_required_episodes_zero_failures_closed_form(p, confidence, expected):
    assert math.ceil(math.log(1 - confidence) / math.log(1 - p)) == expected
    assert required_episodes(p, confidence) == expected


@given(
    p=st.floats(1e-4, 0.5),
    confidence=confidences,
    failures=st.integers(0, 5),
)
def test_required_episodes_is_minimal(p, confidence, failures):
    n = required_episodes(p, confidence, failures)
    assert isinstance(n, int)
    assert clopper_pearson_upper(failures, n, confidence) <= p
    if n - 1 >= max(failures, 1):
        assert clopper_pearson_upper(failures, n - 1, confidence) > p
    if failures == 0:
        exact = math.log(1 - confidence) / math.log(1 - p)
        if abs(exact - round(exact)) > 1e-9:
            assert n == math.ceil(exact)


def test_required_episodes_with_failures_against_scipy():
    # 1 failure allowed, 1e-2 at 95 %: 473 (the Poisson approximation gives 4.74 / p).
    n = required_episodes(0.01, 0.95, failures=1)
    assert n == 473
    assert sst.beta.ppf(0.95, 2, n - 1) <= 0.01 < sst.beta.ppf(0.95, 2, n - 2)


def test_required_episodes_validation():
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError):
            required_episodes(bad)
    with pytest.raises(ValueError):
        required_episodes(0.1, failures=-1)


# ---------------------------------------------------------------------------------------
# SPRT
# ---------------------------------------------------------------------------------------


P0, P1, ALPHA, BETA = 0.01, 0.05, 0.05, 0.1


def test_sprt_thresholds_and_llr_by_hand():
    lower, upper = sprt_thresholds(ALPHA, BETA)
    assert lower == pytest.approx(math.log(0.1 / 0.95))
    assert upper == pytest.approx(math.log(0.9 / 0.05))
    # Each failure adds log(5); each success adds log(0.95 / 0.99).
    assert sprt_llr(2, 10, P0, P1) == pytest.approx(2 * math.log(5) + 8 * math.log(0.95 / 0.99))


def test_sprt_exact_small_cases():
    # Two failures straight away: 2 log 5 = 3.22 >= log 18 = 2.89 -> reject after 2.
    s = SPRT(P0, P1, ALPHA, BETA)
    assert s.update([True]) == "continue"
    assert s.update([True, False, False]) == "reject"
    assert (s.n, s.k) == (2, 2)
    assert s.update([False] * 1000) == "reject" and s.n == 2  # stopped: nothing more used

    # No failures: accept once n log(0.99/0.95) >= log(0.95/0.1): n = 55 (54 is not enough).
    s = SPRT(P0, P1, ALPHA, BETA)
    assert s.update(np.zeros(54, dtype=bool)) == "continue"
    assert s.update(np.zeros(10, dtype=bool)) == "accept"
    assert (s.n, s.k) == (55, 0)

    # One failure first: need (n - 1) log(0.99/0.95) >= log 5 + log 9.5 -> n = 95.
    s = SPRT(P0, P1, ALPHA, BETA)
    assert s.update([1] + [0] * 200) == "accept"
    assert (s.n, s.k) == (95, 1)

    assert sprt_decide(2, 2, P0, P1, ALPHA, BETA) == "reject"
    assert sprt_decide(0, 54, P0, P1, ALPHA, BETA) == "continue"
    assert sprt_decide(0, 55, P0, P1, ALPHA, BETA) == "accept"
    assert sprt_decide(1, 94, P0, P1, ALPHA, BETA) == "continue"
    assert sprt_decide(1, 95, P0, P1, ALPHA, BETA) == "accept"
    np.testing.assert_array_equal(
        sprt_decide(np.array([2, 0, 0]), np.array([2, 54, 55]), P0, P1, ALPHA, BETA),
        ["reject", "continue", "accept"],
    )


@given(outcomes=st.lists(st.booleans(), max_size=150), cut=st.integers(0, 150))
def test_sprt_update_matches_decide_and_is_chunking_invariant(outcomes, cut):
    p0, p1, alpha, beta = 0.05, 0.3, 0.1, 0.2
    whole = SPRT(p0, p1, alpha, beta)
    whole.update(np.array(outcomes, dtype=bool))
    chunked = SPRT(p0, p1, alpha, beta)
    chunked.update(outcomes[:cut])
    chunked.update(outcomes[cut:])
    assert (whole.n, whole.k, whole.decision) == (chunked.n, chunked.k, chunked.decision)
    assert whole.k == sum(outcomes[: whole.n])
    assert whole.decision == sprt_decide(whole.k, whole.n, p0, p1, alpha, beta)
    # No earlier prefix had reached a threshold: the test stopped at the first crossing.
    k = np.cumsum(np.array(outcomes[: whole.n], dtype=int))
    earlier = sprt_decide(k[:-1], np.arange(1, whole.n), p0, p1, alpha, beta)
    assert np.all(earlier == "continue")
    if whole.decision == "continue":
        assert whole.n == len(outcomes)


def test_sprt_operating_characteristic_by_simulation():
    p0, p1, alpha, beta = 0.05, 0.15, 0.05, 0.1
    rng = np.random.default_rng(20240501)
    n_seq, horizon = 2000, 1000
    results = {}
    for rate in (p0, p1):
        fails = rng.random((n_seq, horizon)) < rate
        decisions, used = [], []
        for row in fails:
            s = SPRT(p0, p1, alpha, beta)
            decisions.append(s.update(row))
            used.append(s.n)
        decisions = np.array(decisions)
        assert not np.any(decisions == "continue")  # the horizon is far beyond the ASN
        results[rate] = decisions
        # Cross-check the class against the vectorised pure function on some sequences.
        sub = fails[:100]
        k = np.cumsum(sub, axis=1)
        n = np.broadcast_to(np.arange(1, horizon + 1), k.shape)
        d = sprt_decide(k, n, p0, p1, alpha, beta)
        first = np.argmax(d != "continue", axis=1)
        np.testing.assert_array_equal(first + 1, used[:100])
        np.testing.assert_array_equal(d[np.arange(100), first], decisions[:100])
    # Wald: P(reject | p0) <= alpha / (1 - beta) ~ 0.056 and P(accept | p1) <= 0.11;
    # the binomial standard error with 2000 sequences is ~0.005.
    assert np.mean(results[p0] == "reject") <= alpha + 0.02
    assert np.mean(results[p1] == "accept") <= beta + 0.02
    assert np.mean(results[p0] == "accept") >= 1 - alpha - 0.02
    assert np.mean(results[p1] == "reject") >= 1 - beta - 0.02


def test_sprt_validation():
    with pytest.raises(ValueError):
        SPRT(0.1, 0.05)
    with pytest.raises(ValueError):
        SPRT(0.01, 0.05, alpha=0.6, beta=0.5)
    with pytest.raises(ValueError):
        SPRT(0.01, 0.05).update([0, 2])
    with pytest.raises(ValueError):
        sprt_decide(3, 2, 0.01, 0.05, 0.05, 0.1)


# ---------------------------------------------------------------------------------------
# Paired comparisons
# ---------------------------------------------------------------------------------------


def test_mcnemar_by_hand():
    # A fails on 6 episodes where B succeeds, never the reverse: p = 2 * 0.5**6.
    a = np.array([1] * 6 + [1, 1, 0, 0], dtype=bool)
    b = np.array([0] * 6 + [1, 1, 0, 0], dtype=bool)
    res = mcnemar_exact(a, b)
    assert res == {"n": 10, "b01": 0, "b10": 6, "discordant": 6, "pvalue": 2 * 0.5**6}
    json.dumps(res)
    swapped = mcnemar_exact(b, a)
    assert (swapped["b01"], swapped["b10"]) == (6, 0)
    assert swapped["pvalue"] == res["pvalue"]
    # No discordant pairs: p = 1.
    assert mcnemar_exact(a, a)["pvalue"] == 1.0
    assert mcnemar_exact(a, a)["discordant"] == 0
    with pytest.raises(ValueError):
        mcnemar_exact(a, b[:-1])


@given(
    a=st.lists(st.booleans(), min_size=1, max_size=60).flatmap(
        lambda a: st.tuples(st.just(a), st.lists(st.booleans(), min_size=len(a), max_size=len(a)))
    )
)
def test_mcnemar_equals_binomtest_on_discordant_pairs(a):
    a_fail, b_fail = (np.array(v, dtype=bool) for v in a)
    res = mcnemar_exact(a_fail, b_fail)
    b01 = int(np.sum(~a_fail & b_fail))
    b10 = int(np.sum(a_fail & ~b_fail))
    assert (res["b01"], res["b10"]) == (b01, b10)
    expected = 1.0 if b01 + b10 == 0 else sst.binomtest(b01, b01 + b10, 0.5).pvalue
    assert res["pvalue"] == pytest.approx(expected, rel=1e-12)
    # Adding concordant episodes does not change the test.
    padded = mcnemar_exact(np.r_[a_fail, True, False], np.r_[b_fail, True, False])
    assert padded["pvalue"] == res["pvalue"]


def test_wilcoxon_paired_matches_scipy():
    rng = np.random.default_rng(1)
    x = rng.normal(1.0, 1.0, 40)
    y = x - rng.normal(0.5, 0.5, 40)
    res = wilcoxon_paired(x, y)
    ref = sst.wilcoxon(x, y)
    assert res["statistic"] == pytest.approx(ref.statistic)
    assert res["pvalue"] == pytest.approx(ref.pvalue, rel=1e-12)
    assert res["pvalue"] < 0.01
    assert res["median_difference"] == pytest.approx(np.median(x - y))
    assert res["n"] == 40
    json.dumps(res)


def test_wilcoxon_paired_small_exact_case():
    # All 6 differences positive: W- = 0, exact two-sided p = 2 / 2**6.
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    res = wilcoxon_paired(x + np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), x)
    assert res["statistic"] == 0.0
    assert res["pvalue"] == pytest.approx(2 / 2**6)
    assert res["median_difference"] == pytest.approx(0.35)


def test_wilcoxon_paired_all_zero_differences():
    x = np.array([0.5, 1.0, 2.0])
    res = wilcoxon_paired(x, x.copy())
    assert res == {"n": 3, "statistic": 0.0, "pvalue": 1.0, "median_difference": 0.0}
    with pytest.raises(ValueError):
        wilcoxon_paired(x, x[:2])
    with pytest.raises(ValueError):
        wilcoxon_paired(np.array([1.0, np.nan, 2.0]), x)


def test_holm_by_hand():
    p = np.array([0.01, 0.04, 0.03, 0.005])
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, max(0.04*1, 0.06) = 0.06
    np.testing.assert_allclose(holm(p), [0.03, 0.06, 0.06, 0.02], rtol=1e-12)
    np.testing.assert_allclose(holm([0.5, 0.6]), [1.0, 1.0])
    np.testing.assert_allclose(holm([0.2]), [0.2])
    assert holm([]).shape == (0,)
    with pytest.raises(ValueError):
        holm([0.1, 1.2])


def _holm_stepdown_rejections(p: np.ndarray, alpha: float) -> np.ndarray:
    """The textbook procedure: reject p_(i) while p_(i) <= alpha / (m - i + 1)."""
    m = len(p)
    reject = np.zeros(m, dtype=bool)
    for i, j in enumerate(np.argsort(p, kind="stable")):
        if p[j] > alpha / (m - i):
            break
        reject[j] = True
    return reject


@given(
    p=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20),
    alpha=st.sampled_from([0.01, 0.05, 0.1]),
)
def test_holm_properties(p, alpha):
    p = np.array(p)
    adj = holm(p)
    m = len(p)
    assert np.all(adj >= p) and np.all(adj <= 1.0)
    assert np.all(adj <= np.minimum(1.0, m * p) + 1e-15)
    order = np.argsort(p, kind="stable")
    assert np.all(np.diff(adj[order]) >= 0)  # monotone in the raw p-values
    rejected = adj <= alpha
    bonferroni = p * m <= alpha
    uncorrected = p <= alpha
    assert np.all(rejected <= uncorrected)  # never more than uncorrected
    assert np.all(bonferroni <= rejected)  # never fewer than Bonferroni
    # Adjusted-p rejections equal the step-down procedure, away from exact ties.
    boundary = np.isclose(p[:, None] * (m - np.arange(m))[None, :], alpha, rtol=1e-12)
    if not boundary.any():
        np.testing.assert_array_equal(rejected, _holm_stepdown_rejections(p, alpha))


# ---------------------------------------------------------------------------------------
# Report summaries
# ---------------------------------------------------------------------------------------


def test_summarize_rate_zero_failures():
    s = summarize_rate(0, 300)
    assert s == {
        "count": 0,
        "n": 300,
        "rate": 0.0,
        "ci": [0.0, pytest.approx(1 - 0.025 ** (1 / 300), rel=1e-12)],
        "upper_bound": pytest.approx(zero_failure_upper_bound(300), rel=1e-15),
        "zero_failures": True,
    }
    assert json.loads(json.dumps(s))["n"] == 300


@given(kn=counts(max_n=1000), confidence=confidences)
def test_summarize_rate_types_and_values(kn, confidence):
    k, n = kn
    s = summarize_rate(np.int64(k), n, confidence)
    assert set(s) == {"count", "n", "rate", "ci", "upper_bound", "zero_failures"}
    assert type(s["count"]) is int and type(s["n"]) is int
    assert type(s["rate"]) is float and type(s["upper_bound"]) is float
    assert all(type(v) is float for v in s["ci"]) and type(s["zero_failures"]) is bool
    assert s["rate"] == k / n and s["zero_failures"] == (k == 0)
    lo, hi = clopper_pearson(k, n, confidence)
    assert s["ci"] == [lo, hi]
    assert s["upper_bound"] == clopper_pearson_upper(k, n, confidence)
    # The one-sided bound at c is tighter than the two-sided upper limit at c.
    assert s["upper_bound"] <= hi
    json.dumps(s)
