"""Native numpy robustness engine for discrete-time Signal Temporal Logic (STL).

Signals are numpy arrays of shape ``(..., T)`` sampled at the times ``t`` (shape ``(T,)``,
uniform step ``dt``, seconds). Leading dimensions (episodes, seeds, ...) are evaluated in
one vectorised pass. A formula's *robustness* is a signal of the same shape ``(..., T)``;
its value at a sample says by how much (in the units of the signals) the formula holds
(``> 0``) or is violated (``< 0``) from that sample on. The robustness of a whole trace is
the value at the first sample (:meth:`Formula.evaluate`).

Example
-------
A property is written in Python by composing signals, comparisons and temporal operators:

>>> import numpy as np
>>> from properties.stl import Signal, always, eventually
>>> sep, goal = Signal("sep"), Signal("goal")
>>> spec = always(sep >= 5.0) & eventually(goal <= 1.0, interval=(0.0, 10.0))
>>> t = np.arange(4) * 0.5                                  # s
>>> sig = {"sep": np.array([[9.0, 7.0, 6.0, 8.0], [9.0, 4.0, 6.0, 8.0]]),  # m
...        "goal": np.array([[5.0, 3.0, 0.5, 0.2], [5.0, 3.0, 2.0, 2.0]])}  # m
>>> spec.evaluate(sig, t)
array([ 0.8, -1. ])
>>> spec.to_rtamt()
'always(sep >= 5.0) and eventually[0:10](goal <= 1.0)'
>>> always((sep >= 5.0) & eventually(goal <= 1.0, (0, 10))).to_rtamt()
'always((sep >= 5.0) and eventually[0:10](goal <= 1.0))'

Semantics (quantitative, discrete time)
----------------------------------------
* ``x >= c`` and ``x > c`` have robustness ``x - c``; ``x <= c`` and ``x < c`` have
  ``c - x`` (strictness only matters to the Boolean semantics, :meth:`Formula.satisfied`).
* ``~phi`` is ``-phi``; ``phi & psi`` is ``min``; ``phi | psi`` is ``max``;
  ``phi.implies(psi)`` is ``max(-phi, psi)``.
* ``always(phi, (a, b))`` at sample ``k`` is the minimum of ``phi`` over the samples ``j``
  with ``t_j - t_k`` in ``[a, b]`` (seconds); ``eventually`` is the maximum. ``interval=None``
  means ``[0, inf)``, i.e. to the end of the trace; ``b`` may also be ``math.inf``.
  The window is converted to sample offsets ``[ceil(a / dt), floor(b / dt)]`` (with a
  ``1e-9`` relative tolerance, so ``0.3 / 0.1`` counts as exactly 3).
* ``until(phi, psi, (a, b))`` at ``k`` is ``max`` over offsets ``m`` in the window of
  ``min(psi[k + m], min(phi[k], ..., phi[k + m - 1]))``: ``phi`` must hold from ``k`` up to,
  but not including, the sample where ``psi`` holds (``psi`` at offset 0 suffices).
* **End of trace.** Windows that run past the last sample are truncated to the samples that
  exist; a window with no sample left gives ``+inf`` for ``always`` and ``-inf`` for
  ``eventually`` / ``until``. This is exactly what RTAMT 0.4.10's discrete-time offline
  monitor (``StlDiscreteTimeOfflineSpecification``) computes: its ``visitTimedAlways`` pads
  with ``+inf``, ``visitTimedEventually`` and ``visitTimedUntil`` with ``-inf``, and its
  unbounded operators are reverse cumulative min / max.
* **Valid mask.** ``valid`` (bool, broadcastable to ``(..., T)``) marks the samples that
  belong to the trace; an episode that ended at sample ``k`` has ``valid[k + 1:]`` False.
  Temporal operators ignore invalid samples (they are replaced by the neutral element
  ``+inf`` for minima, ``-inf`` for maxima), so for a mask that is True on a prefix of
  length ``n`` the robustness on ``[..., :n]`` equals that of the trace cut to ``n`` samples.
  Values *at* invalid samples carry no meaning; signals may be NaN there (for instance
  NaN-padded episodes), but NaN at a valid sample is an error.

Algorithms
----------
No Python loop runs over samples. Unbounded ``always`` / ``eventually`` are reverse
cumulative ``np.minimum.accumulate`` / ``np.maximum.accumulate`` on the flipped time axis,
shifted by the lower bound. Bounded windows use :func:`scipy.ndimage.minimum_filter1d` /
``maximum_filter1d`` (van Herk / Gil-Werman style, ``O(T)`` per trace whatever the window
length, implemented in C and applied along the last axis of the whole batch) with
``origin = -(size // 2)`` so that the window is one-sided, ``[k, k + size - 1]``, and
``cval = +-inf`` to truncate at the trace end; the result is then shifted by the lower bound.
Unbounded ``until`` is the backward recurrence ``u[k] = max(psi[k], min(phi[k], u[k + 1]))``,
computed as a parallel suffix scan (``ceil(log2 T)`` vectorised doubling steps) because the
maps ``x -> max(p, min(q, x))`` are closed under composition. Bounded ``until`` then follows
from the exact identity (valid in any totally ordered set, by thresholding the Boolean one)
``phi U[a,b] psi = min(always[0,a-dt] phi, shift_a(phi U psi), eventually[a,b] psi)``.

The Boolean semantics (:meth:`Formula.satisfied`) is computed independently, with prefix
counts instead of sliding extrema, so that the two can check each other.
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from . import STL_NAMES  # the names the package re-exports, listed once there

__all__ = ["RTAMT_RESERVED", "Interval", "Signals", *STL_NAMES]

Interval = tuple[float, float]
"""A time window ``(a, b)`` relative to the current sample, in seconds; ``b`` may be inf."""

Signals = Mapping[str, np.ndarray]
"""Signal name to samples of shape ``(..., T)``, each in the signal's own units (m, m/s, ...)."""

ComparisonOp = Literal[">=", "<=", ">", "<"]

#: Names that RTAMT 0.4.10's lexer takes as keywords (operators, aliases such as ``G``, ``F``,
#: ``U``, time units, type names) or that clash with its ``'time'`` input column; a signal
#: with such a name can be evaluated here but not exported with :meth:`Formula.to_rtamt`.
RTAMT_RESERVED: frozenset[str] = frozenset(
    "G F X U W H O S Y always eventually next prev once historically since until unless not "
    "and or implies iff xor rise fall true false TRUE FALSE abs sqrt exp pow s ms us ns ps "
    "topic import input output internal const real float long complex int bool assertion "
    "specification from time".split()
)

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_REL_TOL = 1e-9  # relative tolerance when converting interval bounds to sample offsets
_DT_RTOL = 1e-6  # relative tolerance on the uniformity of the time grid


# --------------------------------------------------------------------------------------
# Trace context
# --------------------------------------------------------------------------------------


class _Trace:
    """Signals broadcast to a common shape ``(..., T)``, the time step and the valid mask."""

    def __init__(
        self,
        formula: Formula,
        signals: Signals,
        t: np.ndarray,
        valid: np.ndarray | None,
    ) -> None:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"t must be a non-empty 1-D array of times, got shape {t.shape}")
        self.T = t.size
        self.dt: float | None = None
        if self.T >= 2:
            steps = np.diff(t)
            dt = (t[-1] - t[0]) / (self.T - 1)
            if not (np.isfinite(dt) and dt > 0 and np.allclose(steps, dt, rtol=_DT_RTOL, atol=0)):
                raise ValueError("t must be strictly increasing with a uniform step")
            self.dt = float(dt)

        names = sorted(formula.signals())
        arrays: dict[str, np.ndarray] = {}
        for name in names:
            if name not in signals:
                raise KeyError(f"signal {name!r} is read by the formula but was not given")
            arr = np.asarray(signals[name], dtype=float)
            if arr.ndim == 0 or arr.shape[-1] != self.T:
                raise ValueError(
                    f"signal {name!r} has shape {arr.shape}; its last axis must have len(t)="
                    f"{self.T}"
                )
            arrays[name] = arr
        shapes = [a.shape for a in arrays.values()]
        if valid is not None:
            valid_arr = np.asarray(valid)
            if valid_arr.dtype != np.bool_:
                raise TypeError(f"valid must be a bool array, got dtype {valid_arr.dtype}")
            if valid_arr.ndim == 0 or valid_arr.shape[-1] != self.T:
                raise ValueError(f"valid has shape {valid_arr.shape}; last axis must be {self.T}")
            shapes.append(valid_arr.shape)
        self.shape: tuple[int, ...] = np.broadcast_shapes(*shapes) if shapes else (self.T,)
        self.signals = {k: np.broadcast_to(v, self.shape) for k, v in arrays.items()}
        self.valid: np.ndarray | None = None
        if valid is not None:
            v = np.broadcast_to(valid_arr, self.shape)
            if not v.all():
                self.valid = v
        for name, arr in self.signals.items():
            bad = np.isnan(arr) if self.valid is None else np.isnan(arr) & self.valid
            if bad.any():
                raise ValueError(f"signal {name!r} is NaN at a valid sample")

    def offsets(self, interval: Interval | None) -> tuple[int, int | None]:
        """Sample offsets ``(lo, hi)`` of a time window; ``hi`` is None when unbounded."""
        a, b = (0.0, math.inf) if interval is None else interval
        if self.dt is None:  # a single sample: only offset 0 exists
            lo = 0 if a == 0 else 1
            return lo, (None if math.isinf(b) else lo)
        lo = _to_steps(a / self.dt, math.ceil)
        hi = None if math.isinf(b) else _to_steps(b / self.dt, math.floor)
        return lo, hi

    def mask(self, x: np.ndarray, fill: float) -> np.ndarray:
        """``x`` with invalid samples replaced by ``fill``."""
        return x if self.valid is None else np.where(self.valid, x, fill)

    def mask_bool(self, x: np.ndarray, fill: bool) -> np.ndarray:
        """Boolean ``x`` with invalid samples replaced by ``fill``."""
        return x if self.valid is None else np.where(self.valid, x, fill)


def _to_steps(ratio: float, rounding: Callable[[float], int]) -> int:
    """Round a bound measured in samples, snapping to the nearest integer when within tol."""
    nearest = round(ratio)
    if abs(ratio - nearest) <= _REL_TOL * max(1.0, abs(ratio)):
        return int(nearest)
    return int(rounding(ratio))


# --------------------------------------------------------------------------------------
# Vectorised window kernels (all along the last axis)
# --------------------------------------------------------------------------------------


def _window_extremum(x: np.ndarray, lo: int, hi: int | None, kind: str) -> np.ndarray:
    """``out[..., k] = min/max(x[..., k + lo : k + hi + 1])``, truncated at the trace end.

    An empty window (``k + lo >= T`` or ``hi < lo``) gives ``+inf`` for ``min`` and
    ``-inf`` for ``max``. ``hi=None`` means the window runs to the end of the trace.
    """
    is_min = kind == "min"
    fill = math.inf if is_min else -math.inf
    T = x.shape[-1]
    out = np.full(x.shape, fill)
    if lo >= T or (hi is not None and hi < lo):
        return out
    seg = x[..., lo:]
    if hi is None or hi >= T - 1:  # every window reaches the end: reverse cumulative extremum
        ufunc = np.minimum if is_min else np.maximum
        res = np.flip(ufunc.accumulate(np.flip(seg, axis=-1), axis=-1), axis=-1)
    else:
        size = hi - lo + 1
        filt = minimum_filter1d if is_min else maximum_filter1d
        res = filt(seg, size, axis=-1, mode="constant", cval=fill, origin=-(size // 2))
    out[..., : T - lo] = res
    return out


def _shift(x: np.ndarray, lo: int, fill: float) -> np.ndarray:
    """``out[..., k] = x[..., k + lo]``, ``fill`` past the end."""
    if lo == 0:
        return x
    out = np.full(x.shape, fill)
    T = x.shape[-1]
    if lo < T:
        out[..., : T - lo] = x[..., lo:]
    return out


def _until_unbounded(phi: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``u[k] = max(psi[k], min(phi[k], u[k + 1]))`` with ``u[T] = -inf``, as a suffix scan.

    Each sample is the map ``f_k(x) = max(p, min(q, x))`` with ``(p, q) = (psi[k], phi[k])``;
    ``(p1, q1) o (p2, q2) = (max(p1, min(q1, p2)), min(q1, q2))``, and ``u[k]`` is the ``p``
    of ``f_k o ... o f_{T-1}``. Hillis-Steele doubling needs ``ceil(log2 T)`` steps.
    """
    p = np.array(psi, dtype=float, copy=True)
    q = np.array(phi, dtype=float, copy=True)
    T = p.shape[-1]
    s = 1
    while s < T:
        head = slice(0, T - s)
        p[..., head] = np.maximum(p[..., head], np.minimum(q[..., head], p[..., s:]))
        q[..., head] = np.minimum(q[..., head], q[..., s:])
        s *= 2
    return p


def _window_count(mask: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """Number of True samples of ``mask`` in ``[start, stop)`` (index arrays, clipped)."""
    T = mask.shape[-1]
    csum = np.concatenate(
        [np.zeros((*mask.shape[:-1], 1), dtype=np.int64), np.cumsum(mask, axis=-1)], axis=-1
    )
    start = np.clip(start, 0, T)
    stop = np.clip(np.maximum(stop, start), 0, T)
    start, stop = np.broadcast_to(start, mask.shape), np.broadcast_to(stop, mask.shape)
    return np.take_along_axis(csum, stop, axis=-1) - np.take_along_axis(csum, start, axis=-1)


def _window_bounds(T: int, lo: int, hi: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Half-open sample index range ``[k + lo, k + hi + 1)`` of every output sample ``k``."""
    k = np.arange(T)
    stop = np.full(T, T) if hi is None else k + hi + 1
    return k + lo, stop


# --------------------------------------------------------------------------------------
# Formula AST
# --------------------------------------------------------------------------------------


def _fmt_number(x: float) -> str:
    """Shortest round-trip positional decimal for RTAMT (``5.0``, ``-0.00001``; no ``e``)."""
    return np.format_float_positional(float(x), unique=True, trim="0")


def _fmt_bound(x: float) -> str:
    """Interval bound for RTAMT (``0``, ``10``, ``0.5``), parsed exactly as a Decimal."""
    return np.format_float_positional(float(x), unique=True, trim="-")


def _check_interval(interval: Interval | None) -> Interval | None:
    if interval is None:
        return None
    a, b = (float(v) for v in interval)
    if not (math.isfinite(a) and a >= 0 and not math.isnan(b) and b >= a):
        raise ValueError(f"interval must satisfy 0 <= a <= b (b may be inf), got {interval}")
    return (a, b)


def _interval_text(interval: Interval) -> str:
    return f"[{_fmt_bound(interval[0])}:{_fmt_bound(interval[1])}]"


class Formula(ABC):
    """An STL formula; compose with ``&`` (and), ``|`` (or), ``~`` (not), :meth:`implies`."""

    # ---- public API ------------------------------------------------------------------

    def robustness(
        self, signals: Signals, t: np.ndarray, valid: np.ndarray | None = None
    ) -> np.ndarray:
        """Robustness signal: the formula's robustness from every sample on.

        Parameters
        ----------
        signals : Mapping[str, numpy.ndarray]
            Signal name to samples, each of shape ``(..., T)`` (broadcastable to a common
            shape), in the signal's own units (m, m/s, ...). Only :meth:`signals` are read.
        t : numpy.ndarray
            Sample times, shape ``(T,)``, seconds, strictly increasing with a uniform step.
        valid : numpy.ndarray of bool, optional
            Shape broadcastable to ``(..., T)``; False marks samples that are not part of the
            trace (e.g. after an episode ended). Temporal operators ignore them.

        Returns
        -------
        numpy.ndarray
            Float array of the broadcast shape ``(..., T)``, in the units of the signals;
            may hold ``+inf`` / ``-inf`` where a temporal window is empty.
        """
        return self._rob(_Trace(self, signals, t, valid))

    def evaluate(
        self, signals: Signals, t: np.ndarray, valid: np.ndarray | None = None
    ) -> np.ndarray:
        """Robustness of each whole trace: the robustness signal at the first sample.

        Parameters
        ----------
        signals, t, valid
            As for :meth:`robustness` (signals ``(..., T)``, ``t`` in seconds).

        Returns
        -------
        numpy.ndarray
            Float array of shape ``(...)`` (a 0-d array for a single trace).
        """
        return self.robustness(signals, t, valid)[..., 0]

    def satisfied(
        self, signals: Signals, t: np.ndarray, valid: np.ndarray | None = None
    ) -> np.ndarray:
        """Boolean semantics: whether the formula holds from every sample on.

        Computed independently of :meth:`robustness` (prefix counts rather than sliding
        extrema); where the robustness is non-zero, its sign agrees with this value.

        Parameters
        ----------
        signals, t, valid
            As for :meth:`robustness`.

        Returns
        -------
        numpy.ndarray
            Bool array of shape ``(..., T)``. ``always`` over an empty window is True,
            ``eventually`` / ``until`` over an empty window are False.
        """
        return self._sat(_Trace(self, signals, t, valid))

    def holds(self, signals: Signals, t: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """Boolean verdict for each whole trace (:meth:`satisfied` at the first sample).

        Returns
        -------
        numpy.ndarray
            Bool array of shape ``(...)``.
        """
        return self.satisfied(signals, t, valid)[..., 0]

    def signals(self) -> set[str]:
        """Names of the signals the formula reads."""
        out: set[str] = set()
        for child in self._children():
            out |= child.signals()
        return out

    def to_rtamt(self) -> str:
        """Equivalent RTAMT STL specification text (intervals in seconds).

        Evaluate it with RTAMT's discrete-time offline monitor
        (``rtamt.StlDiscreteTimeOfflineSpecification``): declare every name of
        :meth:`signals` as a ``"float"`` variable, set the sampling period to ``dt`` seconds,
        assign this text to ``spec.spec``, ``parse()``, then ``evaluate`` a dict of the
        ``"time"`` column and one list per signal, which returns ``[[t_k, robustness_k], ...]``
        for a single trace (``tests/rtamt_oracle.py``, this engine's oracle, does exactly that).
        RTAMT requires the interval bounds to be multiples of ``dt`` and at least two samples
        (rtamt 0.4.10 raises ``UnboundLocalError`` on a one-sample trace).

        Returns
        -------
        str
            The specification, e.g. ``always((sep >= 5.0) and eventually[0:10](goal <= 1.0))``.

        Raises
        ------
        ValueError
            For a signal name RTAMT cannot read, or an ``until`` over ``[a, inf)`` with
            ``a > 0`` (RTAMT's ``until`` is either unbounded or bounded).
        """
        return self._rtamt()

    def implies(self, other: Formula) -> Implies:
        """``self -> other``, robustness ``max(-self, other)``."""
        return Implies(self, other)

    # ---- operators -------------------------------------------------------------------

    def __and__(self, other: Formula) -> And:
        if not isinstance(other, Formula):
            return NotImplemented
        return And(self, other)

    def __or__(self, other: Formula) -> Or:
        if not isinstance(other, Formula):
            return NotImplemented
        return Or(self, other)

    def __invert__(self) -> Not:
        return Not(self)

    def __bool__(self) -> bool:
        raise TypeError(
            "an STL formula has no truth value; use & | ~ instead of and/or/not, and write "
            "(a <= x) & (x <= b) instead of a chained comparison"
        )

    # ---- implementation hooks --------------------------------------------------------

    @abstractmethod
    def _children(self) -> tuple[Formula, ...]: ...

    @abstractmethod
    def _rob(self, tr: _Trace) -> np.ndarray: ...

    @abstractmethod
    def _sat(self, tr: _Trace) -> np.ndarray: ...

    @abstractmethod
    def _rtamt(self) -> str: ...

    def _operand(self) -> str:
        """RTAMT text of self as an operand of a binary operator (parenthesised)."""
        return f"({self._rtamt()})"


# ---- atoms ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=True)
class Signal:
    """A named signal; comparing it with a number gives a :class:`Predicate`.

    Parameters
    ----------
    name : str
        Key of the signal in the ``signals`` mapping.
    """

    name: str

    def __ge__(self, threshold: float) -> Predicate:
        return Predicate(self.name, ">=", threshold)

    def __gt__(self, threshold: float) -> Predicate:
        return Predicate(self.name, ">", threshold)

    def __le__(self, threshold: float) -> Predicate:
        return Predicate(self.name, "<=", threshold)

    def __lt__(self, threshold: float) -> Predicate:
        return Predicate(self.name, "<", threshold)


@dataclass(frozen=True)
class Predicate(Formula):
    """Atomic predicate ``signal op threshold``.

    Parameters
    ----------
    signal : str
        Signal name.
    op : {">=", ">", "<=", "<"}
        Comparison. ``>=`` / ``>`` have robustness ``x - threshold``, ``<=`` / ``<`` have
        ``threshold - x``; strict and non-strict differ only in the Boolean semantics.
    threshold : float
        Finite threshold, in the units of the signal.
    """

    signal: str
    op: ComparisonOp
    threshold: float

    def __post_init__(self) -> None:
        if self.op not in (">=", ">", "<=", "<"):
            raise ValueError(f"unknown comparison {self.op!r}")
        threshold = float(self.threshold)
        if not math.isfinite(threshold):
            raise ValueError(f"threshold must be a finite number, got {self.threshold!r}")
        object.__setattr__(self, "threshold", threshold)

    def signals(self) -> set[str]:
        return {self.signal}

    def _children(self) -> tuple[Formula, ...]:
        return ()

    def _rob(self, tr: _Trace) -> np.ndarray:
        x = tr.signals[self.signal]
        return x - self.threshold if self.op in (">=", ">") else self.threshold - x

    def _sat(self, tr: _Trace) -> np.ndarray:
        x = tr.signals[self.signal]
        c = self.threshold
        return {">=": x >= c, ">": x > c, "<=": x <= c, "<": x < c}[self.op]

    def _rtamt(self) -> str:
        if not _IDENTIFIER.match(self.signal) or self.signal in RTAMT_RESERVED:
            raise ValueError(f"signal name {self.signal!r} cannot be used in an RTAMT spec")
        return f"{self.signal} {self.op} {_fmt_number(self.threshold)}"


# ---- Boolean connectives -------------------------------------------------------------


@dataclass(frozen=True)
class Not(Formula):
    """Negation; robustness ``-phi``."""

    phi: Formula

    def _children(self) -> tuple[Formula, ...]:
        return (self.phi,)

    def _rob(self, tr: _Trace) -> np.ndarray:
        return -self.phi._rob(tr)

    def _sat(self, tr: _Trace) -> np.ndarray:
        return ~self.phi._sat(tr)

    def _rtamt(self) -> str:
        return f"not({self.phi._rtamt()})"

    def _operand(self) -> str:
        return self._rtamt()


@dataclass(frozen=True, init=False)
class _NAry(Formula):
    """One or more operands combined elementwise (:class:`And`, :class:`Or`)."""

    operands: tuple[Formula, ...]
    _rob_reduce: ClassVar[Any]
    _sat_reduce: ClassVar[Any]
    _word: ClassVar[str]

    def __init__(self, *operands: Formula) -> None:
        if not operands or not all(isinstance(o, Formula) for o in operands):
            raise TypeError(f"{type(self).__name__} needs one or more Formula operands")
        object.__setattr__(self, "operands", tuple(operands))

    def _children(self) -> tuple[Formula, ...]:
        return self.operands

    def _rob(self, tr: _Trace) -> np.ndarray:
        return self._rob_reduce([o._rob(tr) for o in self.operands])

    def _sat(self, tr: _Trace) -> np.ndarray:
        return self._sat_reduce([o._sat(tr) for o in self.operands])

    def _rtamt(self) -> str:
        return f" {self._word} ".join(o._operand() for o in self.operands)


@dataclass(frozen=True, init=False)
class And(_NAry):
    """Conjunction of one or more formulas; robustness is the elementwise minimum."""

    _rob_reduce = staticmethod(np.minimum.reduce)
    _sat_reduce = staticmethod(np.logical_and.reduce)
    _word = "and"


@dataclass(frozen=True, init=False)
class Or(_NAry):
    """Disjunction of one or more formulas; robustness is the elementwise maximum."""

    _rob_reduce = staticmethod(np.maximum.reduce)
    _sat_reduce = staticmethod(np.logical_or.reduce)
    _word = "or"


@dataclass(frozen=True)
class Implies(Formula):
    """Implication ``lhs -> rhs`` = ``~lhs | rhs``; robustness ``max(-lhs, rhs)``."""

    lhs: Formula
    rhs: Formula

    def _children(self) -> tuple[Formula, ...]:
        return (self.lhs, self.rhs)

    def _rob(self, tr: _Trace) -> np.ndarray:
        return np.maximum(-self.lhs._rob(tr), self.rhs._rob(tr))

    def _sat(self, tr: _Trace) -> np.ndarray:
        return ~self.lhs._sat(tr) | self.rhs._sat(tr)

    def _rtamt(self) -> str:
        return f"{self.lhs._operand()} implies {self.rhs._operand()}"


# ---- temporal operators --------------------------------------------------------------


@dataclass(frozen=True)
class _Window(Formula):
    """A temporal operator over one window of one operand (:class:`Always`,
    :class:`Eventually`): the ``min`` or ``max`` of the operand's robustness over the window,
    and, Boolean, whether the window holds a sample where the operand's truth is ``_witness``
    (a violation for ``always``, a witness for ``eventually``)."""

    phi: Formula
    interval: Interval | None = None
    _extremum: ClassVar[str]
    _witness: ClassVar[bool]
    _keyword: ClassVar[str]

    def __post_init__(self) -> None:
        object.__setattr__(self, "interval", _check_interval(self.interval))

    def _children(self) -> tuple[Formula, ...]:
        return (self.phi,)

    def _operand(self) -> str:
        return self._rtamt()

    def _rob(self, tr: _Trace) -> np.ndarray:
        lo, hi = tr.offsets(self.interval)
        neutral = math.inf if self._extremum == "min" else -math.inf
        return _window_extremum(tr.mask(self.phi._rob(tr), neutral), lo, hi, self._extremum)

    def _sat(self, tr: _Trace) -> np.ndarray:
        lo, hi = tr.offsets(self.interval)
        hits = tr.mask_bool(self.phi._sat(tr) == self._witness, False)
        start, stop = _window_bounds(tr.T, lo, hi)
        found = _window_count(hits, start, stop) > 0
        return found if self._witness else ~found

    def _rtamt(self) -> str:
        inner = self.phi._rtamt()
        keyword = self._keyword
        if self.interval is None or self.interval == (0.0, math.inf):
            return f"{keyword}({inner})"
        a, b = self.interval
        if math.isinf(b):  # op[a, inf) phi == op[a, a](op phi) in discrete time
            return f"{keyword}{_interval_text((a, a))}({keyword}({inner}))"
        return f"{keyword}{_interval_text(self.interval)}({inner})"


@dataclass(frozen=True)
class Always(_Window):
    """``always[a, b] phi``: minimum of ``phi`` over the window (``+inf`` if empty).

    Parameters
    ----------
    phi : Formula
        Operand.
    interval : tuple of float, optional
        ``(a, b)`` in seconds relative to the current sample, ``0 <= a <= b``; ``b`` may be
        ``math.inf``. None (default) means ``[0, inf)``, to the end of the trace.
    """

    _extremum = "min"
    _witness = False  # a sample where phi fails violates it
    _keyword = "always"


@dataclass(frozen=True)
class Eventually(_Window):
    """``eventually[a, b] phi``: maximum of ``phi`` over the window (``-inf`` if empty).

    The parameters are those of :class:`Always`: the operand ``phi`` and the ``interval``
    ``(a, b)`` in seconds (None means ``[0, inf)``).
    """

    _extremum = "max"
    _witness = True  # a sample where phi holds satisfies it
    _keyword = "eventually"


@dataclass(frozen=True)
class Until(Formula):
    """``lhs until[a, b] rhs``: ``rhs`` at some offset in the window, ``lhs`` before it.

    Robustness at sample ``k``: ``max`` over offsets ``m`` in the window (and inside the
    trace) of ``min(rhs[k + m], lhs[k], ..., lhs[k + m - 1])``; ``-inf`` if no such ``m``.

    Parameters
    ----------
    lhs, rhs : Formula
        Operands.
    interval : tuple of float, optional
        ``(a, b)`` in seconds, as for :class:`Always`; None means ``[0, inf)``.
    """

    lhs: Formula
    rhs: Formula
    interval: Interval | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "interval", _check_interval(self.interval))

    def _children(self) -> tuple[Formula, ...]:
        return (self.lhs, self.rhs)

    def _rob(self, tr: _Trace) -> np.ndarray:
        lo, hi = tr.offsets(self.interval)
        phi = tr.mask(self.lhs._rob(tr), math.inf)
        psi = tr.mask(self.rhs._rob(tr), -math.inf)
        if hi is not None and hi < lo:
            return np.full(tr.shape, -math.inf)
        out = _shift(_until_unbounded(phi, psi), lo, -math.inf)
        if lo > 0:
            out = np.minimum(out, _window_extremum(phi, 0, lo - 1, "min"))
        if hi is not None:
            out = np.minimum(out, _window_extremum(psi, lo, hi, "max"))
        return out

    def _sat(self, tr: _Trace) -> np.ndarray:
        lo, hi = tr.offsets(self.interval)
        T = tr.T
        lhs_fails = ~tr.mask_bool(self.lhs._sat(tr), True)
        rhs_holds = tr.mask_bool(self.rhs._sat(tr), False)
        # first sample >= k where lhs fails (T if none): rhs must occur at or before it
        idx = np.where(lhs_fails, np.arange(T), T)
        first_fail = np.flip(np.minimum.accumulate(np.flip(idx, axis=-1), axis=-1), axis=-1)
        start, stop = _window_bounds(T, lo, hi)
        stop = np.minimum(stop, first_fail + 1)
        return _window_count(rhs_holds, start, stop) > 0

    def _rtamt(self) -> str:
        left, right = self.lhs._operand(), self.rhs._operand()
        if self.interval is None or self.interval == (0.0, math.inf):
            return f"{left} until {right}"
        if math.isinf(self.interval[1]):
            raise ValueError("RTAMT has no until over [a, inf) with a > 0")
        return f"{left} until{_interval_text(self.interval)} {right}"


# ---- convenience constructors ----------------------------------------------------------


def always(phi: Formula, interval: Interval | None = None) -> Always:
    """``always[a, b] phi`` (``interval`` in seconds; None means ``[0, inf)``)."""
    return Always(phi, interval)


def eventually(phi: Formula, interval: Interval | None = None) -> Eventually:
    """``eventually[a, b] phi`` (``interval`` in seconds; None means ``[0, inf)``)."""
    return Eventually(phi, interval)


def until(lhs: Formula, rhs: Formula, interval: Interval | None = None) -> Until:
    """``lhs until[a, b] rhs`` (``interval`` in seconds; None means ``[0, inf)``)."""
    return Until(lhs, rhs, interval)
