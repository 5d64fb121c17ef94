"""``avo-verify bench rare``: simulations to 10 % relative error, measured error and coverage.

On the analytic lateral cases (:mod:`.analytic`) at 1e-5 and 1e-6, ``seeds`` independent
estimates (``auto``: CE-IS, budget 20,000, target 10 %), each on the real simulator, give: the
mean simulations spent, the mean stated relative error, the measured relative error (the
standard deviation of the estimates over the exact probability), the bias, the coverage of the
95 % interval, and beside them crude Monte Carlo's requirement ``(1 - p) / (p 0.1^2)`` (an
exact formula, not a run) and two variance reductions: that requirement over the simulations
spent, and crude's requirement at the measured relative error over them. Then one
subset-simulation estimate on the paper scenario with AVO behind a noisy sensor
(:data:`PAPER_NOISE`), beside the crude requirement at its estimate.
Targets: at most 20,000 simulations for 10 % at 1e-6 and coverage within 90-98 %.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..campaign import PerturbConfig
from ..scenario import resolve_scenario
from ..sensing import NoiseConfig
from .analytic import lateral_case
from .ce_is import ce_is
from .inputs import InputModel
from .result import Problem
from .subset import subset

__all__ = ["PAPER_NOISE", "run_rare_bench"]

TARGET = 0.1
BUDGET = 20_000
PAPER_NOISE = NoiseConfig(position_sigma=0.2)
"""The sensor of the paper-scenario case."""


def _analytic(p: float, seeds: int) -> dict[str, Any]:
    case = lateral_case(p)
    model = InputModel(case.scenario, "straight", perturb=case.perturb)
    est, cov, sims, hit = [], [], [], 0
    t0 = time.perf_counter()
    for s in range(seeds):
        before = model.simulations
        rng = np.random.default_rng(np.random.SeedSequence([s, 13]))
        r = ce_is(Problem(model, model.dim, rng, BUDGET))
        est.append(r.probability)
        cov.append(r.relative_error)
        sims.append(model.simulations - before)
        hit += r.ci_low <= case.probability <= r.ci_high
    e = np.array(est)
    crude_n = (1 - case.probability) / (case.probability * TARGET**2)
    measured = float(e.std(ddof=1) / case.probability)
    return {
        "probability_exact": case.probability,
        "seeds": seeds,
        "simulations_mean": float(np.mean(sims)),
        "simulations_max": int(np.max(sims)),
        "stated_relative_error_mean": float(np.mean(cov)),
        "measured_relative_error": measured,
        "bias": float(e.mean() / case.probability - 1.0),
        "coverage_95": hit / seeds,
        "crude_simulations_for_10pc": crude_n,
        "variance_reduction_at_10pc": crude_n / float(np.mean(sims)),
        # crude episodes for the relative error measured, over the simulations spent
        "variance_reduction_measured": (1 - case.probability)
        / (case.probability * measured**2)
        / float(np.mean(sims)),
        "wall_s": time.perf_counter() - t0,
    }


def _paper(budget: int) -> dict[str, Any]:
    sc = resolve_scenario("paper")
    model = InputModel(sc, "avo", PAPER_NOISE, PerturbConfig())
    t0 = time.perf_counter()
    rng = np.random.default_rng(5)
    r = subset(Problem(model, model.dim, rng, budget, target_relative_error=TARGET))
    p = r.probability
    crude_n = (1 - p) / (p * r.relative_error**2) if p > 0 and math.isfinite(p) else math.nan
    return {
        "method": "avo",
        "noise": PAPER_NOISE.to_dict(),
        "input_dimension": model.dim,
        "probability": p,
        "ci_low": r.ci_low,
        "ci_high": r.ci_high,
        "relative_error": r.relative_error,
        "simulations": model.simulations,
        "levels": len(r.steps),
        "runs": r.extra["runs"],
        "crude_equivalent_simulations": crude_n,
        "crude_simulations_for_10pc": (1 - p) / (p * TARGET**2) if p > 0 else math.nan,
        "wall_s": time.perf_counter() - t0,
    }


def run_rare_bench(quick: bool = False) -> dict[str, Any]:
    """The figures of the module docstring (``quick``: 20 seeds and a 4,000-run paper case,
    else 50 seeds and 8,000)."""
    seeds = 20 if quick else 50
    out: dict[str, Any] = {}
    for p, name in ((1e-5, "1e-5"), (1e-6, "1e-6")):
        for k, v in _analytic(p, seeds).items():
            out[f"rare_lateral_{name}_{k}"] = v
    out["rare_paper_noise"] = _paper(4000 if quick else 8000)
    for k, v in out["rare_paper_noise"].items():
        if isinstance(v, int | float):
            out[f"rare_paper_noise_{k}"] = v
    return out
