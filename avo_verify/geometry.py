"""Planar geometry: closest point of approach, angles, the line-of-sight frame.

Every public function here is pure and vectorised over arbitrary leading dimensions; the
``*_xy`` functions are their scalar cores, compiled with numba so that the batched kernels of
the simulator and the controllers call the very same code (numba rather than numpy
expressions: a fused per-episode loop is 10-30x cheaper than a chain of numpy temporaries at
the batch sizes campaigns use, see ``avo-verify bench``). Units are SI: metres, seconds,
radians.

Conventions (a contract)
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

import math

import numpy as np

from ._jit import kernel

__all__ = [
    "cpa",
    "cpa_xy",
    "from_los_frame",
    "los_frame",
    "segment_closest",
    "segment_closest_xy",
    "unwrap_near",
    "wrap_angle",
    "wrap_angle_xy",
]

TWO_PI = 2.0 * np.pi


@kernel
def cpa_xy(dx: float, dy: float, vx: float, vy: float) -> tuple[float, float]:
    """Scalar :func:`cpa`: ``(tcpa, dcpa)`` of ``D = (dx, dy)``, ``V = (vx, vy)``.

    This is the one implementation of the closest point of approach; :func:`cpa` and every
    kernel of the toolkit call it.
    """
    vv = vx * vx + vy * vy
    t = -(dx * vx + dy * vy) / vv if vv > 0.0 else 0.0
    s = t if t > 0.0 else 0.0
    cx, cy = dx + vx * s, dy + vy * s
    return t, math.sqrt(cx * cx + cy * cy)  # sqrt, not hypot: 2x faster, no overflow at m scale


@kernel
def _cpa_flat(D: np.ndarray, V: np.ndarray, t: np.ndarray, d: np.ndarray) -> None:
    for i in range(D.shape[0]):
        t[i], d[i] = cpa_xy(D[i, 0], D[i, 1], V[i, 0], V[i, 1])


def _pairs(*arrays: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast ``(..., 2)`` arrays and flatten them to contiguous ``(N, 2)``."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    if arrs[0].ndim == 0 or arrs[0].shape[-1] != 2:
        raise ValueError(f"expected arrays of shape (..., 2), got {arrs[0].shape}")
    shape = arrs[0].shape[:-1]
    return shape, [np.ascontiguousarray(a.reshape(-1, 2)) for a in arrs]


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
    shape, (Df, Vf) = _pairs(D, V)
    t = np.empty(Df.shape[0])
    d = np.empty(Df.shape[0])
    _cpa_flat(Df, Vf, t, d)
    return t.reshape(shape), d.reshape(shape)


@kernel
def segment_closest_xy(d0x: float, d0y: float, d1x: float, d1y: float) -> tuple[float, float]:
    """Scalar :func:`segment_closest`: ``(s, dist)`` for the segment from ``D0`` to ``D1``."""
    ex, ey = d1x - d0x, d1y - d0y
    t, _ = cpa_xy(d0x, d0y, ex, ey)
    s = min(max(t, 0.0), 1.0)
    cx, cy = d0x + ex * s, d0y + ey * s
    return s, math.sqrt(cx * cx + cy * cy)


@kernel
def _segment_flat(D0: np.ndarray, D1: np.ndarray, s: np.ndarray, d: np.ndarray) -> None:
    for i in range(D0.shape[0]):
        s[i], d[i] = segment_closest_xy(D0[i, 0], D0[i, 1], D1[i, 0], D1[i, 1])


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
    shape, (A, Bf) = _pairs(D0, D1)
    s = np.empty(A.shape[0])
    d = np.empty(A.shape[0])
    _segment_flat(A, Bf, s, d)
    return s.reshape(shape), d.reshape(shape)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)`` (rad)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi


@kernel
def wrap_angle_xy(a: float) -> float:
    """Scalar :func:`wrap_angle` for the kernels (rad): the same numbers, bit for bit (Python's
    float ``%`` and numpy's ``mod`` are the same floored remainder). The remainder of
    ``a + pi`` in ``[0, 2 pi)`` is that number itself, so the common case skips ``fmod``
    (a quarter of the fused heading law's time)."""
    s = a + np.pi
    if 0.0 <= s < TWO_PI:
        return s - np.pi
    return s % TWO_PI - np.pi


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
