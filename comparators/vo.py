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

from typing import Any

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.geometry import unwrap_near
from avo_verify.guidance import los_heading
from avo_verify.risk import chance_margin, quantile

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


def _offsets(n: int) -> np.ndarray:
    step = 2.0 * np.pi / n
    k = np.arange(1, n // 2 + 1)
    out = np.empty(1 + 2 * k.size)
    out[0] = 0.0
    out[1::2] = k * step
    out[2::2] = -k * step
    return out[:n]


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
        self._offsets = _offsets(self.n_headings)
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
        return d

    def act(self, obs: Observation) -> ControlOutput:
        psi = obs.rover[:, 2]
        psi_los = los_heading(obs.rover, obs.goal)
        heads = psi_los[:, None] + self._offsets[None, :]  # (B, K)
        v = obs.speed[:, None, None] * np.stack([np.cos(heads), np.sin(heads)], axis=-1)
        D = obs.obstacles[:, None, :, :2] - obs.rover[:, None, None, :2]  # (B, 1, M, 2)
        u = v[:, :, None, :] - obs.obstacles[:, None, :, 2:4]  # (B, K, M, 2)
        radius = np.broadcast_to(obs.safety_distance[:, None], obs.visible.shape)
        if self._kappa is not None:
            radius = radius + chance_margin(
                obs.rover, obs.obstacles, obs.covariances, obs.visible, self._kappa
            )
        ttc = time_to_collision(D, u, radius[:, None, :])
        ttc = np.where(obs.visible[:, None, :], ttc, np.inf)
        if self.single and obs.n_obstacles:
            worst = np.argmin(ttc[:, 0, :], axis=1)
            keep = np.arange(obs.n_obstacles)[None, :] == worst[:, None]
            ttc = np.where(keep[:, None, :], ttc, np.inf)
        first = ttc.min(axis=2, initial=np.inf)  # (B, K)
        ok = first > self.time_horizon
        choice = np.where(ok.any(axis=1), np.argmax(ok, axis=1), np.argmax(first, axis=1))
        rows = np.arange(obs.n_episodes)
        tau = unwrap_near(heads[rows, choice], psi)
        mode = np.where(choice == 0, MODE_TARGET, MODE_AVOID).astype(np.int8)
        return ControlOutput(tau=tau, mode=mode, info={"no_admissible": ~ok.any(axis=1)})


def single_cone() -> VelocityObstacle:
    """``vo-single``: the most dangerous obstacle's cone only (paper eq. 3)."""
    return VelocityObstacle(single=True)


def uncertainty_aware(risk_level: float = 0.01) -> VelocityObstacle:
    """``vo-ua``: every cone inflated by its track's chance-constraint margin at ``risk_level``."""
    return VelocityObstacle(name="vo-ua", risk_level=risk_level)
