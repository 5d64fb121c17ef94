"""Test helper: a small in-memory scenario with the rover at the origin, the way the unit tests
of the controllers, the sensor and the simulator build theirs."""

from __future__ import annotations

from collections.abc import Iterable

from avo_verify.scenario import Goal, Obstacle, Rover, Safety, Scenario, SimSettings
from avo_verify.tracks import Track


def origin_scenario(
    goal: tuple[float, float],
    speed: float,
    radius: float,
    *,
    min_separation: float,
    t_max: float,
    goal_radius: float = 0.5,
    heading_deg: float = 0.0,
    c: float = 0.5,
    dt: float = 1.0,
    obstacles: Iterable[Obstacle] = (),
    tracks: Iterable[Track] = (),
    name: str = "",
) -> Scenario:
    """A scenario with the rover at ``(0, 0)`` (speed m/s, radius m, heading deg, c 1/s), the
    goal at ``goal`` (m) of radius ``goal_radius`` (m), steps of ``dt`` s up to ``t_max`` s,
    and the given obstacles and recorded tracks."""
    return Scenario(
        rover=Rover((0.0, 0.0), heading_deg, speed, c, radius),
        goal=Goal(goal, goal_radius),
        safety=Safety(min_separation),
        sim=SimSettings(dt, t_max),
        obstacles=tuple(obstacles),
        tracks=tuple(tracks),
        name=name,
    )
