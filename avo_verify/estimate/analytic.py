"""Validation cases whose failure probability is known in closed form.

Lateral offset: the ``straight`` rover drives from (0, 0) along +x to the goal (40, 0) m at
1 m/s (dt 1 s, 40 steps); one static obstacle sits at (20, ``y0``) m and the perturbation
moves it by ``sigma`` per axis. The rover stays on ``y = 0`` exactly (the LOS heading is 0),
so the (continuous) minimum separation is the obstacle's lateral offset ``|y0 + sigma n_y|``
as long as its x stays on the path (within 20 m of 20 m: ``|n_x| < 19.5 / sigma``, a
probability below ``1e-9`` for the sigmas used), and ``min_separation < C_s`` fails with

    ``p = Phi((C_s - y0) / sigma) - Phi((-C_s - y0) / sigma)``.

:func:`lateral_case` picks ``sigma`` for a target ``p`` (``C_s = 5`` m, ``y0 = 20`` m).
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy.optimize import brentq
from scipy.stats import norm

from ..campaign import PerturbConfig
from ..scenario import Scenario, parse_scenario

__all__ = ["LateralCase", "lateral_case", "lateral_probability", "lateral_scenario"]

SAFETY = 5.0
"""C_s of the lateral case (m)."""
OFFSET = 20.0
"""Nominal lateral offset ``y0`` of the obstacle (m)."""


def lateral_scenario(offset: float = OFFSET, safety: float = SAFETY) -> Scenario:
    """The lateral-offset scenario of the module docstring."""
    return parse_scenario(
        {
            "name": "lateral-offset",
            "description": "analytic case: straight rover past a static obstacle whose lateral "
            "position is uncertain (min separation = lateral offset)",
            "rover": {
                "position": [0.0, 0.0],
                "heading_deg": 0.0,
                "speed": 1.0,
                "c": 0.5,
                "radius": 0.5,
            },
            "goal": {"position": [40.0, 0.0], "radius": 0.5},
            "safety": {"min_separation": float(safety)},
            "sim": {"dt": 1.0, "t_max": 40.0},
            "obstacles": [
                {"position": [20.0, float(offset)], "heading_deg": 0.0, "speed": 0.0, "radius": 0.5}
            ],
        },
        "<lateral-offset>",
    )


def lateral_probability(sigma: float, offset: float = OFFSET, safety: float = SAFETY) -> float:
    """Closed-form failure probability of the lateral case (module docstring)."""
    return float(norm.cdf((safety - offset) / sigma) - norm.cdf((-safety - offset) / sigma))


@dataclass(frozen=True)
class LateralCase:
    """A lateral case: its scenario, perturbation and exact failure probability."""

    scenario: Scenario
    perturb: PerturbConfig
    probability: float
    sigma: float


def lateral_case(probability: float) -> LateralCase:
    """The lateral case whose exact failure probability is ``probability`` (1e-12 to 0.4)."""
    sigma = brentq(lambda s: lateral_probability(s) - probability, 0.5, 200.0, xtol=1e-13)
    return LateralCase(
        lateral_scenario(),
        PerturbConfig(obstacle_position_sigma=sigma),
        lateral_probability(sigma),
        sigma,
    )
