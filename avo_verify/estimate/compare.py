"""Estimates beside a campaign's crude rates (``compare --estimate``, studies).

A campaign's violation rate of a method with few violations has a wide Clopper-Pearson
interval (zero violations in ``n`` episodes only bound it by about ``3 / n``). For every
method with fewer than :data:`MIN_FAILURES` violations, :func:`estimate_rare_rates` runs a
rare-event estimate of the *same* probability (``min_separation`` robustness < 0 on the
campaign's scenario, noise and perturbation; ``auto`` algorithm; the campaign's seed) and
returns it labelled as an estimate, with its interval, next to the crude count. It never
replaces the crude rate: the report shows both.

For a study, per grid point (``avo_verify.study.run.summarize_point``, whose ``point.spec``
is the point's campaign spec)::

    violations = {m: summary["methods"][m]["violations"] for m in spec.methods}
    summary["estimates"] = estimate_rare_rates(
        point.spec.scenario, point.spec.noise, point.spec.perturb, violations,
        seed=point.spec.seed, budget=BUDGET, confidence=spec.confidence, executor=executor,
    )
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..campaign import PerturbConfig
from ..jsonio import json_ready
from ..scenario import Scenario
from ..sensing import NoiseConfig
from .inputs import basic_robustness
from .run import estimate
from .spec import EstimateSpec

__all__ = ["ESTIMATES_JSON", "MIN_FAILURES", "estimate_rare_rates", "write_estimates"]

MIN_FAILURES = 10
"""Methods with fewer crude violations get an estimate (below 10 failures the crude rate's
relative error exceeds about 30 %)."""
ESTIMATES_JSON = "estimates.json"


def estimate_rare_rates(
    scenario: Scenario,
    noise: NoiseConfig,
    perturb: PerturbConfig,
    violations: Mapping[str, int],
    *,
    seed: int,
    budget: int,
    confidence: float = 0.95,
    target_relative_error: float = 0.1,
    min_failures: int = MIN_FAILURES,
    source: str = "<campaign>",
    executor: Any = None,
) -> dict[str, dict[str, Any]]:
    """Estimated violation probability of every method with fewer than ``min_failures``.

    Parameters
    ----------
    scenario, noise, perturb
        The campaign's (or study grid point's) episode distribution.
    violations : mapping
        Crude violation counts per method (the methods, in order).
    seed : int
        Seed of the estimates (the campaign's).
    budget : int
        Simulations per method at most.
    confidence, target_relative_error : float
    min_failures : int
    source : str
        Named in the estimate's provenance.
    executor : avo_verify.campaign.Executor, optional
        Where the simulations run (a study's one pool); the numbers do not depend on it.

    Returns
    -------
    dict
        ``{method: {"label": "estimate", "probability", "ci_low", "ci_high",
        "relative_error", "simulations", "algorithm", "crude_violations"}}``; methods with
        enough crude failures are absent. Nothing random at all (no noise, no perturbation)
        gives ``{}``: every episode is the same.
    """
    if noise.is_perfect and perturb.is_zero:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for method, k in violations.items():
        if k >= min_failures:
            continue
        spec = EstimateSpec(
            source=source,
            method=method,
            scenario=scenario,
            scenario_ref=scenario.name or scenario.source,
            property="min_separation",
            robustness=basic_robustness("min_separation"),
            needs_trajectory=False,
            seed=int(seed),
            budget=int(budget),
            confidence=confidence,
            target_relative_error=target_relative_error,
            noise=noise,
            perturb=perturb,
        )
        o = estimate(spec, executor=executor)
        r = o.result
        out[method] = {
            "label": "estimate",
            "probability": r.probability,
            "ci_low": r.ci_low,
            "ci_high": r.ci_high,
            "confidence": confidence,
            "relative_error": r.relative_error,
            "simulations": o.simulations,
            "algorithm": r.algorithm,
            "interval": r.interval,
            "crude_violations": int(k),
        }
    return out


def write_estimates(estimates: Mapping[str, Any], directory: str | Path) -> Path:
    """Write ``DIR/estimates.json`` (non-finite numbers as null); returns its path."""
    path = Path(directory) / ESTIMATES_JSON
    path.write_text(json.dumps(json_ready(dict(estimates)), indent=2) + "\n", encoding="utf-8")
    return path
