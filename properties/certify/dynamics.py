"""Enclosures of the simulator's compiled step: the rover, the obstacles, the separation.

Each function takes interval states (:class:`~properties.certify.interval.Iv`, one interval
per cell) and returns intervals that contain both the exact real result and the float64
result of the compiled code it mirrors, for every float state inside the input intervals:

- :func:`rover_step` encloses :func:`avo_verify.model.rover_step_xy` (no turn-rate bound):
  the heading ``tau + (psi0 - tau) q`` in its tight form, and the position integral
  ``int_0^dt (cos, sin)(tau + e1 exp(-c s)) ds`` by the same Taylor series in ``e1`` the
  simulator sums (each term integrated exactly), with a rigorous remainder after the last
  term for any ``|e1|``. The simulator sums a truncated series for ``|e1| <= 0.5`` and
  6-node Gauss-Legendre quadrature above; the difference between its float result and the
  exact integral is bounded and added (:func:`float_step_error`): round-off of every
  operation, and the Gauss-Legendre remainder
  ``(n!)^4 / ((2n + 1) ((2n)!)^3) h^(2n+1) max |f^(2n)|`` with
  ``|f^(12)| <= c^12 T_12(|e1|)`` (Faa di Bruno, ``T_12`` the Touchard polynomial) and
  ``c h < min(1, c dt)`` by the simulator's panel rule.
- :func:`wrap_angle` encloses :func:`avo_verify.geometry.wrap_angle_xy` where it is continuous
  on the interval, and reports the elements where it may jump (a decision to split on).
- :func:`segment_distance_lower` bounds from below the distance the simulator's
  :func:`avo_verify.advance.advance` records for a step (the closest point of the chord of
  relative motion).
"""

from __future__ import annotations

import math

import numpy as np

from .interval import EPS, Iv, cos, sin

__all__ = [
    "RoverStep",
    "float_step_error",
    "point_distance_upper",
    "segment_distance_lower",
    "unwrap_near",
    "wrap_angle",
    "wrap_period",
]

TWO_PI = 2.0 * np.pi  # the float constant avo_verify.geometry uses
_GL6 = math.factorial(6) ** 4 / (13 * math.factorial(12) ** 3)  # 6-node remainder constant
_STIRLING12 = (0, 1, 2047, 86526, 611501, 1379400, 1323652, 627396, 159027, 22275, 1705, 66, 1)
"""Stirling numbers of the second kind S(12, k), k = 0..12."""


def _touchard12(e: np.ndarray) -> np.ndarray:
    return np.asarray(sum(s * e**k for k, s in enumerate(_STIRLING12)))


def float_step_error(
    x_mag: np.ndarray, e_mag: np.ndarray, v: float | np.ndarray, c: float, dt: float
) -> np.ndarray:
    """Bound (m) on ``|float - exact|`` of one coordinate of one rover step.

    ``x_mag`` bounds ``|x|`` at the start (m), ``e_mag`` the heading error ``|e1|`` (rad),
    ``v`` the speed (m/s). Round-off: the position update (``x + v I``, 2 operations) and the
    sum of at most ``6 panels`` quadrature terms or 21 series terms, each term's few
    operations and libm calls (1-2 ulp), counted generously as ``64`` ulp of ``dt`` per term;
    plus the quadrature remainder where ``|e1| > 0.5`` is possible.
    """
    panels = 1.0 + np.maximum(c * dt, 2.0 * e_mag)
    terms = np.maximum(6.0 * panels, 21.0)
    roundoff = 4.0 * EPS * (x_mag + v * dt) + v * dt * 64.0 * EPS * terms
    ch12 = min(1.0, c * dt) ** 12  # a panel spans h < min(dt, 1 / c)
    quad = np.where(e_mag > 0.5, v * dt * _GL6 * ch12 * _touchard12(e_mag), 0.0)
    return roundoff + quad + 1e-300


def _term_integrals(c: float, dt: float, n_max: int) -> list[Iv]:
    """``J_n = int_0^dt exp(-n c s) ds = (1 - exp(-n c dt)) / (n c)`` for n = 0..n_max, as
    intervals (``expm1`` is within 1 ulp; widened by 1e-14 relative)."""
    out = [Iv.of(dt, dt)]
    for n in range(1, n_max + 1):
        j = -math.expm1(-n * c * dt) / (n * c)
        out.append(Iv.of(j * (1.0 - 1e-14), j * (1.0 + 1e-14)))
    return out


class RoverStep:
    """Enclosure of one exact rover step for a fixed ``c`` and ``dt`` (no turn-rate bound).

    Parameters
    ----------
    c : float
        Heading rate constant (1/s).
    dt : float
        Step (s).
    """

    N_MAX = 80

    def __init__(self, c: float, dt: float) -> None:
        self.c, self.dt = float(c), float(dt)
        self.J = _term_integrals(self.c, self.dt, self.N_MAX)
        q = math.exp(-self.c * self.dt)
        em = -math.expm1(-self.c * self.dt)
        self.q = Iv.of(q * (1.0 - 1e-14), q * (1.0 + 1e-14))
        self.em = Iv.of(em * (1.0 - 1e-14), em * (1.0 + 1e-14))

    def __call__(self, x: Iv, y: Iv, psi0: Iv, tau: Iv, v: Iv) -> tuple[Iv, Iv, Iv]:
        """``(x1, y1, psi1)`` enclosing :func:`avo_verify.model.rover_step_xy` (m, m, rad)."""
        dt = self.dt
        e1 = psi0 - tau
        E = e1.mag
        ct, st = cos(tau), sin(tau)
        ix, iy = ct * dt, st * dt
        coef = Iv.point(1.0, E.shape)
        # the largest |e1| of the batch sets the number of terms: the remainder after term N
        # is at most dt E^(N+1) / (N+1)! / (1 - E / (N+2))
        emax = float(np.max(E)) if E.size else 0.0
        n_terms = 1
        tail = dt * emax
        while n_terms < self.N_MAX and not tail < 1e-30 * dt:
            n_terms += 1
            tail *= emax / n_terms
        derivs_x = (ct, -st, -ct, st)  # cos^(n)(tau), n = 0, 1, 2, 3 mod 4
        derivs_y = (st, ct, -st, -ct)
        for n in range(1, n_terms + 1):
            coef = coef * e1 / float(n)
            a = coef * self.J[n]
            ix = ix + a * derivs_x[n % 4]
            iy = iy + a * derivs_y[n % 4]
        N = n_terms
        with np.errstate(over="ignore"):
            rem = dt * E ** (N + 1) / math.factorial(N + 1) / np.maximum(1.0 - E / (N + 2), 1e-3)
        rem = np.where(E / (N + 2) < 0.999, rem, np.inf)
        ix, iy = ix.widen(rem), iy.widen(rem)
        vmax = v.mag
        x1 = (x + v * ix).widen(float_step_error(x.mag, E, vmax, self.c, dt) * 1.0)
        y1 = (y + v * iy).widen(float_step_error(y.mag, E, vmax, self.c, dt) * 1.0)
        # psi1 = tau + e1 q = tau (1 - q) + psi0 q exactly; the float form adds at most a few
        # ulp of |tau| + |e1|
        psi1 = (tau * self.em + psi0 * self.q).widen(4.0 * EPS * (tau.mag + E) + 1e-300)
        return x1, y1, psi1


def wrap_period(a: Iv) -> tuple[np.ndarray, np.ndarray]:
    """The period ``k`` of :func:`avo_verify.geometry.wrap_angle_xy` on ``a``, and where it is
    one period for the whole interval.

    ``s = a + pi``; the float code returns ``s - pi`` on ``[0, 2 pi)`` and
    ``s % (2 pi) - pi`` elsewhere, which is ``a - 2 pi k`` with ``k = floor(s / 2 pi)``. An
    interval that meets (within a margin far above round-off) a period's end may wrap there
    (``ok`` False): a discontinuity to split on.
    """
    s_lo, s_hi = a.lo + np.pi, a.hi + np.pi
    margin = 1e-12 * (1.0 + np.abs(s_lo) + np.abs(s_hi))
    k_lo = np.floor((s_lo - margin) / TWO_PI)
    k_hi = np.floor((s_hi + margin) / TWO_PI)
    ok = (k_lo == k_hi) & a.bounded()
    return np.where(ok, k_lo, 0.0), ok


def _wrap_roundoff(k: np.ndarray, *mags: np.ndarray) -> np.ndarray:
    """Bound on the round-off of the float wrap and the operations around it (5 roundings of
    numbers at most ``sum(mags) + pi + 2 pi |k|``)."""
    return 8.0 * EPS * (sum(mags) + np.pi + TWO_PI * np.abs(k)) + 1e-300


def wrap_angle(a: Iv) -> tuple[Iv, np.ndarray]:
    """Enclosure of :func:`avo_verify.geometry.wrap_angle_xy` and where it is continuous
    (:func:`wrap_period`; the enclosure is ``[-pi, pi]`` where it is not)."""
    k, ok = wrap_period(a)
    out = (a - k * TWO_PI).widen(_wrap_roundoff(k, a.mag))
    lo = np.where(ok, out.lo, -np.pi - 1e-12)
    hi = np.where(ok, out.hi, np.pi + 1e-12)
    return Iv(lo, hi), ok


def unwrap_near(target: Iv, ref: Iv) -> tuple[Iv, np.ndarray]:
    """``ref + wrap_angle_xy(target - ref)`` (the heading law's target), in the tight form
    ``target - 2 pi k`` (exact when one period holds the whole interval) plus the float
    form's round-off: the naive ``ref + (target - ref)`` would double ``ref``'s width at
    every step, and the closed loop's enclosure would grow geometrically."""
    k, ok = wrap_period(target - ref)
    out = (target - k * TWO_PI).widen(_wrap_roundoff(k, target.mag, ref.mag))
    return out, ok


def _box_dist_lower(x: Iv, y: Iv) -> np.ndarray:
    """Lower bound on the distance from the origin to the box ``x x y`` (m)."""
    dx = np.maximum(np.maximum(x.lo, -x.hi), 0.0)
    dy = np.maximum(np.maximum(y.lo, -y.hi), 0.0)
    d = np.sqrt(dx * dx + dy * dy)
    return np.maximum(d * (1.0 - 8.0 * EPS) - 1e-300, 0.0)


def segment_distance_lower(d0x: Iv, d0y: Iv, d1x: Iv, d1y: Iv, pieces: int = 4) -> np.ndarray:
    """Lower bound (m) on ``min_s |d0 + (d1 - d0) s|``, ``s`` in [0, 1], over the boxes.

    The chord is cut into ``pieces``; the points of a piece lie in the box hull of the two
    interpolated boxes at its ends (boxes are convex), whose distance from the origin bounds
    the piece's from below. The simulator computes the point ``d0 + (d1 - d0) s`` at its float
    minimiser ``s`` with an absolute round-off of a few ulp of ``|d0| + |d1|`` (not of the
    distance: at a near-collision the float distance can be 0 where the exact one is not), so
    ``8 eps (|d0| + |d1|)`` is taken off, and the square root's ulp (``1 - 8 eps``). A second
    bound, tight for small boxes, is the centre chord's minimum less the boxes' half
    diagonals; the larger of the two is returned.
    """
    best = np.full(d0x.lo.shape, np.inf)
    ends = []
    for j in range(pieces + 1):
        s = j / pieces
        ends.append((d0x * (1.0 - s) + d1x * s, d0y * (1.0 - s) + d1y * s))
    for j in range(pieces):
        (ax, ay), (bx, by) = ends[j], ends[j + 1]
        hx = Iv(np.minimum(ax.lo, bx.lo), np.maximum(ax.hi, bx.hi))
        hy = Iv(np.minimum(ay.lo, by.lo), np.maximum(ay.hi, by.hi))
        best = np.minimum(best, _box_dist_lower(hx, hy))
    # and the centre chord's exact minimum less the boxes' half diagonals: every chord is
    # within (1 - s) r0 + s r1 <= max(r0, r1) of the centre chord at each s
    c0x, c0y = 0.5 * (d0x.lo + d0x.hi), 0.5 * (d0y.lo + d0y.hi)
    c1x, c1y = 0.5 * (d1x.lo + d1x.hi), 0.5 * (d1y.lo + d1y.hi)
    ex, ey = c1x - c0x, c1y - c0y
    ee = ex * ex + ey * ey
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.where(ee > 0.0, -(c0x * ex + c0y * ey) / ee, 0.0), 0.0, 1.0)
    centre = np.hypot(c0x + ex * t, c0y + ey * t)
    r = 0.5 * np.maximum(np.hypot(d0x.width, d0y.width), np.hypot(d1x.width, d1y.width))
    slack = 8.0 * EPS * (d0x.mag + d0y.mag + d1x.mag + d1y.mag)
    centre = centre * (1.0 - 8.0 * EPS) - r * (1.0 + 1e-12) - slack
    best = np.where(np.isfinite(centre), np.maximum(best - slack, centre), best - slack)
    return np.maximum(best, 0.0)


def point_distance_upper(dx: Iv, dy: Iv) -> np.ndarray:
    """Upper bound (m) on ``|d|`` over the box (the farthest corner), with round-off room."""
    m = np.sqrt(dx.mag**2 + dy.mag**2)
    return m * (1.0 + 8.0 * EPS) + 1e-300
