"""Named safety properties of simulated runs, with signed (STL-style) robustness.

Every property is computed from the **true** trajectories and metrics of a
:class:`avo_verify.simulator.SimResult` (never from the estimates a controller saw) and maps
it to one signed robustness per episode, an array of shape ``(B,)``: positive means the
property holds with that margin, negative that it is violated by that much, in the units of
the property. Robustness is what the fuzzer (:mod:`properties.fuzz`) minimises.

The named properties (the names are a contract)
-----------------------------------------------------------------
``min_separation``
    ``min_t min_i |p_r - p_oi| - C_s`` (m), with the **continuous-time** minimum the
    simulator computes over every step (``metrics["min_separation"]``), so a pass between two
    samples is not missed. It is exactly ``metrics["min_separation"] - safety_distance``;
    the three contract formulas live in :mod:`avo_verify.contract`, which
    :func:`avo_verify.runner.basic_properties` calls too (``avo-verify replay`` compares them
    bit for bit).
``no_collision``
    ``min_i (min_t |p_r - p_oi| - (R_r + R_oi))`` (m), continuous minima per obstacle.
``reach_goal``
    ``r_goal - min_t |p_r - p_goal|`` (m): ``eventually(at_goal)`` with the continuous minimum
    of the goal distance over the run (``metrics["goal_distance_min"]``).
``bounded_turn_rate`` (parameter ``omega_bound``, rad/s, default 0.5)
    ``omega_bound - max_t |psi'|`` (rad/s). The simulator integrates the heading exactly; the
    largest heading rate of a held-command step is at its start, ``min(c |tau - psi|,
    omega_max)``, and ``metrics["max_turn_rate"]`` is the maximum of that over the run.
``no_chattering`` (parameters ``max_switches``, default 2, and ``settle_time``, s, default 30)
    ``max_switches - (largest number of mode switches in one encounter)`` (switches). An
    **encounter** is a maximal cluster of mode switches in which each switch follows the
    previous one by less than ``settle_time`` seconds. Entering avoidance and leaving it after
    a manoeuvre longer than ``settle_time`` is two encounters of one switch each; a blip (in
    and out within ``settle_time``) is one encounter of two; a controller that keeps leaving
    and re-entering avoidance (chattering) makes larger clusters. The definition needs only
    the controller's mode (no geometric threshold), so it reads the same for every method; a
    run without switches has robustness ``max_switches``.

Composition and user-defined properties
---------------------------------------
Properties compose with ``&`` (robustness ``min``), ``|`` (``max``) and ``~`` (negation)::

    safe_and_reach = get_property("min_separation") & get_property("reach_goal")

A property can also be written as an STL formula (:mod:`properties.stl`) over the named
**sampled** trajectory signals of :data:`SIGNALS` (:func:`trajectory_signals`)::

    from properties.stl import Signal, always, eventually
    sep, goal = Signal("separation_margin"), Signal("goal_margin")
    prop = STLProperty("safe_reach", always(sep >= 0.0) & eventually(goal >= 0.0))

Thresholds that differ per episode (``C_s``, the goal radius) enter through the ``*_margin``
signals, so one formula serves a whole batch. **Sampled versus continuous:** the STL signal
``separation`` is sampled at the simulation steps, while the named ``min_separation`` uses
the continuous-time minimum, so ``always(separation_margin >= 0)`` has robustness ``>=`` that
of ``min_separation`` (equal when the closest approach falls on a sample); use the named
property when a pass between samples matters. STL properties need a recorded trajectory
(``simulate(..., record=True)``); the named ones read only the metrics (cheaper for search).

A user property in Python is any :class:`Property` subclass, or a :class:`FunctionProperty`
around ``f(result) -> ndarray (B,)``; :func:`register_property` adds it to the registry so the
CLI finds it by name (``--property NAME``), and ``--property package.module:attribute`` loads
one without registering.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from avo_verify.contract import (
    min_separation_robustness,
    no_collision_robustness,
    reach_goal_robustness,
)
from avo_verify.geometry import wrap_angle
from avo_verify.registry import import_attribute
from avo_verify.simulator import SimResult
from properties.stl import Formula

__all__ = [
    "PROPERTY_NAMES",
    "SIGNALS",
    "AllOf",
    "AnyOf",
    "BoundedTurnRate",
    "FunctionProperty",
    "MinSeparation",
    "Negation",
    "NoChattering",
    "NoCollision",
    "Property",
    "PropertyError",
    "ReachGoal",
    "STLProperty",
    "available_properties",
    "chattering_clusters",
    "get_property",
    "register_property",
    "trajectory_signals",
]


class PropertyError(ValueError):
    """An unknown property name, a bad parameter, or a result the property cannot judge."""


# --------------------------------------------------------------------------------------
# The abstraction
# --------------------------------------------------------------------------------------


class Property(ABC):
    """A property of simulated runs with a signed robustness per episode.

    Attributes
    ----------
    name : str
        Registry / report name.
    units : str
        Units of the robustness (``"m"``, ``"rad/s"``, ...).
    needs_trajectory : bool
        True when :meth:`robustness` reads ``result.trajectory`` (simulate with
        ``record=True``); False when the per-episode metrics suffice.
    """

    name: str = "property"
    units: str = ""
    needs_trajectory: bool = False

    @abstractmethod
    def robustness(self, result: SimResult) -> np.ndarray:
        """Signed robustness of every episode of ``result``.

        Parameters
        ----------
        result : SimResult
            A simulation (with its trajectory when :attr:`needs_trajectory`).

        Returns
        -------
        ndarray of float, shape (B,)
            Positive: holds with that margin; negative: violated by that much (units
            :attr:`units`).
        """

    def holds(self, result: SimResult) -> np.ndarray:
        """Boolean verdict per episode: ``robustness >= 0``."""
        return self.robustness(result) >= 0.0

    def describe(self) -> dict[str, Any]:
        """Name, units and parameters (for reports and counterexample files)."""
        return {"name": self.name, "units": self.units}

    def __and__(self, other: Property) -> AllOf:
        if not isinstance(other, Property):
            return NotImplemented
        return AllOf(self, other)

    def __or__(self, other: Property) -> AnyOf:
        if not isinstance(other, Property):
            return NotImplemented
        return AnyOf(self, other)

    def __invert__(self) -> Negation:
        return Negation(self)

    def __repr__(self) -> str:
        return f"<Property {self.name}>"


class FunctionProperty(Property):
    """A property from a function ``f(result) -> ndarray (B,)``.

    Parameters
    ----------
    name : str
        Name.
    fn : callable
        ``fn(result)`` returning the robustness per episode.
    units : str
        Units of the robustness.
    needs_trajectory : bool
        Whether ``fn`` reads the trajectory.
    """

    def __init__(
        self,
        name: str,
        fn: Callable[[SimResult], np.ndarray],
        units: str = "",
        needs_trajectory: bool = False,
    ) -> None:
        self.name, self._fn, self.units = name, fn, units
        self.needs_trajectory = needs_trajectory

    def robustness(self, result: SimResult) -> np.ndarray:
        return np.asarray(self._fn(result), dtype=float).reshape(result.batch.size)


class _Composite(Property):
    def __init__(self, *operands: Property, name: str | None = None) -> None:
        if not operands or not all(isinstance(p, Property) for p in operands):
            raise PropertyError("a composite property needs Property operands")
        self.operands = tuple(operands)
        sep = " & " if isinstance(self, AllOf) else " | "
        self.name = name or "(" + sep.join(p.name for p in operands) + ")"
        units = {p.units for p in operands}
        self.units = units.pop() if len(units) == 1 else "mixed"
        self.needs_trajectory = any(p.needs_trajectory for p in operands)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": type(self).__name__,
            "operands": [p.describe() for p in self.operands],
        }


class AllOf(_Composite):
    """Conjunction: every operand holds; robustness is the minimum (STL ``and``)."""

    def robustness(self, result: SimResult) -> np.ndarray:
        return np.minimum.reduce([p.robustness(result) for p in self.operands])


class AnyOf(_Composite):
    """Disjunction: some operand holds; robustness is the maximum (STL ``or``)."""

    def robustness(self, result: SimResult) -> np.ndarray:
        return np.maximum.reduce([p.robustness(result) for p in self.operands])


class Negation(Property):
    """``~p``: robustness ``-p``."""

    def __init__(self, operand: Property) -> None:
        self.operand = operand
        self.name = f"~{operand.name}"
        self.units = operand.units
        self.needs_trajectory = operand.needs_trajectory

    def robustness(self, result: SimResult) -> np.ndarray:
        return -self.operand.robustness(result)


# --------------------------------------------------------------------------------------
# The named properties
# --------------------------------------------------------------------------------------


class _ContractProperty(Property):
    """A property whose robustness is one of the contract formulas of
    :mod:`avo_verify.contract` (``formula``, the same function the runner uses)."""

    units = "m"
    formula: ClassVar[Callable[[SimResult], np.ndarray]]

    def robustness(self, result: SimResult) -> np.ndarray:
        return type(self).formula(result)


class MinSeparation(_ContractProperty):
    """``min_separation``: continuous minimum centre distance minus ``C_s`` (m)."""

    name = "min_separation"
    formula = staticmethod(min_separation_robustness)


class NoCollision(_ContractProperty):
    """``no_collision``: ``min_i (min_t |p_r - p_oi| - (R_r + R_oi))`` (m); inf without
    obstacles."""

    name = "no_collision"
    formula = staticmethod(no_collision_robustness)


class ReachGoal(_ContractProperty):
    """``reach_goal``: ``r_goal - min_t |p_r - p_goal|`` (m), continuous minimum."""

    name = "reach_goal"
    formula = staticmethod(reach_goal_robustness)


class BoundedTurnRate(Property):
    """``bounded_turn_rate``: ``omega_bound - max_t |psi'|`` (rad/s).

    Parameters
    ----------
    omega_bound : float
        The allowed heading rate (rad/s), > 0. Default 0.5 rad/s.
    """

    units = "rad/s"

    def __init__(self, omega_bound: float = 0.5) -> None:
        omega_bound = float(omega_bound)
        if not (math.isfinite(omega_bound) and omega_bound > 0):
            raise PropertyError(
                f"bounded_turn_rate: omega_bound must be > 0 rad/s, got {omega_bound}"
            )
        self.omega_bound = omega_bound
        self.name = (
            "bounded_turn_rate" if omega_bound == 0.5 else f"bounded_turn_rate:{omega_bound!r}"
        )

    def robustness(self, result: SimResult) -> np.ndarray:
        return self.omega_bound - result.metrics["max_turn_rate"]

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "omega_bound": self.omega_bound}


def chattering_clusters(mode: np.ndarray, t: np.ndarray, settle_time: float) -> list[list[int]]:
    """Sizes of the switch clusters (encounters) of every episode.

    Parameters
    ----------
    mode : ndarray of int, shape (B, T)
        Recorded modes (-1 after the end of an episode).
    t : ndarray, shape (T,)
        Sample times (s).
    settle_time : float
        Two switches less than this apart (s) belong to the same encounter.

    Returns
    -------
    list of list of int
        Per episode, the number of switches in each encounter, in time order.
    """
    mode = np.asarray(mode)
    out: list[list[int]] = []
    both = (mode[:, 1:] >= 0) & (mode[:, :-1] >= 0)
    switch = both & (mode[:, 1:] != mode[:, :-1])
    for b in range(mode.shape[0]):
        times = t[1:][switch[b]]
        sizes: list[int] = []
        last = -math.inf
        for s in times:
            if sizes and s - last < settle_time:
                sizes[-1] += 1
            else:
                sizes.append(1)
            last = s
        out.append(sizes)
    return out


class NoChattering(Property):
    """``no_chattering``: at most ``max_switches`` mode switches per encounter (switches).

    Parameters
    ----------
    max_switches : int
        Switches allowed in one encounter (default 2: into avoidance and back).
    settle_time : float
        Switches less than this apart (s) belong to one encounter (default 30 s).
    """

    units = "switches"
    needs_trajectory = True

    def __init__(self, max_switches: int = 2, settle_time: float = 30.0) -> None:
        if int(max_switches) != max_switches or max_switches < 0:
            raise PropertyError(
                f"no_chattering: max_switches must be an integer >= 0, got {max_switches}"
            )
        if not settle_time > 0:
            raise PropertyError(f"no_chattering: settle_time must be > 0 s, got {settle_time}")
        self.max_switches = int(max_switches)
        self.settle_time = float(settle_time)
        self.name = (
            "no_chattering" if self.max_switches == 2 else f"no_chattering:{self.max_switches}"
        )

    def robustness(self, result: SimResult) -> np.ndarray:
        traj = _trajectory(result, self.name)
        clusters = chattering_clusters(traj.mode, traj.t, self.settle_time)
        worst = np.array([max(c, default=0) for c in clusters], dtype=float)
        return self.max_switches - worst

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "max_switches": self.max_switches,
            "settle_time_s": self.settle_time,
        }


# --------------------------------------------------------------------------------------
# Sampled signals and STL properties
# --------------------------------------------------------------------------------------

SIGNALS: dict[str, str] = {
    "separation": "min_i |p_r - p_oi| at the sample (m; inf without obstacles)",
    "separation_margin": "separation - C_s (m)",
    "clearance": "min_i (|p_r - p_oi| - R_r - R_oi) (m; inf without obstacles)",
    "goal_distance": "|p_r - p_goal| (m)",
    "goal_margin": "r_goal - goal_distance (m)",
    "turn_rate": "|psi'| at the sample: min(c |tau - psi|, omega_max) (rad/s); the last sample "
    "uses the command of the step that ends there",
    "speed": "chord speed |p_{k+1} - p_k| / dt of the step from the sample (m/s; the last "
    "sample repeats the previous step)",
    "heading_error": "|wrap(psi - psi_LOS)| (rad), the angle between heading and goal bearing",
    "mode": "the controller's mode (0 target reaching, 1 avoidance)",
}
"""The named sampled signals of :func:`trajectory_signals`, with their units."""


def _trajectory(result: SimResult, who: str):
    if result.trajectory is None:
        raise PropertyError(f"{who} needs the trajectory: simulate with record=True")
    return result.trajectory


def trajectory_signals(result: SimResult) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The named signals of :data:`SIGNALS`, sampled on the trajectory's time grid.

    Parameters
    ----------
    result : SimResult
        A recorded simulation (``record=True``).

    Returns
    -------
    signals : dict of str to ndarray, shape (B, T)
        Signals by name (units in :data:`SIGNALS`), computed from the true states.
    t : ndarray, shape (T,)
        Sample times (s).
    valid : ndarray of bool, shape (B, T)
        Samples an episode reached (``trajectory.active``); values elsewhere are meaningless.
    """
    traj = _trajectory(result, "trajectory_signals")
    batch = result.batch
    rover, obs = traj.rover, traj.obstacles
    B, T = rover.shape[:2]
    if batch.n_obstacles:
        d = np.hypot(obs[..., 0] - rover[..., None, 0], obs[..., 1] - rover[..., None, 1])
        d = np.where(np.isnan(d), np.inf, d)  # a recorded track absent at that sample
        sep = d.min(axis=-1)
        radii = batch.rover_radius[:, None, None] + batch.obstacle_radii[:, None, :]
        clearance = (d - radii).min(axis=-1)
    else:
        sep = np.full((B, T), math.inf)
        clearance = np.full((B, T), math.inf)
    gdx = batch.goal[:, None, 0] - rover[..., 0]
    gdy = batch.goal[:, None, 1] - rover[..., 1]
    goal_distance = np.hypot(gdx, gdy)
    psi = rover[..., 2]
    # heading rate at each sample: the command of the step starting there; at the last
    # sample of an episode (no step starts) the command of the step that ends there
    tau = traj.tau.copy()
    prev = np.concatenate([np.full((B, 1), np.nan), tau[:, :-1]], axis=1)
    tau = np.where(np.isfinite(tau), tau, prev)
    tau = np.where(np.isfinite(tau), tau, psi)
    rate = np.minimum(batch.c[:, None] * np.abs(tau - psi), batch.omega_max[:, None])
    chord = np.hypot(np.diff(rover[..., 0], axis=1), np.diff(rover[..., 1], axis=1)) / batch.dt
    if T >= 2:
        speed = np.concatenate([chord, chord[:, -1:]], axis=1)
        # the last valid sample repeats the chord speed of the step that ends there
        last = traj.active & ~np.concatenate([traj.active[:, 1:], np.zeros((B, 1), bool)], axis=1)
        speed = np.where(last, np.concatenate([chord[:, :1], chord], axis=1), speed)
    else:
        speed = np.zeros((B, T))
    heading_error = np.abs(wrap_angle(psi - np.arctan2(gdy, gdx)))
    signals = {
        "separation": sep,
        "separation_margin": sep - batch.safety_distance[:, None],
        "clearance": clearance,
        "goal_distance": goal_distance,
        "goal_margin": batch.goal_radius[:, None] - goal_distance,
        "turn_rate": rate,
        "speed": speed,
        "heading_error": heading_error,
        "mode": traj.mode.astype(float),
    }
    return signals, traj.t, traj.active


class STLProperty(Property):
    """A property written as an STL formula over the signals of :data:`SIGNALS`.

    Parameters
    ----------
    name : str
        Name.
    formula : Formula
        The formula; its robustness at the first sample of each episode's trace (cut at the
        end of the episode through the valid mask) is the property's robustness.
    units : str
        Units of the robustness (those of the signals the formula compares).

    Raises
    ------
    PropertyError
        If the formula reads a signal that :func:`trajectory_signals` does not provide.
    """

    needs_trajectory = True

    def __init__(self, name: str, formula: Formula, units: str = "") -> None:
        unknown = sorted(formula.signals() - set(SIGNALS))
        if unknown:
            raise PropertyError(
                f"property {name!r} reads unknown signals {unknown} (available: {sorted(SIGNALS)})"
            )
        self.name, self.formula, self.units = name, formula, units

    def robustness(self, result: SimResult) -> np.ndarray:
        signals, t, valid = trajectory_signals(result)
        used = {k: signals[k] for k in self.formula.signals()}
        return np.asarray(self.formula.evaluate(used, t, valid), dtype=float)

    def describe(self) -> dict[str, Any]:
        try:
            text = self.formula.to_rtamt()
        except ValueError:
            text = repr(self.formula)
        return {**super().describe(), "formula": text}


# --------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------

_REGISTRY: dict[str, Callable[..., Property]] = {}


def register_property(name: str, factory: Callable[..., Property] | Property) -> None:
    """Make a property available by name (``get_property(name)``, ``--property name``).

    Parameters
    ----------
    name : str
        Registry name (no ``:``).
    factory : Property or callable
        The property, or a factory called with the optional parameter of a
        ``NAME:VALUE`` spec (and with no argument for ``NAME``).
    """
    if ":" in name or not name:
        raise PropertyError(f"property names may not be empty or contain ':', got {name!r}")
    if isinstance(factory, Property):
        prop = factory
        _REGISTRY[name] = lambda: prop
    else:
        _REGISTRY[name] = factory


def available_properties() -> list[str]:
    """Registered property names, sorted."""
    return sorted(_REGISTRY)


def _safe_and_reach() -> Property:
    return AllOf(MinSeparation(), ReachGoal(), name="safe_and_reach")


register_property("min_separation", MinSeparation)
register_property("no_collision", NoCollision)
register_property("reach_goal", ReachGoal)
register_property("bounded_turn_rate", BoundedTurnRate)
register_property("no_chattering", NoChattering)
register_property("safe_and_reach", _safe_and_reach)

PROPERTY_NAMES: tuple[str, ...] = (
    "min_separation",
    "no_collision",
    "reach_goal",
    "bounded_turn_rate",
    "no_chattering",
)
"""The contract names of the properties."""


def get_property(spec: str | Property) -> Property:
    """A property by registry name, ``NAME:VALUE`` or ``package.module:attribute``.

    ``NAME:VALUE`` passes one number to the factory (``bounded_turn_rate:0.2`` is a bound of
    0.2 rad/s, ``no_chattering:4`` allows 4 switches per encounter). A spec whose part before
    ``:`` is not a registered name is imported; the attribute may be a :class:`Property` or a
    factory returning one.

    Raises
    ------
    PropertyError
        Unknown name, bad parameter, or an attribute that is not a property.
    """
    if isinstance(spec, Property):
        return spec
    head, sep, tail = str(spec).partition(":")
    if head in _REGISTRY:
        factory = _REGISTRY[head]
        if not sep:
            return factory()
        try:
            value = float(tail)
        except ValueError:
            raise PropertyError(f"property {spec!r}: {tail!r} is not a number") from None
        try:
            return factory(value)
        except TypeError:
            raise PropertyError(f"property {head!r} takes no parameter") from None
    if sep:
        obj = import_attribute(str(spec), "property", PropertyError)
        if callable(obj) and not isinstance(obj, Property):
            obj = obj()
        if not isinstance(obj, Property):
            raise PropertyError(f"property {spec!r} is {type(obj).__name__}, not a Property")
        return obj
    raise PropertyError(
        f"unknown property {spec!r} (registered: {', '.join(available_properties())}; "
        "or NAME:VALUE, or package.module:attribute)"
    )
