"""The compiled step of every active episode: rover, constant-velocity obstacles, metrics.

One function serves the step-by-step simulator (:func:`avo_verify.simulator.simulate`) and
the fused episode loop (:mod:`avo_verify.fused`), so the two paths cannot drift apart. The
per-episode numbers it needs come packed in two tuples, built once per batch by
:func:`rover_params` and :func:`new_metrics`, which keeps one name list per group in the
code.

Severity metrics (exact for the step's linear relative motion, as the minimum separation)
-----------------------------------------------------------------------------------------
Over a step the relative position of an obstacle is the segment ``d(s) = d0 + s (d1 - d0)``;
``|d(s)| < C_s`` is a quadratic inequality in ``s``, solved in closed form
(:func:`inside_interval`), and ``time_inside_cs`` adds the length of the union over the
obstacles of those intervals (:func:`union_length`: inside C_s of two obstacles at once counts
once). ``cpa_relative_speed`` is the length of the relative chord velocity
``|d1 - d0| / dt`` of the step and obstacle that gave the minimum separation (at ``t = 0``,
the first step's). ``ttc_min`` is, over the states at the start of every step, the smallest
time until ``|p + w tau|`` reaches the sum of the radii under constant velocities
(:func:`time_to_collision`; ``w`` the obstacle's velocity minus the rover's ``v e(psi)``),
0 when already closer, ``+inf`` when never on a collision course.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import inlined_kernel, kernel
from .geometry import segment_closest_xy
from .model import rover_step_xy

__all__ = [
    "METRIC_ARRAYS",
    "LoopArrays",
    "advance",
    "inside_interval",
    "new_metrics",
    "rover_params",
    "step_episode",
    "time_to_collision",
    "union_length",
]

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
    "time_inside_cs",
    "cpa_relative_speed",
    "ttc_min",
    "cs_intervals",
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
    """``(speed, c, omega_max, goal, goal_radius, rover_radius, obstacle_radii,
    safety_distance)`` of a batch, as :func:`advance` takes them (m/s, 1/s, rad/s, m, m, m,
    m, m)."""
    return (
        batch.speed,
        batch.c,
        batch.omega_max,
        batch.goal,
        batch.goal_radius,
        batch.rover_radius,
        batch.obstacle_radii,
        batch.safety_distance,
    )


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
        np.zeros(B),
        np.full(B, np.nan),
        np.full(B, np.inf),
        np.full((B, M, 2), np.nan),
    )
    return metrics, active


@kernel
def inside_interval(d0x, d0y, gx, gy, r):  # pragma: no cover - compiled
    """``(lo, hi)`` in ``[0, 1]`` where ``|d0 + s g| < r`` (m); ``lo > hi`` when nowhere.

    The roots of ``|g|^2 s^2 + 2 (d0 . g) s + |d0|^2 - r^2 = 0``, the smaller one written
    without cancellation, clipped to the step.
    """
    a = gx * gx + gy * gy
    bh = d0x * gx + d0y * gy
    c0 = d0x * d0x + d0y * d0y - r * r
    if a <= 0.0:
        return (0.0, 1.0) if c0 < 0.0 else (1.0, 0.0)
    disc = bh * bh - a * c0
    if disc <= 0.0:
        return 1.0, 0.0
    q = -(bh + math.copysign(math.sqrt(disc), bh))  # the larger-magnitude root's numerator
    s1, s2 = q / a, (c0 / q if q != 0.0 else -q / a)
    lo, hi = min(s1, s2), max(s1, s2)
    return max(lo, 0.0), min(hi, 1.0)


@kernel
def time_to_collision(px, py, wx, wy, r):  # pragma: no cover - compiled
    """Smallest ``tau >= 0`` with ``|p + w tau| = r`` (s; p m, w m/s, r m): 0 when
    ``|p| <= r`` already, ``+inf`` when the constant-velocity motion never comes that close."""
    c0 = px * px + py * py - r * r
    if c0 <= 0.0:
        return 0.0
    bh = px * wx + py * wy
    a = wx * wx + wy * wy
    if bh >= 0.0 or a <= 0.0:
        return math.inf
    disc = bh * bh - a * c0
    if disc < 0.0:
        return math.inf
    return c0 / (-bh + math.sqrt(disc))  # the smaller root, without cancellation


@kernel
def union_length(buf, n):  # pragma: no cover - compiled
    """Total length of the union of the intervals ``buf[:n]`` (rows ``lo, hi``; a row with
    ``lo >= hi`` or a NaN is empty). Reorders ``buf[:n]`` in place: the non-empty rows first,
    sorted by ``lo`` (insertion sort: ``n`` is about the number of obstacles)."""
    m = 0
    for i in range(n):
        lo, hi = buf[i, 0], buf[i, 1]
        if lo < hi:  # False for NaN
            j = m
            while j > 0 and buf[j - 1, 0] > lo:
                buf[j, 0], buf[j, 1] = buf[j - 1, 0], buf[j - 1, 1]
                j -= 1
            buf[j, 0], buf[j, 1] = lo, hi
            m += 1
    total, end = 0.0, -math.inf
    for i in range(m):
        lo, hi = buf[i, 0], buf[i, 1]
        if lo > end:
            total += hi - lo
            end = hi
        elif hi > end:
            total += hi - end
            end = hi
    return total


@inlined_kernel
def step_episode(
    b, x0, y0, x1, y1, p1, vrx, vry, rate, eff, state, obstacles, mode, prev_mode, first,
    rover, dt, t, metrics, arrive, s_end_out,
):  # fmt: skip  # pragma: no cover - compiled; inlined into advance and advance_unicycle
    """Episode ``b``'s step after its rover moved from ``(x0, y0)`` to ``(x1, y1, p1)`` at
    velocity ``(vrx, vry)`` (m/s, at the step's start; ``rate`` its largest turn rate,
    ``eff`` its control effort): goal entry on the chord, the continuous separation from
    every obstacle over the step, the severity and every other metric, the obstacles' step.

    One body for both rover models (:func:`advance` and
    :func:`avo_verify.unicycle.advance_unicycle`), so a metric is computed once.
    """
    _speed, _c, _omega, goal, goal_radius, rover_radius, obstacle_radii, safety = rover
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
        inside_time,
        cpa_speed,
        ttc_min,
        ivl,
    ) = metrics
    M = obstacles.shape[1]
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
        ovx, ovy = obstacles[b, i, 2], obstacles[b, i, 3]
        ox1, oy1 = ox0 + ovx * dt, oy0 + ovy * dt
        d0x, d0y = ox0 - x0, oy0 - y0
        d1x, d1y = ox1 - x1, oy1 - y1
        s, _ = segment_closest_xy(d0x, d0y, d1x, d1y)
        s = min(s, s_end)
        gx, gy = d1x - d0x, d1y - d0y
        ex, ey = d0x + gx * s, d0y + gy * s
        dist = math.sqrt(ex * ex + ey * ey)
        per_obs_min[b, i] = min(per_obs_min[b, i], dist)
        if dist < min_sep[b]:
            min_sep[b], min_sep_time[b], min_sep_obs[b] = dist, t + s * dt, i
            cpa_speed[b] = math.sqrt(gx * gx + gy * gy) / dt
        elif i == min_sep_obs[b] and math.isnan(cpa_speed[b]):
            cpa_speed[b] = math.sqrt(gx * gx + gy * gy) / dt  # the minimum at t = 0
        lo, hi = inside_interval(d0x, d0y, gx, gy, safety[b])
        ivl[b, i, 0], ivl[b, i, 1] = t + lo * dt, t + min(hi, s_end) * dt
        tc = time_to_collision(
            d0x, d0y, ovx - vrx, ovy - vry, rover_radius[b] + obstacle_radii[b, i]
        )
        ttc_min[b] = min(ttc_min[b], tc)
        obstacles[b, i, 0], obstacles[b, i, 1] = ox1, oy1
    if M:
        inside_time[b] += union_length(ivl[b], M)
    path_length[b] += math.sqrt(cx * cx + cy * cy) * s_end
    max_turn[b] = max(max_turn[b], rate)
    effort[b] += eff
    if not first and mode[b] != prev_mode[b]:
        mode_switches[b] += 1
    steps[b] += 1
    if arrive[b]:
        time_to_goal[b] = t + s_end * dt
    state[b, 0], state[b, 1], state[b, 2] = x1, y1, p1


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
    speed, c, omega = rover[0], rover[1], rover[2]
    B = obstacles.shape[0]
    for b in range(B):
        arrive[b] = False
        if not active[b]:
            continue
        x0, y0 = state[b, 0], state[b, 1]
        x1, y1, p1, rate, eff = rover_step_xy(
            x0, y0, state[b, 2], tau[b], speed[b], c[b], omega[b], dt
        )
        vrx, vry = speed[b] * math.cos(state[b, 2]), speed[b] * math.sin(state[b, 2])
        step_episode(
            b, x0, y0, x1, y1, p1, vrx, vry, rate, eff, state, obstacles, mode, prev_mode,
            first, rover, dt, t, metrics, arrive, s_end_out,
        )  # fmt: skip
