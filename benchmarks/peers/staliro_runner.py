"""PSY-TaLiRo as a falsification peer: run its optimizers on one benchmark row.

Runs inside the PSY-TaLiRo virtual environment (``benchmarks/peers/make_venvs.sh`` creates it:
PSY-TaLiRo 3.2.0 needs ``attrs>=24.1``, VerifAI pins ``attrs<23``), with the project on
``PYTHONPATH``. :mod:`avo_verify.bench.falsification` calls it; by hand::

    PYTHONPATH=$PWD ~/.cache/avo-verify/peers/staliro/bin/python \\
        benchmarks/peers/staliro_runner.py '{"method": "avo-delay", "family": "crossing-rare",
        "property": "min_separation", "optimizer": "DualAnnealing", "seeds": [1, 2],
        "budget": 1500}'

prints one JSON list, an entry per seed: ``found``, ``sims`` (cost-function calls up to and
including the first negative cost, or the budget), ``simulations`` (calls made),
``best_robustness``, ``wall_s`` and ``first_params`` (the first counterexample's parameters, in
the family's units, or null).

Protocol. PSY-TaLiRo's public API only: a ``@staliro.costfunc`` cost that reads
``inputs.static[name]`` for every family parameter (the family's box in its own units, as
``TestOptions.static_inputs``) and returns the project's robustness
(:class:`properties.falsify.Evaluator`, one episode per call, the same evaluation as the
toolkit's searches); ``staliro.staliro(cost, optimizer, TestOptions(runs=1, iterations=budget,
seed=seed, static_inputs=...))`` with ``UniformRandom(min_cost=0.0)`` or
``DualAnnealing(min_cost=0.0)``, which stop at the first negative cost. Every call of the cost
function is one simulation; calls past the budget (SciPy's annealing may overshoot ``maxfun``
by a few) are not simulated and do not count. Robustness ``+inf`` is returned as 1e6 m
(annealing needs finite costs).
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

OPTIMIZERS = ("UniformRandom", "DualAnnealing")
"""PSY-TaLiRo optimizers this runner drives."""


def _one(task: dict[str, Any], seed: int, evaluator: Any) -> dict[str, Any]:
    """One seeded run of the task's optimizer (module docstring)."""
    import numpy as np
    import staliro
    from staliro.optimizers import DualAnnealing, UniformRandom

    from properties.families import get_family
    from properties.strategies import PERFECT, Case, corner_tags

    fam = get_family(task["family"])
    budget = int(task["budget"])
    state: dict[str, Any] = {"calls": 0, "first": None, "best": float("inf"), "x": None}

    @staliro.costfunc
    def cost(inputs: Any) -> float:
        if state["calls"] >= budget:
            return 1e6  # past the budget: not simulated, not counted
        x = np.array([inputs.static[p.name] for p in fam.params], dtype=float)
        x = np.clip(x, fam.lows, fam.highs)  # the optimizers stay in the box; round-off
        sc = fam.scenario(x)
        case = Case(sc, PERFECT, 0, corner_tags(sc, PERFECT), fam.name, tuple(x))
        rob = float(evaluator.robustness([case])[0])
        state["calls"] += 1
        state["best"] = min(state["best"], rob)
        if rob < 0.0 and state["first"] is None:
            state["first"], state["x"] = state["calls"], [float(v) for v in x]
        return rob if np.isfinite(rob) else 1e6

    optimizer = {
        "UniformRandom": UniformRandom(min_cost=0.0),
        "DualAnnealing": DualAnnealing(min_cost=0.0),
    }[task["optimizer"]]
    options = staliro.TestOptions(
        runs=1,
        iterations=budget,
        seed=int(seed),
        static_inputs={p.name: (p.low, p.high) for p in fam.params},
    )
    t0 = time.perf_counter()
    staliro.staliro(cost, optimizer, options)
    found = state["first"] is not None
    return {
        "found": found,
        "sims": state["first"] if found else budget,
        "simulations": state["calls"],
        "best_robustness": state["best"],
        "wall_s": time.perf_counter() - t0,
        "first_params": state["x"],
    }


def run(task: dict[str, Any]) -> list[dict[str, Any]]:
    """Every seed of one task (module docstring); seeds must be > 0 (PSY-TaLiRo's rule)."""
    from properties.falsify import Evaluator

    evaluator = Evaluator(task["method"], task["property"])
    return [_one(task, int(seed), evaluator) for seed in task["seeds"]]


if __name__ == "__main__":
    print(json.dumps(run(json.loads(sys.argv[1]))))
