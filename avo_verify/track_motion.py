"""Recorded tracks in motion: their per-episode transforms, their states at a time, and their
step with the exact continuous separation and the severity metrics.

A track moves linearly between its samples, so over one simulator step the separation from it
is minimised in closed form on every sub-interval between the step's ends, the track's sample
times and its first and last sample (the relative motion is linear on each). The simulator
(:mod:`avo_verify.simulator`) calls :func:`track_step` after the rover and the
constant-velocity obstacles have moved; reading and validating track files is
:mod:`avo_verify.tracks`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._jit import inlined_kernel, kernel
from .advance import inside_interval, time_to_collision, union_length
from .scenario import Scenario

__all__ = ["track_fields", "track_states_at", "track_step", "track_velocities"]


def track_fields(scenarios: Sequence[Scenario]) -> dict[str, np.ndarray]:
    """Shared samples, per-episode transforms and ``t = 0`` states of the scenarios' tracks."""
    first = scenarios[0].tracks
    for s in scenarios[1:]:
        if len(s.tracks) != len(first) or any(
            a.t != b.t or a.xy != b.xy for a, b in zip(s.tracks, first, strict=True)
        ):
            raise ValueError("scenarios of one batch must share the recorded tracks' samples")
    n, b = len(first), len(scenarios)
    k = max((len(tr.t) for tr in first), default=1)
    tt, txy = np.zeros((n, k)), np.zeros((n, k, 2))
    for j, tr in enumerate(first):
        tt[j, : len(tr.t)], tt[j, len(tr.t) :] = tr.t, tr.t[-1]
        txy[j, : len(tr.t)], txy[j, len(tr.t) :] = tr.xy, tr.xy[-1]
    out = {
        "track_t": tt,
        "track_xy": txy,
        "track_n": np.array([len(tr.t) for tr in first], dtype=np.int64),
        "track_time_offset": np.array([[tr.time_offset for tr in s.tracks] for s in scenarios]),
        "track_time_scale": np.array([[tr.time_scale for tr in s.tracks] for s in scenarios]),
        "track_affine": np.array([[tr.affine() for tr in s.tracks] for s in scenarios]),
    }
    for key, shape in (("track_time_offset", (b, n)), ("track_time_scale", (b, n))):
        out[key] = out[key].reshape(shape)
    out["track_affine"] = out["track_affine"].reshape(b, n, 4)
    states = np.empty((b, n, 4))
    track_states_at(
        tt,
        txy,
        track_velocities(tt, txy),
        out["track_n"],
        out["track_time_offset"],
        out["track_time_scale"],
        out["track_affine"],
        0.0,
        np.zeros((b, n), dtype=np.int64),
        states,
    )
    out["_states0"] = states
    return out


def track_velocities(tt: np.ndarray, txy: np.ndarray) -> np.ndarray:
    """Recorded velocity of every segment ``(N, K, 2)`` (m/s, track clock; 0 after the last)."""
    v = np.zeros_like(txy)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.diff(txy, axis=1) / np.diff(tt, axis=1)[..., None]
    v[:, :-1] = np.where(np.isfinite(d), d, 0.0)  # padding repeats the last sample: 0 / 0
    return np.ascontiguousarray(v)


@inlined_kernel
def _track_xy(tt, txy, tv, j, n, T, k):  # pragma: no cover - compiled
    """Recorded position of track ``j`` at track time ``T`` (s), clamped to its samples, and
    the segment ``k`` (searched forward from ``k``) it is on. No division: the segment
    velocities are precomputed (:func:`track_velocities`)."""
    while k + 2 < n and tt[j, k + 1] <= T:
        k += 1
    dT = min(max(T, tt[j, 0]), tt[j, n - 1]) - tt[j, k]
    return txy[j, k, 0] + dT * tv[j, k, 0], txy[j, k, 1] + dT * tv[j, k, 1], k


@inlined_kernel
def _track_state(tt, txy, tv, tn, t0, scale, aff, b, j, u, k):  # pragma: no cover - compiled
    """``(x, y, vx, vy, k)`` of episode ``b``'s track ``j`` at scenario time ``u`` (s): NaN
    while absent (track time before the first sample or after the last)."""
    n, sc = tn[j], scale[b, j]
    T = t0[b, j] + sc * u
    if T < tt[j, 0] or T > tt[j, n - 1]:
        return math.nan, math.nan, math.nan, math.nan, k
    px, py, k = _track_xy(tt, txy, tv, j, n, T, k)
    c, s, bx, by = aff[b, j, 0], aff[b, j, 1], aff[b, j, 2], aff[b, j, 3]
    vx, vy = tv[j, k, 0] * sc, tv[j, k, 1] * sc
    return c * px - s * py + bx, s * px + c * py + by, c * vx - s * vy, s * vx + c * vy, k


@kernel
def track_states_at(tt, txy, tv, tn, t0, scale, aff, u, cursor, out):  # pragma: no cover
    """True states ``(B, N, 4)`` of every episode's tracks at scenario time ``u`` (s)."""
    for b in range(out.shape[0]):
        for j in range(out.shape[1]):
            x, y, vx, vy, k = _track_state(tt, txy, tv, tn, t0, scale, aff, b, j, u, cursor[b, j])
            out[b, j, 0], out[b, j, 1], out[b, j, 2], out[b, j, 3] = x, y, vx, vy
            cursor[b, j] = k


@kernel
def track_step(
    prev,
    state,
    s_end,
    active,
    tt,
    txy,
    tv,
    vmax,
    tn,
    t0,
    scale,
    aff,
    dt,
    t,
    mcv,
    tracks,
    cursor,
    per_obs_min,
    min_sep,
    min_sep_time,
    min_sep_obs,
    severity,
):  # pragma: no cover - compiled; tested through simulate()
    """The tracks' part of one step (after :func:`_advance` moved the rover from ``prev`` to
    ``state``): exact minimum separation on every sub-interval where the relative motion is
    linear, within the track's presence and up to the goal entry; then the new true states.

    A step whose lower bound (distance at its start minus the largest relative speed times
    its length, ``vmax``: the track's fastest recorded segment) cannot beat the obstacle's
    minimum so far is not split: the result is the same (the skipped pieces cannot lower the
    minimum), and a receding track costs one distance per step. The pieces compare squared
    distances (one square root per track and step). ``benchmarks/tracks_cpu.py`` measures
    tracks against the same motion as constant-velocity obstacles.

    ``severity`` is ``(speed, radii, safety, inside_time, cpa_speed, ttc_min, ivl)``: the
    tracks' pieces add to the severity metrics as :func:`advance` does for the others
    (``ivl`` holds the constant-velocity obstacles' intervals inside ``C_s`` of this step,
    absolute times, so that the union counts time inside two circles once), and a step is
    split whenever its lower bound could come within ``C_s``.
    """
    speed, radii, safety, inside_time, cpa_speed, ttc_min, ivl = severity
    B, N = state.shape[0], tn.shape[0]
    buf = np.empty((mcv + N * (tt.shape[1] + 1), 2))
    for b in range(B):
        if not active[b]:
            continue
        rx0, ry0 = prev[b, 0], prev[b, 1]
        rcx, rcy = (state[b, 0] - rx0) / dt, (state[b, 1] - ry0) / dt  # chord velocity
        vrx, vry = speed[b] * math.cos(prev[b, 2]), speed[b] * math.sin(prev[b, 2])
        cs = safety[b]
        n_buf = 0
        for i in range(mcv):
            buf[n_buf, 0], buf[n_buf, 1] = ivl[b, i, 0], ivl[b, i, 1]
            n_buf += 1
        for j in range(N):
            n, off, sc = tn[j], t0[b, j], scale[b, j]
            inv = 1.0 / sc
            c, s, bx, by = aff[b, j, 0], aff[b, j, 1], aff[b, j, 2], aff[b, j, 3]
            lo = max(t, (tt[j, 0] - off) * inv)  # scenario times (s)
            hi = min(t + s_end[b] * dt, (tt[j, n - 1] - off) * inv)
            k = cursor[b, j]
            i = mcv + j
            if lo <= hi and lo == t and not math.isnan(tracks[b, j, 0]):
                dax, day = tracks[b, j, 0] - rx0, tracks[b, j, 1] - ry0
                tc = time_to_collision(
                    dax, day, tracks[b, j, 2] - vrx, tracks[b, j, 3] - vry, radii[b, j]
                )
                ttc_min[b] = min(ttc_min[b], tc)
                da = math.sqrt(dax * dax + day * day)
                v = math.sqrt(rcx * rcx + rcy * rcy) + sc * vmax[j]
                if da - v * (hi - lo) - 1e-9 * (1.0 + da) > max(per_obs_min[b, i], cs):
                    hi = -math.inf  # cannot come closer, nor inside C_s: skip the split
            if lo <= hi:
                a, best2, best_t, best_w = lo, math.inf, lo, math.nan
                px, py, k = _track_xy(tt, txy, tv, j, n, off + sc * a, k)
                ax, ay = c * px - s * py + bx, s * px + c * py + by
                while True:
                    e = hi
                    if k + 1 < n:
                        e = min(hi, (tt[j, k + 1] - off) * inv)
                    # on segment k up to e (clamped to it: no search past its end)
                    dT = min(max(off + sc * e, tt[j, k]), tt[j, min(k + 1, n - 1)]) - tt[j, k]
                    px, py = txy[j, k, 0] + dT * tv[j, k, 0], txy[j, k, 1] + dT * tv[j, k, 1]
                    ex_, ey_ = c * px - s * py + bx, s * px + c * py + by
                    d0x, d0y = ax - (rx0 + rcx * (a - t)), ay - (ry0 + rcy * (a - t))
                    d1x, d1y = ex_ - (rx0 + rcx * (e - t)), ey_ - (ry0 + rcy * (e - t))
                    # segment_closest_xy's closed form, squared (one square root per step)
                    gx, gy = d1x - d0x, d1y - d0y
                    vv, dot = gx * gx + gy * gy, d0x * gx + d0y * gy
                    f = min(-dot / vv, 1.0) if dot < 0.0 else 0.0
                    cx, cy = d0x + gx * f, d0y + gy * f
                    d2 = cx * cx + cy * cy
                    if d2 < best2:
                        best2, best_t = d2, a + f * (e - a)
                        # the piece's relative velocity: the track's (rotated, scaled) minus
                        # the rover's chord
                        wx, wy = (
                            (tv[j, k, 0] * c - tv[j, k, 1] * s) * sc,
                            (tv[j, k, 0] * s + tv[j, k, 1] * c) * sc,
                        )
                        best_w = math.sqrt((wx - rcx) ** 2 + (wy - rcy) ** 2)
                    s_lo, s_hi = inside_interval(d0x, d0y, gx, gy, cs)
                    if s_lo < s_hi:
                        buf[n_buf, 0], buf[n_buf, 1] = a + s_lo * (e - a), a + s_hi * (e - a)
                        n_buf += 1
                    if e >= hi or k + 2 >= n:
                        break
                    k += 1
                    a, ax, ay = e, ex_, ey_
                dist = math.sqrt(best2)
                per_obs_min[b, i] = min(per_obs_min[b, i], dist)
                if dist < min_sep[b]:
                    min_sep[b], min_sep_time[b], min_sep_obs[b] = dist, best_t, i
                    cpa_speed[b] = best_w
                elif i == min_sep_obs[b] and math.isnan(cpa_speed[b]):
                    cpa_speed[b] = best_w  # the minimum at t = 0
            x, y, vx, vy, k = _track_state(tt, txy, tv, tn, t0, scale, aff, b, j, t + dt, k)
            tracks[b, j, 0], tracks[b, j, 1], tracks[b, j, 2], tracks[b, j, 3] = x, y, vx, vy
            cursor[b, j] = k
        if n_buf > mcv:  # the tracks' time inside C_s beyond the other obstacles'
            inside_time[b] += union_length(buf, n_buf) - union_length(ivl[b], mcv)
