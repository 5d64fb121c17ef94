"""Subset simulation with adaptive conditional sampling (aCS).

Au & Beck, Prob. Eng. Mech. 16 (2001) 263-277, with the conditional sampler of Papaioannou,
Betz, Zwirglmaier & Straub, Prob. Eng. Mech. 41 (2015) 89-103:

- level 0: ``N`` independent ``u ~ N(0, I)``, one batched evaluation;
- each level's threshold ``b_j`` is the ``p0``-quantile of the current robustness (the mean
  of the ``N p0``-th and next smallest values); once at least ``N p0`` samples fail
  (``b_j <= 0``) the last factor is the failing fraction and the run ends;
- the ``N p0`` samples below ``b_j`` seed ``N p0`` Markov chains of ``1 / p0`` states
  (the seed included), advanced *in parallel*: each chain step is one batched evaluation of
  ``N p0`` inputs. The aCS move is ``u' = rho u + s xi`` per dimension, ``s_i = min(1,
  lambda sigma_i)``, ``rho_i = sqrt(1 - s_i^2)``, ``sigma_i`` the seeds' sample standard
  deviation; it leaves ``N(0, I)`` invariant, so a move is accepted exactly when
  ``g(u') <= b_j``. ``lambda`` (0.6 at the first level, then carried over) is updated after
  every parallel step towards the acceptance rate 0.44: ``lambda <- lambda exp((a - 0.44) /
  sqrt(i))`` (Papaioannou et al. adapt after each group of ``N p0 p_a`` chains; here a
  group is one parallel step of all chains, the batched form);
- estimate ``p = prod p_j``; squared relative error ``sum_j delta_j^2`` with
  ``delta_j^2 = (1 - p_j) / (N p_j) (1 + gamma_j)`` and ``gamma_j`` Au & Beck's
  chain-correlation factor ``2 sum_k (1 - k / N_s) rho_j(k)`` from the indicator
  autocovariance of the chains (``gamma_0 = 0``). The levels' correlation is neglected, as in
  Au & Beck; the bias is ``O(1 / N)``. Their upper bound (levels fully correlated,
  ``delta <= sum_j delta_j``) is reported beside it as ``relative_error_upper``. Coverage is
  measured, not assumed.

A budget larger than one run buys independent runs, averaged (their stated variances
combine as those of a mean) until the relative error reaches the target. Hand-written rather
than OpenTURNS' ``SubsetSampling``: the batched chains, the kept failing inputs and the
streaming selection of seeds (only ``2 N p0`` inputs are held, so thousands of dimensions
fit in memory) need the samples; OpenTURNS is the oracle in the tests.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .result import EstimateResult, FailureSet, LimitState, Problem, lognormal_result

__all__ = ["ACCEPTANCE_TARGET", "MAX_LEVELS", "chain_gamma", "subset", "subset_run"]

ACCEPTANCE_TARGET = 0.44
"""aCS target acceptance rate (Papaioannou et al. 2015)."""
MAX_LEVELS = 40
"""Levels of one run at most (``p >= p0^40``)."""
INITIAL_LAMBDA = 0.6
MAX_DOUBLES = 2**22
"""Largest block of level-0 inputs drawn at once (32 MiB)."""


def chain_gamma(indicator: np.ndarray) -> float:
    """Au & Beck's ``gamma`` of chains ``indicator`` of shape (chains, length).

    ``gamma = 2 sum_{k=1}^{Ns-1} (1 - k / Ns) R(k) / R(0)``, ``R(k)`` the indicator's
    autocovariance at lag ``k`` pooled over the chains (0 when ``R(0) = 0``).
    """
    i = np.asarray(indicator, dtype=float)
    nc, ns = i.shape
    p = i.mean()
    r0 = p * (1.0 - p)
    if r0 <= 0.0:
        return 0.0
    g = 0.0
    for k in range(1, ns):
        rk = float((i[:, : ns - k] * i[:, k:]).sum()) / (nc * (ns - k)) - p * p
        g += 2.0 * (1.0 - k / ns) * rk / r0
    return g


class _Lowest:
    """The ``k`` inputs of smallest robustness offered so far (streaming selection)."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.u: np.ndarray | None = None
        self.y = np.zeros(0)

    def add(self, u: np.ndarray, y: np.ndarray) -> None:
        if self.u is not None:
            u, y = np.concatenate([self.u, u]), np.concatenate([self.y, y])
        order = np.argsort(y, kind="stable")[: self.k]
        self.u, self.y = u[order], y[order]


def subset_run(
    g: LimitState,
    dim: int,
    rng: np.random.Generator,
    samples: int = 1000,
    p0: float = 0.1,
    failures: FailureSet | None = None,
    max_evaluations: int | None = None,
) -> dict[str, Any]:
    """One run of subset simulation (module docstring).

    Returns
    -------
    dict
        ``probability``, ``relative_error``, ``evaluations``, ``levels`` (threshold,
        conditional_probability, relative_error, gamma, acceptance, lambda, samples),
        ``converged`` (the failure level was reached within ``max_evaluations`` and
        :data:`MAX_LEVELS`).
    """
    nc = round(samples * p0)
    ns = round(1.0 / p0)
    if nc < 2 or abs(nc * ns - samples) > 0 or abs(ns * p0 - 1.0) > 1e-9:
        raise ValueError(f"need 1/p0 integer and samples * p0 >= 2 integer: {samples}, {p0}")
    failures = failures if failures is not None else FailureSet(0)
    cap = math.inf if max_evaluations is None else max_evaluations
    lowest = _Lowest(nc)
    ys0 = []
    rows = max(nc, MAX_DOUBLES // max(dim, 1))  # level 0 in chunks: memory, same stream
    for s0 in range(0, samples, rows):
        u = rng.standard_normal((min(rows, samples - s0), dim))
        y = np.asarray(g(u), dtype=float)
        failures.add(u, y)
        lowest.add(u, y)
        ys0.append(y)
    y = np.concatenate(ys0)
    n_eval = samples
    chains: np.ndarray | None = None  # (nc, ns) robustness of the level's chains
    lam = INITIAL_LAMBDA
    levels: list[dict[str, Any]] = []
    p = 1.0
    var = 0.0
    linear = 0.0  # sum of the levels' deltas: the CoV if the levels were fully correlated
    converged = capped = False
    for _ in range(MAX_LEVELS):
        ys = np.sort(y)
        b = 0.5 * (ys[nc - 1] + ys[nc])
        final = b <= 0.0
        if final:
            b = 0.0
        # conditional probability of {g <= b} (final: {g < 0}) from this level's samples
        ind = (y < 0.0) if final else (y <= b)
        pj = float(ind.mean())
        gamma = 0.0 if chains is None else chain_gamma(ind.reshape(chains.shape))
        dj2 = (1.0 - pj) / (samples * pj) * (1.0 + gamma) if pj > 0 else math.inf
        p *= pj
        var += dj2
        linear += math.sqrt(dj2)
        lv = {
            "threshold": float(b),
            "conditional_probability": pj,
            "relative_error": math.sqrt(dj2),
            "gamma": gamma,
            "samples": samples,
        }
        levels.append(lv)
        if final or pj == 0.0:
            converged = final and pj > 0.0
            break
        if not math.isfinite(b) or (len(levels) > 1 and b >= levels[-2]["threshold"]):
            break  # no progress (a plateau of the robustness): not converged
        if n_eval + nc * (ns - 1) > cap:
            capped = True
            break
        # seeds: the nc lowest; chains advanced in parallel
        assert lowest.u is not None
        cur_u, cur_y = lowest.u.copy(), lowest.y.copy()
        sigma = cur_u.std(axis=0, ddof=1)
        chains = np.empty((nc, ns))
        chains[:, 0] = cur_y
        lowest = _Lowest(nc)
        lowest.add(cur_u, cur_y)
        accepted = 0
        for t in range(1, ns):
            s = np.minimum(1.0, lam * sigma)
            cand = np.sqrt(1.0 - s * s) * cur_u + s * rng.standard_normal(cur_u.shape)
            yc = np.asarray(g(cand), dtype=float)
            n_eval += nc
            failures.add(cand, yc)
            acc = yc <= b
            cur_u[acc] = cand[acc]
            cur_y[acc] = yc[acc]
            chains[:, t] = cur_y
            lowest.add(cur_u.copy(), cur_y.copy())  # states with multiplicity, as in chains
            a = float(acc.mean())
            accepted += int(acc.sum())
            lam *= math.exp((a - ACCEPTANCE_TARGET) / math.sqrt(t))
        lv["acceptance"] = accepted / (nc * (ns - 1))
        lv["lambda"] = lam
        y = chains.ravel()
    return {
        "probability": p if converged else math.nan,
        "relative_error": math.sqrt(var) if converged else math.inf,
        "relative_error_upper": linear if converged else math.inf,
        "evaluations": n_eval,
        "levels": levels,
        "converged": converged,
        "capped": capped,
        "bound": p,
    }


def subset(problem: Problem, samples: int = 1000, p0: float = 0.1) -> EstimateResult:
    """Estimate ``P(g(u) < 0)`` by subset simulation, repeated runs averaged up to the budget.

    Parameters
    ----------
    problem : Problem
        What every estimator is given; a run that would not fit its budget (by the dearest
        run so far plus a level) is not started.
    samples : int
        Samples per level ``N`` (``N p0`` and ``1 / p0`` integers).
    p0 : float
        Level probability.
    """
    g, dim, rng, budget = problem.g, problem.dim, problem.rng, problem.budget
    failures = FailureSet(problem.keep)
    runs: list[dict[str, Any]] = []
    cut = 0
    n_eval = 0
    p = math.nan
    cov = math.inf
    while True:
        # start a run only if the dearest run so far plus one level fits the budget
        cost = max((r["evaluations"] for r in runs), default=samples)
        cost += round(samples * (1.0 - p0)) if runs else 0
        if n_eval + cost > budget:
            break
        r = subset_run(g, dim, rng, samples, p0, failures, budget - n_eval)
        n_eval += r["evaluations"]
        if not r["converged"]:
            if r["capped"] and runs:
                cut += 1  # stopped by the budget: not used (rare, counted in runs_cut)
            else:
                runs.append(r)
            break
        runs.append(r)
        ps = np.array([x["probability"] for x in runs])
        sd = np.array([x["probability"] * x["relative_error"] for x in runs])
        p = float(ps.mean())
        cov = float(math.sqrt(float((sd**2).sum())) / len(runs) / p) if p > 0 else math.inf
        if cov <= problem.target_relative_error:
            break
    upper = math.inf
    if runs and p > 0 and math.isfinite(p):
        su = np.array([x["probability"] * x["relative_error_upper"] for x in runs])
        upper = float(math.sqrt(float((su**2).sum())) / len(runs) / p)
    ok = bool(runs) and all(r["converged"] for r in runs)
    if not ok:
        p, cov = math.nan, math.inf
    levels = [dict(lv, run=i) for i, r in enumerate(runs) for lv in r["levels"]]
    return lognormal_result(
        "subset",
        p,
        cov,
        ok,
        problem.confidence,
        n_eval,
        levels,
        failures,
        "log-normal with the stated relative error (Au-Beck CoV with chain gamma)",
        {
            "runs": len(runs),
            "runs_cut": cut,
            "run_probabilities": [r["probability"] for r in runs],
            "samples_per_level": samples,
            "p0": p0,
            "reached_failure_level": ok,
            # Au & Beck's upper bound: levels fully correlated (the stated error assumes none)
            "relative_error_upper": upper if ok else None,
            "last_level_probability": runs[-1]["bound"] if runs else None,
        },
    )
