"""The result of a rare-event estimate, its interval, and the failing inputs kept.

Intervals
---------
``ce-is`` and ``subset`` estimates are products or ratios of averages, roughly log-normal;
their interval at confidence ``c`` is log-normal with the estimator's coefficient of
variation ``delta``: ``p exp(-+ z s)``, ``s = sqrt(ln(1 + delta^2))``, ``z = Phi^-1((1 +
c) / 2)`` (it stays positive, unlike ``p (1 -+ z delta)``). ``crude`` has the exact
Clopper-Pearson interval of its failure count. The coverage these intervals reach is
measured (``tests/test_estimate.py``, ``avo-verify bench rare``), not assumed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np

from ..jsonio import json_ready

__all__ = [
    "EstimateResult",
    "FailureSet",
    "LimitState",
    "Problem",
    "crude_equivalent",
    "lognormal_interval",
    "lognormal_result",
]

LimitState = Callable[[np.ndarray], np.ndarray]
"""A batched limit state: ``(n, dim)`` standard normals to ``(n,)`` robustness (< 0 fails)."""


@dataclass(frozen=True)
class Problem:
    """What every estimator (``ce_is``, ``subset``, ``crude``) is given: estimate
    ``P(g(u) < 0)`` for ``u ~ N(0, I_dim)``.

    Attributes
    ----------
    g : LimitState
        The batched limit state.
    dim : int
        Dimension of ``u``.
    rng : numpy.random.Generator
        The only source of the estimator's draws.
    budget : int
        Evaluations of ``g`` (rows of ``u``) at most.
    confidence : float
        Level of the interval.
    target_relative_error : float
        Stop once the stated relative error is at most this.
    keep : int
        How many of the most likely failing inputs to keep.
    """

    g: LimitState
    dim: int
    rng: np.random.Generator
    budget: int
    confidence: float = 0.95
    target_relative_error: float = 0.1
    keep: int = 10


def lognormal_interval(p: float, cov: float, confidence: float) -> tuple[float, float]:
    """The log-normal interval of the module docstring (``(0, 0)`` for ``p = 0``)."""
    if p <= 0.0 or not math.isfinite(cov):
        return (0.0, 1.0) if not math.isfinite(cov) else (0.0, 0.0)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    s = math.sqrt(math.log1p(cov * cov))
    return p * math.exp(-z * s), min(1.0, p * math.exp(z * s))


def crude_equivalent(p: float, cov: float) -> float:
    """Episodes crude Monte Carlo needs for CoV ``cov`` at ``p``: ``(1 - p) / (p cov^2)``."""
    if p <= 0.0 or cov <= 0.0 or not math.isfinite(cov):
        return math.nan
    return (1.0 - p) / (p * cov * cov)


class FailureSet:
    """The ``keep`` failing inputs of highest standard-normal density seen so far.

    Density order is ``|u|^2`` ascending (the most likely failure first); ties keep the
    earlier one.
    """

    def __init__(self, keep: int = 10) -> None:
        self.keep = int(keep)
        self.u = np.zeros((0, 0))
        self.robustness = np.zeros(0)
        self.count = 0

    def add(self, u: np.ndarray, rob: np.ndarray) -> None:
        """Offer samples ``u`` (n, d) with robustness ``rob`` (n,); keeps those with rob < 0."""
        bad = np.asarray(rob) < 0.0
        self.count += int(bad.sum())
        if not bad.any() or self.keep <= 0:
            return
        u = np.asarray(u)[bad]
        r = np.asarray(rob)[bad]
        if self.u.size:
            u = np.concatenate([self.u, u])
            r = np.concatenate([self.robustness, r])
        # the same input may come back (a rejected MCMC move keeps its state): unique rows
        _, first = np.unique(u, axis=0, return_index=True)
        first.sort()
        u, r = u[first], r[first]
        order = np.argsort(np.einsum("ij,ij->i", u, u), kind="stable")[: self.keep]
        self.u, self.robustness = u[order], r[order]


@dataclass
class EstimateResult:
    """A failure-probability estimate (the fields of ``estimate.json``).

    Attributes
    ----------
    algorithm : str
        ``ce-is``, ``subset``, ``crude`` or ``ams``.
    probability : float
        Estimated ``P(robustness < 0)``.
    relative_error : float
        The estimator's coefficient of variation (stated, see each algorithm).
    ci_low, ci_high : float
        Interval at ``confidence`` (module docstring).
    confidence : float
    simulations : int
        Episodes simulated (``ams``: episode-equivalents, rover steps over the mean steps
        of an episode run from the start).
    steps : list of dict
        ``levels`` (subset) or ``iterations`` (ce-is, crude): thresholds, conditional
        probabilities, samples.
    failures : FailureSet
        The most likely failing inputs found.
    interval : str
        How the interval is built.
    extra : dict
        Algorithm details (runs, proposal shift, acceptance probability).
    """

    algorithm: str
    probability: float
    relative_error: float
    ci_low: float
    ci_high: float
    confidence: float
    simulations: int
    steps: list[dict[str, Any]]
    failures: FailureSet = field(default_factory=FailureSet)
    interval: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def crude_equivalent_simulations(self) -> float:
        """Episodes crude Monte Carlo needs for the same relative error."""
        return crude_equivalent(self.probability, self.relative_error)

    @property
    def variance_reduction(self) -> float:
        """``crude_equivalent_simulations / simulations``."""
        c = self.crude_equivalent_simulations
        return c / self.simulations if self.simulations and math.isfinite(c) else math.nan

    @property
    def steps_key(self) -> str:
        """``levels`` for subset simulation, ``iterations`` otherwise."""
        return "levels" if self.algorithm == "subset" else "iterations"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers as None: :func:`avo_verify.jsonio.json_ready`)."""
        return json_ready(
            {
                "algorithm": self.algorithm,
                "probability": self.probability,
                "ci_low": self.ci_low,
                "ci_high": self.ci_high,
                "confidence": self.confidence,
                "interval": self.interval,
                "relative_error": self.relative_error,
                "simulations": self.simulations,
                "crude_equivalent_simulations": self.crude_equivalent_simulations,
                "variance_reduction": self.variance_reduction,
                self.steps_key: self.steps,
                "failures_found": self.failures.count,
                **self.extra,
            }
        )


def lognormal_result(
    algorithm: str,
    p: float,
    cov: float,
    reached: bool,
    confidence: float,
    simulations: int,
    steps: list[dict[str, Any]],
    failures: FailureSet,
    interval: str,
    extra: dict[str, Any],
) -> EstimateResult:
    """The result of an estimator with a log-normal interval (CE-IS, subset simulation).

    The interval is :func:`lognormal_interval` of ``(p, cov)`` where the failure level was
    ``reached``, else the uninformative ``[0, 1]``; the other arguments are the fields of
    :class:`EstimateResult` (``p`` its ``probability``, ``cov`` its ``relative_error``).
    """
    lo, hi = lognormal_interval(p, cov, confidence) if reached else (0.0, 1.0)
    return EstimateResult(
        algorithm=algorithm,
        probability=p,
        relative_error=cov,
        ci_low=lo,
        ci_high=hi,
        confidence=confidence,
        simulations=simulations,
        steps=steps,
        failures=failures,
        interval=interval,
        extra=extra,
    )
