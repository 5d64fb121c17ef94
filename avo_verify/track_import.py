"""``avo-verify import``: a scenario around a recorded track file.

The written scenario references the track file (``[[tracks]] file = ...``, relative to the
scenario) with every id except the rover's as an obstacle. The rover either replaces one of the
recorded agents (``rover_from``: it starts at that agent's first sample, heading to its second,
at its mean speed, with the goal at its last sample, and the scenario's ``t = 0`` is that first
sample's time) or is given (``start``, ``goal``; ``t = 0`` is the file's first sample). The
scenario is validated as :func:`avo_verify.scenario.load_scenario` would before it is written,
so a track overlapping the rover at the first sample is reported with its file and line.

Defaults (SI units), each a command-line option: obstacle radius 0.3 m and rover radius 0.3 m
(a pedestrian and a small robot), ``c = 1`` 1/s, safety distance 1.0 m, goal radius 0.5 m,
``dt`` the file's median sample interval, ``t_max`` twice the straight-line time to the goal.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .outpaths import atomic_write_text, check_new_file
from .scenario import Scenario, ScenarioError, parse_scenario
from .tracks import TrackError, read_track_file

__all__ = ["import_tracks"]

_ONE_LINE = re.compile(r"\[\n((?:[ ]+[-+0-9.eE]+,\n)+)\]")  # tomli_w's arrays, on one line


def _err(source: str, key: str, reason: str) -> ScenarioError:
    return ScenarioError(source, key, reason)


def import_tracks(
    path: str | Path,
    fmt: str,
    out: str | Path,
    *,
    frame_dt: float | None = None,
    rover_from: int | None = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    speed: float | None = None,
    heading_deg: float | None = None,
    radius: float = 0.3,
    rover_radius: float = 0.3,
    c: float = 1.0,
    safety: float = 1.0,
    goal_radius: float = 0.5,
    dt: float | None = None,
    t_max: float | None = None,
) -> Scenario:
    """Write ``out`` (a scenario TOML) around the track file ``path``; return the scenario.

    Parameters
    ----------
    path : str or Path
        The track file.
    fmt : {"csv", "eth-ucy"}
    out : str or Path
        Scenario file to write.
    frame_dt : float, optional
        Seconds per frame (``eth-ucy``).
    rover_from : int, optional
        The id whose recorded start, mean speed and end become the rover's start, speed and
        goal; it is not an obstacle.
    start, goal : (float, float), optional
        Rover start and goal (m); required without ``rover_from`` (and override it).
    speed : float, optional
        Rover speed (m/s); default the ``rover_from`` track's mean speed, else 1.0.
    heading_deg : float, optional
        Initial heading (deg); default towards the ``rover_from`` track's second sample, else
        towards the goal.
    radius, rover_radius, c, safety, goal_radius, dt, t_max : float
        See the module docstring.

    Raises
    ------
    ScenarioError
        A bad track file (file, line, reason), a missing start or goal, or a scenario that
        does not validate.
    """
    source = str(path)
    out = check_new_file(out, "--out", inputs=[path])  # before reading: never over the input
    try:
        tracks = read_track_file(path, fmt, frame_dt=frame_dt, radius=radius)
    except TrackError as exc:
        raise _err(exc.source, exc.key, exc.reason) from None
    ids = [t.id for t in tracks]
    t0 = min(t.t[0] for t in tracks)
    rover_track = None
    if rover_from is not None:
        if rover_from not in ids:
            raise _err(source, "--rover-from", f"id {rover_from} is not in the file (ids: {ids})")
        rover_track = tracks[ids.index(rover_from)]
        if len(rover_track.t) < 2:
            raise _err(source, "--rover-from", f"id {rover_from} has a single sample")
        t0 = rover_track.t[0]
        start = start if start is not None else rover_track.xy[0]
        goal = goal if goal is not None else rover_track.xy[-1]
        if speed is None:
            speed = rover_track.mean_speed()
        if heading_deg is None:
            (x0, y0), (x1, y1) = rover_track.xy[0], rover_track.xy[1]
            heading_deg = math.degrees(math.atan2(y1 - y0, x1 - x0))
    if start is None or goal is None:
        raise _err("import", "--start/--goal", "give both, or --rover-from ID")
    start = (float(start[0]), float(start[1]))
    goal = (float(goal[0]), float(goal[1]))
    speed = 1.0 if speed is None else float(speed)
    if heading_deg is None:
        heading_deg = math.degrees(math.atan2(goal[1] - start[1], goal[0] - start[0]))
    if dt is None:
        gaps = np.concatenate([np.diff(t.t) for t in tracks if len(t.t) > 1] or [np.ones(1)])
        dt = round(float(np.median(gaps)), 9)  # frame * frame_dt differences: 0.4000000000004
    if t_max is None:
        t_max = round(max(2.0 * math.dist(start, goal) / speed, dt), 9) if speed > 0 else dt
    obstacle_ids = [i for i in ids if i != rover_from]
    if not obstacle_ids:
        raise _err(source, "", "no obstacle ids left besides the rover's")
    rel = os.path.relpath(Path(path).resolve(), out.resolve().parent)
    table: dict[str, Any] = {"file": Path(rel).as_posix(), "format": fmt}
    if fmt == "eth-ucy":
        table["frame_dt"] = frame_dt
    table |= {"radius": radius, "ids": obstacle_ids, "time_offset": float(t0)}
    doc: dict[str, Any] = {
        "name": f"imported-{Path(path).stem}",
        "description": f"recorded tracks of {Path(path).name}"
        + (f", rover in place of id {rover_from}" if rover_from is not None else ""),
        "rover": {
            "position": list(start),
            "heading_deg": float(heading_deg),
            "speed": round(speed, 9),
            "c": float(c),
            "radius": float(rover_radius),
        },
        "goal": {"position": list(goal), "radius": float(goal_radius)},
        "safety": {"min_separation": float(safety)},
        "sim": {"dt": float(dt), "t_max": float(t_max)},
        "tracks": [table],
    }
    try:  # the checks a load of the written file makes; errors name the options, not --out
        scenario = parse_scenario(doc, str(out))
    except ScenarioError as exc:
        if exc.source != str(out):
            raise
        raise _err("import options", exc.key, exc.reason) from None
    text = _ONE_LINE.sub(
        lambda m: "[" + ", ".join(v.strip(" ,") for v in m.group(1).splitlines()) + "]",
        tomli_w.dumps(doc),
    )
    atomic_write_text(out, text)
    return scenario
