"""Adversaries that change course: piecewise-constant heading and speed, stepped exactly.

An obstacle of a *turning* family starts on a crossing course (the ``crossing`` family's
``angle``, ``speed_ratio``, ``cross_x`` and ``timing``: where it would be on that straight
course at ``t = 0``) and then follows a heading and speed signal with ``k`` control points:
the run ``[0, t_max]`` is cut into ``k`` equal segments whose boundaries are whole steps, and
on segment ``j`` the heading and speed are constant. At the boundary ``j`` (``j = 1 .. k-1``)
the heading changes by ``turn{j}`` (deg) and the speed is multiplied by ``speed_scale{j}``,
then clipped to the family's speed bounds. The turn-rate bound ``turn_rate`` (deg/s) bounds
every change by ``turn_rate`` times the segment's duration (the mean turn rate over a segment
never exceeds it); the speed bounds bound every segment's speed (``speed_ratio`` times the
rover's speed, the same range as the initial speed).

Stepped exactly. The obstacle is a recorded track (:class:`avo_verify.tracks.Track`) whose
samples are the segment boundaries (and ``t = 0``, ``t_max + dt``): between samples it moves
linearly, so within every simulation step its motion is one straight segment and the
simulator's closed-form continuous separation stays exact (the boundaries fall on step ends;
the simulator also splits a step at a sample time, so this holds for any boundary). No
simulator change: a turning scenario is a scenario file with a ``[[tracks]]`` table, and a
counterexample replays bit for bit like any other.

The constant-velocity members of a turning family are its points with every ``turn{j} = 0``
and every ``speed_scale{j} = 1``: exactly the ``crossing`` family's scenarios on the same
``angle``, ``speed_ratio``, ``cross_x``, ``timing`` box (:func:`constant_velocity_ranges`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from avo_verify.tracks import Track

__all__ = [
    "TURNING_SPEC",
    "TurningBuilder",
    "TurningSpec",
    "constant_velocity_ranges",
    "turning_params",
    "turning_track",
]


@dataclass(frozen=True)
class TurningSpec:
    """The signal of a turning family.

    Attributes
    ----------
    k : int
        Control points: segments of constant heading and speed (>= 1).
    turn_rate : float
        Bound of the mean turn rate over a segment (deg/s, >= 0).
    speed_low, speed_high : float
        Bounds of every segment's speed, as a ratio to the rover's speed.
    scale_low, scale_high : float
        Range of the speed multiplier at a control point (``scale_low <= 1 <= scale_high``).
    """

    k: int = 3
    turn_rate: float = 1.0
    speed_low: float = 0.1
    speed_high: float = 0.5
    scale_low: float = 0.5
    scale_high: float = 2.0

    def __post_init__(self) -> None:
        if int(self.k) != self.k or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        if not (self.turn_rate >= 0.0 and 0.0 < self.speed_low <= self.speed_high):
            raise ValueError("turn_rate must be >= 0 and 0 < speed_low <= speed_high")
        if not (0.0 < self.scale_low <= 1.0 <= self.scale_high):
            raise ValueError("speed scales must satisfy 0 < scale_low <= 1 <= scale_high")

    def boundaries(self, t_max: float, dt: float) -> list[float]:
        """Times of the control points ``j = 1 .. k-1`` (s): equal segments, whole steps."""
        steps = round(t_max / dt)
        return [round(j * steps / self.k) * dt for j in range(1, self.k)]

    def max_turn(self, t_max: float, dt: float) -> float:
        """The largest heading change at one control point (deg): ``turn_rate`` times the
        shortest segment's duration."""
        ts = [0.0, *self.boundaries(t_max, dt), t_max]
        return self.turn_rate * min(b - a for a, b in itertools.pairwise(ts))


def turning_params(spec: TurningSpec, t_max: float, dt: float) -> list[tuple]:
    """The signal's parameters: ``(name, low, high, unit, doc)`` for ``turn{j}`` and
    ``speed_scale{j}``, ``j = 1 .. k-1``."""
    m = spec.max_turn(t_max, dt)
    out: list[tuple] = []
    for j, t in enumerate(spec.boundaries(t_max, dt), start=1):
        out.append((f"turn{j}", -m, m, "deg", f"heading change at t = {t:g} s (+ is left)"))
        out.append(
            (f"speed_scale{j}", spec.scale_low, spec.scale_high, "1",
             f"speed multiplier at t = {t:g} s (clipped to the speed bounds)")
        )  # fmt: skip
    return out


def constant_velocity_ranges(spec: TurningSpec) -> dict[str, tuple[float, float]]:
    """Ranges that pin the signal to constant velocity (every turn 0, every scale 1)."""
    out: dict[str, tuple[float, float]] = {}
    for j in range(1, spec.k):
        out[f"turn{j}"] = (0.0, 0.0)
        out[f"speed_scale{j}"] = (1.0, 1.0)
    return out


def turning_track(
    spec: TurningSpec,
    v: Mapping[str, float],
    rover_speed: float,
    t_max: float,
    dt: float,
    radius: float,
) -> Track:
    """The obstacle's track for the values ``v`` of a turning family (module docstring).

    Parameters
    ----------
    spec : TurningSpec
    v : mapping
        ``angle`` (deg), ``speed_ratio``, ``cross_x`` (m), ``timing`` (s), and ``turn{j}``
        (deg), ``speed_scale{j}`` for ``j = 1 .. k-1``.
    rover_speed, t_max, dt, radius : float
        m/s, s, s, m.

    Returns
    -------
    Track
        Samples at ``t = 0``, the control points and ``t_max + dt`` (scenario clock).
    """
    speed = v["speed_ratio"] * rover_speed
    heading = v["angle"]
    h = math.radians(heading)
    t_arrive = v["cross_x"] / rover_speed + v["timing"]
    x, y = v["cross_x"] - speed * t_arrive * math.cos(h), -speed * t_arrive * math.sin(h)
    times = [0.0, *spec.boundaries(t_max, dt), t_max + dt]
    xy = [(x, y)]
    lo, hi = spec.speed_low * rover_speed, spec.speed_high * rover_speed
    for j in range(1, len(times)):
        seg = times[j] - times[j - 1]
        x += speed * seg * math.cos(h)
        y += speed * seg * math.sin(h)
        xy.append((x, y))
        if j < spec.k:  # the control point j: new heading and speed for segment j
            heading += v[f"turn{j}"]
            h = math.radians(heading)
            speed = float(np.clip(speed * v[f"speed_scale{j}"], lo, hi))
    return Track(id=1, t=tuple(times), xy=tuple(xy), radius=radius, source="family")


@dataclass(frozen=True)
class TurningBuilder:
    """Builder of a turning family (:func:`properties.turning.turning_track`)."""

    spec: TurningSpec

    def __call__(self, fam: Any, v: Mapping[str, float]) -> Any:
        e = fam.setup
        tr = turning_track(self.spec, v, e.rover_speed, e.t_max, e.dt, e.obstacle_radius)
        return 0.0, (e.goal_distance, 0.0), [], (tr,)


TURNING_SPEC = TurningSpec(k=3, turn_rate=1.0, speed_low=0.1, speed_high=0.5)
"""The signal of ``crossing-turning``: 3 control points (2 changes, at 100 s and 200 s of
the 300 s run), turns of at most 1 deg/s on average over a 100 s segment (100 deg), speeds
0.1-0.5 x the rover (the range of its initial speed), multipliers 0.5-2 per change."""
