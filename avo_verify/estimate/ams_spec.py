"""``algorithm = "ams"`` of the estimate spec: independent AMS runs to a target error.

:func:`ams_estimate` runs independent AMS runs (:func:`~avo_verify.estimate.ams.ams_run` on
an :class:`~avo_verify.estimate.ams_episodes.EpisodeSystem`) until the relative error of
their mean reaches the target or the next run would pass the budget of episode-equivalents
at the mean cost of those done (:func:`~avo_verify.estimate.ams.ams_rounds`; the first run
always runs, so a budget below one run's cost is passed by that run). ``simulations``
counts episode-equivalents: the rover steps simulated in all (replays included),
``simulated_steps``, over the mean steps of the replicas run from the start (episodes of
the spec from ``t = 0``).

Spec keys (optional, in ``[estimate]``): ``ams_replicas`` (``N``, default 100),
``ams_kill`` (``k``, default 10), ``ams_score`` (``predicted`` or ``separation``, default
:data:`DEFAULT_SCORE`).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

from ..campaign import PerturbConfig
from ..scenario import Scenario
from ..sensing import NoiseConfig
from .ams import AmsRounds, ams_rounds, ams_run, run_summary
from .ams_episodes import AMS_PROPERTIES, EpisodeSystem, fused_applies
from .result import EstimateResult, FailureSet

__all__ = ["DEFAULT_SCORE", "ams_applies", "ams_estimate", "ams_task", "iterations"]
DEFAULT_SCORE = "predicted"
"""The score when the spec names none: on head-on at about 1.8e-2, 8 runs of 100 replicas
died out 0 times with it against 2 with ``separation``, at a lower spread; ``avo-verify bench
rare`` measures both at 1e-3."""


def ams_applies(method: str, property: str, noise: NoiseConfig) -> str:
    """Why ``ams`` cannot run this estimate, or ``""`` when it can."""
    if noise.is_perfect:
        return "ams splits on per-step sensor noise: give a [noise] table"
    if property not in AMS_PROPERTIES:
        return f"ams estimates {', '.join(AMS_PROPERTIES)}, not {property!r}"
    if not fused_applies(method):
        return f"ams copies episodes of the fused controllers (avo, vo, straight), not {method!r}"
    return ""


def ams_task(
    scenario: Scenario,
    method: str,
    noise: NoiseConfig,
    perturb: PerturbConfig,
    property: str,
    score: str,
    n: int,
    k: int,
    seed: int,
    run: int,
) -> dict[str, Any]:
    """One independent AMS run on the episodes (an executor task): its
    :func:`~avo_verify.estimate.ams.run_summary`."""
    system = EpisodeSystem(scenario, method, noise, perturb, property, score)
    return run_summary(system, ams_run(system, n, k, seed, run), run)


def ams_estimate(spec: Any, executor: Any = None) -> EstimateResult:
    """The AMS estimate of an :class:`~avo_verify.estimate.spec.EstimateSpec` (module
    docstring); the numbers do not depend on ``executor`` or its workers (a test)."""
    n, k, score = spec.ams_replicas, spec.ams_kill, spec.ams_score
    head = (spec.scenario, spec.method, spec.noise, spec.perturb, spec.property, score, n, k)
    task = partial(ams_task, *head, spec.seed)
    mapper: Callable[[Any, list[int]], list[Any]] | None = None
    if executor is not None and executor.kind != "serial" and executor.parallelism > 1:

        def mapper(fn: Any, idx: list[int]) -> list[Any]:
            return executor.map(ams_task, [(*head, spec.seed, i) for i in idx])

    r = ams_rounds(task, spec.budget, spec.target_relative_error, spec.confidence, mapper)
    return EstimateResult(
        algorithm="ams",
        probability=r.probability,
        relative_error=r.relative_error,
        ci_low=r.ci_low,
        ci_high=r.ci_high,
        confidence=spec.confidence,
        simulations=round(r.simulations),
        steps=iterations(r),
        failures=FailureSet(0),
        interval=(
            f"log-normal at the standard error of the mean of {len(r.runs)} independent AMS "
            f"runs, Student-t quantile ({len(r.runs) - 1} degrees of freedom)"
        ),
        extra={
            "simulated_steps": r.simulated_steps,
            "mean_episode_steps": r.mean_episode_steps,
            "runs": len(r.runs),
            "replicas": n,
            "kill": k,
            "score": score,
            "levels_mean": sum(x["levels"] for x in r.runs) / len(r.runs),
            "extinct_runs": sum(x["extinct"] for x in r.runs),
            "estimator": "unbiased AMS (Brehier et al. 2016): prod(1 - K_q / N) * failures / N",
        },
    )


def iterations(r: AmsRounds) -> list[dict[str, Any]]:
    """``estimate.json``'s ``iterations`` of AMS: per run, its estimate (``run_estimate``),
    the running mean (``probability``) and the cumulative episode-equivalents (``samples``)."""
    done, total, out = 0, 0.0, []
    for i, x in enumerate(r.runs):
        done += x["simulated_steps"]
        total += x["probability"]
        rest = {key: v for key, v in x.items() if key != "probability"}
        out.append(
            {
                **rest,
                "run_estimate": x["probability"],
                "probability": total / (i + 1),
                "samples": done / r.mean_episode_steps,
            }
        )
    return out
