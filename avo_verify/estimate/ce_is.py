"""Cross-entropy importance sampling in standard-normal space (shifted-normal proposal).

Rubinstein & Kroese, *The Cross-Entropy Method* (2004), in the form used for reliability:

1. iteration ``t`` draws ``samples`` inputs from ``h_t = N(mu_t, I)`` (``mu_0 = 0``), one
   batched evaluation; the level ``gamma_t`` is the ``rho``-quantile of the robustness,
   floored at 0;
2. the new mean is the likelihood-ratio-weighted mean of the elite (robustness <=
   ``gamma_t``), weights ``w = phi(u) / h_t(u) = exp(-u . mu_t + |mu_t|^2 / 2)``;
3. once ``gamma_t = 0`` (the failure level), the proposal is fitted to the failures and
   frozen; a pilot batch of ``samples`` from it sets the sample size that reaches the target
   relative error (``n (cov / target)^2``, 10 % margin), then batches are drawn up to that
   size or the budget (no stopping on the estimate's own dips). The estimate is
   ``mean(w 1[g < 0])`` over these batches only (unbiased: the proposal was fixed before
   they were drawn); its relative error is the sample standard deviation of ``w 1[g < 0]``
   over ``sqrt(n)`` and the mean.

Only the mean is adapted, not the covariance: a unit-covariance proposal keeps the weights'
second moment finite in every direction (a fitted variance below 1/2 in a direction the
failure set is unbounded in makes it infinite), at the price of some efficiency on narrow
failure sets. Meant for the low-dimensional perturbation inputs (``auto`` picks it when the
sensor is perfect); in hundreds of dimensions the weights degenerate (use ``subset``).
Hand-written rather than OpenTURNS' ``StandardSpaceCrossEntropyImportanceSampling``: the
continuation to a target relative error and the kept failing inputs need the samples.
"""

from __future__ import annotations

import math

import numpy as np

from .result import EstimateResult, FailureSet, Problem, lognormal_result

__all__ = ["MAX_ITERATIONS", "ce_is"]

MAX_ITERATIONS = 30
"""Adaptive iterations before giving up on reaching the failure level."""
MIN_ESTIMATION_BATCHES = 2
"""Final-stage batches at least (1 gave 93 % coverage of the 95 % interval on the lateral
case at 1e-6 over 300 seeds, stated relative error 7.6 % against 8.1 % measured)."""


def _log_weights(u: np.ndarray, mu: np.ndarray) -> np.ndarray:
    return -(u @ mu) + 0.5 * float(mu @ mu)


def ce_is(problem: Problem, samples: int = 1000, rho: float = 0.1) -> EstimateResult:
    """Estimate ``P(g(u) < 0)`` by cross-entropy importance sampling (module docstring).

    Parameters
    ----------
    problem : Problem
        What every estimator is given; its budget includes the adaptive iterations.
    samples : int
        Samples per iteration and per final batch.
    rho : float
        Elite fraction of the adaptive iterations.
    """
    g, dim, rng, budget = problem.g, problem.dim, problem.rng, problem.budget
    samples = max(2, min(int(samples), int(budget)))
    mu = np.zeros(dim)
    failures = FailureSet(problem.keep)
    iterations: list[dict] = []
    n_eval = 0
    reached = False
    for _ in range(MAX_ITERATIONS):
        if n_eval + samples > budget:
            break
        u = rng.standard_normal((samples, dim)) + mu
        y = np.asarray(g(u), dtype=float)
        n_eval += samples
        failures.add(u, y)
        finite = y[np.isfinite(y)]
        q = float(np.quantile(finite, rho)) if finite.size else math.inf
        gamma = max(q, 0.0)
        elite = y <= gamma
        iterations.append(
            {
                "stage": "adapt",
                "threshold": gamma,
                "samples": samples,
                "elite": int(elite.sum()),
                "shift_norm": float(np.linalg.norm(mu)),
            }
        )
        if not elite.any() or not math.isfinite(gamma):
            break
        lw = _log_weights(u[elite], mu)
        w = np.exp(lw - lw.max())
        mu = (w[:, None] * u[elite]).sum(axis=0) / w.sum()
        if gamma == 0.0:
            reached = True
            break
    total = 0.0
    total_sq = 0.0
    n_final = 0
    k = 0
    cov = math.inf
    p = 0.0
    # a pilot batch fixes the sample size (n_pilot (cov / target)^2, 10 % margin); stopping
    # at the first batch whose own CoV dips below the target would understate the error
    needed = samples
    while reached and n_final < needed and n_eval + samples <= budget:
        u = rng.standard_normal((samples, dim)) + mu
        y = np.asarray(g(u), dtype=float)
        n_eval += samples
        failures.add(u, y)
        fail = y < 0.0
        x = np.where(fail, np.exp(_log_weights(u, mu)), 0.0)
        total += float(x.sum())
        total_sq += float((x * x).sum())
        n_final += samples
        k += int(fail.sum())
        p = total / n_final
        if p > 0.0 and n_final > 1:
            var = max(total_sq / n_final - p * p, 0.0) * n_final / (n_final - 1)
            cov = math.sqrt(var / n_final) / p
        if n_final == samples:  # the pilot
            ratio = (cov / problem.target_relative_error) ** 2 if math.isfinite(cov) else math.inf
            needed = int(
                min(budget, max(MIN_ESTIMATION_BATCHES * samples, math.ceil(1.1 * n_final * ratio)))
            )
        iterations.append(
            {
                "stage": "estimate",
                "threshold": 0.0,
                "samples": n_final,
                "failures": k,
                "probability": p,
                "relative_error": cov,
                "shift_norm": float(np.linalg.norm(mu)),
            }
        )
    return lognormal_result(
        "ce-is",
        p if n_final else math.nan,
        cov,
        bool(reached and n_final),
        problem.confidence,
        n_eval,
        iterations,
        failures,
        "log-normal with the stated relative error",
        {
            "reached_failure_level": reached,
            "proposal_shift": [float(v) for v in mu] if dim <= 64 else None,
            "estimation_samples": n_final,
        },
    )
