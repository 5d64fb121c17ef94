"""The robustness formulas of the three contract properties, in one place.

Each maps a :class:`~avo_verify.simulator.SimResult` to one signed robustness per episode
(shape ``(B,)``, m): positive means the property holds with that margin. They read the
simulator's **continuous-time** minima, so a pass between two samples is not missed.
``avo-verify run`` (:func:`avo_verify.runner.basic_properties`) and the property library
(:mod:`properties.properties`) both call these functions, which is why ``avo-verify replay``
reproduces a fuzzer's robustness bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .simulator import SimResult

__all__ = [
    "CONTRACT_ROBUSTNESS",
    "min_separation_robustness",
    "no_collision_robustness",
    "reach_goal_robustness",
]


def min_separation_robustness(result: SimResult) -> np.ndarray:
    """``min_t min_i |p_r - p_oi| - C_s`` (m)."""
    return result.metrics["min_separation"] - result.batch.safety_distance


def no_collision_robustness(result: SimResult) -> np.ndarray:
    """``min_i (min_t |p_r - p_oi| - (R_r + R_oi))`` (m); ``inf`` without obstacles."""
    batch = result.batch
    if batch.n_obstacles == 0:
        return np.full(batch.size, math.inf)
    per = result.metrics["per_obstacle_min_separation"]
    margins = per - (batch.rover_radius[:, None] + batch.obstacle_radii)
    return margins.min(axis=1)


def reach_goal_robustness(result: SimResult) -> np.ndarray:
    """``r_goal - min_t |p_r - p_goal|`` (m)."""
    return result.batch.goal_radius - result.metrics["goal_distance_min"]


CONTRACT_ROBUSTNESS: dict[str, Callable[[SimResult], np.ndarray]] = {
    "min_separation": min_separation_robustness,
    "no_collision": no_collision_robustness,
    "reach_goal": reach_goal_robustness,
}
"""Contract property name -> robustness formula."""
