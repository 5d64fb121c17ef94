"""Exact statistics for safety campaigns: binomial intervals, sample sizes, SPRT, paired tests.

All rates are per-episode failure probabilities (dimensionless, in [0, 1]); counts are
numbers of episodes.  Everything is built on SciPy: the quantiles come from
:mod:`scipy.special` (``betaincinv``, ``ndtri``, ``gammaincinv``: the functions behind
``scipy.stats.beta.ppf``, ``norm.ppf`` and ``chi2.ppf``, bit for bit, measured on 20,000
random arguments with SciPy 1.17), whose import costs 0.3 s where :mod:`scipy.stats` costs
1.2-1.5 s, most of a one-episode campaign's start-up; the paired tests import
:mod:`scipy.stats` when they run (``binomtest``, ``wilcoxon``):

* :func:`clopper_pearson`, :func:`clopper_pearson_upper`, :func:`wilson` — binomial
  confidence intervals;
* :func:`zero_failure_upper_bound`, :func:`required_episodes` — "how many clean episodes
  do we need" (the rule of three, exactly);
* :class:`SPRT`, :func:`sprt_decide` — Wald's sequential probability ratio test for a
  Bernoulli failure rate;
* :func:`mcnemar_exact`, :func:`wilcoxon_paired`, :func:`holm` — paired comparison of two
  methods on the same episodes and multiple-comparison correction;
* :func:`summarize_rate` — a JSON-serialisable summary for reports.
"""

from __future__ import annotations

import math
from typing import Literal, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy import special as _sp

__all__ = [
    "SPRT",
    "clopper_pearson",
    "clopper_pearson_upper",
    "holm",
    "mcnemar_exact",
    "required_episodes",
    "sprt_decide",
    "sprt_llr",
    "sprt_thresholds",
    "summarize_rate",
    "wilcoxon_paired",
    "wilson",
    "zero_failure_upper_bound",
]

Decision = Literal["accept", "reject", "continue"]


# ---------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------


def _check_confidence(confidence: float) -> float:
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return c


def _counts(k: ArrayLike, n: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate failure counts ``k`` and episode counts ``n`` (integers, 0 <= k <= n, n >= 1)."""
    k_arr = np.asarray(k)
    n_arr = np.asarray(n)
    for name, a in (("k", k_arr), ("n", n_arr)):
        if a.dtype == bool or not (
            np.issubdtype(a.dtype, np.integer)
            or (np.issubdtype(a.dtype, np.floating) and np.all(a == np.round(a)))
        ):
            raise ValueError(f"{name} must be integer counts")
    k_arr = k_arr.astype(float)
    n_arr = n_arr.astype(float)
    if np.any(n_arr < 1) or np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError("counts must satisfy 0 <= k <= n and n >= 1")
    k_b, n_b = np.broadcast_arrays(k_arr, n_arr)
    return k_b, n_b


def _out(a: np.ndarray) -> float | np.ndarray:
    """Return a Python float for 0-d results, the array otherwise."""
    a = np.asarray(a, dtype=float)
    return float(a) if a.ndim == 0 else a


# ---------------------------------------------------------------------------------------
# Binomial confidence intervals
# ---------------------------------------------------------------------------------------


def clopper_pearson(
    k: ArrayLike, n: ArrayLike, confidence: float = 0.95
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Two-sided exact (Clopper-Pearson) confidence interval for a binomial proportion.

    Parameters
    ----------
    k : int or array_like of int
        Number of failures (events), ``0 <= k <= n``.
    n : int or array_like of int
        Number of episodes (trials), ``n >= 1``; broadcast against ``k``.
    confidence : float, default 0.95
        Two-sided confidence level in (0, 1).

    Returns
    -------
    lo, hi : float or numpy.ndarray
        Interval bounds on the per-episode failure probability (dimensionless):
        ``lo = Beta.ppf(a/2; k, n-k+1)`` (0 when ``k == 0``) and
        ``hi = Beta.ppf(1-a/2; k+1, n-k)`` (1 when ``k == n``), ``a = 1 - confidence``.
        Python floats for scalar input.

    Notes
    -----
    Equal to ``scipy.stats.binomtest(k, n).proportion_ci(confidence, method='exact')``,
    which finds the same roots numerically.
    """
    c = _check_confidence(confidence)
    k_arr, n_arr = _counts(k, n)
    a = 1.0 - c
    lo_safe_k = np.where(k_arr > 0, k_arr, 1.0)
    hi_safe_nk = np.where(k_arr < n_arr, n_arr - k_arr, 1.0)
    lo = np.where(k_arr > 0, _sp.betaincinv(lo_safe_k, n_arr - k_arr + 1, a / 2), 0.0)
    hi = np.where(k_arr < n_arr, _sp.betaincinv(k_arr + 1, hi_safe_nk, 1 - a / 2), 1.0)
    return _out(lo), _out(hi)


def clopper_pearson_upper(
    k: ArrayLike, n: ArrayLike, confidence: float = 0.95
) -> float | np.ndarray:
    """One-sided exact (Clopper-Pearson) upper confidence bound on a failure rate.

    Parameters
    ----------
    k, n : int or array_like of int
        Failures and episodes, as for :func:`clopper_pearson`.
    confidence : float, default 0.95
        One-sided confidence level in (0, 1).

    Returns
    -------
    float or numpy.ndarray
        ``Beta.ppf(confidence; k+1, n-k)``, the rate ``p`` at which observing ``k`` or
        fewer failures has probability ``1 - confidence`` (dimensionless); 1 when
        ``k == n``.  For ``k == 0`` it is evaluated in the closed form of
        :func:`zero_failure_upper_bound`.
    """
    c = _check_confidence(confidence)
    k_arr, n_arr = _counts(k, n)
    safe_nk = np.where(k_arr < n_arr, n_arr - k_arr, 1.0)
    general = _sp.betaincinv(k_arr + 1, safe_nk, c)
    zero = -np.expm1(np.log1p(-c) / n_arr)
    hi = np.where(k_arr == 0, zero, np.where(k_arr < n_arr, general, 1.0))
    return _out(hi)


def wilson(
    k: ArrayLike, n: ArrayLike, confidence: float = 0.95
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Two-sided Wilson score interval (no continuity correction) for a proportion.

    Parameters
    ----------
    k, n, confidence
        As for :func:`clopper_pearson` (``confidence`` two-sided).

    Returns
    -------
    lo, hi : float or numpy.ndarray
        Interval bounds on the failure probability (dimensionless); ``lo = 0`` when
        ``k == 0`` and ``hi = 1`` when ``k == n`` exactly, as in
        ``scipy.stats.binomtest(k, n).proportion_ci(method='wilson')``.
    """
    c = _check_confidence(confidence)
    k_arr, n_arr = _counts(k, n)
    z = _sp.ndtri(0.5 + 0.5 * c)
    p = k_arr / n_arr
    denom = 2.0 * (n_arr + z**2)
    center = (2.0 * n_arr * p + z**2) / denom
    delta = z / denom * np.sqrt(4.0 * n_arr * p * (1.0 - p) + z**2)
    lo = np.where(k_arr == 0, 0.0, np.clip(center - delta, 0.0, 1.0))
    hi = np.where(k_arr == n_arr, 1.0, np.clip(center + delta, 0.0, 1.0))
    return _out(lo), _out(hi)


def zero_failure_upper_bound(n: ArrayLike, confidence: float = 0.95) -> float | np.ndarray:
    """Exact one-sided upper bound on the failure rate after ``n`` failure-free episodes.

    Parameters
    ----------
    n : int or array_like of int
        Number of episodes, all without failure, ``n >= 1``.
    confidence : float, default 0.95
        One-sided confidence level in (0, 1).

    Returns
    -------
    float or numpy.ndarray
        ``1 - (1 - confidence)**(1/n)`` (dimensionless), the rate at which ``n`` clean
        episodes have probability ``1 - confidence``; about ``3/n`` at 95 % (the "rule of
        three").  Equals :func:`clopper_pearson_upper` at ``k = 0``.  Evaluated as
        ``-expm1(log1p(-confidence)/n)`` to keep full relative precision for large ``n``.
    """
    c = _check_confidence(confidence)
    _, n_arr = _counts(0, n)
    return _out(-np.expm1(np.log1p(-c) / n_arr))


def required_episodes(p: float, confidence: float = 0.95, failures: int = 0) -> int:
    """Smallest number of episodes that can demonstrate a failure rate of at most ``p``.

    Parameters
    ----------
    p : float
        Target failure rate (dimensionless), in (0, 1).
    confidence : float, default 0.95
        One-sided confidence level in (0, 1).
    failures : int, default 0
        Number of failures allowed to be observed.

    Returns
    -------
    int
        The smallest ``n`` such that observing ``failures`` failures in ``n`` episodes
        gives a one-sided Clopper-Pearson upper bound
        (:func:`clopper_pearson_upper`) ``<= p``.  For ``failures = 0`` this is
        ``ceil(log(1 - confidence) / log(1 - p))``.
    """
    c = _check_confidence(confidence)
    p = float(p)
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p!r}")
    f = int(failures)
    if f != failures or f < 0:
        raise ValueError(f"failures must be a non-negative integer, got {failures!r}")

    def ok(n: int) -> bool:
        return bool(clopper_pearson_upper(f, n, c) <= p)

    if f == 0:
        n = max(1, math.ceil(math.log1p(-c) / math.log1p(-p)))
        # Guard against round-off in the closed form at the boundary.
        while n > 1 and ok(n - 1):
            n -= 1
        while not ok(n):
            n += 1
        return n
    # The bound decreases in n; bracket (lo fails, hi works) and bisect.
    lo = f  # n = failures gives an upper bound of 1 > p
    hi = max(f + 1, math.ceil(2.0 * _sp.gammaincinv(f + 1, c) / (2.0 * p)))
    while not ok(hi):
        lo, hi = hi, 2 * hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


# ---------------------------------------------------------------------------------------
# Wald's sequential probability ratio test
# ---------------------------------------------------------------------------------------


def _check_sprt(p0: float, p1: float, alpha: float, beta: float) -> None:
    if not 0.0 < p0 < p1 < 1.0:
        raise ValueError(f"need 0 < p0 < p1 < 1, got p0={p0!r}, p1={p1!r}")
    if not (0.0 < alpha < 1.0 and 0.0 < beta < 1.0 and alpha + beta < 1.0):
        raise ValueError(f"need alpha, beta in (0, 1) with alpha + beta < 1, got {alpha}, {beta}")


def sprt_thresholds(alpha: float, beta: float) -> tuple[float, float]:
    """Wald's log-likelihood-ratio thresholds.

    Parameters
    ----------
    alpha : float
        Target probability of rejecting H0 (declaring the rate too high) when the rate
        is ``p0``.
    beta : float
        Target probability of accepting H0 (declaring the rate acceptable) when the rate
        is ``p1``.

    Returns
    -------
    lower, upper : float
        ``log(beta / (1 - alpha))`` (accept H0 at or below) and
        ``log((1 - beta) / alpha)`` (reject H0 at or above), in nats.
    """
    return math.log(beta / (1.0 - alpha)), math.log((1.0 - beta) / alpha)


def sprt_llr(k: ArrayLike, n: ArrayLike, p0: float, p1: float) -> float | np.ndarray:
    """Log-likelihood ratio of H1 (rate ``p1``) to H0 (rate ``p0``) after ``k`` of ``n``.

    Parameters
    ----------
    k : int or array_like of int
        Failures observed.
    n : int or array_like of int
        Episodes observed (``0 <= k <= n``; ``n = 0`` gives 0).
    p0, p1 : float
        Failure rates under H0 and H1, ``0 < p0 < p1 < 1``.

    Returns
    -------
    float or numpy.ndarray
        ``k log(p1/p0) + (n - k) log((1-p1)/(1-p0))`` (nats).
    """
    k_arr = np.asarray(k, dtype=float)
    n_arr = np.asarray(n, dtype=float)
    llr = k_arr * math.log(p1 / p0) + (n_arr - k_arr) * (math.log1p(-p1) - math.log1p(-p0))
    return _out(llr)


def sprt_decide(
    k: ArrayLike,
    n: ArrayLike,
    p0: float,
    p1: float,
    alpha: float,
    beta: float,
) -> Decision | np.ndarray:
    """Wald SPRT decision after ``n`` episodes with ``k`` failures.

    Tests H0: failure rate ``<= p0`` against H1: rate ``>= p1``.

    Parameters
    ----------
    k : int or array_like of int
        Failures observed so far.
    n : int or array_like of int
        Episodes observed so far (``0 <= k <= n``).
    p0, p1 : float
        Acceptable and unacceptable failure rates, ``0 < p0 < p1 < 1``.
    alpha : float
        Type I error (reject H0 although the rate is ``p0``).
    beta : float
        Type II error (accept H0 although the rate is ``p1``).

    Returns
    -------
    str or numpy.ndarray of str
        ``"reject"`` (rate too high) if the log-likelihood ratio is
        ``>= log((1-beta)/alpha)``, ``"accept"`` (H0 accepted: safe enough) if it is
        ``<= log(beta/(1-alpha))``, else ``"continue"``.  Arrays for array input.

    Notes
    -----
    This is the state of the test at ``(k, n)``; it does not check that the boundary was
    not crossed earlier along the path (:class:`SPRT` stops at the first crossing).
    """
    _check_sprt(p0, p1, alpha, beta)
    k_arr = np.asarray(k)
    n_arr = np.asarray(n)
    if np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError("counts must satisfy 0 <= k <= n")
    lower, upper = sprt_thresholds(alpha, beta)
    llr = np.asarray(sprt_llr(k_arr, n_arr, p0, p1))
    out = np.where(llr >= upper, "reject", np.where(llr <= lower, "accept", "continue"))
    return cast(Decision, str(out)) if out.ndim == 0 else out  # a 0-d array of a Decision


class SPRT:
    """Wald's sequential probability ratio test for a Bernoulli failure rate.

    H0: failure rate ``<= p0`` (safe enough) against H1: rate ``>= p1``.  Feed episode
    outcomes with :meth:`update`; the test stops at the first episode whose cumulative
    log-likelihood ratio reaches a Wald threshold, and later outcomes are ignored.

    Parameters
    ----------
    p0 : float
        Acceptable failure rate (dimensionless).
    p1 : float
        Unacceptable failure rate, ``p0 < p1 < 1``.
    alpha : float, default 0.05
        Nominal probability of rejecting H0 when the rate is ``p0``.
    beta : float, default 0.1
        Nominal probability of accepting H0 when the rate is ``p1``.

    Attributes
    ----------
    decision : {"accept", "reject", "continue"}
        ``"accept"``: H0 accepted (safe enough); ``"reject"``: H0 rejected (failure rate
        too high); ``"continue"``: more episodes are needed.
    n : int
        Episodes used so far (up to and including the deciding one).
    k : int
        Failures among those ``n`` episodes.
    """

    def __init__(self, p0: float, p1: float, alpha: float = 0.05, beta: float = 0.1) -> None:
        _check_sprt(p0, p1, alpha, beta)
        self.p0, self.p1 = float(p0), float(p1)
        self.alpha, self.beta = float(alpha), float(beta)
        self.lower, self.upper = sprt_thresholds(self.alpha, self.beta)
        self.n = 0
        self.k = 0
        self.decision: Decision = "continue"

    @property
    def llr(self) -> float:
        """Current log-likelihood ratio of H1 to H0 (nats)."""
        return float(sprt_llr(self.k, self.n, self.p0, self.p1))

    def update(self, failures: ArrayLike) -> Decision:
        """Add episode outcomes in order; stop at the first threshold crossing.

        Parameters
        ----------
        failures : bool or array_like of bool
            Per-episode failure indicators, in the order the episodes were run (a
            multi-dimensional array is read in C order).

        Returns
        -------
        str
            The decision after this update (see :attr:`decision`).
        """
        f = np.asarray(failures)
        if f.dtype != bool:
            if not np.all((f == 0) | (f == 1)):
                raise ValueError("failures must be booleans (or 0/1)")
            f = f.astype(bool)
        f = f.ravel()
        if self.decision != "continue" or f.size == 0:
            return self.decision
        k_path = self.k + np.cumsum(f, dtype=np.int64)
        n_path = self.n + np.arange(1, f.size + 1, dtype=np.int64)
        llr = np.asarray(sprt_llr(k_path, n_path, self.p0, self.p1))
        crossed = np.flatnonzero((llr >= self.upper) | (llr <= self.lower))
        last = int(crossed[0]) if crossed.size else f.size - 1
        self.k = int(k_path[last])
        self.n = int(n_path[last])
        if crossed.size:
            self.decision = "reject" if llr[last] >= self.upper else "accept"
        return self.decision

    def __repr__(self) -> str:
        return (
            f"SPRT(p0={self.p0}, p1={self.p1}, alpha={self.alpha}, beta={self.beta}, "
            f"n={self.n}, k={self.k}, decision={self.decision!r})"
        )


# ---------------------------------------------------------------------------------------
# Paired comparisons
# ---------------------------------------------------------------------------------------


def mcnemar_exact(a_fail: ArrayLike, b_fail: ArrayLike) -> dict[str, float | int]:
    """Exact McNemar test comparing two methods' failures on the same episodes.

    Parameters
    ----------
    a_fail, b_fail : array_like of bool
        Per-episode failure indicators of methods A and B on the same episodes
        (same shape).

    Returns
    -------
    dict
        ``{"n": episodes, "b01": A ok & B failed, "b10": A failed & B ok,
        "discordant": b01 + b10, "pvalue": two-sided exact binomial p-value of b01 out of
        the discordant pairs at probability 1/2}``; ``pvalue`` is 1.0 when there are no
        discordant pairs.  Python ints and floats.
    """
    a = np.asarray(a_fail)
    b = np.asarray(b_fail)
    if a.shape != b.shape:
        raise ValueError(f"a_fail and b_fail must have the same shape, got {a.shape}, {b.shape}")
    a = a.astype(bool)
    b = b.astype(bool)
    b01 = int(np.count_nonzero(~a & b))
    b10 = int(np.count_nonzero(a & ~b))
    m = b01 + b10
    from scipy import stats  # slow import: scipy.stats (1.2 s), only for paired tests

    pvalue = 1.0 if m == 0 else float(stats.binomtest(b01, m, 0.5).pvalue)
    return {"n": int(a.size), "b01": b01, "b10": b10, "discordant": m, "pvalue": pvalue}


def wilcoxon_paired(x: ArrayLike, y: ArrayLike) -> dict[str, float | int]:
    """Wilcoxon signed-rank test on paired per-episode metrics of two methods.

    Parameters
    ----------
    x, y : array_like of float
        The same metric (any unit) for methods A and B on the same episodes; 1-D, same
        length, finite.

    Returns
    -------
    dict
        ``{"n": pairs, "statistic": scipy's W statistic, "pvalue": two-sided p-value,
        "median_difference": median of x - y (units of x)}`` from
        ``scipy.stats.wilcoxon(x, y)`` (zero differences dropped, scipy's default).  When
        every difference is zero the test is undefined; then ``statistic = 0.0`` and
        ``pvalue = 1.0``.
    """
    x_arr = np.asarray(x, dtype=float)
    y_arr = np.asarray(y, dtype=float)
    if x_arr.ndim != 1 or x_arr.shape != y_arr.shape or x_arr.size == 0:
        raise ValueError("x and y must be non-empty 1-D arrays of the same length")
    if not (np.all(np.isfinite(x_arr)) and np.all(np.isfinite(y_arr))):
        raise ValueError("x and y must be finite")
    d = x_arr - y_arr
    median = float(np.median(d))
    if np.all(d == 0.0):
        return {"n": int(d.size), "statistic": 0.0, "pvalue": 1.0, "median_difference": median}
    from scipy import stats  # slow import: scipy.stats (1.2 s), only for paired tests

    res = stats.wilcoxon(x_arr, y_arr)
    return {
        "n": int(d.size),
        "statistic": float(res.statistic),
        "pvalue": float(res.pvalue),
        "median_difference": median,
    }


def holm(pvalues: ArrayLike) -> np.ndarray:
    """Holm-Bonferroni step-down adjusted p-values.

    Parameters
    ----------
    pvalues : array_like of float
        Raw p-values in [0, 1] (1-D).

    Returns
    -------
    numpy.ndarray
        Adjusted p-values in the input order: with ``p_(1) <= ... <= p_(m)`` sorted,
        ``adj_(i) = max_{j <= i} min(1, (m - j + 1) p_(j))``.  Rejecting where
        ``adj <= alpha`` controls the family-wise error rate at ``alpha``.
    """
    p = np.asarray(pvalues, dtype=float)
    if p.ndim != 1:
        raise ValueError("pvalues must be 1-D")
    if np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError("pvalues must be in [0, 1]")
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = (m - np.arange(m)) * p[order]
    adj_sorted = np.minimum(np.maximum.accumulate(scaled), 1.0)
    adj = np.empty(m)
    adj[order] = adj_sorted
    return adj


# ---------------------------------------------------------------------------------------
# Reporting
# ---------------------------------------------------------------------------------------


def summarize_rate(k: int, n: int, confidence: float = 0.95) -> dict[str, object]:
    """JSON-serialisable summary of a failure count for reports.

    Parameters
    ----------
    k : int
        Number of failures.
    n : int
        Number of episodes, ``n >= 1``.
    confidence : float, default 0.95
        Confidence level of the two-sided interval and of the one-sided bound.

    Returns
    -------
    dict
        ``{"count": k, "n": n, "rate": k/n, "ci": [lo, hi], "upper_bound": ub,
        "zero_failures": k == 0}`` with Python ints, floats and bool only: ``ci`` is the
        two-sided Clopper-Pearson interval and ``upper_bound`` the one-sided
        Clopper-Pearson upper bound (:func:`zero_failure_upper_bound` when ``k == 0``).
    """
    if isinstance(k, bool) or isinstance(n, bool):
        raise ValueError("k and n must be integer counts")
    k_i, n_i = int(k), int(n)
    if k_i != k or n_i != n:
        raise ValueError("k and n must be integer counts")
    lo, hi = clopper_pearson(k_i, n_i, confidence)
    return {
        "count": k_i,
        "n": n_i,
        "rate": k_i / n_i,
        "ci": [float(lo), float(hi)],
        "upper_bound": float(clopper_pearson_upper(k_i, n_i, confidence)),
        "zero_failures": k_i == 0,
    }
