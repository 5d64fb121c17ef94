"""Checks against a baseline and on quantiles: ``no_worse_than_baseline``,
``median_no_worse_than_baseline``, ``at_least`` / ``at_most`` (with ``quantile``).

Each function returns the keyword arguments of a :class:`~properties.gate.checks.Check`
(:func:`~properties.gate.checks.evaluate` builds it), and :func:`comparison_curve` the exact
operating characteristic of the kind (``--characteristic``, the check's figures). The
statistics are those of :mod:`properties.gate.paired`.

- ``no_worse_than_baseline = m`` on a ``property``: the exact non-inferiority test on the
  discordant pairs (:func:`~properties.gate.paired.noninferiority_passes`); MEASURED is the
  one-sided upper confidence bound of the rate difference candidate - baseline that the test
  inverts to (the smallest margin at which it would pass), BOUND the margin. With
  ``sequential = true``, the looks of :class:`~properties.gate.paired.PairedRule`.
- ``median_no_worse_than_baseline = m`` on a ``metric`` (``better = "lower"``, the default:
  PASS when the candidate's median ``<= (1 + m)`` x the baseline's; ``"higher"``: ``>= (1 -
  m)`` x). ``median_method = "order-statistics"`` (default) compares an upper confidence bound
  of the candidate's median with a lower bound of the baseline's, each an order statistic at
  ``1 - (1 - confidence) / 2`` (Bonferroni: valid whatever the dependence between the paired
  samples). It tests exactly the stated parameter, the ratio of the two medians.
  ``"sign-test"`` is the exact sign test on the paired differences ``c_i - (1 + m) b_i``
  (``(1 - m) b_i - c_i`` for ``"higher"``), ties counted against the candidate: more powerful
  (it uses the pairing), but its parameter is the median of the paired differences, which is
  not the difference of the medians; kept as an option.
- ``at_least = x`` with ``quantile = q``: the order statistic ``X_(k)`` that is an exact
  lower confidence bound of the ``q``-quantile (:func:`~properties.gate.paired.
  lower_order_index`) is ``>= x``; ``at_most``: the upper bound is ``<= x``.

A metric value that is NaN (``time_to_goal`` of an episode that never reached the goal) counts
as the worst value: ``+inf`` when lower is better (``at_most``, ``better = "lower"``), ``-inf``
otherwise.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import stats as _st

from .montecarlo import ScenarioRun, failure_indicators, pair_codes
from .paired import (
    PairedRule,
    lower_order_index,
    noninferiority_curve,
    noninferiority_passes,
    noninferiority_statistic,
    upper_order_index,
)
from .spec import QUANTILE_KINDS, GateSpec, Requirement

__all__ = [
    "comparison_check",
    "comparison_curve",
    "comparison_figures",
    "rate_difference_bound",
    "sign_test_max",
]

CURVE_POINTS = 25
"""Points of a comparison characteristic (plus the limit itself)."""


def _status(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def _worst(values: np.ndarray, bad: np.ndarray, k: int = 20) -> list[int]:
    idx = np.flatnonzero(bad)
    return [int(i) for i in idx[np.argsort(values[idx], kind="stable")][:k]]


@lru_cache(maxsize=4096)
def rate_difference_bound(b: int, c: int, n: int, confidence: float, share: float) -> float:
    """The smallest margin ``m`` in (0, 1) at which ``(b, c)`` of ``n`` pass (to 1e-9): the
    test's one-sided upper confidence bound of ``p_cand - p_base``, floored at 0 (the test
    is monotone in ``m > 0``); 1 when no margin below 1 passes."""

    def ok(m: float) -> bool:
        st = noninferiority_statistic(b, c, n, m, confidence, share)
        return st["d_upper"] < m or st["p_value"] <= st["test_level"]

    if not ok(1.0 - 1e-12):
        return 1.0
    lo, hi = 0.0, 1.0 - 1e-12
    if ok(1e-12):
        return 0.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def sign_test_max(n: int, confidence: float) -> int:
    """The most paired differences against the candidate with which the sign test passes:
    the largest ``k`` with ``P(Binomial(n, 1/2) <= k) <= 1 - confidence`` (-1: none)."""
    k = np.arange(n + 1)
    ok = np.flatnonzero(_st.binom.cdf(k, n, 0.5) <= 1.0 - confidence)
    return int(ok[-1]) if ok.size else -1


def _empirical(x: np.ndarray, q: float) -> float:
    """The empirical ``q``-quantile (an order statistic: no interpolation across infinities)."""
    return float(np.quantile(x, q, method="inverted_cdf"))


def _metric(cols: dict[str, np.ndarray], name: str, worst: float) -> np.ndarray:
    x = np.asarray(cols[name], dtype=float)
    return np.where(np.isnan(x), worst, x)


# --------------------------------------------------------------------------- checks


def _paired(spec: GateSpec, r: Requirement, run: ScenarioRun) -> dict[str, Any]:
    assert run.baseline_columns is not None and run.baseline_robustness is not None
    n = run.episodes_used
    cap = run.entry.episodes
    fc = failure_indicators(r, run.columns, run.robustness)
    fb = failure_indicators(r, run.baseline_columns, run.baseline_robustness)
    codes = pair_codes(fc, fb)
    b, c = int(np.count_nonzero(codes == 1)), int(np.count_nonzero(codes == 2))
    kc, kb = int(fc.sum()), int(fb.sum())
    conf, m, share = spec.confidence, r.bound, spec.nuisance_share
    pct = f"{100 * conf:g} %"
    assert r.property_name is not None  # a rate comparison always names its property
    rob = run.robustness[r.property_name]
    order = np.where(np.isnan(rob), -np.inf, rob)
    names = f"{spec.controller} vs baseline {spec.baseline}"
    paired = {
        "controller": spec.controller,
        "baseline": spec.baseline,
        "pairs": n,
        "candidate_only_failures": b,
        "baseline_only_failures": c,
        "both_failed": int(np.count_nonzero(fc & fb)),
        "candidate_failures": kc,
        "baseline_failures": kb,
        "margin": m,
        "nuisance_share": share,
    }
    base: dict[str, Any] = dict(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        bound=m,
        relation="<=",
        unit="",
        episodes=n,
        failures=b,
        failing_episodes=_worst(order, codes == 1),
        property_name=r.property_name,
        characteristic=comparison_figures(spec, r, cap),
    )
    counts = (
        f"{names}: {b} candidate-only and {c} baseline-only {r.property_name} violations "
        f"({b + c} discordant of {n} pairs; candidate {kc}/{n}, baseline {kb}/{n}); margin "
        f"{m:g}"
    )
    if not spec.sequential:
        st = noninferiority_statistic(b, c, n, m, conf, share)
        passed = noninferiority_passes(b, c, n, m, conf, share)
        u = rate_difference_bound(b, c, n, conf, share)
        paired.update(st, upper_bound=u, rule="fixed")
        how = (
            f"discordant rate <= {st['d_upper']:.4g} < margin"
            if st["d_upper"] < m
            else f"p-value {st['p_value']:.4g} vs {st['test_level']:.4g} at pi0 {st['pi0']:.4g}, "
            f"discordant rate <= {st['d_upper']:.4g}"
        )
        return {
            **base,
            "status": _status(passed),
            "measured": u,
            "margin": m - u,
            "statistic": f"one-sided {pct} upper bound of the {r.property_name} violation-rate "
            "difference candidate - baseline (exact test on the discordant pairs)",
            "detail": f"{counts}; {how}",
            "decided_by": "paired exact",
            "paired": paired,
        }
    rule = PairedRule(m, conf, share, cap)
    test = rule.start()
    test.update(codes)
    info = {**rule.describe(), "decision": test.decision, "decided_at": test.n}
    paired.update(rule="sequential", look_b=test.b, look_c=test.c)
    if test.decision == "continue":
        return {
            **base,
            "status": "UNDECIDED",
            "measured": float(test.b),
            "margin": None,
            "statistic": "candidate-only failures (sequential paired rule, undecided)",
            "detail": f"{counts}; undecided when the scenario stopped after {n} episodes "
            "because another requirement failed",
            "decided_by": "undecided",
            "sprt": info,
            "paired": paired,
            "compared_to": f"looks at {', '.join(map(str, rule.looks))}",
        }
    j = test.look if test.look is not None else len(rule.looks) - 1
    table = rule.tables()[j]
    most = int(table[test.b + test.c])
    return {
        **base,
        "status": _status(test.passed),
        "measured": float(test.b),
        "margin": float(most - test.b),
        "statistic": f"candidate-only failures at look {test.n} (looks "
        f"{', '.join(map(str, rule.looks))}; level {rule.alphas[j]:.4g} there)",
        "detail": f"{counts}; sequential paired rule {test.decision}ed at look {test.n} with "
        f"{test.b} candidate-only / {test.c} baseline-only",
        "decided_by": "paired sequential",
        "sprt": info,
        "paired": paired,
        "compared_to": f"<= {most} of {test.b + test.c} discordant",
    }


def _median(spec: GateSpec, r: Requirement, run: ScenarioRun) -> dict[str, Any]:
    assert run.baseline_columns is not None and r.metric is not None
    n = run.episodes_used
    lower = r.better == "lower"
    worst = math.inf if lower else -math.inf
    x = _metric(run.columns, r.metric, worst)
    y = _metric(run.baseline_columns, r.metric, worst)
    conf, m = spec.confidence, r.bound
    factor = 1.0 + m if lower else 1.0 - m
    rel = "<=" if lower else ">="
    names = f"{spec.controller} vs baseline {spec.baseline}"
    med = f"medians {_empirical(x, 0.5):.4g} vs {_empirical(y, 0.5):.4g}"
    paired: dict[str, Any] = {
        "controller": spec.controller,
        "baseline": spec.baseline,
        "pairs": n,
        "margin": m,
    }
    base: dict[str, Any] = dict(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        relation=rel,
        unit="",
        episodes=n,
        characteristic=comparison_figures(spec, r, n),
    )
    if r.median_method == "order-statistics":
        half = 1.0 - (1.0 - conf) / 2.0
        ku, kl = upper_order_index(n, 0.5, half), lower_order_index(n, 0.5, half)
        xs, ys = np.sort(x), np.sort(y)
        if lower:  # candidate's upper bound against (1 + m) x the baseline's lower bound
            cand, other = float(xs[ku - 1]), float(ys[kl - 1])
        else:
            cand, other = float(xs[kl - 1]), float(ys[ku - 1])
        limit = factor * other
        passed = cand <= limit if lower else cand >= limit
        side, bside = ("upper", "lower") if lower else ("lower", "upper")
        paired.update(candidate_bound=cand, baseline_bound=other, order_indices=[ku, kl])
        bad = x > limit if lower else x < limit
        return {
            **base,
            "status": _status(bool(passed)),
            "measured": cand,
            "bound": limit,
            "margin": (limit - cand) if lower else (cand - limit),
            "statistic": f"one-sided {100 * half:g} % {side} bound of the candidate's median "
            f"{r.metric} (order statistic), against {factor:g} x the baseline's {bside} bound",
            "detail": f"{names}: {med}; baseline {bside} bound {other:.4g}; order statistics "
            f"{ku} and {kl} of {n}; Bonferroni over the two bounds",
            "decided_by": "order statistics",
            "failures": int(np.count_nonzero(bad)),
            "failing_episodes": _worst(-x if lower else x, bad),
            "paired": paired,
        }
    d = x - factor * y if lower else factor * y - x
    against = ~(d < 0.0)  # ties and NaN (inf - inf) count against the candidate
    k = int(np.count_nonzero(against))
    kmax = sign_test_max(n, conf)
    p = float(_st.binom.cdf(k, n, 0.5))
    paired.update(against=k, sign_test_max=kmax, p_value=p)
    return {
        **base,
        "status": _status(k <= kmax),
        "measured": float(k),
        "bound": float(kmax),
        "relation": "<=",
        "margin": float(kmax - k),
        "statistic": f"pairs with candidate {r.metric} not better than {factor:g} x the "
        "baseline's (exact sign test)",
        "detail": f"{names}: {med}; {k}/{n} pairs against, p-value {p:.4g}; PASS with at "
        f"most {kmax}",
        "decided_by": "sign test",
        "failures": k,
        "failing_episodes": _worst(-d, against),
        "paired": paired,
    }


def _quantile(spec: GateSpec, r: Requirement, run: ScenarioRun) -> dict[str, Any]:
    assert r.metric is not None and r.quantile is not None
    n = run.episodes_used
    least = r.kind == "at_least"
    x = _metric(run.columns, r.metric, -math.inf if least else math.inf)
    conf, q = spec.confidence, r.quantile
    k = (lower_order_index if least else upper_order_index)(n, q, conf)
    xk = float(np.sort(x)[k - 1])
    passed = xk >= r.bound if least else xk <= r.bound
    bad = x < r.bound if least else x > r.bound
    side = "lower" if least else "upper"
    return {
        "requirement": r.name,
        "kind": r.kind,
        "scenario": run.entry.label,
        "status": _status(bool(passed)),
        "measured": xk,
        "bound": r.bound,
        "relation": ">=" if least else "<=",
        "unit": r.unit,
        "margin": (xk - r.bound) if least else (r.bound - xk),
        "statistic": f"one-sided {100 * conf:g} % {side} bound of the {q:g} quantile of "
        f"{r.metric} (order statistic {k} of {n})",
        "detail": f"{int(bad.sum())}/{n} episodes {'below' if least else 'above'} "
        f"{r.bound:g}; empirical {q:g} quantile {_empirical(x, q):.4g}",
        "episodes": n,
        "failures": int(bad.sum()),
        "decided_by": "order statistics",
        "failing_episodes": _worst(x if least else -x, bad),
        "characteristic": comparison_figures(spec, r, n),
    }


def comparison_check(spec: GateSpec, r: Requirement, run: ScenarioRun) -> dict[str, Any]:
    """The keyword arguments of the check of a comparison or quantile requirement."""
    if r.kind == "no_worse_than_baseline":
        return _paired(spec, r, run)
    if r.kind == "median_no_worse_than_baseline":
        return _median(spec, r, run)
    return _quantile(spec, r, run)


# --------------------------------------------------------------------------- characteristic


def comparison_curve(
    spec: GateSpec, r: Requirement, n: int, points: int = CURVE_POINTS
) -> dict[str, Any]:
    """The operating characteristic of a comparison or quantile requirement on ``n``
    episodes (the cap when sequential).

    Returns
    -------
    dict
        ``axis`` (what the x values are), ``limit`` (the x at the requirement's boundary),
        ``points`` (``[x, P(PASS)]``; for ``no_worse_than_baseline`` the worst case over the
        nuisance grid), ``points_least`` (the least case, or empty), ``exact`` (False: an
        upper bound of P(PASS), for the order-statistics median), ``pass_probability_at_limit``.
    """
    conf = spec.confidence
    if r.kind == "no_worse_than_baseline":
        m = r.bound
        x = np.union1d(np.linspace(-m, 3.0 * max(m, 0.01), points), [0.0, m])
        worst, least = noninferiority_curve(n, m, conf, x, spec.nuisance_share, spec.sequential)
        at = float(worst[np.flatnonzero(x == m)[0]])
        return {
            "axis": "true violation-rate difference candidate - baseline (worst and least "
            "P(PASS) over the baseline-only rate)",
            "limit": m,
            "points": [[float(a), float(p)] for a, p in zip(x, worst, strict=True)],
            "points_least": [[float(a), float(p)] for a, p in zip(x, least, strict=True)],
            "exact": True,
            "pass_probability_at_limit": at,
        }
    theta = np.union1d(np.linspace(0.0, 1.0, points), [0.5])
    if r.kind == "median_no_worse_than_baseline":
        if r.median_method == "sign-test":
            kmax = sign_test_max(n, conf)
            p = _st.binom.cdf(kmax, n, theta) if kmax >= 0 else np.zeros_like(theta)
            axis = "P(a pair's difference counts against the candidate)"
            exact = True
        else:
            half = 1.0 - (1.0 - conf) / 2.0
            ku = upper_order_index(n, 0.5, half)
            p = np.minimum(1.0, _st.binom.sf(ku - 1, n, 1.0 - theta) + (1.0 - half))
            axis = (
                "P(candidate's metric is worse than (1 +/- margin) x the baseline's median); "
                "an upper bound of P(PASS)"
            )
            exact = False
        limit = 0.5
    else:
        q = r.quantile
        assert q is not None
        least = r.kind == "at_least"
        k = (lower_order_index if least else upper_order_index)(n, q, conf)
        axis_q = q if least else 1.0 - q
        theta = np.union1d(np.linspace(0.0, min(1.0, 4.0 * axis_q), points), [axis_q])
        if least:  # PASS iff fewer than k episodes below the bound
            p = _st.binom.cdf(k - 1, n, theta)
            axis = f"P({r.metric} < {r.bound:g})"
        else:  # PASS iff at most n - k episodes above it
            p = _st.binom.cdf(n - k, n, theta)
            axis = f"P({r.metric} > {r.bound:g})"
        limit, exact = axis_q, True
    pts = [[float(a), float(b)] for a, b in zip(theta, p, strict=True)]
    at = float(np.asarray(p)[np.flatnonzero(theta == limit)[0]])
    return {
        "axis": axis,
        "limit": float(limit),
        "points": pts,
        "points_least": [],
        "exact": exact,
        "pass_probability_at_limit": at,
    }


def comparison_figures(spec: GateSpec, r: Requirement, n: int) -> dict[str, Any]:
    """The check's figures: ``pass_probability_at_limit``, ``episodes``, ``sequential``,
    ``confidence``, ``axis``, ``exact`` and, for ``no_worse_than_baseline``, the least and
    worst P(PASS) when the candidate equals the baseline (``delta = 0``)."""
    if r.kind == "no_worse_than_baseline":
        key = (r.bound, spec.confidence, spec.nuisance_share, spec.sequential, int(n))
        return dict(_paired_figures(*key))
    return _other_figures(spec, r, n)


@lru_cache(maxsize=256)
def _paired_figures(
    margin: float, conf: float, share: float, sequential: bool, n: int
) -> dict[str, Any]:
    worst, least = noninferiority_curve(n, margin, conf, [margin, 0.0], share, sequential)
    return {
        "pass_probability_at_limit": float(worst[0]),
        "pass_probability_equal_worst": float(worst[1]),
        "pass_probability_equal_least": float(least[1]),
        "episodes": int(n),
        "sequential": sequential,
        "confidence": conf,
        "axis": "rate difference",
        "exact": True,
    }


def _other_figures(spec: GateSpec, r: Requirement, n: int) -> dict[str, Any]:
    conf = spec.confidence
    c = comparison_curve(spec, r, n, points=3)
    return {
        "pass_probability_at_limit": c["pass_probability_at_limit"],
        "episodes": int(n),
        "sequential": False,
        "confidence": conf,
        "axis": c["axis"],
        "exact": c["exact"],
    }


def is_quantile(r: Requirement) -> bool:
    """``at_least`` / ``at_most``."""
    return r.kind in QUANTILE_KINDS
