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
from dataclasses import replace
from typing import Any

import numpy as np

from ..campaign import PerturbConfig
from ..estimate.ams_spec import DEFAULT_SCORE, ams_estimate
from ..estimate.analytic import lateral_case
from ..estimate.ce_is import ce_is
from ..estimate.inputs import InputModel, basic_robustness
from ..estimate.result import Problem
from ..estimate.spec import EstimateSpec
from ..estimate.subset import subset
from ..registry import load_controller
from ..scenario import resolve_scenario
from ..sensing import NoiseConfig, NoisySensor
from ..simulator import Batch, simulate
from ..stats import clopper_pearson

__all__ = ["AMS_TARGETS", "PAPER_NOISE", "run_ams_bench", "run_rare_bench"]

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
    out["rare_ams"] = run_ams_bench(quick)
    return out


# --- adaptive multilevel splitting (ams) ------------------------------------------------------

AMS_TARGETS = {
    "headon_1e3": (0.1, 4000),
    "paper_noise": (0.1, 5000),
    "headon_1e6": (0.2, 20000),
}
"""``case: (relative error, episode-equivalents at most)`` of the ``ams`` targets."""
HEADON = {"headon_1e3": 0.2, "headon_1e6": 0.12, "coverage": 0.3}
"""Sensor position sigma (m) of the head-on cases: AVO, no perturbation, so a failure comes
from the per-step noise only."""


def _crude_reference(scenario: str, sigma: float, episodes: int, seed: int) -> dict[str, Any]:
    """Crude Monte Carlo with the campaign's seeded sensor (exact Clopper-Pearson 95 %)."""

    sc = resolve_scenario(scenario)
    t0 = time.perf_counter()
    k, done = 0, 0
    while done < episodes:
        n = min(5000, episodes - done)
        r = simulate(
            Batch.repeat(sc, n),
            load_controller("avo"),
            sensor=NoisySensor(NoiseConfig(position_sigma=sigma), seed=seed),
            seeds=np.arange(done, done + n),
        )
        k += int((r.metrics["min_separation"] < sc.safety.min_separation).sum())
        done += n
    lo, hi = clopper_pearson(k, episodes, 0.95)
    return {
        "episodes": episodes,
        "failures": k,
        "probability": k / episodes,
        "ci_low": float(lo),
        "ci_high": float(hi),
        "seed": seed,
        "wall_s": time.perf_counter() - t0,
    }


def _ams_spec(scenario: str, sigma: float, seed: int, budget: int, target: float, score: str):

    return EstimateSpec(
        source="<bench rare>",
        method="avo",
        scenario=resolve_scenario(scenario),
        scenario_ref=scenario,
        property="min_separation",
        robustness=basic_robustness("min_separation"),
        needs_trajectory=False,
        seed=seed,
        budget=budget,
        target_relative_error=target,
        noise=NoiseConfig(position_sigma=sigma),
        algorithm="ams",
        ams_score=score,
    )


def _ams_case(
    name: str, scenario: str, sigma: float, score: str, reference: dict[str, Any] | None
) -> dict[str, Any]:

    target, budget = AMS_TARGETS[name]
    t0 = time.perf_counter()
    r = ams_estimate(_ams_spec(scenario, sigma, 5, budget, target, score))
    met = r.relative_error <= target and r.simulations <= budget
    out: dict[str, Any] = {
        "scenario": scenario,
        "method": "avo",
        "position_sigma": sigma,
        "score": score,
        "probability": r.probability,
        "ci_low": r.ci_low,
        "ci_high": r.ci_high,
        "relative_error": r.relative_error,
        "simulations": r.simulations,
        "simulated_steps": r.extra["simulated_steps"],
        "runs": r.extra["runs"],
        "extinct_runs": r.extra["extinct_runs"],
        "levels_mean": r.extra["levels_mean"],
        "crude_equivalent_simulations": r.crude_equivalent_simulations,
        "variance_reduction": r.variance_reduction,
        "target_relative_error": target,
        "target_simulations": budget,
        "target_met": bool(met),
        # the relative error reached against the target; the cost it would take at this
        # error's rate (relative variance times simulations is about constant)
        "relative_error_over_target": r.relative_error / target,
        "simulations_for_target_at_this_rate": r.simulations * (r.relative_error / target) ** 2,
        "why": (
            "met"
            if met
            else f"{r.extra['extinct_runs']} of {r.extra['runs']} runs died out (every replica "
            f"tied at a level: estimate 0); relative error {r.relative_error:.3g} against "
            f"{target:g} in {r.simulations} episode-equivalents"
        ),
        "wall_s": time.perf_counter() - t0,
    }
    if reference is not None:
        out["crude_reference"] = reference
        se = math.hypot(
            r.probability * r.relative_error if math.isfinite(r.relative_error) else math.inf,
            math.sqrt(
                reference["probability"] * (1 - reference["probability"]) / reference["episodes"]
            ),
        )
        out["agreement_z"] = (r.probability - reference["probability"]) / se if se > 0 else math.nan
        out["crude_in_interval"] = bool(r.ci_low <= reference["probability"] <= r.ci_high)
    return out


def _ams_coverage(seeds: int, reference: dict[str, Any]) -> dict[str, Any]:
    """Coverage of the stated 95 % interval at the crude reference's estimate, over ``seeds``
    estimates of one round-limited budget each (50 replicas, k = 5)."""

    p = reference["probability"]
    hit, informative, hit_informative, rel, sims = 0, 0, 0, [], []
    t0 = time.perf_counter()
    for s in range(seeds):
        spec = replace(
            _ams_spec("head-on", HEADON["coverage"], 1000 + s, 400, 0.1, DEFAULT_SCORE),
            ams_replicas=50,
            ams_kill=5,
        )
        r = ams_estimate(spec)
        hit += r.ci_low <= p <= r.ci_high
        informative += r.ci_high < 1.0
        hit_informative += r.ci_high < 1.0 and r.ci_low <= p <= r.ci_high
        rel.append(r.relative_error)
        sims.append(r.simulations)

    lo, hi = clopper_pearson(hit, seeds, 0.95)
    return {
        "scenario": "head-on",
        "position_sigma": HEADON["coverage"],
        "seeds": seeds,
        "covered": hit,
        "coverage_95": hit / seeds,
        # an estimate whose runs all died out states [0, 1]: it covers without informing
        "informative_intervals": informative,
        "covered_informative": hit_informative,
        "score": DEFAULT_SCORE,
        "coverage_ci_low": float(lo),
        "coverage_ci_high": float(hi),
        "stated_relative_error_median": float(np.median(rel)),
        "simulations_mean": float(np.mean(sims)),
        "reference": reference,
        "note": "coverage of the crude estimate (not the exact probability: the crude "
        "reference has its own error, in `reference`)",
        "wall_s": time.perf_counter() - t0,
    }


def run_ams_bench(quick: bool = False) -> dict[str, Any]:
    """AMS on noise-driven failures: the targets of :data:`AMS_TARGETS`, met or missed, the
    two scores side by side at 1e-3, agreement with crude runs, and the coverage of the
    interval at a higher probability of the same family (head-on, AVO, noisy sensor)."""
    crude_n = 20_000 if quick else 100_000
    out: dict[str, Any] = {"quick": quick}
    ref_1e3 = _crude_reference("head-on", HEADON["headon_1e3"], crude_n, 71)
    for score in ("separation", "predicted"):
        out[f"headon_1e3_{score}"] = _ams_case(
            "headon_1e3", "head-on", HEADON["headon_1e3"], score, ref_1e3
        )
    ref_paper = _crude_reference("paper", PAPER_NOISE.position_sigma, crude_n // 5, 72)
    out["paper_noise"] = _ams_case(
        "paper_noise", "paper", PAPER_NOISE.position_sigma, DEFAULT_SCORE, ref_paper
    )
    out["headon_1e6"] = _ams_case(
        "headon_1e6", "head-on", HEADON["headon_1e6"], DEFAULT_SCORE, None
    )
    ref_cov = _crude_reference("head-on", HEADON["coverage"], crude_n // 5, 73)
    out["coverage"] = _ams_coverage(30 if quick else 100, ref_cov)
    return out
