"""Names the searchers share, in a module light enough for the gate's spec parser to import.

:data:`STRATEGIES` are the search strategies of ``avo-verify fuzz``; :data:`DEFAULT_STRATEGY`
is the default of ``fuzz`` and of the gate's ``[fuzz]``, the one the falsification benchmark
(:mod:`properties.bench`) names as its headline: on its clean rows Hypothesis (targeted, with
the families' corner cases) needs the fewest simulations to a first counterexample
(``benchmarks/results/falsification-peers.json``).
"""

from __future__ import annotations

__all__ = ["DEFAULT_STRATEGY", "STRATEGIES"]

STRATEGIES: tuple[str, ...] = ("hypothesis", "random", "cem", "cmaes")
"""The search strategies of :func:`properties.fuzz.fuzz`."""

DEFAULT_STRATEGY = "hypothesis"
"""The default strategy of ``fuzz`` and of the gate's ``[fuzz]`` (the benchmark's headline)."""
