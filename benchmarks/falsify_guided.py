"""Experiment: CMA-ES guided by the scenario's straight-course closest approach.

The benchmark's CMA-ES minimises the controller's ``min_separation`` robustness. Here it
minimises ``rob + w * dcpa`` wherever ``rob >= 0`` (``rob`` unchanged where it is negative, so
a counterexample is one exactly when it is one for the benchmark): ``dcpa`` is the closest
approach (m, centre distance) of the obstacles' constant-velocity courses to the rover's
straight course to the goal, computed from the scenario without simulating
(:func:`avo_verify.geometry.cpa`). It slopes down to exact collision courses, where
``avo-blind``'s dead zone bites. Same budget (1500), seeds ``0..9`` (controls of the base
``avo``: ``1000..1009``), stop at the first counterexample, one process::

    python benchmarks/falsify_guided.py            # about 4.5 min here
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from avo_verify.geometry import cpa
from properties.falsify import Evaluator, run_search
from properties.strategies import Case

BUDGET = 1500
FAMILIES = ("crossing-clear", "crossing-rare", "crossing-sparse")
METHODS = ("avo-blind", "avo-kmh", "avo-delay", "avo-delay1", "avo")


def straight_dcpa(case: Case) -> float:
    """Smallest closest approach (m) of the obstacles' courses to the rover's straight one."""
    sc = case.scenario
    p, g = np.array(sc.rover.position), np.array(sc.goal.position)
    v_rover = sc.rover.speed * (g - p) / np.linalg.norm(g - p)
    best = math.inf
    for o in sc.obstacles:
        h = math.radians(o.heading_deg)
        v = o.speed * np.array([math.cos(h), math.sin(h)])
        best = min(best, float(cpa(np.array(o.position) - p, v - v_rover)[1]))
    return best


class Guided:
    """An evaluator whose non-negative robustness is raised by ``w * straight_dcpa``."""

    def __init__(self, method: str, w: float = 1.0) -> None:
        self.ev, self.w = Evaluator(method, "min_separation"), w

    @property
    def simulations(self) -> int:
        return self.ev.simulations

    def robustness(self, cases: Sequence[Case]) -> np.ndarray:
        rob = self.ev.robustness(cases)
        d = np.array([straight_dcpa(c) for c in cases])
        return np.where(rob < 0, rob, rob + self.w * d)


def main() -> None:
    jobs = [(m, f, range(10)) for f in FAMILIES for m in METHODS]
    jobs += [("avo", f, range(1000, 1010)) for f in FAMILIES[1:]]
    for method, family, seeds in jobs:
        sims = []
        for s in seeds:
            r = run_search("cmaes", family, Guided(method), BUDGET, s, stop_on_first=True)
            sims.append(r.first_at if r.found else BUDGET)
        found = sum(x < BUDGET for x in sims)
        print(
            f"{method:10s} {family:16s} seeds {seeds.start}-{seeds.stop - 1}: found {found}/10, "
            f"median {'>= ' if found < 10 else ''}{np.median(sims):g}  {sims}",
            flush=True,
        )


if __name__ == "__main__":
    main()
