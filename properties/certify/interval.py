"""Interval arithmetic with outward rounding, vectorised over cells.

An :class:`Iv` holds two float64 arrays ``lo <= hi`` of one shape: one interval per cell of a
branch-and-bound batch. Every operation returns an interval that contains the exact real
result for every choice of real operands in the operand intervals, *and* the float64 result
the ordinary simulator computes from any float operands in them:

- ``+ - * /`` and ``sqrt`` are correctly rounded in IEEE 754 (round to nearest), so the
  nearest-rounded endpoint is within half an ulp of the exact one; moving it one ulp outward
  (``np.nextafter``) encloses both the exact value and every rounded one (rounding is monotone).
  numpy has no control of the rounding mode, and neither has numba, which is why the
  endpoints are widened after each operation rather than computed rounded down and up.
- ``sin``, ``cos``, ``exp``, ``expm1``, ``atan2`` are not correctly rounded. glibc documents
  errors of at most 1-2 ulp for them on x86-64, and numpy's own SIMD loops claim at most 4 ulp;
  the endpoints are widened by :data:`TRANSCENDENTAL_ULPS` ulp (relative) plus a few of the
  smallest subnormals (absolute), which covers the error of the function that computed the
  endpoint and of the one the simulator calls. The tests check every primitive against
  python-flint's ``arb`` balls on drawn inputs, edges included.

Hand-written rather than a library: the interval packages for Python (``mpmath.iv``,
``pyinterval``) work on one scalar interval at a time in Python objects, a thousand times too
slow for a closed loop of 3600 steps over thousands of cells; this is the numpy form of the
same outward-rounded operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EPS", "TRANSCENDENTAL_ULPS", "Iv", "atan2", "cos", "exp", "hull", "sin", "sqrt"]

EPS = float(np.finfo(float).eps)
"""2^-52: the relative spacing of float64 at 1."""
TRANSCENDENTAL_ULPS = 8.0
"""Relative widening (in units of ``EPS``) of the transcendental functions' endpoints."""
_TINY = 4.0 * 5e-324  # four subnormals: absolute widening next to zero
_INF = math.inf


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -_INF)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, _INF)


def _wide_down(x: np.ndarray) -> np.ndarray:
    """``x`` moved down by :data:`TRANSCENDENTAL_ULPS` ulp and a few subnormals."""
    return _down(x - (np.abs(x) * (TRANSCENDENTAL_ULPS * EPS) + _TINY))


def _wide_up(x: np.ndarray) -> np.ndarray:
    return _up(x + (np.abs(x) * (TRANSCENDENTAL_ULPS * EPS) + _TINY))


@dataclass(frozen=True)
class Iv:
    """Intervals ``[lo, hi]``, one per element (float64 arrays of one shape).

    NaN endpoints never arise from finite operands except through ``inf - inf``; an interval
    with a NaN endpoint is treated as unbounded by :meth:`bounded`.
    """

    lo: np.ndarray
    hi: np.ndarray

    @staticmethod
    def point(x: np.ndarray | float, shape: tuple[int, ...] | None = None) -> Iv:
        """The degenerate interval ``[x, x]`` (broadcast to ``shape``)."""
        a = np.asarray(x, dtype=float)
        if shape is not None:
            a = np.broadcast_to(a, shape)
        a = np.array(a, dtype=float)
        return Iv(a, a.copy())

    @staticmethod
    def of(lo: np.ndarray | float, hi: np.ndarray | float) -> Iv:
        """``[lo, hi]`` as float arrays (no widening: exact endpoints)."""
        lo_a, hi_a = np.broadcast_arrays(np.asarray(lo, float), np.asarray(hi, float))
        return Iv(np.array(lo_a), np.array(hi_a))

    @property
    def width(self) -> np.ndarray:
        return self.hi - self.lo

    @property
    def mag(self) -> np.ndarray:
        """``max |x|`` over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def bounded(self) -> np.ndarray:
        """Elements with finite endpoints."""
        return np.isfinite(self.lo) & np.isfinite(self.hi)

    def __getitem__(self, idx) -> Iv:
        return Iv(self.lo[idx], self.hi[idx])

    def __neg__(self) -> Iv:
        return Iv(-self.hi, -self.lo)

    def __add__(self, o: Iv | float) -> Iv:
        o = _as_iv(o)
        return Iv(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __sub__(self, o: Iv | float) -> Iv:
        o = _as_iv(o)
        return Iv(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, o: float) -> Iv:
        return _as_iv(o) - self

    def __mul__(self, o: Iv | float) -> Iv:
        o = _as_iv(o)
        p = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
        hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
        return Iv(_down(lo), _up(hi))

    __rmul__ = __mul__

    def __truediv__(self, o: Iv | float) -> Iv:
        o = _as_iv(o)
        zero = (o.lo <= 0.0) & (o.hi >= 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            p = (self.lo / o.lo, self.lo / o.hi, self.hi / o.lo, self.hi / o.hi)
        lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
        hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
        lo = np.where(zero, -_INF, _down(lo))
        hi = np.where(zero, _INF, _up(hi))
        return Iv(lo, hi)

    def sqr(self) -> Iv:
        """``x * x`` with the dependency kept (``[0, ...]`` when the interval holds 0)."""
        a, b = self.lo * self.lo, self.hi * self.hi
        straddle = (self.lo < 0.0) & (self.hi > 0.0)
        lo = np.where(straddle, 0.0, _down(np.minimum(a, b)))
        return Iv(np.maximum(lo, 0.0), _up(np.maximum(a, b)))

    def abs(self) -> Iv:
        lo = np.where(self.lo > 0.0, self.lo, np.where(self.hi < 0.0, -self.hi, 0.0))
        return Iv(lo, self.mag)

    def widen(self, r: np.ndarray | float) -> Iv:
        """``[lo - r, hi + r]`` (``r >= 0``), rounded outward."""
        return Iv(_down(self.lo - r), _up(self.hi + r))


def _as_iv(x: Iv | float | np.ndarray) -> Iv:
    return x if isinstance(x, Iv) else Iv.point(x)


def hull(a: Iv, b: Iv) -> Iv:
    """The smallest interval containing both."""
    return Iv(np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi))


def where(mask: np.ndarray, a: Iv, b: Iv) -> Iv:
    """Elementwise ``a if mask else b``."""
    return Iv(np.where(mask, a.lo, b.lo), np.where(mask, a.hi, b.hi))


def sqrt(x: Iv) -> Iv:
    """``sqrt`` of the non-negative part (negative endpoints clip to 0)."""
    lo = np.maximum(_down(np.sqrt(np.maximum(x.lo, 0.0))), 0.0)
    return Iv(lo, _up(np.sqrt(np.maximum(x.hi, 0.0))))


def exp(x: Iv) -> Iv:
    return Iv(np.maximum(_wide_down(np.exp(x.lo)), 0.0), _wide_up(np.exp(x.hi)))


def _sin_cos(x: Iv, phase: float) -> Iv:
    """``sin(x + phase)`` for ``phase`` 0 (sin) or pi/2 (cos), by range analysis.

    The extremes are at the endpoints or at the critical points ``pi/2 + k pi - phase``;
    a critical point that may lie in the interval (tested with a margin, since pi is not a
    float) puts +-1 in the result, which is sound whether or not it really lies inside.
    """
    fn = np.sin if phase == 0.0 else np.cos
    a, b = fn(x.lo), fn(x.hi)
    lo = _wide_down(np.minimum(a, b))
    hi = _wide_up(np.maximum(a, b))
    # index of critical points: t = (x + phase) / pi - 1/2; maxima at even k, minima at odd
    with np.errstate(invalid="ignore"):
        t_lo = (x.lo + phase) / math.pi - 0.5
        t_hi = (x.hi + phase) / math.pi - 0.5
    slack = 1e-9 + 4.0 * EPS * np.maximum(np.abs(t_lo), np.abs(t_hi))
    k0 = np.ceil(t_lo - slack)
    k1 = np.floor(t_hi + slack)
    wide = ~np.isfinite(t_lo) | ~np.isfinite(t_hi) | (k1 - k0 >= 2)
    has = k1 >= k0
    # with at most two candidates k0, k0 + 1 (both in range when k1 = k0 + 1)
    even0 = np.mod(k0, 2.0) == 0.0
    has_max = wide | (has & (even0 | (k1 > k0)))
    has_min = wide | (has & (~even0 | (k1 > k0)))
    hi = np.where(has_max, 1.0, np.minimum(hi, 1.0))
    lo = np.where(has_min, -1.0, np.maximum(lo, -1.0))
    return Iv(lo, hi)


def sin(x: Iv) -> Iv:
    return _sin_cos(x, 0.0)


def cos(x: Iv) -> Iv:
    return _sin_cos(x, 0.5 * math.pi)


def atan2(y: Iv, x: Iv) -> tuple[Iv, np.ndarray]:
    """``atan2(y, x)`` over the box ``y x x``, and where it is continuous on the box.

    Returns ``(angle, ok)``: on boxes that contain neither the origin nor a point of the branch
    cut (``x <= 0``, ``y = 0``), the angle's extremes are at the corners; elsewhere the result
    is ``[-pi, pi]`` (widened) and ``ok`` is False, a discontinuity the caller must split on.
    """
    cut = (x.lo <= 0.0) & (y.lo <= 0.0) & (y.hi >= 0.0)
    c = [np.arctan2(yy, xx) for yy in (y.lo, y.hi) for xx in (x.lo, x.hi)]
    lo = np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))
    hi = np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))
    lo = np.where(cut, -math.pi, lo)
    hi = np.where(cut, math.pi, hi)
    return Iv(_wide_down(lo), _wide_up(hi)), ~cut
