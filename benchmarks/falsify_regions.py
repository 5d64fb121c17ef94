"""Where the falsification benchmark's mutants fail: box fractions and 1-D robustness profiles.

Prints, for each family, the fraction of ``--points`` uniform points of the box (seed 123)
at which each method breaks ``C_s`` (``min_separation`` robustness < 0) and its lowest
robustness; then the robustness of ``avo``, ``avo-blind``, ``avo-kmh`` and ``straight`` along
one parameter through a collision course of ``crossing-clear`` whose bearing lies in
``avo-blind``'s dead zone (angle 105 deg, speed ratio 0.4, crossing 20 m ahead, timing 0).
Perfect sensing, one process::

    python benchmarks/falsify_regions.py                  # 8,192 points (about 40 s here)
    python benchmarks/falsify_regions.py --points 1024
"""

from __future__ import annotations

import argparse

import numpy as np

from properties.falsify import Evaluator
from properties.families import get_family
from properties.strategies import PERFECT, Case

FAMILIES = ("crossing-clear", "crossing-rare", "crossing-sparse")
METHODS = ("straight", "avo", "avo-blind", "avo-kmh")
COURSE = (105.0, 0.4, 20.0, 0.0)
"""A collision course of ``crossing-clear`` at a constant bearing of -19.3 deg."""


def robustness(method: str, family: str, xs: np.ndarray) -> np.ndarray:
    """``min_separation`` robustness (m) of ``method`` at the parameter vectors ``xs``."""
    fam, ev = get_family(family), Evaluator(method, "min_separation")
    cases = [Case(fam.scenario(x), PERFECT, 0, (), family, tuple(x)) for x in xs]
    return np.concatenate([ev.robustness(cases[i : i + 256]) for i in range(0, len(cases), 256)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=8192)
    n = ap.parse_args().points
    for family in FAMILIES:
        fam = get_family(family)
        xs = fam.from_unit(np.random.default_rng(123).random((n, fam.dim)))
        for m in METHODS:
            rob = robustness(m, family, xs)
            print(
                f"{family:16s} {m:10s} fails at {int((rob < 0).sum()):4d} of {n} "
                f"({(rob < 0).mean():.3%}), lowest {rob.min():+.4f} m"
            )
    for dim, values in ((3, np.linspace(-60.0, 60.0, 25)), (0, np.linspace(30.0, 150.0, 25))):
        xs = np.tile(COURSE, (len(values), 1))
        xs[:, dim] = values
        profiles = {m: robustness(m, "crossing-clear", xs) for m in METHODS}
        print(f"\ncrossing-clear through {COURSE}, along {get_family('crossing-clear').names[dim]}")
        for i, v in enumerate(values):
            print(f"{v:8.1f} " + " ".join(f"{m}={profiles[m][i]:+.3f}" for m in METHODS))


if __name__ == "__main__":
    main()
