"""A rover that can brake: the exact step of the paper's heading law with a varying speed.

The model (the paper's eq. 1 with the speed as a state)::

    x' = v cos(psi),   y' = v sin(psi),   psi' = -c psi + c tau  (|psi'| <= omega_max)
    v' = a,            |a| <= accel_max,  0 <= v <= max_speed

Over one step the heading command ``tau`` and the speed command ``u`` are held. The speed
moves towards ``u* = clip(u, 0, max_speed)`` at the bound ``accel_max`` (m/s^2) until it
gets there (at ``t_a = |u* - v0| / accel_max``, or never within the step) and is constant
after: ``v(s) = v1 - a (t_a - s)`` on ``[0, t_a]``, ``v1`` on ``[t_a, dt]``. The heading does
not depend on the speed; its exact profile is :func:`avo_verify.model.heading_at`.

Exact position
--------------
The displacement is ``int_0^dt v(s) e(psi(s)) ds`` with ``e = (cos, sin)``. Written as

    v1 int_0^dt e(psi(s)) ds  -  a int_0^t_a (t_a - s) e(psi(s)) ds

the first term is the constant-speed step of :func:`avo_verify.model.rover_step_xy` at speed
``v1`` (closed forms and its quadrature, exact to round-off) and the second, the speed
deficit while accelerating, is a polynomial times the smooth heading profile on each piece
(split at the turn-rate saturation time), integrated by Gauss-Legendre quadrature on panels
that each span at most one time constant ``1 / c`` and half a radian of turn, as
:func:`~avo_verify.model.rover_step_xy` does. A step with ``u* = v0`` has no second term and
gives :func:`~avo_verify.model.rover_step_xy`'s numbers bit for bit. The tests check the step
against ``scipy.integrate.solve_ivp`` (DOP853, ``rtol = 1e-12``).

Hand-written, not an ODE solver: the step runs inside the compiled loops, and the closed
forms make it exact rather than tolerance-bound.

A scenario asks for this rover with ``rover.model = "unicycle"`` (``docs/worlds.md``); the
simulator's step-by-step loop then moves it with :func:`advance_unicycle` under the
controller's optional speed command (:func:`speed_command`); the fused loop does not.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .advance import step_episode
from .controller import ControlOutput, checked_command
from .model import GAUSS_NODES, heading_at, rover_step_xy

__all__ = ["MODELS", "advance_unicycle", "speed_command", "speed_profile", "unicycle_step_xy"]

MODELS: tuple[str, ...] = ("constant-speed", "unicycle")
"""The values of ``rover.model``: the paper's constant speed (default) and the braking rover."""

_X, _W = np.polynomial.legendre.leggauss(GAUSS_NODES)
_NODES = 0.5 * (_X + 1.0)  # Gauss-Legendre nodes and weights on [0, 1]
_WEIGHTS = 0.5 * _W


@kernel
def _turn_limited_time(e0: float, c: float, omega_max: float) -> float:
    """Time (s) the heading spends at the turn-rate bound before it decays exponentially."""
    if not math.isfinite(omega_max) or c * abs(e0) <= omega_max:
        return 0.0
    return (abs(e0) - omega_max / c) / omega_max


@kernel
def speed_profile(
    v0: float, u: float, accel_max: float, max_speed: float, dt: float
) -> tuple[float, float, float]:
    """``(a, t_a, v1)``: the acceleration (m/s^2) held for ``t_a`` (s, <= dt) and the speed at
    the end of the step (m/s), from ``v0`` towards ``clip(u, 0, max_speed)``."""
    target = min(max(u, 0.0), max_speed)
    dv = target - v0
    if dv == 0.0 or accel_max <= 0.0:
        return 0.0, 0.0, v0
    a = accel_max if dv > 0.0 else -accel_max
    ta = abs(dv) / accel_max
    if ta < dt:
        return a, ta, target
    return a, dt, min(max(v0 + a * dt, 0.0), max_speed)


@kernel
def unicycle_step_xy(
    x: float,
    y: float,
    psi0: float,
    tau: float,
    v0: float,
    u: float,
    accel_max: float,
    max_speed: float,
    c: float,
    omega_max: float,
    dt: float,
) -> tuple[float, float, float, float, float, float]:
    """One exact step: ``(x1, y1, psi1, v1, max_turn_rate, turn_effort)``.

    Parameters
    ----------
    x, y, psi0 : float
        Start position (m) and heading (rad).
    tau, u : float
        Held heading command (rad) and speed command (m/s).
    v0 : float
        Start speed (m/s), in ``[0, max_speed]``.
    accel_max, max_speed : float
        Acceleration bound (m/s^2) and top speed (m/s).
    c, omega_max, dt : float
        Heading rate constant (1/s), turn-rate bound (rad/s, inf: none), step (s).
    """
    a, ta, v1 = speed_profile(v0, u, accel_max, max_speed, dt)
    x1, y1, psi1, rate, effort = rover_step_xy(x, y, psi0, tau, v1, c, omega_max, dt)
    if ta <= 0.0:
        return x1, y1, psi1, v1, rate, effort
    if ta >= dt:  # the speed ramps over the whole step: v(s) = v0 + a s
        a = (v1 - v0) / dt  # the same as a unless clipped by round-off
        ta = dt
    t1 = min(_turn_limited_time(psi0 - tau, c, omega_max), ta)
    cx = 0.0
    cy = 0.0
    lo = 0.0
    for piece in range(2):
        hi = t1 if piece == 0 else ta
        if hi <= lo:
            continue
        p_lo, _ = heading_at(psi0, tau, c, omega_max, lo)
        p_hi, _ = heading_at(psi0, tau, c, omega_max, hi)
        panels = 1 + int(max(c * (hi - lo), 2.0 * abs(p_hi - p_lo)))
        h = (hi - lo) / panels
        for j in range(panels):
            for k in range(GAUSS_NODES):
                s = lo + h * (j + _NODES[k])
                p, _ = heading_at(psi0, tau, c, omega_max, s)
                w = h * _WEIGHTS[k] * (ta - s)
                cx += w * math.cos(p)
                cy += w * math.sin(p)
        lo = hi
    return x1 - a * cx, y1 - a * cy, psi1, v1, rate, effort


@kernel
def advance_unicycle(
    state,
    speed_now,
    u,
    accel_max,
    max_speed,
    obstacles,
    tau,
    mode,
    prev_mode,
    first,
    active,
    rover,
    dt,
    t,
    metrics,
    arrive,
    s_end_out,
):  # pragma: no cover - compiled; tested through simulate()
    """:func:`avo_verify.advance.advance` for the braking rover: the rover moves by
    :func:`unicycle_step_xy` from its current speed ``speed_now`` (B,) under the speed
    command ``u`` (B,) (m/s), and ``speed_now`` receives the speed at the end of the step;
    the goal entry, the continuous separation and every metric are the same body
    (:func:`avo_verify.advance.step_episode`). A test runs both kernels on the same motion
    (a unicycle rover commanded to keep its speed) and requires equal numbers, bit for bit.
    """
    c, omega = rover[1], rover[2]
    B = obstacles.shape[0]
    for b in range(B):
        arrive[b] = False
        if not active[b]:
            continue
        x0, y0, psi0, v0 = state[b, 0], state[b, 1], state[b, 2], speed_now[b]
        x1, y1, p1, v1, rate, eff = unicycle_step_xy(
            x0, y0, psi0, tau[b], v0, u[b], accel_max[b], max_speed[b], c[b], omega[b], dt
        )
        speed_now[b] = v1
        vrx, vry = v0 * math.cos(psi0), v0 * math.sin(psi0)
        step_episode(
            b, x0, y0, x1, y1, p1, vrx, vry, rate, eff, state, obstacles, mode, prev_mode,
            first, rover, dt, t, metrics, arrive, s_end_out,
        )  # fmt: skip


def speed_command(
    out: ControlOutput, b: int, active: np.ndarray, name: str, current: np.ndarray
) -> np.ndarray:
    """The speed commands (m/s) of a step of the braking rover: the controller's, or the
    current speed where it gives none."""
    if out.speed is None:
        return current.copy()
    u = checked_command(out.speed, b, active, name, "speed")
    return np.ascontiguousarray(np.where(active, u, current))
