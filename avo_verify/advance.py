"""The compiled step of every active episode: rover, constant-velocity obstacles, metrics.

One function serves the step-by-step simulator (:func:`avo_verify.simulator.simulate`) and
the fused episode loop (:mod:`avo_verify.fused`), so the two paths cannot drift apart. The
per-episode numbers it needs come packed in two tuples, built once per batch by
:func:`rover_params` and :func:`new_metrics`, which keeps one name list per group in the
code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel
from .geometry import segment_closest_xy
from .model import rover_step_xy

__all__ = ["METRIC_ARRAYS", "LoopArrays", "advance", "new_metrics", "rover_params"]

METRIC_ARRAYS: tuple[str, ...] = (
    "per_obs_min",
    "min_sep",
    "min_sep_time",
    "min_sep_obs",
    "goal_min",
    "path_length",
    "max_turn",
    "effort",
    "mode_switches",
    "steps",
    "time_to_goal",
)
"""The order of the arrays in the ``metrics`` tuple of :func:`advance`."""


@dataclass
class LoopArrays:
    """What both simulation loops advance, built once per batch (mutated in place).

    Attributes
    ----------
    state : ndarray, shape (B, 3)
        Rover states (m, m, rad).
    obstacles : ndarray, shape (B, M, 4)
        True obstacle states (m, m/s).
    active, reached : ndarray of bool, shape (B,)
        Episodes still running; episodes that entered the goal circle.
    rover : tuple of ndarray
        :func:`rover_params`.
    metrics : tuple of ndarray
        :func:`new_metrics` (order :data:`METRIC_ARRAYS`).
    """

    state: np.ndarray
    obstacles: np.ndarray
    active: np.ndarray
    reached: np.ndarray
    rover: tuple[np.ndarray, ...]
    metrics: tuple[np.ndarray, ...]


def rover_params(batch) -> tuple[np.ndarray, ...]:
    """``(speed, c, omega_max, goal, goal_radius)`` of a batch, as :func:`advance` takes them
    (m/s, 1/s, rad/s, m, m)."""
    return (batch.speed, batch.c, batch.omega_max, batch.goal, batch.goal_radius)


def new_metrics(
    state: np.ndarray, obstacles: np.ndarray, dist_goal0: np.ndarray, goal_radius: np.ndarray
) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """The metric arrays at ``t = 0`` (order :data:`METRIC_ARRAYS`) and the active mask.

    Parameters
    ----------
    state : ndarray, shape (B, 3)
        Rover states at ``t = 0`` (m, m, rad).
    obstacles : ndarray, shape (B, M, 4)
        Obstacle states at ``t = 0`` (NaN: a recorded track absent then).
    dist_goal0, goal_radius : ndarray, shape (B,)
        Distances to the waypoints at ``t = 0`` and goal radii (m).
    """
    B, M = obstacles.shape[:2]
    active = dist_goal0 > goal_radius
    d0 = np.hypot(*(obstacles[..., :2] - state[:, None, :2]).transpose(2, 0, 1))
    per_obs_min = np.where(np.isnan(d0), np.inf, d0) if M else np.full((B, 0), np.inf)
    min_sep = per_obs_min.min(axis=1) if M else np.full(B, np.inf)
    min_sep_time = np.zeros(B) if M else np.full(B, np.nan)  # no obstacle: no such time
    min_sep_obs = (per_obs_min.argmin(axis=1) if M else np.full(B, -1)).astype(np.int64)
    min_sep_obs[np.isinf(min_sep)] = -1  # no obstacle present (yet)
    time_to_goal = np.where(active, np.nan, 0.0)
    metrics = (
        per_obs_min,
        min_sep,
        min_sep_time,
        min_sep_obs,
        dist_goal0.copy(),
        np.zeros(B),
        np.zeros(B),
        np.zeros(B),
        np.zeros(B, dtype=np.int64),
        np.zeros(B, dtype=np.int64),
        time_to_goal,
    )
    return metrics, active


@kernel
def advance(
    state, obstacles, tau, mode, prev_mode, first, active, rover, dt, t, metrics, arrive, s_end_out
):  # pragma: no cover - compiled; tested through simulate()
    """One step of every active episode: exact rover step, obstacle step, goal entry on the
    chord, continuous separation over the step, metric updates. Mutates its arguments.

    ``rover`` is :func:`rover_params`' tuple, ``metrics`` :func:`new_metrics`' (order
    :data:`METRIC_ARRAYS`); ``arrive`` and ``s_end_out`` (B,) receive whether the episode
    entered the goal circle and at which fraction of the step.
    """
    speed, c, omega, goal, goal_radius = rover
    (
        per_obs_min,
        min_sep,
        min_sep_time,
        min_sep_obs,
        goal_min,
        path_length,
        max_turn,
        effort,
        mode_switches,
        steps,
        time_to_goal,
    ) = metrics
    B, M = obstacles.shape[0], obstacles.shape[1]
    for b in range(B):
        arrive[b] = False
        if not active[b]:
            continue
        x0, y0 = state[b, 0], state[b, 1]
        x1, y1, p1, rate, eff = rover_step_xy(
            x0, y0, state[b, 2], tau[b], speed[b], c[b], omega[b], dt
        )
        cx, cy = x1 - x0, y1 - y0
        g0x, g0y = goal[b, 0] - x0, goal[b, 1] - y0
        _, dg = segment_closest_xy(g0x, g0y, goal[b, 0] - x1, goal[b, 1] - y1)
        goal_min[b] = min(goal_min[b], dg)
        s_end = 1.0
        if dg <= goal_radius[b]:
            # smallest s in [0, 1] with |g0 - s chord| = r
            arrive[b] = True
            a = cx * cx + cy * cy
            bq = -2.0 * (g0x * cx + g0y * cy)
            cq = g0x * g0x + g0y * g0y - goal_radius[b] * goal_radius[b]
            root = (-bq - math.sqrt(max(bq * bq - 4.0 * a * cq, 0.0))) / (2.0 * a) if a > 0 else 0.0
            s_end = min(max(root, 0.0), 1.0)
        s_end_out[b] = s_end
        for i in range(M):
            ox0, oy0 = obstacles[b, i, 0], obstacles[b, i, 1]
            ox1, oy1 = ox0 + obstacles[b, i, 2] * dt, oy0 + obstacles[b, i, 3] * dt
            d0x, d0y = ox0 - x0, oy0 - y0
            d1x, d1y = ox1 - x1, oy1 - y1
            s, _ = segment_closest_xy(d0x, d0y, d1x, d1y)
            s = min(s, s_end)
            ex, ey = d0x + (d1x - d0x) * s, d0y + (d1y - d0y) * s
            dist = math.sqrt(ex * ex + ey * ey)
            per_obs_min[b, i] = min(per_obs_min[b, i], dist)
            if dist < min_sep[b]:
                min_sep[b], min_sep_time[b], min_sep_obs[b] = dist, t + s * dt, i
            obstacles[b, i, 0], obstacles[b, i, 1] = ox1, oy1
        path_length[b] += math.sqrt(cx * cx + cy * cy) * s_end
        max_turn[b] = max(max_turn[b], rate)
        effort[b] += eff
        if not first and mode[b] != prev_mode[b]:
            mode_switches[b] += 1
        steps[b] += 1
        if arrive[b]:
            time_to_goal[b] = t + s_end * dt
        state[b, 0], state[b, 1], state[b, 2] = x1, y1, p1
