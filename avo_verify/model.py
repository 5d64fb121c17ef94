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
pieces are exact. The position is the integral of ``v (cos psi(s), sin psi(s))`` over the exact
heading profile, computed with Gauss-Legendre quadrature on each smooth piece separately
(:data:`GAUSS_NODES` nodes each, so the kink at ``t1`` costs no accuracy). For the smooth,
slowly varying integrands of a rover step this is accurate to round-off; the tests check it
against an RK4 reference with fine substeps.

Obstacles (paper eq. 2) move at constant speed and heading: their step is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GAUSS_NODES",
    "KMH",
    "StepResult",
    "heading_profile",
    "step_obstacles",
    "step_rover",
]

KMH = 1.0 / 3.6
"""One km/h in m/s (the paper's speeds: 0.16 km/h = 0.0444 m/s, 0.1 km/h = 0.0278 m/s)."""

GAUSS_NODES = 8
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


def _saturation(e0: np.ndarray, c: np.ndarray, omega_max: np.ndarray) -> np.ndarray:
    """Time spent at the turn-rate bound before the exponential phase (s, >= 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.abs(e0) - omega_max / c) / omega_max
    return np.where(np.isfinite(t1) & (t1 > 0.0), t1, 0.0)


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
    psi0, tau, c, omega_max, s = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (psi0, tau, c, omega_max, s))
    )
    e0 = psi0 - tau
    sign = np.sign(e0)
    t1 = _saturation(e0, c, omega_max)
    in_sat = s < t1
    # after saturation the error is exactly omega_max / c in size
    e1 = np.where(t1 > 0.0, sign * np.divide(omega_max, c, where=t1 > 0.0, out=np.ones_like(c)), e0)
    decay = np.exp(-c * np.maximum(s - t1, 0.0))
    psi_exp = tau + e1 * decay
    rate_exp = -c * e1 * decay
    psi_sat = psi0 - sign * np.where(in_sat, omega_max, 0.0) * s
    psi = np.where(in_sat, psi_sat, psi_exp)
    rate = np.where(in_sat, -sign * np.where(in_sat, omega_max, 0.0), rate_exp)
    return psi, rate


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
    x, y, psi0 = state[..., 0], state[..., 1], state[..., 2]
    tau, speed, c, omega_max = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (tau, speed, c, omega_max))
    )
    e0 = psi0 - tau
    t1 = np.minimum(_saturation(e0, c, omega_max), dt)
    # Gauss-Legendre on [0, t1] and on [t1, dt]; nodes on a new trailing axis
    lengths = (t1, dt - t1)
    starts = (np.zeros_like(t1), t1)
    ix = np.zeros_like(x)
    iy = np.zeros_like(y)
    ex = (psi0[..., None], tau[..., None], c[..., None], omega_max[..., None])
    for start, length in zip(starts, lengths, strict=True):
        s = start[..., None] + length[..., None] * _GL_X01
        ps, _ = heading_profile(*ex, s)
        ix = ix + length * (np.cos(ps) @ _GL_W01)
        iy = iy + length * (np.sin(ps) @ _GL_W01)
    psi_end, _ = heading_profile(psi0, tau, c, omega_max, np.full_like(psi0, dt))
    new_state = np.stack([x + speed * ix, y + speed * iy, psi_end], axis=-1)

    rate0 = np.minimum(c * np.abs(e0), omega_max)
    # effort: omega^2 t1 on the saturated piece, c e1^2 (1 - exp(-2 c T)) / 2 on the rest
    e1 = np.where(t1 > 0.0, np.minimum(np.abs(e0), omega_max / c), np.abs(e0))
    effort = np.where(t1 > 0.0, omega_max, 0.0) ** 2 * t1 + 0.5 * c * e1**2 * (
        -np.expm1(-2.0 * c * (dt - t1))
    )
    return StepResult(new_state, rate0, effort)


def step_obstacles(obstacles: np.ndarray, dt: float) -> np.ndarray:
    """Advance constant-velocity obstacles ``(..., 4)`` = (x, y, vx, vy) by ``dt`` seconds."""
    out = np.array(obstacles, dtype=float, copy=True)
    out[..., 0:2] += out[..., 2:4] * dt
    return out
