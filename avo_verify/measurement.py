"""The measurement model of one obstacle at one step, compiled.

One scalar function, :func:`measure_xy`, serves the step-by-step sensor
(:func:`avo_verify.sensing.measure`, through the batch loop :func:`measure_batch`) and the
fused episode loop (:mod:`avo_verify.fused`), so the two give the same measurements bit for
bit: numpy's vectorised ``cos``/``sin``/``arctan2`` and libm's (what compiled code calls)
differ in the last bit for some arguments.
"""

from __future__ import annotations

import math

from ._jit import inlined_kernel, kernel

__all__ = ["measure_batch", "measure_xy"]


@inlined_kernel
def measure_xy(
    rx, ry, px, py, d, noise
):  # pragma: no cover - compiled; tested through sensing.measure and the fused loop
    """``(zx, zy, detected)`` for an obstacle at ``(px, py)`` seen from ``(rx, ry)`` (m).

    ``d`` is the step's five standard normals (detection, range, bearing, x, y) and
    ``noise`` the tuple ``(Phi^-1(p), range_sigma, bearing_sigma, position_sigma,
    detection_range)``. In this order: detection range, detection probability
    (``d[0] < Phi^-1(p)``), range-bearing noise (only when a polar sigma is positive),
    Cartesian noise. An undetected obstacle (or one whose true position is NaN: a recorded
    track that is absent) returns NaN coordinates and False.
    """
    det_thr, range_sigma, bearing_sigma, pos_sigma, det_range = noise
    detected = d[0] < det_thr
    dx, dy = px - rx, py - ry
    limited = math.isfinite(det_range)
    polar = range_sigma > 0.0 or bearing_sigma > 0.0
    # sqrt, not hypot (glibc's hypot was 7 % of a noisy campaign episode; no overflow at m)
    dist = math.sqrt(dx * dx + dy * dy) if limited or polar else 0.0
    if limited:
        detected = detected and dist <= det_range
    if polar:
        r = dist + range_sigma * d[1]
        a = math.atan2(dy, dx) + bearing_sigma * d[2]
        zx, zy = rx + r * math.cos(a), ry + r * math.sin(a)
    else:
        zx, zy = px, py
    if pos_sigma > 0.0:
        zx += pos_sigma * d[3]
        zy += pos_sigma * d[4]
    if not (detected and math.isfinite(zx) and math.isfinite(zy)):
        return math.nan, math.nan, False
    return zx, zy, True


@kernel
def measure_batch(rover_xy, truth, draws, noise, out):  # pragma: no cover - compiled
    """:func:`measure_xy` for every episode ``b`` and obstacle ``i``: ``rover_xy`` (B, 2),
    ``truth`` (B, M, >=2), ``draws`` (B, M, 5); fills ``out`` (B, M, 2)."""
    for b in range(truth.shape[0]):
        for i in range(truth.shape[1]):
            zx, zy, _ = measure_xy(
                rover_xy[b, 0], rover_xy[b, 1], truth[b, i, 0], truth[b, i, 1], draws[b, i], noise
            )
            out[b, i, 0], out[b, i, 1] = zx, zy
