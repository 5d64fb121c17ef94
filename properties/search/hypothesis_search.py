"""The ``hypothesis`` strategy of ``fuzz`` as a search with the batched searches' accounting
(:func:`hypothesis_search`; :mod:`properties.fuzz` and the benchmark call it)."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import HealthCheck, Phase, Verbosity, given, settings, target
from hypothesis import seed as hseed

from avo_verify.sensing import NoiseConfig
from properties.falsify import Evaluator, SearchResult
from properties.families import Family, get_family
from properties.strategies import PERFECT, Case, family_cases

__all__ = ["hypothesis_search"]


class _Violation(AssertionError):
    pass


def hypothesis_search(
    family: Family | str,
    evaluator: Evaluator,
    budget: int,
    seed: int,
    noise: NoiseConfig = PERFECT,
    stop_on_first: bool = False,
) -> tuple[SearchResult, Case | None]:
    """The ``hypothesis`` strategy as a search: Hypothesis generates cases of the family
    (:func:`properties.strategies.family_cases`) guided by ``target(-robustness)``.

    Every distinct case is simulated once (a repeated example is looked up, not simulated),
    one episode per simulation, and the search never spends more than ``budget``: once it is
    spent, further examples pass unsimulated.
    :attr:`SearchResult.first_at` counts the simulations up to and including the first
    failing case, as the batched searches do; shrinking is not counted there.

    Parameters
    ----------
    family : Family or str
    evaluator : Evaluator
        Method and property (its simulation counter is read and advanced).
    budget : int
        Most simulations of the generation and targeting phases (and shrinking).
    seed : int
        ``hypothesis.seed``; no example database, so a seed fixes the run.
    noise : NoiseConfig
        Sensor model of the cases.
    stop_on_first : bool
        Stop at the first failure (no shrinking by Hypothesis).

    Returns
    -------
    result : SearchResult
        Strategy ``"hypothesis"``; ``failures`` lists every failing case seen (generation,
        targeting and Hypothesis's own shrinking).
    shrunk : Case or None
        Hypothesis's shrunk failing case (the first failure when ``stop_on_first``).
    """
    fam = get_family(family)
    memo: dict[tuple, float] = {}
    res = SearchResult("hypothesis")
    state: dict[str, Any] = {"last": None}
    start = evaluator.simulations

    def rob_of(case: Case) -> float:
        key = (case.scenario, case.noise, case.noise_seed)
        if key not in memo:
            if evaluator.simulations - start >= budget:
                return math.inf  # spent: a pass, not simulated (Hypothesis runs out soon)
            rob = float(evaluator.robustness([case])[0])
            memo[key] = rob
            res.simulations = evaluator.simulations - start
            res.history.append(rob)
            if rob < res.best_robustness:
                res.best, res.best_robustness = case, rob
            if rob < 0.0:
                if res.first_at is None:
                    res.first_at = res.sims_to_first = res.simulations
                res.failures.append((case, rob))
        return memo[key]

    phases: tuple[Phase, ...] = (Phase.generate, Phase.target)
    if not stop_on_first:
        phases = (*phases, Phase.shrink)

    @settings(
        max_examples=int(budget),
        database=None,
        deadline=None,
        derandomize=False,
        phases=phases,
        report_multiple_bugs=False,
        suppress_health_check=list(HealthCheck),
        verbosity=Verbosity.quiet,
        print_blob=False,
    )
    @hseed(int(seed))
    @given(family_cases(fam, noise=noise))
    def probe(case: Case) -> None:
        rob = rob_of(case)
        target(-min(rob, 1e9), label="-robustness")
        if rob < 0.0:
            state["last"] = case
            raise _Violation(f"robustness {rob!r}")

    try:
        probe()
    except _Violation:
        pass
    res.simulations = evaluator.simulations - start
    return res, state["last"]
