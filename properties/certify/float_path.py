"""The rover's float path per cell, by the simulator's own compiled kernels.

When the box ranges over obstacle keys only, the rover starts at the same float state in every
cell. As long as every decision of the controller is settled on a cell to a branch whose
desired heading depends on the rover's state alone (the LOS for ``straight`` and AVO's target
mode; the grid heading ``psi_LOS + offsets[k]`` with ``k`` the same at every point for VO),
every point of the cell drives exactly the same float path, bit for bit, so the path is not
enclosed but computed: :func:`steer_and_step` is the heading law of
:func:`avo_verify.fused._steer_rows` and the rover step and goal entry of
:func:`avo_verify.advance.advance`, the same operations in the same order, calling the same
compiled functions (:func:`avo_verify.guidance.los_angle`,
:func:`avo_verify.geometry.wrap_angle_xy`, :func:`avo_verify.model.rover_step_xy`,
:func:`avo_verify.geometry.segment_closest_xy`). A test compares the paths with the
simulator's recorded trajectories, bit for bit. Only the obstacles and the decisions are then
intervals, and the enclosure has no wrapping effect to fight.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from avo_verify.geometry import segment_closest_xy, wrap_angle_xy
from avo_verify.guidance import los_angle
from avo_verify.model import rover_step_xy

__all__ = ["los_angles", "new_paths", "steer_and_step"]

_compiled = numba.njit(cache=False, error_model="numpy")
"""Not cached on disk: numba keys a cache by the caller's source file only, and these kernels
compile the simulator's functions into themselves; a cached copy would keep running an old
``rover_step_xy`` after it changed, and the certificate would describe another simulator."""


@_compiled
def los_angles(x, y, gx, gy, out):  # pragma: no cover - compiled
    """``out[b] = los_angle(x[b], y[b], gx, gy)`` (rad)."""
    for b in range(x.shape[0]):
        out[b] = los_angle(x[b], y[b], gx, gy)


@_compiled
def steer_and_step(
    x, y, psi, prev, mode_prev, psi_des, mode, run, law, rover, goal, arrive
):  # pragma: no cover - compiled; tested against the simulator's trajectories
    """One step of every cell in ``run``: the heading law for the desired headings
    ``psi_des`` and modes ``mode``, the exact rover step, the goal entry on the chord.

    ``law`` is ``(feedforward, jump_limit, restart_on_switch)``, ``rover`` ``(v, c,
    omega_max, dt)``, ``goal`` ``(gx, gy, radius)``; ``x, y, psi`` (m, m, rad), ``prev`` (the
    last desired heading, NaN before the first step) and ``mode_prev`` are advanced in place;
    ``arrive`` receives the cells that entered the goal circle in this step.
    """
    feedforward, jump_limit, restart = law
    v, c, om, dt = rover
    gx, gy, gr = goal
    for b in range(x.shape[0]):
        arrive[b] = False
        if not run[b]:
            continue
        p = psi[b]
        target = p + wrap_angle_xy(psi_des[b] - p)
        if feedforward:
            change = wrap_angle_xy(psi_des[b] - prev[b])
            rate = change / dt
            if math.isnan(prev[b]) or abs(change) > jump_limit:
                rate = 0.0
            elif restart and mode[b] != mode_prev[b]:
                rate = 0.0
            tau = target + rate / c
        else:
            tau = target
        prev[b] = psi_des[b]
        x0, y0 = x[b], y[b]
        x1, y1, p1, _, _ = rover_step_xy(x0, y0, p, tau, v, c, om, dt)
        _, dg = segment_closest_xy(gx - x0, gy - y0, gx - x1, gy - y1)
        arrive[b] = dg <= gr
        x[b], y[b], psi[b] = x1, y1, p1
        mode_prev[b] = mode[b]


def new_paths(n: int, x0: float, y0: float, psi0: float) -> tuple[np.ndarray, ...]:
    """``(x, y, psi, prev, mode_prev)`` arrays of ``n`` cells at the rover's start."""
    return (
        np.full(n, float(x0)),
        np.full(n, float(y0)),
        np.full(n, float(psi0)),
        np.full(n, np.nan),
        np.zeros(n, dtype=np.int8),
    )
