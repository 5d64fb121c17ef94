"""Crude Monte Carlo: the baseline every estimate is compared with.

Batches of independent ``u ~ N(0, I)`` until the stated relative error
``sqrt((1 - p) / (n p))`` reaches the target (once a failure was seen) or the budget is spent.
The interval is the exact Clopper-Pearson interval of the failure count
(:func:`avo_verify.stats.clopper_pearson`); zero failures give ``[0, upper]``, an upper bound,
with an infinite relative error.
"""

from __future__ import annotations

import math

import numpy as np

from ..stats import clopper_pearson
from .result import EstimateResult, FailureSet, Problem

__all__ = ["BATCH", "crude"]

BATCH = 10_000
"""Samples per batched evaluation."""


def crude(problem: Problem, batch: int = BATCH) -> EstimateResult:
    """Estimate ``P(g(u) < 0)`` by crude Monte Carlo.

    Parameters
    ----------
    problem : Problem
        What every estimator is given.
    batch : int
        Samples per call of ``g``.
    """
    g, dim, rng, budget = problem.g, problem.dim, problem.rng, problem.budget
    n = k = 0
    failures = FailureSet(problem.keep)
    steps = []
    cov = math.inf
    while n < budget:
        m = min(batch, budget - n, max(1, 2**22 // max(dim, 1)))  # <= 32 MiB of inputs
        u = rng.standard_normal((m, dim))
        y = np.asarray(g(u), dtype=float)
        failures.add(u, y)
        k += int((y < 0.0).sum())
        n += m
        p = k / n
        cov = math.sqrt((1.0 - p) / (n * p)) if k else math.inf
        steps.append({"samples": n, "failures": k, "probability": p, "relative_error": cov})
        if cov <= problem.target_relative_error:
            break
    lo, hi = clopper_pearson(k, n, problem.confidence)
    return EstimateResult(
        algorithm="crude",
        probability=k / n if n else math.nan,
        relative_error=cov,
        ci_low=float(lo),
        ci_high=float(hi),
        confidence=problem.confidence,
        simulations=n,
        steps=steps,
        failures=failures,
        interval="Clopper-Pearson (exact binomial)",
        extra={"failures": k},
    )
