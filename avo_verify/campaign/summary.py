"""Summary statistics of a campaign: the ``summary.json`` document.

:func:`summarize` gives Clopper-Pearson intervals of the violation, collision and success
rates (:mod:`avo_verify.stats`), the one-sided upper bound of each failure rate (which, for
zero failures, is reported as a bound and never as "safe"), distribution figures of the
minimum separation, the severity metrics and the time to goal, the solver diagnostics, and
paired comparisons of every method with the reference (the first method): exact McNemar on
the violations and on reaching the goal, Wilcoxon signed-rank on the minimum separation and on
the time to goal (episodes both reached), each Holm-adjusted over the pairs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import stats

__all__ = ["PAIRED_TESTS", "summarize", "summarize_method"]


def _rate(k: int, n: int, confidence: float) -> dict[str, Any]:
    lo, hi = stats.clopper_pearson(k, n, confidence)
    ub = (
        stats.zero_failure_upper_bound(n, confidence)
        if k == 0
        else stats.clopper_pearson_upper(k, n, confidence)
    )
    return {"rate": k / n, "ci": [float(lo), float(hi)], "upper_bound": float(ub)}


def _distribution(x: np.ndarray) -> dict[str, Any]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "min": None, "p05": None, "median": None, "mean": None, "p95": None,
                "max": None}  # fmt: skip
    p05, med, p95 = np.percentile(x, [5.0, 50.0, 95.0])
    return {
        "n": int(x.size),
        "min": float(x.min()),
        "p05": float(p05),
        "median": float(med),
        "mean": float(x.mean()),
        "p95": float(p95),
        "max": float(x.max()),
    }


def _bound_statement(what: str, k: int, n: int, ub: float, confidence: float) -> str:
    pct = f"{100.0 * confidence:g} %"
    if k == 0:
        return (
            f"0 {what} in {n} episodes: the {what[:-1]} rate is at most {ub:.3g} "
            f"(one-sided {pct} Clopper-Pearson upper bound); an upper bound, not a proof "
            "of safety"
        )
    return f"{k} {what} in {n} episodes: rate {k / n:.3g}, at most {ub:.3g} (one-sided {pct})"


def summarize_method(cols: Mapping[str, np.ndarray], confidence: float) -> dict[str, Any]:
    """The summary of one method's rows (see :func:`summarize`)."""
    n = int(cols["episode"].size)
    if n == 0:
        return {"episodes": 0}
    out: dict[str, Any] = {"episodes": n}
    for key, col, what in (
        ("violation", "violated", "violations"),
        ("collision", "collided", "collisions"),
    ):
        k = int(np.count_nonzero(cols[col]))
        r = _rate(k, n, confidence)
        out[what] = k
        out[f"{key}_rate"] = r["rate"]
        out[f"{key}_ci"] = r["ci"]
        out[f"{key}_upper_bound"] = r["upper_bound"]
        out[f"{key}_statement"] = _bound_statement(what, k, n, r["upper_bound"], confidence)
    reached = int(np.count_nonzero(cols["reached_goal"]))
    r = _rate(reached, n, confidence)
    out["reached"] = reached
    out["success_rate"] = r["rate"]
    out["success_ci"] = r["ci"]
    out["min_separation"] = _distribution(cols["min_separation"])  # over finite values
    out["min_separation"]["no_obstacle"] = int(
        np.count_nonzero(np.isposinf(cols["min_separation"]))
    )
    for c in ("violation_depth", "time_inside_cs", "cpa_relative_speed"):
        if c in cols:  # absent from a campaign stored before the severity columns
            out[c] = _distribution(cols[c])
    if "ttc_min" in cols:
        out["ttc_min"] = _distribution(cols["ttc_min"])  # over the episodes on a course
        out["ttc_min"]["never"] = int(np.count_nonzero(~np.isfinite(cols["ttc_min"])))
    out["time_to_goal"] = _distribution(cols["time_to_goal"][cols["reached_goal"]])
    out["path_length"] = _distribution(cols["path_length"])
    out["path_efficiency"] = _distribution(cols["path_efficiency"][cols["reached_goal"]])
    out["control_effort"] = _distribution(cols["control_effort"])
    out["max_turn_rate"] = _distribution(cols["max_turn_rate"])
    out["mode_switches"] = _distribution(cols["mode_switches"].astype(float))
    for c in ("step_compute_us_median_wall", "step_compute_us_p99_wall"):
        if c in cols:  # wall clock: machine-dependent, kept apart from the deterministic rest
            out[c] = _distribution(cols[c])
    for c in ("solver_failures", "fallback_steps", "slack_steps"):
        out[c] = int(cols[c].sum())
        out[f"episodes_with_{c}"] = int(np.count_nonzero(cols[c]))
    return out


PAIRED_TESTS: tuple[str, ...] = (
    "mcnemar_violations",
    "wilcoxon_min_separation",
    "mcnemar_reached_goal",
    "wilcoxon_time_to_goal",
)
"""The paired tests of every method against the reference, each a Holm family."""


def _wilcoxon(x: np.ndarray, y: np.ndarray) -> dict[str, Any] | None:
    if x.size and np.isfinite(x).all() and np.isfinite(y).all():
        return stats.wilcoxon_paired(x, y)
    return None


def _pair(ref: Mapping[str, np.ndarray], other: Mapping[str, np.ndarray]) -> dict[str, Any]:
    common, ia, ib = np.intersect1d(ref["episode"], other["episode"], return_indices=True)
    out: dict[str, Any] = {"episodes": int(common.size)}
    out["mcnemar_violations"] = (
        stats.mcnemar_exact(ref["violated"][ia], other["violated"][ib]) if common.size else None
    )
    out["wilcoxon_min_separation"] = _wilcoxon(
        ref["min_separation"][ia], other["min_separation"][ib]
    )
    # a failure to reach the goal is the "failure" of this McNemar: b01 = the reference
    # reached and the method did not
    out["mcnemar_reached_goal"] = (
        stats.mcnemar_exact(~ref["reached_goal"][ia], ~other["reached_goal"][ib])
        if common.size
        else None
    )
    both = ref["reached_goal"][ia] & other["reached_goal"][ib]
    out["wilcoxon_time_to_goal"] = _wilcoxon(
        ref["time_to_goal"][ia][both], other["time_to_goal"][ib][both]
    )
    return out


def summarize(
    data: Mapping[str, Mapping[str, np.ndarray]],
    methods: Sequence[str],
    confidence: float,
    campaign: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` document of a campaign.

    Parameters
    ----------
    data : mapping
        ``method -> column -> array`` (as :meth:`CampaignStore.load` or
        :func:`read_episodes_csv` return).
    methods : sequence of str
        Method order; the first is the reference of the paired comparisons.
    confidence : float
        Confidence level of every interval and bound, in (0, 1).
    campaign : mapping, optional
        Copied under ``"campaign"`` (seed, scenario, noise, ...).

    Returns
    -------
    dict
        ``{"confidence", "campaign", "methods": {name: {...}}, "pairs": [...]}``. Per method:
        ``episodes``; ``violations``, ``violation_rate``, ``violation_ci`` (two-sided
        Clopper-Pearson), ``violation_upper_bound`` (one-sided; the exact zero-failure bound
        when there is none) and ``violation_statement``; the same for ``collision*``;
        ``reached``, ``success_rate``, ``success_ci``; ``min_separation``, the severity
        ``violation_depth``, ``time_inside_cs``, ``cpa_relative_speed`` and ``ttc_min``
        (over the episodes on a collision course; ``never`` counts the others), ``time_to_goal``
        (reached episodes only), ``path_length``, ``path_efficiency`` (reached episodes
        only), ``control_effort``, ``max_turn_rate``, ``mode_switches`` and the wall-clock
        ``step_compute_us_median_wall`` / ``step_compute_us_p99_wall`` (per-episode values)
        as ``{"n", "min", "p05", "median", "mean", "p95", "max"}`` (numpy's linear
        percentiles; m, s, m, 1, rad^2/s, rad/s, count, us); the totals
        ``solver_failures``, ``fallback_steps``, ``slack_steps`` and the numbers of episodes
        with any. Each entry of ``pairs`` compares a method with the
        reference on their common episodes: ``mcnemar_violations`` (exact McNemar on
        ``violated``: ``b01`` = reference ok and method violated, ``b10`` the reverse) and
        ``wilcoxon_min_separation`` (signed-rank on reference minus method),
        ``mcnemar_reached_goal`` (exact McNemar on not reaching the goal) and
        ``wilcoxon_time_to_goal`` (signed-rank on the episodes both reached), each with
        ``pvalue_holm``, Holm-adjusted over the pairs within that test's family.
    """
    ms = {m: summarize_method(data[m], confidence) for m in methods}
    pairs: list[dict[str, Any]] = []
    if methods:
        ref = methods[0]
        for m in methods[1:]:
            pairs.append({"reference": ref, "method": m, **_pair(data[ref], data[m])})
        for key in PAIRED_TESTS:
            idx = [i for i, p in enumerate(pairs) if p[key] is not None]
            if idx:
                adj = stats.holm([pairs[i][key]["pvalue"] for i in idx])
                for i, a in zip(idx, adj, strict=True):
                    pairs[i][key]["pvalue_holm"] = float(a)
    return {
        "confidence": float(confidence),
        "campaign": dict(campaign or {}),
        "methods": ms,
        "pairs": pairs,
        "notes": {
            "intervals": "two-sided Clopper-Pearson at the stated confidence",
            "upper_bounds": "one-sided Clopper-Pearson; for zero failures the exact bound "
            "1 - (1 - confidence)^(1/n), about 3/n at 95 %: a bound, not a proof of safety",
            "holm": "p-values adjusted over the pairs, separately for each test",
            "percentiles": "numpy linear interpolation",
            "min_separation": "statistics over the episodes with an obstacle; no_obstacle "
            "counts those without any (separation +inf, null in metrics.json)",
        },
    }
