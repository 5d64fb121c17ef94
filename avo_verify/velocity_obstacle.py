"""Truncated velocity obstacles over a heading grid, compiled: the decision of ``vo``.

The controller (:class:`comparators.vo.VelocityObstacle`, where the method is described) and
the fused episode loop (:mod:`avo_verify.fused`) call the same per-episode function,
:func:`vo_heading`, so the two paths decide bit for bit alike. It lives in the core because
the fused loop must call it and the core imports no comparator (the layers point one way).

The search tries the grid's headings in the controller's order (the LOS, then +d, -d, +2d,
...) and stops at the first admissible one, the one it returns; only when none is admissible
does it evaluate the whole grid (then the heading with the latest first collision). With the
LOS clear that is one heading against every obstacle instead of 180: the numpy form it
replaces evaluated all 180 headings of every episode at every step.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import inlined_kernel, inlined_refcount_free_kernel, kernel
from .guidance import los_angle

__all__ = ["heading_offsets", "ttc_xy", "vo_batch", "vo_heading"]


def heading_offsets(n: int) -> np.ndarray:
    """The grid's offsets from the LOS in the order they are tried (rad): 0, +d, -d, +2d, ...
    with ``d = 2 pi / n`` (ties go left), ``n`` of them."""
    step = 2.0 * np.pi / n
    k = np.arange(1, n // 2 + 1)
    out = np.empty(1 + 2 * k.size)
    out[0] = 0.0
    out[1::2] = k * step
    out[2::2] = -k * step
    return out[:n]


@kernel
def ttc_xy(dx: float, dy: float, ux: float, uy: float, radius: float) -> float:
    """Time (s) until ``|D - u t|`` first drops below ``radius``: ``inf`` if never, 0 if
    already inside and closing; ``D = (dx, dy)`` the obstacle relative to the rover (m),
    ``u = (ux, uy)`` the rover's velocity relative to the obstacle (m/s). The same operations
    as :func:`comparators.vo.time_to_collision` (a test compares the bits)."""
    a = ux * ux + uy * uy
    du = dx * ux + dy * uy
    c0 = dx * dx + dy * dy - radius * radius
    if c0 <= 0.0:
        return 0.0 if du > 0.0 else math.inf
    disc = du * du - a * c0
    if a > 0.0 and disc >= 0.0 and du > 0.0:
        return max((du - math.sqrt(disc)) / a, 0.0)
    return math.inf


@inlined_kernel
def _cone_ttc(b, i, px, py, vx, vy, obstacles, safety, margin):  # pragma: no cover - compiled
    """:func:`ttc_xy` of the rover at ``(px, py)`` with velocity ``(vx, vy)`` against
    obstacle ``i``'s cone of radius ``safety[b] + margin[b, i]``."""
    dx, dy = obstacles[b, i, 0] - px, obstacles[b, i, 1] - py
    ux, uy = vx - obstacles[b, i, 2], vy - obstacles[b, i, 3]
    return ttc_xy(dx, dy, ux, uy, safety[b] + margin[b, i])


def vo_heading(
    b, state, speed, goal, obstacles, visible, safety, margin, offsets, horizon, single
):  # pragma: no cover - compiled; tested through vo_batch and the fused loop
    """``(heading, choice, admissible)`` of episode ``b``: the chosen heading (rad, on the
    LOS's branch), its index in ``offsets`` (0: the LOS itself), and whether it is admissible
    (False: no heading is, and this one collides last).

    ``state`` (B, 3), ``speed`` (B,), ``goal`` (B, 2), ``obstacles`` (B, M, 4) estimates,
    ``visible`` (B, M); obstacle ``i``'s cone has the radius ``safety[b] + margin[b, i]``
    (m: ``C_s`` and the chance-constraint margin, 0 for ``vo``); ``offsets`` from
    :func:`heading_offsets`, ``horizon`` the cones' truncation (s); ``single``: only the
    obstacle that collides first along the LOS counts (``vo-single``; the first of equals).
    """
    px, py = state[b, 0], state[b, 1]
    psi_los = los_angle(px, py, goal[b, 0], goal[b, 1])
    M = obstacles.shape[1]
    keep = -1
    if single and M > 0:
        h = psi_los + offsets[0]
        vx, vy = speed[b] * math.cos(h), speed[b] * math.sin(h)
        worst = math.inf
        keep = 0
        for i in range(M):
            if visible[b, i]:
                t = _cone_ttc(b, i, px, py, vx, vy, obstacles, safety, margin)
                if t < worst:
                    worst, keep = t, i
    best, best_k = -1.0, 0
    for k in range(offsets.shape[0]):
        h = psi_los + offsets[k]
        vx, vy = speed[b] * math.cos(h), speed[b] * math.sin(h)
        first = math.inf
        for i in range(M):
            if visible[b, i] and (keep < 0 or i == keep):
                t = _cone_ttc(b, i, px, py, vx, vy, obstacles, safety, margin)
                first = min(first, t)
        if first > horizon:
            return h, k, True
        if first > best:
            best, best_k = first, k
    return psi_los + offsets[best_k], best_k, False


vo_heading = inlined_refcount_free_kernel(vo_heading)


@kernel
def vo_batch(
    state, speed, goal, obstacles, visible, safety, margin, offsets, horizon, single, out
):  # pragma: no cover - compiled
    """:func:`vo_heading` for every episode; fills ``out = (heading, choice, admissible)``,
    three (B,) arrays."""
    heading, choice, admissible = out
    for b in range(state.shape[0]):
        heading[b], choice[b], admissible[b] = vo_heading(
            b, state, speed, goal, obstacles, visible, safety, margin, offsets, horizon, single
        )
