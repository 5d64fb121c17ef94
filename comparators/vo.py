"""Classic velocity obstacles (Fiorini & Shiller 1998) for a constant-speed rover, batched.

``vo``: the truncated collision cones of *all* visible obstacles, each obstacle's disc
inflated to the safety distance ``C_s`` (centre to centre, as the metrics measure it). The
rover's speed is fixed, so its reachable velocities are ``v (cos h, sin h)`` for a grid of
``n_headings`` headings ``h``. A heading is admissible when its time to collision with every
inflated disc exceeds the horizon ``time_horizon``. The controller commands the admissible
heading nearest the LOS (offsets tried in the order 0, +d, -d, +2d, ...: ties go left); if
none is admissible, the heading with the latest time to collision.

``vo-single``: the cone of the most dangerous obstacle only (the earliest collision along the
LOS heading), so the rover takes the nearer edge ``psi_d +/- beta`` of that one cone (paper
eq. 3); the paper's motivation for AVO is that this ignores the other obstacles.

``vo-ua``: every cone inflated by the chance-constraint tightening of its obstacle's track,
``C_s + Phi^-1(1 - delta) sqrt(n^T Sigma n)`` (:func:`avo_verify.risk.chance_margin`): the
Gaussian reading of the probabilistic velocity obstacle (Fulgenzi, Spalanzani, Laugier, ICRA
2007), with ``delta = risk_level`` per obstacle and step. With zero covariance the radius is
``C_s + 0`` and ``vo-ua`` is ``vo`` bit for bit.

Inside an inflated disc, a heading is admissible when it increases the distance (the time to
collision is 0 for closing headings and infinite for opening ones).

The command is the chosen heading itself, unwrapped to the branch nearest the current heading
(no ``psi_d' / c`` feed-forward: the chosen heading is piecewise constant on the grid).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.fused import KIND_VO, FusedLaw, register_fused_law
from avo_verify.geometry import unwrap_near
from avo_verify.risk import chance_margin, quantile
from avo_verify.velocity_obstacle import heading_offsets, vo_batch

__all__ = ["VelocityObstacle", "single_cone", "time_to_collision", "uncertainty_aware"]


def time_to_collision(D: np.ndarray, u: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Time until ``|D - u t|`` first drops below ``radius``.

    Parameters
    ----------
    D : ndarray, shape (..., 2)
        Obstacle position relative to the rover (m).
    u : ndarray, shape (..., 2)
        Rover velocity relative to the obstacle, ``v_r - v_o`` (m/s).
    radius : ndarray, shape (...)
        Inflated radius (m).

    Returns
    -------
    ndarray, shape (...)
        Time to collision (s): ``inf`` if never, 0 if already inside and closing.
    """
    a = u[..., 0] ** 2 + u[..., 1] ** 2
    du = D[..., 0] * u[..., 0] + D[..., 1] * u[..., 1]
    c0 = D[..., 0] ** 2 + D[..., 1] ** 2 - radius**2
    disc = du * du - a * c0
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (du - np.sqrt(np.maximum(disc, 0.0))) / a
    hit = (a > 0.0) & (disc >= 0.0) & (du > 0.0)
    ttc = np.where(hit, np.maximum(t1, 0.0), np.inf)
    return np.where(c0 <= 0.0, np.where(du > 0.0, 0.0, np.inf), ttc)


class VelocityObstacle:
    """Truncated velocity obstacles over a heading grid.

    Parameters
    ----------
    time_horizon : float
        Truncation of the cones (s): collisions later than this are ignored. Default 240 s,
        the paper's upper TCPA bound (4 min).
    n_headings : int
        Heading grid size (default 180: 2 degree resolution).
    single : bool
        Avoid only the most dangerous obstacle's cone (``vo-single``).
    name : str
        Name for reports.
    risk_level : float, optional
        ``delta`` of the chance-constraint inflation of each cone (``vo-ua``); None: none.
    """

    def __init__(
        self,
        time_horizon: float = 240.0,
        n_headings: int = 180,
        single: bool = False,
        name: str | None = None,
        risk_level: float | None = None,
    ) -> None:
        if time_horizon <= 0 or n_headings < 2:
            raise ValueError("time_horizon must be > 0 s and n_headings >= 2")
        self.time_horizon = float(time_horizon)
        self.n_headings = int(n_headings)
        self.single = single
        self.name = name or ("vo-single" if single else "vo")
        self._offsets = heading_offsets(self.n_headings)
        self.risk_level = risk_level
        self._kappa = None if risk_level is None else quantile(risk_level)

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        """Stateless: nothing to reset."""

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "method": self.name,
            "time_horizon_s": self.time_horizon,
            "n_headings": self.n_headings,
            "single_cone": self.single,
            "inflated_radius": "safety distance C_s",
        }
        if self.risk_level is not None:
            d["risk_level"] = self.risk_level
            d["inflated_radius"] = "C_s + Phi^-1(1 - risk_level) sqrt(n^T Sigma_pos n)"
        cones = "the first-colliding obstacle's cone" if self.single else "every obstacle's cone"
        d["sensing"] = "nominal" if self.risk_level is None else "uncertainty-aware"
        d["description"] = (
            f"velocity obstacle: the heading nearest the LOS among {self.n_headings} that leaves "
            f"{cones} truncated at {self.time_horizon:g} s, each cone of radius "
            + (
                "C_s (the estimates taken as exact)"
                if self.risk_level is None
                else f"C_s plus the track's chance-constraint margin at risk level "
                f"{self.risk_level:g}"
            )
        )
        return d

    def margin(self, obs: Observation) -> np.ndarray:
        """The cones' inflation beyond ``C_s`` (m), shape (B, M): the chance-constraint
        margin for ``vo-ua``, 0 for ``vo``."""
        if self._kappa is None:
            return np.zeros(obs.visible.shape)
        return chance_margin(obs.rover, obs.obstacles, obs.covariances, obs.visible, self._kappa)

    def act(self, obs: Observation) -> ControlOutput:
        B = obs.n_episodes
        out = (np.empty(B), np.empty(B, dtype=np.int64), np.empty(B, dtype=np.bool_))
        vo_batch(
            np.ascontiguousarray(obs.rover, dtype=float),
            np.ascontiguousarray(obs.speed, dtype=float),
            np.ascontiguousarray(obs.goal, dtype=float),
            np.ascontiguousarray(obs.obstacles, dtype=float),
            np.ascontiguousarray(obs.visible, dtype=np.bool_),
            np.ascontiguousarray(obs.safety_distance, dtype=float),
            np.ascontiguousarray(self.margin(obs), dtype=float),
            self._offsets,
            self.time_horizon,
            self.single,
            out,
        )
        heading, choice, admissible = out
        tau = unwrap_near(heading, obs.rover[:, 2])
        mode = np.where(choice == 0, MODE_TARGET, MODE_AVOID).astype(np.int8)
        return ControlOutput(tau=tau, mode=mode, info={"no_admissible": ~admissible})


def single_cone() -> VelocityObstacle:
    """``vo-single``: the most dangerous obstacle's cone only (paper eq. 3)."""
    return VelocityObstacle(single=True)


def uncertainty_aware(risk_level: float = 0.01) -> VelocityObstacle:
    """``vo-ua``: every cone inflated by its track's chance-constraint margin at ``risk_level``."""
    return VelocityObstacle(name="vo-ua", risk_level=risk_level)


def _fused_law(c: VelocityObstacle) -> FusedLaw:
    """``vo``, ``vo-single`` and ``vo-ua`` in the fused episode loop: the same kernel
    (:func:`avo_verify.velocity_obstacle.vo_heading`), the margin of ``vo-ua`` from the same
    :func:`avo_verify.risk.chance_margin` loop, no feed-forward."""
    return FusedLaw(
        kind=KIND_VO,
        feedforward=False,
        jump_limit=math.inf,
        kappa=math.nan if c._kappa is None else float(c._kappa),
        offsets=c._offsets,
        horizon=c.time_horizon,
        single=c.single,
    )


register_fused_law(VelocityObstacle, _fused_law)
