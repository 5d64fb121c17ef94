"""Names the searchers share, in a module light enough for the gate's spec parser to import.

:data:`STRATEGIES` are the search strategies of ``avo-verify fuzz``; :data:`DEFAULT_STRATEGY`
is the default of ``fuzz`` and of the gate's ``[fuzz]``, the one the falsification benchmark
(:mod:`avo_verify.bench.falsification`) names as its headline: the cross-entropy method,
the search with the lowest pooled median of simulations to a first counterexample on the
benchmark's clean rows
(``headline_by_search`` of ``benchmarks/results/falsification-peers.json``). Hypothesis needed
fewer simulations on the unshifted rows, but by breaking the unweakened controller itself
there (its simple values, 0 and the bounds, are an exact collision course at a box corner),
so none of those rows is clean under its own base check, and on the shifted boxes it was
slower than CEM on every row.
"""

from __future__ import annotations

__all__ = ["DEFAULT_STRATEGY", "STRATEGIES"]

STRATEGIES: tuple[str, ...] = ("hypothesis", "random", "cem", "cmaes")
"""The search strategies of :func:`properties.fuzz.fuzz`."""

DEFAULT_STRATEGY = "cem"
"""The default strategy of ``fuzz`` and of the gate's ``[fuzz]`` (the benchmark's headline)."""
