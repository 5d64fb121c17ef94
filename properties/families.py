"""Scenario families: named parameter boxes mapped deterministically to validated scenarios.

A :class:`Family` has a few named parameters, each with a closed range (the *box*), and a
builder that turns one parameter vector of the box into a :class:`~avo_verify.scenario.Scenario`
(validated by the scenario module's own checks). The map is deterministic and fixes the number
of obstacles ``M`` and the step ``dt``, so a population of parameter vectors of one family is
one batch (:meth:`avo_verify.simulator.Batch.from_scenarios`). Searches work in the unit cube
(:meth:`Family.from_unit`), so every dimension has the same scale.

Common frame (all families): the paper's rover (0.16 km/h = 0.0444 m/s,
``c = 0.5`` 1/s, radius 1.5 m) starts at the origin with heading 0; obstacles of radius 1 m;
``C_s = 5`` m; ``dt = 1`` s. ``v_r`` below is the rover speed, ``t_c = x_c / v_r`` the time
the rover would reach the point ``(x_c, 0)`` on a straight course to the goal at
``(goal_distance, 0)``. These are :class:`FixedSetup` fields; :meth:`Family.variant` derives a
family with other ranges or another fixed setup (the falsification benchmark does, and says
so).

Families (``avo-verify families`` prints the ranges)
----------------------------------------------------
``head-on``      one obstacle on a reciprocal course; where the straight courses meet, the
                 lateral offset of its line and its speed.
``crossing``     one obstacle crossing the path: crossing angle, speed ratio, crossing point and
                 the timing offset (s) of its arrival at the crossing point after the rover's.
``overtaking``   one slower obstacle ahead on (nearly) the same course.
``converging``   three obstacles whose straight-line paths pass one point at one time (their
                 closest approaches to a straight-going rover coincide), from both sides.
``swarm``        eight crossing obstacles, each with its own crossing point, angle and timing.
``goal-behind``  the goal behind the rover (bearing 150-210 deg, 180 exactly on the box) and
                 one obstacle crossing the way back.
``recorded-track`` one recorded (piecewise-linear) obstacle track that crosses the path and
                 turns back across it: the offsets (m) and the time offset (s) of the track
                 (:data:`TURNING_TRACK`; ``time_offset < 0`` makes it appear mid-run).
``receding``     the negative control: four obstacles that start outside ``C_s`` and move
                 radially away at least as fast as the rover; no controller can violate ``C_s``
                 (proof in :func:`_receding`), so a search that reports a counterexample there
                 has a bug.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from avo_verify.scenario import (
    Goal,
    Obstacle,
    Rover,
    Safety,
    Scenario,
    SimSettings,
    parse_scenario,
    scenario_to_dict,
)
from avo_verify.tracks import Track
from properties.shifted import TIMING_SHIFT, ShiftedBuilder
from properties.turning import TURNING_SPEC, TurningBuilder, TurningSpec, turning_params

__all__ = [
    "FAMILIES",
    "Family",
    "FamilyError",
    "FixedSetup",
    "Param",
    "family_names",
    "get_family",
    "register_family",
    "shifted",
    "turning_family",
]

ROVER_SPEED = 0.16 / 3.6  # m/s (0.16 km/h, the paper's rover)
OBSTACLE_SPEED = 0.1 / 3.6  # m/s (0.1 km/h, the paper's obstacles)


class FamilyError(ValueError):
    """Unknown family, or a parameter vector outside its box."""


@dataclass(frozen=True)
class Param:
    """One named parameter of a family.

    Attributes
    ----------
    name : str
        Identifier.
    low, high : float
        The closed range ``[low, high]`` (``low <= high``).
    unit : str
        Unit (``"m"``, ``"deg"``, ``"s"``, ``"1"`` for ratios).
    doc : str
        What it sets.
    """

    name: str
    low: float
    high: float
    unit: str
    doc: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise FamilyError(f"parameter {self.name!r}: bad range [{self.low}, {self.high}]")


@dataclass(frozen=True)
class FixedSetup:
    """The fixed part of a family's scenarios: rover, goal distance, safety distance and
    simulation settings (SI units).

    Attributes
    ----------
    rover_speed : float
        m/s.
    c : float
        Heading rate constant (1/s).
    rover_radius, obstacle_radius : float
        m.
    omega_max : float or None
        Turn-rate bound (rad/s); None for none.
    goal_distance, goal_radius : float
        Distance of the goal from the start and its radius (m).
    safety : float
        ``C_s`` (m), centre to centre.
    dt, t_max : float
        Step and horizon (s).
    """

    rover_speed: float = ROVER_SPEED
    c: float = 0.5
    rover_radius: float = 1.5
    obstacle_radius: float = 1.0
    omega_max: float | None = None
    goal_distance: float = 50.0
    goal_radius: float = 0.5
    safety: float = 5.0
    dt: float = 1.0
    t_max: float = 3600.0


Built = (
    tuple[float, tuple[float, float], list[Obstacle]]
    | tuple[float, tuple[float, float], list[Obstacle], tuple[Track, ...]]
)
"""A builder's result: rover heading (deg), goal position (m), obstacles (and, optionally,
recorded tracks)."""

Builder = Callable[["Family", Mapping[str, float]], Built]
"""``builder(family, values) -> (rover heading (deg), goal (m), obstacles)``."""


@dataclass(frozen=True)
class Family:
    """A named parameter box and its deterministic map to scenarios.

    Attributes
    ----------
    name : str
        Registry name.
    description : str
        One line.
    params : tuple of Param
        The box, in vector order.
    n_obstacles : int
        ``M`` of every scenario of the family.
    builder : callable
        ``builder(family, values)``: rover heading (deg), goal position (m) and the list of
        :class:`~avo_verify.scenario.Obstacle`.
    setup : FixedSetup
        The fixed rover, goal distance, safety distance and simulation settings.
    negative_control : bool
        True when no controller can violate ``min_separation`` / ``no_collision`` on the
        family (``receding``).
    """

    name: str
    description: str
    params: tuple[Param, ...]
    n_obstacles: int
    builder: Builder = field(repr=False, compare=False)
    setup: FixedSetup = field(default_factory=FixedSetup)
    negative_control: bool = False

    # ---- the box -------------------------------------------------------------------

    @property
    def dim(self) -> int:
        """Number of parameters."""
        return len(self.params)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in vector order."""
        return tuple(p.name for p in self.params)

    @property
    def lows(self) -> np.ndarray:
        """Lower bounds, shape (dim,)."""
        return np.array([p.low for p in self.params], dtype=float)

    @property
    def highs(self) -> np.ndarray:
        """Upper bounds, shape (dim,)."""
        return np.array([p.high for p in self.params], dtype=float)

    def from_unit(self, u: Sequence[float] | np.ndarray) -> np.ndarray:
        """Parameter vector(s) of unit-cube point(s) ``u`` (clipped to ``[0, 1]``).

        Parameters
        ----------
        u : array_like, shape (..., dim)
            Points of the unit cube.

        Returns
        -------
        ndarray, shape (..., dim)
            ``low + u (high - low)`` per dimension (units of the parameters).
        """
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        if u.shape[-1] != self.dim:
            raise FamilyError(f"family {self.name!r} has {self.dim} parameters, got {u.shape[-1]}")
        return self.lows + u * (self.highs - self.lows)

    def to_unit(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """Inverse of :meth:`from_unit` (0 for a degenerate range)."""
        x = np.asarray(x, dtype=float)
        span = self.highs - self.lows
        return np.where(span > 0, (x - self.lows) / np.where(span > 0, span, 1.0), 0.0)

    def values(self, x: Sequence[float] | Mapping[str, float] | np.ndarray) -> dict[str, float]:
        """Check a parameter vector (or mapping) against the box; ``{name: value}``.

        Raises
        ------
        FamilyError
            Wrong length, unknown or missing names, a non-finite value or one outside the box.
        """
        if isinstance(x, Mapping):
            unknown = set(x) - set(self.names)
            missing = set(self.names) - set(x)
            if unknown or missing:
                raise FamilyError(
                    f"family {self.name!r}: unknown {sorted(unknown)}, missing {sorted(missing)}"
                )
            vec = [float(x[n]) for n in self.names]
        else:
            vec = [float(v) for v in np.asarray(x, dtype=float).ravel()]
            if len(vec) != self.dim:
                raise FamilyError(f"family {self.name!r} has {self.dim} parameters, got {len(vec)}")
        out = {}
        for p, v in zip(self.params, vec, strict=True):
            if not (math.isfinite(v) and p.low <= v <= p.high):
                raise FamilyError(
                    f"family {self.name!r}: {p.name} = {v!r} outside [{p.low}, {p.high}] {p.unit}"
                )
            out[p.name] = v
        return out

    # ---- scenarios -----------------------------------------------------------------

    def scenario(self, x: Sequence[float] | Mapping[str, float] | np.ndarray) -> Scenario:
        """The validated scenario of one parameter vector of the box (deterministic).

        Parameters
        ----------
        x : array_like, shape (dim,), or mapping
            Parameter values (units of :attr:`params`).

        Returns
        -------
        Scenario
            Named after the family; the description lists the parameter values (``repr``,
            so the file says exactly which point of the box it came from).
        """
        vals = self.values(x)
        heading_deg, goal, obstacles, *tracks = self.builder(self, vals)
        e = self.setup
        sc = Scenario(
            rover=Rover(
                position=(0.0, 0.0),
                heading_deg=float(heading_deg),
                speed=e.rover_speed,
                c=e.c,
                radius=e.rover_radius,
                omega_max=e.omega_max,
            ),
            goal=Goal(position=(float(goal[0]), float(goal[1])), radius=e.goal_radius),
            safety=Safety(min_separation=e.safety),
            sim=SimSettings(dt=e.dt, t_max=e.t_max),
            obstacles=tuple(obstacles),
            tracks=tuple(tracks[0]) if tracks else (),
            name=self.name,
            description=f"family {self.name}: " + ", ".join(f"{k}={v!r}" for k, v in vals.items()),
            source=f"family:{self.name}",
        )
        # the scenario module's own validation (the same checks a file goes through)
        return parse_scenario(scenario_to_dict(sc), f"family:{self.name}")

    def scenarios(self, xs: np.ndarray) -> list[Scenario]:
        """Scenarios of several parameter vectors (rows of ``xs``)."""
        return [self.scenario(row) for row in np.atleast_2d(xs)]

    def center(self) -> np.ndarray:
        """The middle of the box."""
        return 0.5 * (self.lows + self.highs)

    # ---- variants ------------------------------------------------------------------

    def variant(
        self,
        name: str | None = None,
        ranges: Mapping[str, tuple[float, float]] | None = None,
        **setup: Any,
    ) -> Family:
        """A family with some ranges or fixed-setup fields changed.

        Parameters
        ----------
        name : str, optional
            New name (default: unchanged).
        ranges : mapping of str to (low, high), optional
            New ranges by parameter name.
        **setup
            :class:`FixedSetup` fields to change (``t_max=900.0``, ...).
        """
        ranges = dict(ranges or {})
        unknown = set(ranges) - set(self.names)
        if unknown:
            raise FamilyError(f"family {self.name!r} has no parameters {sorted(unknown)}")
        params = tuple(
            replace(p, low=float(ranges[p.name][0]), high=float(ranges[p.name][1]))
            if p.name in ranges
            else p
            for p in self.params
        )
        return replace(
            self, name=name or self.name, params=params, setup=replace(self.setup, **setup)
        )

    def describe(self) -> dict[str, Any]:
        """JSON-ready description: name, obstacles, parameters with ranges, environment."""
        return {
            "name": self.name,
            "description": self.description,
            "n_obstacles": self.n_obstacles,
            "negative_control": self.negative_control,
            "params": [
                {"name": p.name, "low": p.low, "high": p.high, "unit": p.unit, "doc": p.doc}
                for p in self.params
            ],
            "env": {k: getattr(self.setup, k) for k in self.setup.__dataclass_fields__},
        }


# --------------------------------------------------------------------------------------
# Builders
# --------------------------------------------------------------------------------------


def _obstacle(fam: Family, x: float, y: float, heading_deg: float, speed: float) -> Obstacle:
    return Obstacle(
        position=(float(x), float(y)),
        heading_deg=float(heading_deg),
        speed=float(speed),
        radius=fam.setup.obstacle_radius,
    )


def _arriving(
    fam: Family, px: float, py: float, heading_deg: float, speed: float, t_arrive: float
) -> Obstacle:
    """An obstacle at constant velocity that is at ``(px, py)`` at time ``t_arrive`` (s)."""
    h = math.radians(heading_deg)
    return _obstacle(
        fam,
        px - speed * t_arrive * math.cos(h),
        py - speed * t_arrive * math.sin(h),
        heading_deg,
        speed,
    )


def _goal(fam: Family) -> tuple[float, float]:
    return (fam.setup.goal_distance, 0.0)


def _head_on(fam: Family, v: Mapping[str, float]) -> Built:
    """Reciprocal course: the obstacle moves at heading 180 deg on the line ``y = offset`` and
    reaches ``x = meet_x`` when the rover (straight) does. Its start is at ``x >= meet_x >= 10``
    m, clear of the rover."""
    vr = fam.setup.rover_speed
    vo = v["speed_ratio"] * vr
    t_meet = v["meet_x"] / vr
    return 0.0, _goal(fam), [_arriving(fam, v["meet_x"], v["offset"], 180.0, vo, t_meet)]


def _crossing(fam: Family, v: Mapping[str, float]) -> Built:
    """Crossing: heading ``angle`` (deg, from the right for angles in (0, 180)), at the
    crossing point ``(cross_x, 0)`` at ``t_c + timing``. Its line passes the origin at distance
    ``cross_x sin(angle) >= 10 sin 30 = 5`` m, so it never starts on the rover."""
    vr = fam.setup.rover_speed
    vo = v["speed_ratio"] * vr
    t = v["cross_x"] / vr + v["timing"]
    return 0.0, _goal(fam), [_arriving(fam, v["cross_x"], 0.0, v["angle"], vo, t)]


def _overtaking(fam: Family, v: Mapping[str, float]) -> Built:
    """A slower obstacle ahead: at ``(gap, offset)`` with heading ``heading_dev`` (deg)."""
    vo = v["speed_ratio"] * fam.setup.rover_speed
    return 0.0, _goal(fam), [_obstacle(fam, v["gap"], v["offset"], v["heading_dev"], vo)]


def _converging(fam: Family, v: Mapping[str, float]) -> Built:
    """Obstacles ``i = 0, 1, 2`` with headings ``angle + (i - 1) spread`` (odd ``i`` mirrored:
    from the left), all passing ``(meet_x, offset)`` at ``t_c + timing``: their closest
    approaches to the straight-going rover coincide. Headings stay within 20-160 deg of the
    path, so every line passes the origin at ``>= 15 sin 20 - 2 = 3.1`` m."""
    vr = fam.setup.rover_speed
    vo = v["speed_ratio"] * vr
    t = v["meet_x"] / vr + v["timing"]
    obs = []
    for i in range(fam.n_obstacles):
        h = v["angle"] + (i - 1) * v["spread"]
        if i % 2:
            h = -h
        obs.append(_arriving(fam, v["meet_x"], v["offset"], h, vo, t))
    return 0.0, _goal(fam), obs


def _swarm(fam: Family, v: Mapping[str, float]) -> Built:
    """``M`` crossing obstacles, each with its own crossing point, angle and timing (even
    indices from the right, odd from the left); lines pass the origin at ``>= 8 sin 20 =
    2.7`` m, outside the radii sum of 2.5 m."""
    vr = fam.setup.rover_speed
    vo = v["speed_ratio"] * vr
    obs = []
    for i in range(fam.n_obstacles):
        cx, a, dt = v[f"cross_x{i}"], v[f"angle{i}"], v[f"timing{i}"]
        obs.append(_arriving(fam, cx, 0.0, -a if i % 2 else a, vo, cx / vr + dt))
    return 0.0, _goal(fam), obs


def _goal_behind(fam: Family, v: Mapping[str, float]) -> Built:
    """Goal at ``goal_distance`` in direction ``goal_bearing`` (deg; 180 is straight behind
    the heading 0). The obstacle crosses the line to the goal at ``cross_frac`` of the way, at
    ``angle`` (deg) to it, ``timing`` s after the rover would (it first turns around: the
    arrival time counts ``pi / c`` s for the turn). The crossing point is ``>= 15`` m away and
    the line passes the origin at ``>= 15 sin 30`` m."""
    e = fam.setup
    b = math.radians(v["goal_bearing"])
    goal = (e.goal_distance * math.cos(b), e.goal_distance * math.sin(b))
    d = v["cross_frac"] * e.goal_distance
    px, py = d * math.cos(b), d * math.sin(b)
    t = d / e.rover_speed + math.pi / e.c + v["timing"]
    vo = v["speed_ratio"] * e.rover_speed
    heading = v["goal_bearing"] + v["angle"]
    return 0.0, goal, [_arriving(fam, px, py, heading, vo, t)]


def _receding(fam: Family, v: Mapping[str, float]) -> Built:
    """Obstacle ``i`` starts at distance ``d_i = C_s + 1 m + extra_i`` in direction
    ``bearing_i`` and moves radially away from the rover's start at speed ``s_i = ratio_i v_r``.

    **Why no controller can violate ``C_s`` here.** The rover has constant speed ``v_r`` and
    starts at the origin, so whatever it is commanded, ``|p_r(t)| <= v_r t`` for every ``t``.
    Obstacle ``i`` is at ``p_i(t) = (d_i + s_i t) u_i`` with ``|u_i| = 1``. By the triangle
    inequality ``|p_i(t) - p_r(t)| >= |p_i(t)| - |p_r(t)| >= d_i + (s_i - v_r) t >= d_i``
    because ``s_i >= v_r`` (``ratio_i >= 1``). The box has ``d_i >= C_s + 1`` m
    (``C_s + 1 > R_r + R_o`` too), so the separation never drops below ``C_s + 1`` m. The
    simulator's continuous minimum takes, over a step, the segment between the sampled
    relative positions: the rover's point on its chord is a convex combination of two points
    within ``v_r t_k`` and ``v_r t_{k+1}`` of the origin, so it is within ``v_r t`` too, and
    the obstacle's motion is exactly linear, so the bound holds for the computed minimum as
    well. Sensing noise, dropouts and delays change only what the controller sees, not this
    bound. Hence ``min_separation`` and ``no_collision`` hold with robustness ``>= 1`` m (up
    to floating-point round-off, ``1 - 1e-15``) for every controller, and a counterexample
    reported on this family is a bug of the search.
    """
    e = fam.setup
    obs = []
    for i in range(fam.n_obstacles):
        extra, ratio = v[f"extra{i}"], v[f"ratio{i}"]
        if extra < 0.0 or ratio < 1.0:  # a variant whose box breaks the proof is refused
            raise FamilyError(f"receding: extra{i} must be >= 0 m and ratio{i} >= 1")
        b = math.radians(v[f"bearing{i}"])
        d = e.safety + RECEDING_MARGIN + extra
        obs.append(
            _obstacle(
                fam, d * math.cos(b), d * math.sin(b), v[f"bearing{i}"], ratio * e.rover_speed
            )
        )
    return 0.0, _goal(fam), obs


def _turning_track() -> Track:
    """The recorded track of ``recorded-track``: samples every 40 s of an obstacle at the
    paper's obstacle speed (0.0278 m/s) that moves +y along ``x = 25`` m from ``y = -20`` m for
    920 s, turns left through 180 deg on a 4 m circle, and comes back along ``x = 17`` m."""
    v, step = OBSTACLE_SPEED, 40.0
    leg, r = 920.0, 4.0
    turn = math.pi * r / v  # s
    t_end = 2.0 * leg + turn
    ts = np.arange(0.0, t_end + step / 2, step)
    xy = []
    for t in ts:
        if t <= leg:
            xy.append((25.0, -20.0 + v * t))
        elif t <= leg + turn:
            a = v * (t - leg) / r  # rad turned
            y0 = -20.0 + v * leg
            xy.append((21.0 + r * math.cos(a), y0 + r * math.sin(a)))
        else:
            xy.append((17.0, -20.0 + v * leg - v * (t - leg - turn)))
    return Track(id=1, t=tuple(float(t) for t in ts), xy=tuple(xy), radius=1.0, source="family")


TURNING_TRACK = _turning_track()
"""The recorded track of the ``recorded-track`` family (synthetic, generated here)."""


def _recorded_track(fam: Family, v: Mapping[str, float]) -> Built:
    """:data:`TURNING_TRACK` shifted by ``(offset_x, offset_y)`` (m) and started at its time
    ``time_offset`` (s). Where it is present at ``t = 0`` (``0 <= time_offset <= 600`` s) it
    is on its first leg, at ``x >= 25 - 10 = 15`` m from the rover's start."""
    tr = replace(
        TURNING_TRACK,
        offset=(v["offset_x"], v["offset_y"]),
        time_offset=v["time_offset"],
        radius=fam.setup.obstacle_radius,
    )
    return 0.0, _goal(fam), [], (tr,)


# --------------------------------------------------------------------------------------
# The registry
# --------------------------------------------------------------------------------------

RECEDING_MARGIN = 1.0
"""Receding obstacles start at least ``C_s + RECEDING_MARGIN`` (m) from the rover."""

FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Add a family to the registry (``--family NAME``); returns it."""
    FAMILIES[family.name] = family
    return family


def get_family(name: str | Family) -> Family:
    """A family by name.

    Raises
    ------
    FamilyError
        Unknown name.
    """
    if isinstance(name, Family):
        return name
    if name not in FAMILIES:
        raise FamilyError(f"unknown family {name!r} (known: {', '.join(FAMILIES)})")
    return FAMILIES[name]


def family_names() -> list[str]:
    """Registered family names, in registration order."""
    return list(FAMILIES)


register_family(
    Family(
        "head-on",
        "one obstacle on a reciprocal course",
        (
            Param("meet_x", 10.0, 40.0, "m", "where the straight courses meet (x)"),
            Param("offset", -8.0, 8.0, "m", "lateral offset of the obstacle's line"),
            Param("speed_ratio", 0.25, 2.0, "1", "obstacle speed / rover speed"),
        ),
        1,
        _head_on,
    )
)
register_family(
    Family(
        "crossing",
        "one obstacle crossing the path",
        (
            Param("angle", 30.0, 150.0, "deg", "obstacle heading (from the right, moving +y)"),
            Param("speed_ratio", 0.25, 2.0, "1", "obstacle speed / rover speed"),
            Param("cross_x", 10.0, 40.0, "m", "crossing point on the path (x)"),
            Param(
                "timing",
                -300.0,
                300.0,
                "s",
                "obstacle's arrival at the crossing point after the rover's",
            ),
        ),
        1,
        _crossing,
    )
)
register_family(
    Family(
        "overtaking",
        "one slower obstacle ahead on nearly the same course",
        (
            Param("gap", 8.0, 30.0, "m", "initial distance ahead"),
            Param("offset", -6.0, 6.0, "m", "lateral offset"),
            Param("speed_ratio", 0.1, 0.8, "1", "obstacle speed / rover speed"),
            Param("heading_dev", -15.0, 15.0, "deg", "obstacle heading"),
        ),
        1,
        _overtaking,
    )
)
register_family(
    Family(
        "converging",
        "three obstacles from both sides whose closest approaches coincide",
        (
            Param("meet_x", 15.0, 35.0, "m", "common meeting point on the path (x)"),
            Param("offset", -2.0, 2.0, "m", "lateral offset of the meeting point"),
            Param("angle", 60.0, 120.0, "deg", "mean crossing angle"),
            Param("spread", 0.0, 40.0, "deg", "angle between consecutive obstacles"),
            Param("speed_ratio", 0.3, 1.5, "1", "obstacle speed / rover speed"),
            Param("timing", -60.0, 60.0, "s", "their arrival at the point after the rover's"),
        ),
        3,
        _converging,
    )
)
_SWARM_M = 8
register_family(
    Family(
        "swarm",
        f"{_SWARM_M} crossing obstacles, each with its own crossing point, angle and timing",
        (
            Param("speed_ratio", 0.3, 1.5, "1", "obstacle speed / rover speed (all)"),
            *(
                p
                for i in range(_SWARM_M)
                for p in (
                    Param(f"cross_x{i}", 8.0, 45.0, "m", f"obstacle {i}: crossing point (x)"),
                    Param(f"angle{i}", 20.0, 160.0, "deg", f"obstacle {i}: crossing angle"),
                    Param(f"timing{i}", -400.0, 400.0, "s", f"obstacle {i}: timing offset"),
                )
            ),
        ),
        _SWARM_M,
        _swarm,
    )
)
register_family(
    Family(
        "goal-behind",
        "the goal behind the rover, one obstacle crossing the way back",
        (
            Param("goal_bearing", 150.0, 210.0, "deg", "direction of the goal"),
            Param("cross_frac", 0.3, 0.8, "1", "crossing point as a fraction of the way"),
            Param("angle", 30.0, 150.0, "deg", "crossing angle to the line to the goal"),
            Param("speed_ratio", 0.25, 2.0, "1", "obstacle speed / rover speed"),
            Param("timing", -300.0, 300.0, "s", "timing offset at the crossing point"),
        ),
        1,
        _goal_behind,
    )
)
register_family(
    Family(
        "recorded-track",
        "one recorded track that crosses the path and turns back across it",
        (
            Param("offset_x", -10.0, 10.0, "m", "shift of the whole track (x)"),
            Param("offset_y", -10.0, 10.0, "m", "shift of the whole track (y)"),
            Param("time_offset", -600.0, 600.0, "s", "track time at t = 0 (< 0: appears later)"),
        ),
        1,
        _recorded_track,
    )
)
_RECEDING_M = 4
register_family(
    Family(
        "receding",
        "negative control: obstacles outside C_s moving radially away at >= the rover's "
        "speed; no violation is possible",
        tuple(
            p
            for i in range(_RECEDING_M)
            for p in (
                Param(f"bearing{i}", -180.0, 180.0, "deg", f"obstacle {i}: direction"),
                Param(
                    f"extra{i}",
                    0.0,
                    40.0,
                    "m",
                    f"obstacle {i}: start distance beyond C_s + {RECEDING_MARGIN} m (>= 0)",
                ),
                Param(f"ratio{i}", 1.0, 2.0, "1", f"obstacle {i}: speed / rover speed (>= 1)"),
            )
        ),
        _RECEDING_M,
        _receding,
        negative_control=True,
    )
)


# --------------------------------------------------------------------------------------
# The falsification benchmark's families (avo_verify.bench.falsification)
# --------------------------------------------------------------------------------------

FAST_ROVER_SPEED = 1.6 / 3.6
"""m/s (1.6 km/h): the benchmark's rover, ten times the paper's, so that an encounter takes a
tenth of the steps and 1500-simulation budgets stay affordable for the QP and NLP methods."""

CLEAR_ROVER_SPEED = 0.8 / 3.6
"""m/s (0.8 km/h): the rover of the benchmark's *clear* families. In ``crossing-clear`` the
unmodified ``avo`` survived every search of the benchmark (5 seeded runs each of CMA-ES and
CEM, 1500 simulations; in ``crossing-rare`` CMA-ES brought it to 0.6 micrometres of ``C_s``),
and ``vo`` survived the CEM but not CMA-ES (1 run in 5); at 1.6 km/h VO overshoots ``C_s`` by
millimetres once in three CEM runs. A step moves the rover 0.22 m."""

RARE_TIMING = (-6000.0, 6000.0)
"""s: the timing range of the *rare* families, four times the clear ones' +-1500 s. An
encounter needs the obstacle within a few ``C_s`` of the rover's path while the rover passes,
a window of 100-500 s for these obstacle speeds. Measured over 8,192 uniform points of each
box (seed 123, ``straight``, whose separation is the geometry's): a separation below
``C_s + 1`` m in 2.3 % of ``crossing-rare`` against 8.9 % of ``crossing-clear``. The base
``avo`` kept ``C_s`` at all of them (lowest margin 9 mm). The same widening of
``converging-clear`` was tried and dropped: the base ``avo`` broke ``C_s`` there (1 point of
8,192, by 0.42 m), so no row of it could be clean."""

SPARSE_TIMING = (-24000.0, 24000.0)
"""s: the timing range of ``crossing-sparse``, four times ``crossing-rare``'s (+-400 min): the
obstacle may pass its crossing point hours before or after the rover, as most obstacles of a
long traverse do. Measured over 8,192 uniform points of the box (seed 123): ``straight``
breaks ``C_s`` at 0.50 % of them (``crossing-rare``: 1.93 %, ``crossing-clear``: 7.3 %), a
separation below ``C_s + 1`` m at 0.67 %; the base ``avo`` kept ``C_s`` at all of them
(lowest margin 6.3 mm), but CMA-ES broke it once in 10 runs of the benchmark's control (seed
1005: by 1.4 cm, at angle 150 deg, speed ratio 0.13, crossing 10.0 m ahead, timing -342 s)."""

_BENCH_VARIANTS: tuple[tuple[str, str, float, float, dict[str, tuple[float, float]], str], ...] = (
    # (base family, name, rover speed m/s, t_max s, ranges, description)
    (
        "crossing",
        "crossing-wide",
        FAST_ROVER_SPEED,
        150.0,
        {"speed_ratio": (0.25, 1.0), "cross_x": (10.0, 500.0), "timing": (-1500.0, 1500.0)},
        "benchmark: a crossing obstacle anywhere within 500 m and +-25 min of the "
        "rover's path (rover 1.6 km/h, t_max 150 s); encounters are rare",
    ),
    (
        "head-on",
        "head-on-fast",
        FAST_ROVER_SPEED,
        80.0,
        {"meet_x": (10.0, 25.0)},
        "benchmark: head-on at 1.6 km/h, t_max 80 s",
    ),
    (
        "receding",
        "receding-fast",
        FAST_ROVER_SPEED,
        150.0,
        {},
        "benchmark negative control: receding at 1.6 km/h, t_max 150 s",
    ),
    (
        "crossing",
        "crossing-clear",
        CLEAR_ROVER_SPEED,
        300.0,
        {"speed_ratio": (0.1, 0.5), "cross_x": (10.0, 35.0), "timing": (-1500.0, 1500.0)},
        "benchmark: a slow obstacle (0.1-0.5 x the rover) crossing 10-35 m ahead within "
        "+-25 min of the rover (rover 0.8 km/h, t_max 300 s); the goal (50 m) lies at least "
        "15 m beyond every crossing point",
    ),
    (
        "converging",
        "converging-clear",
        CLEAR_ROVER_SPEED,
        300.0,
        {"meet_x": (15.0, 35.0), "speed_ratio": (0.1, 0.5), "timing": (-1500.0, 1500.0)},
        "benchmark: three slow obstacles (0.1-0.5 x the rover) from both sides meeting 15-35 m "
        "ahead within +-25 min of the rover (rover 0.8 km/h, t_max 300 s)",
    ),
    (
        "crossing",
        "crossing-rare",
        CLEAR_ROVER_SPEED,
        300.0,
        {"speed_ratio": (0.1, 0.5), "cross_x": (10.0, 35.0), "timing": RARE_TIMING},
        "benchmark: crossing-clear with the obstacle's arrival anywhere within +-100 min of the "
        "rover's (rover 0.8 km/h, t_max 300 s): an encounter in about 2 % of the box",
    ),
    (
        "crossing",
        "crossing-sparse",
        CLEAR_ROVER_SPEED,
        300.0,
        {"speed_ratio": (0.1, 0.5), "cross_x": (10.0, 35.0), "timing": SPARSE_TIMING},
        "benchmark: crossing-clear with the obstacle's arrival anywhere within +-400 min of the "
        "rover's (rover 0.8 km/h, t_max 300 s): an encounter in about 0.7 % of the box",
    ),
)
for _base, _name, _speed, _t_max, _ranges, _text in _BENCH_VARIANTS:
    _fam = FAMILIES[_base].variant(name=_name, ranges=_ranges, t_max=_t_max, rover_speed=_speed)
    register_family(replace(_fam, description=_text))


# --------------------------------------------------------------------------------------
# Shifted boxes: the same scenarios, no simple value on an encounter
# --------------------------------------------------------------------------------------


def shifted(family: Family | str, name: str, shifts: Mapping[str, float]) -> Family:
    """``family`` renamed ``name`` with parameter ``p`` replaced by ``p_shifted = p + shift``
    for every ``p: shift`` (family units) of ``shifts``: the same scenarios, but the simple
    values (0, the bounds) land elsewhere."""
    base = get_family(family)
    unknown = set(shifts) - set(base.names)
    if unknown:
        raise FamilyError(f"family {base.name!r} has no parameters {sorted(unknown)}")
    params = tuple(
        replace(p, name=p.name + "_shifted", low=p.low + shifts[p.name],
                high=p.high + shifts[p.name], doc=f"{p.doc}, plus {shifts[p.name]:g} {p.unit}")
        if p.name in shifts else p
        for p in base.params
    )  # fmt: skip
    moved = tuple((k + "_shifted", k, float(s)) for k, s in shifts.items())
    builder = ShiftedBuilder(base.builder, moved)
    text = f"{base.description}; the axes {', '.join(sorted(shifts))} shifted (no simple value "
    text += "is an encounter)"
    return replace(base, name=name, description=text, params=params, builder=builder)


for _base in ("crossing-clear", "crossing-rare", "crossing-sparse"):
    register_family(shifted(_base, _base + "-shifted", {"timing": TIMING_SHIFT}))


# --------------------------------------------------------------------------------------
# Adversaries that change course (properties.turning)
# --------------------------------------------------------------------------------------


def turning_family(
    name: str,
    spec: TurningSpec,
    base: Family | str = "crossing-clear",
    description: str | None = None,
) -> Family:
    """A family whose one obstacle starts on ``base``'s crossing course and then changes
    heading and speed at ``spec.k - 1`` control points (:mod:`properties.turning`).

    Parameters
    ----------
    name : str
    spec : TurningSpec
        ``k``, the turn-rate bound and the speed bounds.
    base : Family or str
        A crossing family (its ``angle``, ``speed_ratio``, ``cross_x``, ``timing`` box and
        its fixed setup).
    description : str, optional
    """
    b = get_family(base)
    if b.names != ("angle", "speed_ratio", "cross_x", "timing"):
        raise FamilyError(f"turning_family needs a crossing family, got {b.name!r}")
    e = b.setup
    extra = tuple(Param(*p) for p in turning_params(spec, e.t_max, e.dt))
    text = description or (
        f"{b.description}; the obstacle changes heading (<= {spec.turn_rate:g} deg/s mean "
        f"turn rate) and speed ({spec.speed_low:g}-{spec.speed_high:g} x the rover) at "
        f"{spec.k - 1} control points"
    )
    return Family(name, text, (*b.params, *extra), 1, TurningBuilder(spec), e)


register_family(
    turning_family(
        "crossing-turning",
        TURNING_SPEC,
        "crossing-clear",
        "a crossing-clear obstacle that changes heading (<= 100 deg) and speed (0.1-0.5 x the "
        "rover) at 100 s and 200 s; piecewise-linear, stepped exactly (a recorded track)",
    )
)
