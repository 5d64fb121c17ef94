"""Paired comparisons with a baseline, and distribution-free quantile bounds.

Non-inferiority of a violation rate on paired episodes
------------------------------------------------------
Episode ``i`` of the candidate and of the baseline see the same scenario draw and the same
sensor noise, so each episode is one pair of failure indicators. With ``b`` candidate-only
failures, ``c`` baseline-only failures and ``s = b + c`` discordant pairs out of ``n``, the
counts ``(b, c, n - s)`` are multinomial with cell probabilities ``(p10, p01, 1 - d)``,
``d = p10 + p01``; the concordant pairs (both fail, neither fails) carry no information on the
difference of the marginal rates ``delta = p_cand - p_base = p10 - p01``. The requirement
``no_worse_than_baseline = m`` tests ``H0: delta >= m`` (the candidate is worse by the margin
or more) and PASSES only when H0 is rejected.

Construction (:func:`noninferiority_passes`): the conditional binomial on the discordant
pairs, made exact for a margin by a confidence bound on the nuisance parameter ``d`` (the
Berger-Boos device). Given ``s``, ``b ~ Binomial(s, pi)`` with ``pi = p10 / d = 1/2 +
delta / (2 d)``: for ``m = 0`` that is McNemar's exact test, but for ``m > 0`` the value of
``pi`` at the margin depends on ``d``, which is unknown, so the conditional test at a fixed
``pi`` is not exact (at ``pi = (1 + m) / 2``, its value at ``d = 1``, it is valid but has
almost no power when discordant pairs are rare). With ``a = 1 - confidence`` and a share
``eta`` (``[gate].nuisance_share``, default 0.1) of it, ``g = eta a``:

1. ``d_U(s)``: the one-sided Clopper-Pearson upper bound of ``d`` at confidence ``1 - g``
   (``s`` is ``Binomial(n, d)``); ``d_U = 1`` when ``g = 0``;
2. PASS when ``d_U(s) < m`` (so few discordant pairs that even all of them candidate-only
   could not reach the margin), or when ``P(Binomial(s, pi0) <= b) <= a - g`` with
   ``pi0 = 1/2 + m / (2 d_U(s))``.

With ``m = 0`` the rule is McNemar's exact one-sided test at ``a`` (``g = 0``: ``pi0 = 1/2``
needs no bound on ``d``).

Proof that ``P(PASS) <= a`` for every ``delta >= m``, whatever the concordant rate, the split
of the concordant pairs and ``n``. Let ``E = {d_U(s) >= d}``; ``P(not E) <= g`` (exact
Clopper-Pearson coverage). Under H0, ``d >= delta >= m``, so the first PASS branch
(``d_U < m <= d``) lies outside ``E``. On ``E``, ``pi0 = 1/2 + m / (2 d_U) <= 1/2 +
m / (2 d) <= 1/2 + delta / (2 d) = pi``, and the binomial CDF falls as its probability
rises, so ``F(b; s, pi) <= F(b; s, pi0)``; given ``s``, ``F(b; s, pi)`` is a valid p-value
(``P(F(b; s, pi) <= t | s) <= t``). Hence ``P(PASS and E) <= a - g`` and ``P(PASS) <= g +
a - g = a``. The PASS set is a down-set in ``b``: if ``(b + 1, c)`` passes so does
``(b, c)`` (``d_U`` rises with ``s`` and ``F(b; s, pi) <= F(b + 1; s + 1, pi)``).

The exact ``P(PASS | p10, p01)`` (:func:`noninferiority_pass_probability`) sums over ``s``:
``Binom(s; n, d) [1{d_U(s) < m} + 1{d_U(s) >= m} F(b*(s); s, p10 / d)]`` with ``b*(s)`` the
largest passing ``b``; its worst case over the nuisance at a fixed ``delta``
(:func:`noninferiority_curve`) is the characteristic the gate shows.

Sequential (``sequential = true``): looks at ``n_1 < ... < n_J = cap``
(:func:`paired_looks`: the cap halved up to three times, looks of at least 20 episodes),
the fixed rule at look ``j`` with level ``a_j = a n_j / sum(n)``; PASS at the first look that
passes; FAIL at a look before the cap when McNemar's exact one-sided test at level ``a_j``
shows the candidate worse than the baseline (``P(Binomial(s, 1/2) >= b) <= a_j``: a candidate
no worse than the baseline, ``delta <= 0``, is failed early with probability at most ``a``), or
as soon as no later look can pass whatever the remaining episodes (curtailment). Stopping to
FAIL only removes paths that could pass, so ``P(PASS) <= sum_j P(PASS at look j) <= sum_j a_j
= a`` at every cap (a union bound: each look's rule is exact at its level). Its exact
P(PASS) comes from the distribution of ``(b, c)`` on the paths still running, carried from
look to look by a 2-D convolution with the trinomial increment
(:meth:`PairedRule.pass_probability`).

Hand-written: no library implements a non-inferiority test on paired binary data with an
exact guarantee over the nuisance parameter (``statsmodels``' McNemar test has no margin).

Order-statistic bounds
----------------------
For ``n`` independent draws of a metric, the ``k``-th order statistic ``X_(k)`` is a lower
confidence bound of the ``q``-quantile ``xi_q`` with ``P(X_(k) <= xi_q) >= P(Binomial(n, q) >=
k)``, and an upper bound with ``P(X_(k) >= xi_q) >= P(Binomial(n, q) <= k - 1)`` (equalities
for a continuous distribution); :func:`lower_order_index` and :func:`upper_order_index` pick
the tightest ``k`` at a confidence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from scipy import signal as _sig
from scipy import stats as _st
from scipy.special import gammaln, xlogy

from avo_verify.stats import clopper_pearson_upper

__all__ = [
    "DEFAULT_NUISANCE_SHARE",
    "MIN_LOOK",
    "PairedRule",
    "PairedTest",
    "lower_order_index",
    "noninferiority_curve",
    "noninferiority_pass_probability",
    "noninferiority_passes",
    "paired_looks",
    "pass_table",
    "upper_order_index",
]

DEFAULT_NUISANCE_SHARE = 0.1
"""Share of ``1 - confidence`` spent on the upper bound of the discordant rate."""
MIN_LOOK = 20
"""The smallest look (episodes) of the sequential paired rule."""
MAX_LOOKS = 4
"""The most looks of the sequential paired rule (the cap and up to three halvings)."""


def _levels(alpha: float, margin: float, share: float) -> tuple[float, float]:
    """``(g, a - g)``: the nuisance bound's level and the conditional test's."""
    g = 0.0 if margin == 0.0 else share * alpha
    return g, alpha - g


def _discordant_bound(s: np.ndarray, n: int, g: float) -> np.ndarray:
    """Upper bound ``d_U(s)`` of the discordant rate at confidence ``1 - g``."""
    if g <= 0.0:
        return np.ones_like(np.asarray(s, dtype=float))
    return np.asarray(clopper_pearson_upper(s, n, 1.0 - g), dtype=float)


@lru_cache(maxsize=512)
def pass_table(n: int, margin: float, alpha: float, share: float) -> np.ndarray:
    """``b*(s)`` for ``s = 0 .. n``: the most candidate-only failures with which ``s``
    discordant pairs of ``n`` pass (-1: none; ``s``: every split passes).

    Evaluates the rule of the module docstring at every ``(s, b)``; the passing ``b`` form
    ``0 .. b*(s)`` (the p-value rises with ``b``).
    """
    g, a = _levels(alpha, margin, share)
    s = np.arange(n + 1)
    du = _discordant_bound(s, n, g)
    out = np.full(n + 1, -1, dtype=np.int64)
    small = du < margin
    out[small] = s[small]
    pi0 = np.where(small, 0.5, 0.5 + margin / (2.0 * np.maximum(du, margin)))
    pi0 = np.minimum(pi0, 1.0)
    for i in np.flatnonzero(~small):
        si = int(s[i])
        cdf = _st.binom.cdf(np.arange(si + 1), si, pi0[i])
        ok = np.flatnonzero(cdf <= a)
        out[i] = int(ok[-1]) if ok.size else -1
    return out


def noninferiority_passes(
    b: int, c: int, n: int, margin: float, confidence: float, share: float = DEFAULT_NUISANCE_SHARE
) -> bool:
    """Whether ``b`` candidate-only and ``c`` baseline-only failures in ``n`` pairs pass
    ``no_worse_than_baseline = margin`` at ``confidence`` (module docstring)."""
    return bool(b <= pass_table(int(n), float(margin), 1.0 - confidence, float(share))[b + c])


def noninferiority_statistic(
    b: int, c: int, n: int, margin: float, confidence: float, share: float = DEFAULT_NUISANCE_SHARE
) -> dict[str, float]:
    """The numbers the verdict shows: ``d_upper`` (the discordant rate's bound), ``pi0`` and
    the conditional ``p_value`` (1 when the first branch decided or ``s = 0``)."""
    alpha = 1.0 - confidence
    g, a = _levels(alpha, margin, share)
    s = b + c
    du = float(_discordant_bound(np.asarray(s), n, g))
    if du < margin:
        return {"d_upper": du, "pi0": math.nan, "p_value": 0.0, "test_level": a, "g": g}
    pi0 = min(1.0, 0.5 + margin / (2.0 * du))
    p = float(_st.binom.cdf(b, s, pi0)) if s else 1.0
    return {"d_upper": du, "pi0": pi0, "p_value": p, "test_level": a, "g": g}


def _pass_given_s(table: np.ndarray, n: int, p10: np.ndarray, p01: np.ndarray) -> np.ndarray:
    """Exact P(PASS) of one fixed look at cell probabilities ``(p10, p01)`` (vectorised)."""
    s = np.arange(n + 1)
    d = p10 + p01
    ps = _st.binom.pmf(s[None, :], n, d[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        pi = np.where(d > 0, p10 / np.where(d > 0, d, 1.0), 0.0)
    cond = np.where(
        table[None, :] >= 0, _st.binom.cdf(table[None, :], s[None, :], pi[:, None]), 0.0
    )
    return np.clip((ps * cond).sum(axis=1), 0.0, 1.0)


def noninferiority_pass_probability(
    n: int,
    margin: float,
    confidence: float,
    p10: Sequence[float] | np.ndarray,
    p01: Sequence[float] | np.ndarray,
    share: float = DEFAULT_NUISANCE_SHARE,
    sequential: bool = False,
) -> np.ndarray:
    """Exact P(PASS) of ``no_worse_than_baseline = margin`` on ``n`` pairs (the cap when
    ``sequential``) at candidate-only rates ``p10`` and baseline-only rates ``p01``."""
    p10 = np.atleast_1d(np.asarray(p10, dtype=float))
    p01 = np.atleast_1d(np.asarray(p01, dtype=float))
    if sequential:
        rule = PairedRule(margin, confidence, share, int(n))
        return np.asarray([rule.pass_probability(x, y) for x, y in zip(p10, p01, strict=True)])
    table = pass_table(int(n), float(margin), 1.0 - confidence, float(share))
    return _pass_given_s(table, int(n), p10, p01)


def nuisance_grid(delta: float, points: int = 17) -> np.ndarray:
    """Baseline-only rates ``p01`` admissible with a rate difference ``delta``: from
    ``max(0, -delta)`` to ``(1 - delta) / 2`` (where no pair is concordant), denser near 0."""
    lo, hi = max(0.0, -delta), (1.0 - delta) / 2.0
    u = np.linspace(0.0, 1.0, points) ** 2
    return lo + (hi - lo) * u


def noninferiority_curve(
    n: int,
    margin: float,
    confidence: float,
    deltas: Sequence[float] | np.ndarray,
    share: float = DEFAULT_NUISANCE_SHARE,
    sequential: bool = False,
    points: int = 17,
) -> tuple[np.ndarray, np.ndarray]:
    """``(worst, least)``: the largest and smallest exact P(PASS) over the nuisance grid
    (:func:`nuisance_grid`) at each true rate difference ``delta``."""
    worst, least = [], []
    for dl in np.asarray(deltas, dtype=float):
        p01 = nuisance_grid(float(dl), points)
        p10 = p01 + dl
        pp = noninferiority_pass_probability(n, margin, confidence, p10, p01, share, sequential)
        worst.append(float(pp.max()))
        least.append(float(pp.min()))
    return np.asarray(worst), np.asarray(least)


# --------------------------------------------------------------------------- sequential


def paired_looks(cap: int, min_look: int = MIN_LOOK) -> tuple[int, ...]:
    """Episode counts at which the sequential paired rule looks: ``cap`` and up to three
    halvings of it (rounded up), each of at least ``min_look`` episodes."""
    looks = {int(cap)}
    for k in range(1, MAX_LOOKS):
        v = math.ceil(cap / 2**k)
        if v >= min_look:
            looks.add(v)
    return tuple(sorted(looks))


Decision = Literal["accept", "reject", "continue"]


@dataclass(frozen=True)
class PairedRule:
    """The sequential paired rule (module docstring) of one margin on one scenario.

    Its :meth:`start` test has the interface of :class:`~properties.gate.sequential.
    TruncatedSPRT` that :func:`~properties.gate.sequential.sequential_stop` uses, fed
    per-episode codes (0 concordant, 1 candidate-only failure, 2 baseline-only failure).
    """

    margin: float
    confidence: float
    share: float
    cap: int
    min_look: int = MIN_LOOK

    @property
    def looks(self) -> tuple[int, ...]:
        """The episode counts it decides at (:func:`paired_looks`)."""
        return paired_looks(self.cap, self.min_look)

    @property
    def alphas(self) -> tuple[float, ...]:
        """Level of each look: ``(1 - confidence) n_j / sum(n)``."""
        a = 1.0 - self.confidence
        tot = float(sum(self.looks))
        return tuple(a * v / tot for v in self.looks)

    def tables(self) -> list[np.ndarray]:
        """:func:`pass_table` of each look at its level."""
        return [
            pass_table(v, self.margin, al, self.share)
            for v, al in zip(self.looks, self.alphas, strict=True)
        ]

    def start(self) -> PairedTest:
        """A fresh test following this rule."""
        return PairedTest(self)

    def describe(self) -> dict[str, object]:
        """JSON-ready looks, levels and parameters."""
        return {
            "looks": list(self.looks),
            "alphas": list(self.alphas),
            "margin": self.margin,
            "nuisance_share": self.share,
            "cap": self.cap,
        }

    def pass_probability(self, p10: float, p01: float) -> float:
        """Exact P(PASS) at cell probabilities ``(p10, p01)`` (2-D convolution from look to
        look; round-off below 1e-12)."""
        looks, tables = self.looks, self.tables()
        state = np.ones((1, 1))  # mass of running paths over (b, c)
        prev, total = 0, 0.0
        p00 = max(0.0, 1.0 - p10 - p01)
        for j, (v, t) in enumerate(zip(looks, tables, strict=True)):
            state = np.clip(_sig.convolve(state, _trinomial(v - prev, p10, p01, p00)), 0.0, None)
            prev = v
            nb, nc = state.shape
            b = np.arange(nb)[:, None]
            c = np.arange(nc)[None, :]
            s = np.minimum(b + c, v)
            passing = (b <= t[s]) & (b + c <= v)
            total += float(state[passing].sum())
            state = np.where(passing, 0.0, state)
            if j + 1 < len(looks):
                stop = _worse(b, c, self.alphas[j]) | _futile(
                    b, c, v, looks[j + 1 :], tables[j + 1 :]
                )
                state = np.where(stop, 0.0, state)
        return min(1.0, total)


def _trinomial(m: int, p10: float, p01: float, p00: float) -> np.ndarray:
    """``P(db, dc)`` of ``m`` episodes' increments (shape ``(m + 1, m + 1)``)."""
    db = np.arange(m + 1)[:, None]
    dc = np.arange(m + 1)[None, :]
    ok = db + dc <= m
    with np.errstate(divide="ignore", invalid="ignore"):
        logp = (
            gammaln(m + 1)
            - gammaln(db + 1)
            - gammaln(dc + 1)
            - gammaln(np.where(ok, m - db - dc, 0) + 1)
            + xlogy(db, p10)
            + xlogy(dc, p01)
            + xlogy(np.where(ok, m - db - dc, 0), p00)
        )
    return np.where(ok, np.exp(logp), 0.0)


def _worse(b: np.ndarray, c: np.ndarray, alpha: float) -> np.ndarray:
    """McNemar's exact one-sided test at ``alpha`` shows the candidate worse: ``P(Binomial(b +
    c, 1/2) >= b) <= alpha`` (vectorised; never with no discordant pair)."""
    s = b + c
    return (s > 0) & (_st.binom.sf(b - 1, s, 0.5) <= alpha)


def _futile(
    b: np.ndarray, c: np.ndarray, v: int, looks: Sequence[int], tables: Sequence[np.ndarray]
) -> np.ndarray:
    """Whether no later look can pass from ``(b, c)`` at look ``v``, whatever follows
    (vectorised over the grid ``b`` x ``c``): a later look ``w`` passes with ``b' >= b``
    only if ``b`` itself passes with some ``c' in [c, c + w - v]`` (the PASS set is a
    down-set in ``b``)."""
    bb = np.broadcast_to(b, np.broadcast_shapes(b.shape, c.shape))
    cc = np.broadcast_to(c, bb.shape)
    can = np.zeros(bb.shape, dtype=bool)
    for w, t in zip(looks, tables, strict=True):
        for extra in range(w - v + 1):
            s = np.minimum(bb + cc + extra, w)
            can |= (bb <= t[s]) & (bb + cc + extra <= w)
    return ~can


class PairedTest:
    """The state of one :class:`PairedRule` fed per-episode codes in order.

    Attributes
    ----------
    decision : {"accept", "reject", "continue"}
    n, b, c : int
        Episodes, candidate-only and baseline-only failures up to the deciding look (or all
        fed so far while undecided).
    """

    def __init__(self, rule: PairedRule) -> None:
        self.rule = rule
        self.n = self.b = self.c = 0
        self.decision: Decision = "continue"
        self.look: int | None = None

    @property
    def llr(self) -> float:
        """NaN: the interface of :class:`~properties.gate.sequential.TruncatedSPRT`; this rule
        has no likelihood ratio."""
        return math.nan

    def update(self, codes: np.ndarray) -> Decision:
        """Add per-episode codes (0, 1, 2) in episode order; decide at the looks."""
        if self.decision != "continue":
            return self.decision
        codes = np.asarray(codes, dtype=np.int64).ravel()
        looks, tables = self.rule.looks, self.rule.tables()
        start = self.n
        codes = codes[: max(self.rule.cap - start, 0)]
        cb = np.cumsum(codes == 1)
        cc = np.cumsum(codes == 2)
        for j, (v, t) in enumerate(zip(looks, tables, strict=True)):
            if v <= start or v > start + codes.size:
                continue
            b = self.b + int(cb[v - start - 1])
            c = self.c + int(cc[v - start - 1])
            if b <= t[b + c]:
                self._set(v, b, c, "accept", j)
                return self.decision
            rest = looks[j + 1 :]
            bb, cc_ = np.asarray(b), np.asarray(c)
            futile = (
                not rest
                or bool(_worse(bb, cc_, self.rule.alphas[j]))
                or bool(_futile(bb, cc_, v, rest, tables[j + 1 :]))
            )
            if futile:
                self._set(v, b, c, "reject", j)
                return self.decision
        if codes.size:
            self.b += int(cb[-1])
            self.c += int(cc[-1])
            self.n = start + codes.size
        return self.decision

    def _set(self, v: int, b: int, c: int, decision: Decision, j: int) -> None:
        self.n, self.b, self.c, self.decision, self.look = v, b, c, decision, j

    @property
    def passed(self) -> bool:
        """Accepted at a look."""
        return self.decision == "accept"


# --------------------------------------------------------------------------- quantiles


def lower_order_index(n: int, q: float, confidence: float) -> int:
    """The largest ``k`` (1-based) with ``P(Binomial(n, q) >= k) >= confidence``: ``X_(k)``
    is then a lower confidence bound of the ``q``-quantile (0: no order statistic is)."""
    k = np.arange(1, n + 1)
    ok = np.flatnonzero(_st.binom.sf(k - 1, n, q) >= confidence)
    return int(k[ok[-1]]) if ok.size else 0


def upper_order_index(n: int, q: float, confidence: float) -> int:
    """The smallest ``k`` (1-based) with ``P(Binomial(n, q) <= k - 1) >= confidence``:
    ``X_(k)`` is then an upper confidence bound of the ``q``-quantile (0: none is)."""
    k = np.arange(1, n + 1)
    ok = np.flatnonzero(_st.binom.cdf(k - 1, n, q) >= confidence)
    return int(k[ok[0]]) if ok.size else 0
