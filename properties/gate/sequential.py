"""The gate's sequential rule: Wald's SPRT truncated at the episode cap, with an exact
terminal rule, and where a sequential scenario stops.

The rule for one failure-rate limit ``r`` (a ``max_*_rate``, or ``1 - min_success_rate``),
confidence ``c`` and ``indifference`` ``q`` tests ``H0: p <= p0 = q r`` against
``H1: p >= p1 = r`` with ``alpha = beta = 1 - c`` (:func:`sprt_parameters`). After each
episode ``n`` with ``k`` failures the log-likelihood ratio
``llr = k log(p1/p0) + (n - k) log((1-p1)/(1-p0))`` (:func:`avo_verify.stats.sprt_llr`) is
compared with two thresholds:

- ``llr >= log((1 - beta) / alpha)`` (Wald's upper threshold): FAIL;
- ``llr <= log(beta)``: PASS. This is not Wald's ``log(beta / (1 - alpha))``: with it, the
  likelihood ratio on every accepted path is at most ``beta``, so that
  ``P(PASS by acceptance | p1) = E_p0[LR; accept] <= beta P(accept | p0) <= beta`` for every
  cap (the change-of-measure argument behind Wald's inequalities, without the
  ``1 / (1 - alpha)`` factor);
- undecided at the cap ``N``: PASS exactly when ``k <= terminal``, where ``terminal`` is the
  largest count for which the whole rule's ``P(PASS | p1)``, computed exactly by dynamic
  programming (:func:`sprt_paths`), is still ``<= beta`` (-1: the rule then never passes at
  the cap). These are "exact truncated boundaries": the terminal boundary spends, exactly,
  what the acceptance boundary leaves of ``beta``.

``P(PASS | p)`` is non-increasing in ``p`` (a path with fewer failures has a smaller ``llr``
at every episode), so ``P(PASS | p) <= beta = 1 - c`` for every true rate at or above the
limit and every cap. For ``r = 0.05``, 95 %, ``q = 0.5`` the computed ``P(PASS | p = r)``
is 0.043 at cap 300, 0.048 at 650 and 0.047 at 2000 and 5000 (Wald's undecided paths sent to
the fixed-sample Clopper-Pearson rule instead gave 0.044, 0.067 and 0.050), and the power at
the indifference rate ``p0``, ``P(PASS | p0)``, is 0.68 at cap 300, 0.91 at 650 and 0.96 from
2000 on. A controller with no failure passes after 116 episodes (Wald's threshold: 114); one
failing every episode fails after 5.

Hand-written (no library implements a truncated SPRT with an exact terminal boundary); the
tests check the dynamic programme against enumeration of every path and against Monte Carlo
runs of :func:`sequential_stop` and :class:`TruncatedSPRT`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from avo_verify.stats import sprt_llr

__all__ = [
    "DEFAULT_INDIFFERENCE",
    "SequentialRule",
    "TruncatedSPRT",
    "sequential_rule",
    "sequential_stop",
    "sprt_parameters",
    "sprt_paths",
]

DEFAULT_INDIFFERENCE = 0.5
"""``p0 = DEFAULT_INDIFFERENCE * p1`` of the SPRTs."""

DP_TOLERANCE = 1e-15
"""The dynamic programme stops once less probability than this is still undecided at every
rate it follows; its figures are exact to this."""

Decision = Literal["accept", "reject", "continue"]


def sprt_parameters(
    limit: float, confidence: float, indifference: float = DEFAULT_INDIFFERENCE
) -> tuple[float, float, float, float] | None:
    """``(p0, p1, alpha, beta)`` of the SPRT of a failure-rate limit (module docstring).

    Parameters
    ----------
    limit : float
        The largest acceptable failure rate ``r`` (dimensionless).
    confidence : float
        The gate's confidence; ``alpha = beta = 1 - confidence``.
    indifference : float
        ``p0 / p1``, in (0, 1).

    Returns
    -------
    tuple or None
        ``(indifference * r, r, 1 - confidence, 1 - confidence)``; None when ``r >= 1``
        (every controller passes: nothing to test).
    """
    if limit >= 1.0:
        return None
    a = 1.0 - confidence
    return indifference * limit, limit, a, a


@dataclass(frozen=True)
class SprtPaths:
    """What the truncated SPRT does at each of several true failure rates.

    Attributes
    ----------
    accepted, rejected : ndarray, shape (G,)
        Probability of crossing the acceptance (rejection) threshold by the cap.
    k0 : int
        Failure count of column 0 of ``undecided``.
    undecided : ndarray, shape (G, W)
        Probability of being undecided after ``n`` episodes with ``k0 + j`` failures.
    n : int
        The episode the programme stopped at: the cap, or earlier when less than its
        tolerance was undecided.
    """

    accepted: np.ndarray
    rejected: np.ndarray
    k0: int
    undecided: np.ndarray
    n: int

    def passed(self, terminal: int) -> np.ndarray:
        """P(PASS) when an undecided path passes at the cap with ``<= terminal`` failures."""
        j = terminal - self.k0 + 1
        tail = self.undecided[:, : max(j, 0)].sum(axis=1)
        return self.accepted + tail


def sprt_paths(
    p0: float,
    p1: float,
    lower: float,
    upper: float,
    cap: int,
    rates: Sequence[float],
    tolerance: float = DP_TOLERANCE,
) -> SprtPaths:
    """Exact distribution of the SPRT's outcome at the cap, by dynamic programming.

    Follows, episode by episode, the probability of every still-undecided failure count
    (a band of about ``(upper - lower) / log(p1 (1 - p0) / (p0 (1 - p1)))`` counts), removes
    what crosses a threshold (the same :func:`~avo_verify.stats.sprt_llr` comparison as
    :class:`TruncatedSPRT`), and stops at the cap, or earlier once less than
    :data:`DP_TOLERANCE` is undecided at every rate.

    Parameters
    ----------
    p0, p1 : float
        The SPRT's hypotheses.
    lower, upper : float
        Accept at ``llr <= lower``, reject at ``llr >= upper`` (nats).
    cap : int
        The most episodes.
    rates : sequence of float
        True failure rates in [0, 1].
    tolerance : float
        Stop before the cap once less than this is undecided at every rate (0: never).

    Returns
    -------
    SprtPaths
    """
    p = np.asarray(rates, dtype=float).reshape(-1, 1)
    q = 1.0 - p
    acc = np.zeros(p.shape[0])
    rej = np.zeros(p.shape[0])
    band = np.ones((p.shape[0], 1))  # failure counts k0 .. k0 + W - 1
    k0 = 0
    for n in range(1, cap + 1):
        new = np.zeros((band.shape[0], band.shape[1] + 1))
        new[:, :-1] += band * q
        new[:, 1:] += band * p
        k = np.arange(k0, k0 + new.shape[1])
        llr = np.asarray(sprt_llr(k, n, p0, p1))
        a, r = llr <= lower, llr >= upper
        acc += new[:, a].sum(axis=1)
        rej += new[:, r].sum(axis=1)
        keep = np.flatnonzero(~a & ~r)
        if keep.size == 0:
            return SprtPaths(acc, rej, k0, np.zeros((p.shape[0], 0)), n)
        band = new[:, keep[0] : keep[-1] + 1]  # llr rises with k: one interval
        k0 = int(k[keep[0]])
        if n < cap and float(band.sum(axis=1).max()) < tolerance:
            return SprtPaths(acc, rej, k0, band, n)
    return SprtPaths(acc, rej, k0, band, cap)


@lru_cache(maxsize=256)
def _terminal(p0: float, p1: float, lower: float, upper: float, beta: float, cap: int) -> int:
    paths = sprt_paths(p0, p1, lower, upper, cap, [p1])
    cum = paths.accepted[0] + np.cumsum(paths.undecided[0])
    if paths.n < cap and cum[-1] > beta:  # stopped early, undecided: follow to the cap
        paths = sprt_paths(p0, p1, lower, upper, cap, [p1], tolerance=0.0)
        cum = paths.accepted[0] + np.cumsum(paths.undecided[0])
    ok = np.flatnonzero(cum <= beta)  # a prefix: cum never decreases
    if ok.size == cum.size:
        return cap  # every undecided path may pass (its count is at most the cap)
    return int(paths.k0 + ok[-1]) if ok.size else -1


@dataclass(frozen=True)
class SequentialRule:
    """The truncated SPRT of one failure-rate limit on one scenario (module docstring).

    Attributes
    ----------
    p0, p1, alpha, beta : float
        The SPRT's hypotheses and error probabilities.
    cap : int
        The scenario's most episodes.
    """

    p0: float
    p1: float
    alpha: float
    beta: float
    cap: int

    @property
    def lower(self) -> float:
        """Acceptance threshold ``log(beta)`` (nats): PASS at or below it."""
        return math.log(self.beta)

    @property
    def upper(self) -> float:
        """Rejection threshold ``log((1 - beta) / alpha)`` (Wald's, nats): FAIL at or above."""
        return math.log((1.0 - self.beta) / self.alpha)

    @property
    def terminal(self) -> int:
        """Undecided at the cap: PASS with at most this many failures (-1: never)."""
        return _terminal(self.p0, self.p1, self.lower, self.upper, self.beta, self.cap)

    def start(self) -> TruncatedSPRT:
        """A fresh test following this rule."""
        return TruncatedSPRT(self)

    def pass_probability(self, rates: Sequence[float]) -> np.ndarray:
        """Exact ``P(PASS)`` of this rule at true failure rates ``rates``."""
        paths = sprt_paths(self.p0, self.p1, self.lower, self.upper, self.cap, rates)
        return paths.passed(self.terminal)

    def describe(self) -> dict[str, float | int | list[float]]:
        """JSON-ready parameters and thresholds."""
        return {
            "p0": self.p0,
            "p1": self.p1,
            "alpha": self.alpha,
            "beta": self.beta,
            "cap": self.cap,
            "thresholds": [self.lower, self.upper],
            "terminal_max_failures": self.terminal,
        }


def sequential_rule(
    limit: float, confidence: float, indifference: float, cap: int
) -> SequentialRule | None:
    """The rule of a failure-rate limit (None when ``limit >= 1``: nothing to test)."""
    params = sprt_parameters(limit, confidence, indifference)
    return None if params is None else SequentialRule(*params, cap=int(cap))


class TruncatedSPRT:
    """The state of one :class:`SequentialRule` fed episode outcomes in order.

    Attributes
    ----------
    decision : {"accept", "reject", "continue"}
        After the outcomes fed so far (``"continue"``: neither threshold crossed).
    n, k : int
        Episodes and failures up to and including the deciding episode.
    """

    def __init__(self, rule: SequentialRule) -> None:
        self.rule = rule
        self.n = 0
        self.k = 0
        self.decision: Decision = "continue"

    @property
    def llr(self) -> float:
        """Log-likelihood ratio of H1 to H0 after ``n`` episodes (nats)."""
        return float(sprt_llr(self.k, self.n, self.rule.p0, self.rule.p1))

    def update(self, failures: np.ndarray) -> Decision:
        """Add per-episode failure indicators (bool, in episode order); stop at the first
        threshold crossing and ignore what follows."""
        f = np.asarray(failures, dtype=bool).ravel()
        room = self.rule.cap - self.n
        f = f[: max(room, 0)]
        if self.decision != "continue" or f.size == 0:
            return self.decision
        k_path = self.k + np.cumsum(f, dtype=np.int64)
        n_path = self.n + np.arange(1, f.size + 1, dtype=np.int64)
        llr = np.asarray(sprt_llr(k_path, n_path, self.rule.p0, self.rule.p1))
        crossed = np.flatnonzero((llr <= self.rule.lower) | (llr >= self.rule.upper))
        last = int(crossed[0]) if crossed.size else f.size - 1
        self.k, self.n = int(k_path[last]), int(n_path[last])
        if crossed.size:
            self.decision = "reject" if llr[last] >= self.rule.upper else "accept"
        return self.decision

    @property
    def at_cap(self) -> bool:
        """Undecided after all ``cap`` episodes: the terminal rule decides."""
        return self.decision == "continue" and self.n >= self.rule.cap

    @property
    def passed(self) -> bool:
        """Accepted, or undecided at the cap within the terminal boundary."""
        if self.decision == "accept":
            return True
        return self.at_cap and self.k <= self.rule.terminal


def sequential_stop(
    tests: Sequence[tuple[SequentialRule, np.ndarray]],
    breaches: Sequence[np.ndarray],
    n_done: int,
    cap: int,
) -> int | None:
    """Where a sequential scenario stops, given its first ``n_done`` episodes.

    Parameters
    ----------
    tests : sequence of (rule, indicators)
        One rule per rate requirement, with its per-episode failure indicators (bool,
        length ``>= n_done``, in episode order); or a
        :class:`~properties.gate.paired.PairedRule` with per-episode pair codes.
    breaches : sequence of ndarray of bool
        Per-episode indicators that end the gate at once (an episode below
        ``min_separation_at_least``).
    n_done : int
        Episodes evaluated so far.
    cap : int
        The scenario's episode count.

    Returns
    -------
    int or None
        The stopping episode count ``N <= n_done``: the first ``n`` at which some test
        rejected or some breach occurred, or at which every test had decided (if there is at
        least one); ``cap`` when ``n_done >= cap`` without either; None to go on. ``N``
        depends on the indicator sequences only, not on how they were cut into chunks.
    """
    t_reject = math.inf
    t_all = -math.inf if tests else math.inf
    for rule, failures in tests:
        s = rule.start()
        s.update(np.asarray(failures[:n_done]))  # each rule's test reads its own indicators
        if s.decision == "reject":
            t_reject = min(t_reject, s.n)
        if s.decision == "continue":
            t_all = math.inf
        else:
            t_all = max(t_all, s.n)
    for b in breaches:
        hit = np.flatnonzero(np.asarray(b[:n_done], dtype=bool))
        if hit.size:
            t_reject = min(t_reject, int(hit[0]) + 1)
    stop = min(t_reject, t_all)
    if stop <= n_done:
        return int(stop)
    if n_done >= cap:
        return int(cap)
    return None
