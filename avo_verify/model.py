"""The rover and obstacle models (paper eqs. 1-2) and their exact-step integrators.

Rover (paper eq. 1)::

    x' = v cos(psi),   y' = v sin(psi),   psi' = -c psi + c tau

with constant speed ``v`` (m/s), heading ``psi`` (rad, a real number: never wrapped), heading
command ``tau`` (rad) held constant over a control step, and rate constant ``c`` (1/s). An
optional turn-rate bound ``|psi'| <= omega_max`` (rad/s) saturates the heading rate; the paper
has none (``omega_max = inf``).

Integration
-----------
Under a held ``tau`` the heading has a closed form: with ``e0 = psi0 - tau``,
``psi(s) = tau + e0 exp(-c s)``. With a turn-rate bound and ``c |e0| > omega_max`` the heading
first moves at the bound, linearly, until ``|psi - tau| = omega_max / c`` (at
``t1 = (|e0| - omega_max / c) / omega_max``) and then decays exponentially from there. Both
pieces are exact. The position is the integral of ``v (cos psi(s), sin psi(s))`` over that
exact heading profile: in closed form on the saturated piece (a circular arc), in closed form
for small heading errors (a series truncated below round-off), and otherwise with
Gauss-Legendre quadrature (:data:`GAUSS_NODES` nodes per panel, a panel per time constant
``1/c`` and per half radian of turn) on the exponential piece, whose integrand is smooth, so
the kink at ``t1`` costs no accuracy. :func:`rover_step_xy` is the scalar core, compiled with
numba, that every batched call uses. The tests check it against an RK4 reference with fine
substeps (agreement to 1e-8 m per step).

Obstacles (paper eq. 2) move at constant speed and heading: their step is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import inlined_kernel, kernel

__all__ = [
    "GAUSS_NODES",
    "KMH",
    "StepResult",
    "heading_at",
    "heading_profile",
    "rover_step_xy",
    "step_obstacles",
    "step_rover",
]

KMH = 1.0 / 3.6
"""One km/h in m/s (the paper's speeds: 0.16 km/h = 0.0444 m/s, 0.1 km/h = 0.0278 m/s)."""

GAUSS_NODES = 6
SERIES_MAX_ERROR = 0.5
"""Up to this heading error (rad) a step is integrated by a closed-form series (at most
:data:`SERIES_TERMS` terms), above it by quadrature."""
SERIES_TERMS = 20
"""Terms of the series after the first (a multiple of 4): 0.5^21 / 21! < 1e-26."""
_QUARTER_ULP = 2.0**-55  # |x| < |y| 2^-55 is below a quarter ulp of y: y + x rounds to y
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GAUSS_NODES)
_GL_X01 = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W01 = 0.5 * _GL_W  # weights on [0, 1]


@dataclass(frozen=True)
class StepResult:
    """The rover state after one step, and what the step did.

    Attributes
    ----------
    state : ndarray, shape (..., 3)
        ``(x, y, psi)`` at the end of the step (m, m, rad).
    max_turn_rate : ndarray, shape (...)
        ``max |psi'|`` over the step (rad/s); it is reached at the start of the step.
    turn_effort : ndarray, shape (...)
        ``integral of psi'(s)^2 ds`` over the step (rad^2/s).
    """

    state: np.ndarray
    max_turn_rate: np.ndarray
    turn_effort: np.ndarray


@kernel
def _saturation_time(e0: float, c: float, omega_max: float) -> float:
    """Time spent at the turn-rate bound before the exponential phase (s, >= 0)."""
    if not math.isfinite(omega_max) or c * abs(e0) <= omega_max:
        return 0.0
    return (abs(e0) - omega_max / c) / omega_max


@inlined_kernel
def _series_term(n, e1, q, em, c, geo, qn, coef):  # pragma: no cover - compiled
    """Term ``n + 1`` of :func:`rover_step_xy`'s series: ``(n + 1, geo, qn, coef, integral)``
    with ``integral = e1^(n+1) / (n+1)! (1 - q^(n+1)) / ((n+1) c)``."""
    n += 1
    geo += qn
    qn *= q
    coef *= e1 / n
    return n, geo, qn, coef, coef * em * geo / (n * c)


@kernel
def heading_at(
    psi0: float, tau: float, c: float, omega_max: float, s: float
) -> tuple[float, float]:
    """Exact heading (rad) and heading rate (rad/s) at ``s`` seconds into a held-``tau`` step."""
    e0 = psi0 - tau
    sign = 1.0 if e0 > 0.0 else (-1.0 if e0 < 0.0 else 0.0)
    t1 = _saturation_time(e0, c, omega_max)
    if s < t1:
        return psi0 - sign * omega_max * s, -sign * omega_max
    e1 = sign * omega_max / c if t1 > 0.0 else e0
    decay = math.exp(-c * (s - t1))
    return tau + e1 * decay, -c * e1 * decay


@kernel
def rover_step_xy(
    x: float, y: float, psi0: float, tau: float, v: float, c: float, omega_max: float, dt: float
) -> tuple[float, float, float, float, float]:
    """One exact step of one rover: ``(x1, y1, psi1, max_turn_rate, turn_effort)``.

    Scalar core of :func:`step_rover` (units there). The saturated piece ``[0, t1]`` has a
    linear heading and its arc is integrated in closed form; the exponential piece
    ``[t1, dt]`` in closed form too while the heading error is at most
    :data:`SERIES_MAX_ERROR` (a Taylor series in the error, each term integrated exactly,
    truncated below round-off: the common case of a rover tracking its heading), else by
    Gauss-Legendre quadrature on panels that each span at most one time constant ``1/c``
    and half a radian of turn.
    """
    e0 = psi0 - tau
    sign = 1.0 if e0 > 0.0 else (-1.0 if e0 < 0.0 else 0.0)
    t1 = min(_saturation_time(e0, c, omega_max), dt)
    ix = 0.0
    iy = 0.0
    if t1 > 0.0:
        # psi(s) = psi0 - sign omega s: the exact arc of a circle
        w = sign * omega_max
        p1 = psi0 - w * t1
        ix = (math.sin(psi0) - math.sin(p1)) / w
        iy = (math.cos(p1) - math.cos(psi0)) / w
        e1 = sign * omega_max / c
    else:
        e1 = e0
    rest = dt - t1
    em = -math.expm1(-c * rest) if rest > 0.0 else 0.0  # 1 - q, without cancellation
    if rest > 0.0 and abs(e1) <= SERIES_MAX_ERROR:
        # psi(s) = tau + d(s), d = e1 exp(-c s): cos(tau + d) = sum_n d^n/n! cos^(n)(tau), and
        # each int_0^rest d(s)^n ds = e1^n (1 - q^n) / (n c) in closed form (q = exp(-c rest));
        # 1 + SERIES_TERMS terms reach round-off for |e1| <= 0.5 rad (the next is < 1e-26
        # rest); the sum stops at the first term below a quarter ulp of both partial sums:
        # each later term is smaller still (by a factor of at most 2 |e1| / n), so none of
        # them could move a bit. Up to 0.5 rad the series is cheaper than the 6-node
        # quadrature (6 exp and 6 sincos), which a bound of 0.05 rad left to a share of the
        # paper's AVO steps
        ct, st = math.cos(tau), math.sin(tau)
        q = 1.0 - em
        geo = 0.0  # 1 + q + ... + q^(n-1), so 1 - q^n = em * geo
        qn = 1.0
        coef = 1.0  # e1^n / n!
        jx = rest * ct
        jy = rest * st
        # the derivatives of cos repeat every 4 terms (cos, -sin, -cos, sin; of sin: sin, cos,
        # -sin, -cos): the loop runs over groups of 4 with the signs written out, which LLVM
        # compiles without a branch per term (the loop over n with n % 4 was not unrolled)
        n = 0
        for _ in range(SERIES_TERMS // 4):
            n, geo, qn, coef, integral = _series_term(n, e1, q, em, c, geo, qn, coef)
            if abs(integral) < min(abs(jx), abs(jy)) * _QUARTER_ULP:
                break
            jx -= integral * st
            jy += integral * ct
            n, geo, qn, coef, integral = _series_term(n, e1, q, em, c, geo, qn, coef)
            if abs(integral) < min(abs(jx), abs(jy)) * _QUARTER_ULP:
                break
            jx -= integral * ct
            jy -= integral * st
            n, geo, qn, coef, integral = _series_term(n, e1, q, em, c, geo, qn, coef)
            if abs(integral) < min(abs(jx), abs(jy)) * _QUARTER_ULP:
                break
            jx += integral * st
            jy -= integral * ct
            n, geo, qn, coef, integral = _series_term(n, e1, q, em, c, geo, qn, coef)
            if abs(integral) < min(abs(jx), abs(jy)) * _QUARTER_ULP:
                break
            jx += integral * ct
            jy += integral * st
        ix += jx
        iy += jy
    elif rest > 0.0:
        # a panel spans at most one time constant and half a radian of turn
        turn = abs(e1) * em
        panels = 1 + int(max(c * rest, 2.0 * turn))
        h = rest / panels
        for j in range(panels):
            for k in range(GAUSS_NODES):
                p = tau + e1 * math.exp(-c * h * (j + _GL_X01[k]))
                ix += h * _GL_W01[k] * math.cos(p)
                iy += h * _GL_W01[k] * math.sin(p)
    psi1, _ = heading_at(psi0, tau, c, omega_max, dt)
    rate0 = min(c * abs(e0), omega_max)
    effort = omega_max * omega_max * t1 if t1 > 0.0 else 0.0
    effort += 0.5 * c * e1 * e1 * (em * (2.0 - em))  # 1 - q^2 = (1 - q)(1 + q): one expm1
    return x + v * ix, y + v * iy, psi1, rate0, effort


@kernel
def _step_flat(
    state: np.ndarray,
    tau: np.ndarray,
    v: np.ndarray,
    c: np.ndarray,
    omega: np.ndarray,
    dt: float,
    out: np.ndarray,
    rate: np.ndarray,
    effort: np.ndarray,
) -> None:
    for i in range(state.shape[0]):
        x1, y1, p1, r, e = rover_step_xy(
            state[i, 0], state[i, 1], state[i, 2], tau[i], v[i], c[i], omega[i], dt
        )
        out[i, 0], out[i, 1], out[i, 2] = x1, y1, p1
        rate[i], effort[i] = r, e


def heading_profile(
    psi0: np.ndarray,
    tau: np.ndarray,
    c: np.ndarray,
    omega_max: np.ndarray,
    s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact heading and heading rate at time ``s`` into a step with held command ``tau``.

    Parameters
    ----------
    psi0 : ndarray
        Heading at the start of the step (rad).
    tau : ndarray
        Held heading command (rad).
    c : ndarray
        Heading rate constant (1/s), > 0.
    omega_max : ndarray
        Turn-rate bound (rad/s); ``inf`` for none.
    s : ndarray
        Time into the step (s), broadcastable against the others.

    Returns
    -------
    psi, rate : ndarray
        Heading (rad) and heading rate (rad/s) at ``s``.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (psi0, tau, c, omega_max, s)))
    flat = [a.ravel() for a in arrs]
    psi = np.empty(flat[0].size)
    rate = np.empty(flat[0].size)
    for i in range(psi.size):
        psi[i], rate[i] = heading_at(*(float(a[i]) for a in flat))
    return psi.reshape(arrs[0].shape), rate.reshape(arrs[0].shape)


def step_rover(
    state: np.ndarray,
    tau: np.ndarray,
    *,
    speed: np.ndarray,
    c: np.ndarray,
    omega_max: np.ndarray,
    dt: float,
) -> StepResult:
    """Advance rover states by one step of ``dt`` seconds under held commands ``tau``.

    Parameters
    ----------
    state : ndarray, shape (..., 3)
        ``(x, y, psi)`` (m, m, rad).
    tau : ndarray, shape (...)
        Heading commands (rad), held over the step.
    speed, c, omega_max : ndarray, shape (...) or scalar
        Speed (m/s), heading rate constant (1/s), turn-rate bound (rad/s, ``inf`` for none).
    dt : float
        Step length (s), > 0.

    Returns
    -------
    StepResult
        New states and the step's turn-rate maximum and turning effort.
    """
    state = np.asarray(state, dtype=float)
    lead = state.shape[:-1]
    tau, speed, c, omega_max = (
        np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), lead)).ravel()
        for a in (tau, speed, c, omega_max)
    )
    flat = np.ascontiguousarray(state.reshape(-1, 3))
    out = np.empty_like(flat)
    rate = np.empty(flat.shape[0])
    effort = np.empty(flat.shape[0])
    _step_flat(flat, tau, speed, c, omega_max, float(dt), out, rate, effort)
    return StepResult(out.reshape(state.shape), rate.reshape(lead), effort.reshape(lead))


def step_obstacles(obstacles: np.ndarray, dt: float) -> np.ndarray:
    """Advance constant-velocity obstacles ``(..., 4)`` = (x, y, vx, vy) by ``dt`` seconds."""
    out = np.array(obstacles, dtype=float, copy=True)
    out[..., 0:2] += out[..., 2:4] * dt
    return out
