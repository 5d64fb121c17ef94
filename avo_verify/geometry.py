"""Planar geometry: closest point of approach, angles, the line-of-sight frame.

Every function here is pure and vectorised over arbitrary leading dimensions. Units are SI:
metres, seconds, radians.

Conventions (DESIGN section 3, a contract)
------------------------------------------
Relative motion is always *other minus self*: ``D = p_o - p_r`` is the obstacle's position
seen from the rover and ``V = v_o - v_r`` its velocity seen from the rover. Then

``TCPA = -(D . V) / |V|^2``  (0 when ``|V| = 0``),   ``DCPA = |D + V max(TCPA, 0)|``.

The paper's eqs. (4)-(5) write ``DCPA = |D| sin(phi)`` and
``TCPA = v^T D / (|v|^2 cos(phi))`` with ``D = p_r - p_o`` and ``v = v_r - v_o``: eq. (5)
divides by ``cos(phi)`` once too often (the projection ``v^T D / |v|`` already carries it) and
has the sign of an *elapsed* time for approaching bodies with that ``D``; eq. (4) gives the
distance to the closest point on the whole line, also for bodies that are separating.
:func:`cpa` is the one place in the toolkit that computes a closest point of approach.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "cpa",
    "from_los_frame",
    "los_frame",
    "segment_closest",
    "unwrap_near",
    "wrap_angle",
]

TWO_PI = 2.0 * np.pi


def cpa(D: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time and distance of the closest point of approach.

    Parameters
    ----------
    D : ndarray, shape (..., 2)
        Relative position ``p_other - p_self`` (m).
    V : ndarray, shape (..., 2)
        Relative velocity ``v_other - v_self`` (m/s); broadcastable against ``D``.

    Returns
    -------
    tcpa : ndarray, shape (...)
        Time to the closest point of approach (s); negative when the bodies separate, 0 when
        their relative velocity is exactly zero.
    dcpa : ndarray, shape (...)
        Distance at the closest point of approach in the future (m):
        ``|D + V max(tcpa, 0)|``, i.e. the current distance for separating bodies.
    """
    D = np.asarray(D, dtype=float)
    V = np.asarray(V, dtype=float)
    vv = V[..., 0] * V[..., 0] + V[..., 1] * V[..., 1]
    dv = D[..., 0] * V[..., 0] + D[..., 1] * V[..., 1]
    moving = vv > 0.0
    tcpa = np.where(moving, -dv / np.where(moving, vv, 1.0), 0.0)
    s = np.maximum(tcpa, 0.0)
    cx = D[..., 0] + V[..., 0] * s
    cy = D[..., 1] + V[..., 1] * s
    return tcpa, np.hypot(cx, cy)


def segment_closest(D0: np.ndarray, D1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest distance of a relative position that moves linearly from ``D0`` to ``D1``.

    The relative motion over one step ``r(s) = D0 + (D1 - D0) s``, ``s`` in [0, 1], is treated as
    a straight segment; the minimum of ``|r(s)|`` is found in closed form with :func:`cpa`
    (the step is the time unit), so a pass between two samples is never missed.

    Parameters
    ----------
    D0, D1 : ndarray, shape (..., 2)
        Relative positions at the start and the end of the step (m).

    Returns
    -------
    s : ndarray, shape (...)
        Fraction of the step at which the minimum occurs, in [0, 1].
    dist : ndarray, shape (...)
        The minimum distance (m).
    """
    D0 = np.asarray(D0, dtype=float)
    dD = np.asarray(D1, dtype=float) - D0
    tcpa, _ = cpa(D0, dD)
    s = np.clip(tcpa, 0.0, 1.0)
    return s, np.hypot(D0[..., 0] + dD[..., 0] * s, D0[..., 1] + dD[..., 1] * s)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)`` (rad)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi


def unwrap_near(a: np.ndarray | float, ref: np.ndarray | float) -> np.ndarray:
    """The branch ``a + 2 pi k`` nearest to ``ref`` (rad).

    The rover's heading is a real number, not an angle modulo 2 pi (the term ``-c psi`` of the
    model is not periodic), so every desired heading is moved to this branch before it enters
    the control law. A difference of exactly pi goes to the branch below ``ref``.
    """
    ref = np.asarray(ref, dtype=float)
    return ref + wrap_angle(np.asarray(a, dtype=float) - ref)


def los_frame(
    points: np.ndarray, origin: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of ``points`` in the line-of-sight frame.

    The frame has ``origin`` (the rover) at (0, 0) and ``target`` (the waypoint) on the +x axis.

    Parameters
    ----------
    points : ndarray, shape (..., K, 2)
        Points in the world frame (m).
    origin, target : ndarray, shape (..., 2)
        Frame origin and the point that defines the +x axis (m). Where they coincide, the world
        axes are used.

    Returns
    -------
    local : ndarray, shape (..., K, 2)
        The points in the LOS frame (m).
    axis : ndarray, shape (..., 2)
        The unit +x axis of the frame, in world coordinates.
    """
    origin = np.asarray(origin, dtype=float)
    g = np.asarray(target, dtype=float) - origin
    n = np.hypot(g[..., 0], g[..., 1])
    safe = n > 0.0
    ex = np.where(safe, g[..., 0] / np.where(safe, n, 1.0), 1.0)
    ey = np.where(safe, g[..., 1] / np.where(safe, n, 1.0), 0.0)
    rel = np.asarray(points, dtype=float) - origin[..., None, :]
    x = rel[..., 0] * ex[..., None] + rel[..., 1] * ey[..., None]
    y = -rel[..., 0] * ey[..., None] + rel[..., 1] * ex[..., None]
    return np.stack([x, y], axis=-1), np.stack([ex, ey], axis=-1)


def from_los_frame(local: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Inverse of :func:`los_frame`: LOS-frame points (..., K, 2) back to the world frame (m)."""
    ex = np.asarray(axis)[..., 0][..., None]
    ey = np.asarray(axis)[..., 1][..., None]
    x = local[..., 0] * ex - local[..., 1] * ey
    y = local[..., 0] * ey + local[..., 1] * ex
    return np.stack([x, y], axis=-1) + np.asarray(origin)[..., None, :]
