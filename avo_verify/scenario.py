"""Scenarios: the TOML schema of ``docs/scenario-schema.md``, validated into frozen dataclasses.

The schema, key by key, is ``docs/scenario-schema.md`` (recorded obstacle motion,
``[[tracks]]``, is ``docs/scenario-tracks.md``); ``examples/scenario.toml`` is a commented
example the test-suite parses. Every error names the file, the key and the reason
(:class:`ScenarioError`, an :class:`~avo_verify.errors.InputError`); the CLI turns it into
exit code 2 without a traceback. :func:`save_scenario` writes a file that
:func:`load_scenario` reads back to an equal :class:`Scenario` (floats are written with
``repr``, which round-trips exactly).
"""

from __future__ import annotations

import math
import re
import sys
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .agents import Agent, agent_to_table, parse_agent_tables
from .errors import InputError
from .tomlspec import Table, read_toml
from .tracks import Track, TrackError, parse_track_tables, track_to_table
from .unicycle import MODELS

__all__ = [
    "BUILTIN_SCENARIOS",
    "MAX_HEADING_DEG",
    "MAX_OBSTACLES",
    "MAX_STEPS",
    "MAX_STEP_OBSTACLES",
    "MIN_DT",
    "Agent",
    "CoarseStepWarning",
    "Goal",
    "Obstacle",
    "Rover",
    "Safety",
    "Scenario",
    "ScenarioError",
    "SimSettings",
    "coarse_step_message",
    "dumps_scenario",
    "load_scenario",
    "parse_scenario",
    "read_toml",
    "resolve_scenario",
    "save_scenario",
    "scenario_to_dict",
]


MAX_STEPS = 100_000
"""The most steps (``ceil(t_max / dt)``) a scenario may ask for: 100,000 (the built-ins use
3600). It bounds every run: a recorded ``run`` keeps about ``10 + 8 M`` floats per step, and
MPC costs milliseconds per step; beyond it the file is rejected (exit 2) naming ``sim.t_max``."""


MIN_DT = 1e-6
"""The smallest step ``sim.dt`` a scenario may ask for (s): a microsecond is far below any
controller's period, and beyond it the step count and the sums of a run lose meaning."""

MAX_OBSTACLES = 1000
"""The most obstacles (constant-velocity ones plus recorded tracks) a scenario may have. The
AVO rule (2) grows its inside set to a fixed point over obstacle pairs: O(M^2) work per pass
and up to M passes per step (one or two in practice); at M = 1000 one pass is 10^6 pair
tests. Beyond it the file is rejected (exit 2) naming its obstacles."""

MAX_STEP_OBSTACLES = 5_000_000
"""The most ``steps x max(obstacles, 1)`` a scenario may ask for. A recorded ``run`` keeps
about ``10 + 8 M`` floats per step, so this bounds a run's trajectory to a few hundred MB
(100,000 steps with 50 obstacles, or the built-ins' 3600 steps with 1000)."""

MAX_HEADING_DEG = 3600.0
"""The largest magnitude of a heading (deg): ten turns; a larger angle is a typo, and at
1e300 degrees the cosine is noise."""


class CoarseStepWarning(UserWarning):
    """A step so coarse that the separation can shrink by more than ``C_s`` within one step;
    the CLI prints it on stderr (``avo-verify CMD: warning: FILE: sim.dt: ...``)."""


class ScenarioError(InputError):
    """A scenario that cannot be used: names the source, the key and the reason."""


def cos_sin_deg(deg: float) -> tuple[float, float]:
    """``(cos, sin)`` of an angle in degrees, exact at multiples of 90 deg.

    ``math.sin(math.radians(180))`` is 1.2e-16, not 0: an obstacle heading 180 deg would get
    a sideways velocity of 1e-16 times its speed, and a "head-on" scenario would not be
    symmetric (a controller could escape by round-off). Quadrant multiples are snapped.
    """
    q, r = divmod(float(deg), 90.0)
    if r == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(q) % 4]
    h = math.radians(deg)
    return math.cos(h), math.sin(h)


@dataclass(frozen=True)
class Rover:
    """The rover.

    Position (m), heading (deg), speed (m/s; the initial speed of a ``unicycle``), c (1/s),
    radius (m), omega_max (rad/s or None); ``model`` (``constant-speed``, the paper's, or
    ``unicycle``: :mod:`avo_verify.unicycle`) with its ``max_speed`` (m/s) and ``accel_max``
    (m/s^2), None for ``constant-speed``.
    """

    position: tuple[float, float]
    heading_deg: float
    speed: float
    c: float
    radius: float
    omega_max: float | None = None
    model: str = "constant-speed"
    max_speed: float | None = None
    accel_max: float | None = None

    @property
    def heading(self) -> float:
        """Initial heading (rad)."""
        return math.radians(self.heading_deg)


@dataclass(frozen=True)
class Goal:
    """The waypoint: position (m) and the radius (m) within which it counts as reached."""

    position: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle at constant velocity.

    Position (m), heading (deg), speed (m/s), radius (m).
    """

    position: tuple[float, float]
    heading_deg: float
    speed: float
    radius: float

    @property
    def velocity(self) -> tuple[float, float]:
        """Velocity (m/s); exact for headings that are multiples of 90 deg."""
        c, s = cos_sin_deg(self.heading_deg)
        return (self.speed * c, self.speed * s)


@dataclass(frozen=True)
class Safety:
    """The safety distance ``C_s`` (m), measured centre to centre."""

    min_separation: float


@dataclass(frozen=True)
class SimSettings:
    """Fixed step ``dt`` (s) and horizon ``t_max`` (s)."""

    dt: float
    t_max: float

    @property
    def n_steps(self) -> int:
        """Number of steps to reach ``t_max`` (the last may end past it by < dt)."""
        return math.ceil(self.t_max / self.dt - 1e-9)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (the schema: ``docs/scenario-schema.md``)."""

    rover: Rover
    goal: Goal
    safety: Safety
    sim: SimSettings
    obstacles: tuple[Obstacle, ...] = ()
    name: str = ""
    description: str = ""
    tracks: tuple[Track, ...] = ()
    source: str = field(default="<memory>", compare=False)
    agents: tuple[Agent, ...] = ()

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles M (constant-velocity obstacles, reactive agents, then recorded
        tracks)."""
        return len(self.obstacles) + len(self.agents) + len(self.tracks)

    def obstacle_states(self) -> np.ndarray:
        """Initial states ``(M, 4)`` of the constant-velocity obstacles, then of the agents
        (:mod:`avo_verify.agents`): x, y, vx, vy (m, m/s)."""
        rows = [(*o.position, *o.velocity) for o in self.obstacles]
        rows += [(*a.position, *a.velocity) for a in self.agents]
        return np.asarray(rows, dtype=float).reshape(len(rows), 4)

    def with_obstacles(self, obstacles: tuple[Obstacle, ...]) -> Scenario:
        """A copy with other obstacles (validated)."""
        return _check_semantics(replace(self, obstacles=tuple(obstacles)))


# --------------------------------------------------------------------------- parsing

_KEYS: dict[str, tuple[str, ...]] = {
    "rover": (
        "position",
        "heading_deg",
        "speed",
        "c",
        "radius",
        "omega_max",
        "model",
        "max_speed",
        "accel_max",
    ),
    "goal": ("position", "radius"),
    "obstacles": ("position", "heading_deg", "speed", "radius"),
    "safety": ("min_separation",),
    "sim": ("dt", "t_max"),
}
_POINTS = ("position",)
_OPTIONAL = ("omega_max", "model", "max_speed", "accel_max")
_STRINGS = ("model",)
_TOP_LEVEL = {
    "name",
    "description",
    "rover",
    "goal",
    "obstacles",
    "safety",
    "sim",
    "tracks",
    "agents",
}
_REQUIRED_TABLES = ("rover", "goal", "safety", "sim")


def _fields(table: Table, kind: str) -> dict[str, Any]:
    """The typed values of a ``kind`` table (``rover``, ``goal``, ...), in schema order."""
    out: dict[str, Any] = {}
    for k in _KEYS[kind]:
        if k in _OPTIONAL and not table.has(k):
            continue
        if k in _STRINGS:
            out[k] = table.string(k)
        else:
            out[k] = table.point(k) if k in _POINTS else table.number(k)
    return out


def _require(cond: bool, source: str, key: str, reason: str) -> None:
    if not cond:
        raise ScenarioError(source, key, reason)


def parse_scenario(data: Mapping[str, Any], source: str = "<memory>") -> Scenario:
    """Validate a decoded TOML document into a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Naming ``source``, the offending key and the reason.
    """
    doc = Table(data, source, allowed=sorted(_TOP_LEVEL), error=ScenarioError)
    name = doc.string("name", "")
    description = doc.string("description", "")
    tables = {  # in file order, so the first problem is the one reported
        t: _fields(doc.table(t, allowed=_KEYS[t], required=_required(t)), t)
        for t in _REQUIRED_TABLES
    }
    obstacles = tuple(
        Obstacle(**_fields(o, "obstacles"))
        for o in doc.tables("obstacles", allowed=_KEYS["obstacles"], required=_KEYS["obstacles"])
    )
    rover = Rover(**tables["rover"])
    agents = parse_agent_tables(doc.tables("agents"), rover.position, rover.radius)
    try:
        tracks = parse_track_tables(data.get("tracks", []), source, rover.position, rover.radius)
    except TrackError as exc:
        raise ScenarioError(exc.source, exc.key, exc.reason) from None
    scenario = Scenario(
        rover=rover,
        goal=Goal(**tables["goal"]),
        safety=Safety(**tables["safety"]),
        sim=SimSettings(**tables["sim"]),
        tracks=tracks,
        obstacles=obstacles,
        name=name,
        description=description,
        source=source,
        agents=agents,
    )
    return _check_semantics(scenario)


def _required(kind: str) -> tuple[str, ...]:
    return tuple(k for k in _KEYS[kind] if k not in _OPTIONAL)


def _check_semantics(s: Scenario) -> Scenario:
    src = s.source
    r = s.rover
    _require(r.speed > 0.0, src, "rover.speed", f"must be > 0 m/s, got {r.speed!r}")
    _require(r.c > 0.0, src, "rover.c", f"must be > 0 1/s, got {r.c!r}")
    _require(r.radius >= 0.0, src, "rover.radius", f"must be >= 0 m, got {r.radius!r}")
    if r.omega_max is not None:
        _require(
            r.omega_max > 0.0, src, "rover.omega_max", f"must be > 0 rad/s, got {r.omega_max!r}"
        )
    _check_model(r, src)
    _require(s.goal.radius > 0.0, src, "goal.radius", f"must be > 0 m, got {s.goal.radius!r}")
    _require(
        s.safety.min_separation >= 0.0,
        src,
        "safety.min_separation",
        f"must be >= 0 m, got {s.safety.min_separation!r}",
    )
    _require(s.sim.dt >= MIN_DT, src, "sim.dt", f"must be >= {MIN_DT:g} s, got {s.sim.dt!r}")
    _require(s.sim.t_max >= s.sim.dt, src, "sim.t_max", f"must be >= sim.dt, got {s.sim.t_max!r}")
    steps = s.sim.t_max / s.sim.dt  # a float: never a 300-digit count in a message
    _require(
        steps <= MAX_STEPS,
        src,
        "sim.t_max",
        f"{steps:.4g} steps of dt = {s.sim.dt:g} s, more than the {MAX_STEPS} allowed: "
        "use a larger dt or a shorter t_max",
    )
    m = s.n_obstacles
    _require(
        m <= MAX_OBSTACLES,
        src,
        "tracks" if s.tracks else "obstacles",
        f"{m} obstacles, more than the {MAX_OBSTACLES} allowed (docs/limits-and-safety.md)",
    )
    _require(
        s.sim.n_steps * max(m, 1) <= MAX_STEP_OBSTACLES,
        src,
        "sim.t_max",
        f"{s.sim.n_steps} steps x {m} obstacles = {s.sim.n_steps * max(m, 1)}, more than the "
        f"{MAX_STEP_OBSTACLES} allowed: use a larger dt, a shorter t_max or fewer obstacles",
    )
    _require(
        abs(r.heading_deg) <= MAX_HEADING_DEG,
        src,
        "rover.heading_deg",
        f"must be in [-{MAX_HEADING_DEG:g}, {MAX_HEADING_DEG:g}] deg, got {r.heading_deg!r}",
    )
    for i, o in enumerate(s.obstacles):
        key = f"obstacles[{i}]"
        _require(o.speed >= 0.0, src, f"{key}.speed", f"must be >= 0 m/s, got {o.speed!r}")
        _require(
            abs(o.heading_deg) <= MAX_HEADING_DEG,
            src,
            f"{key}.heading_deg",
            f"must be in [-{MAX_HEADING_DEG:g}, {MAX_HEADING_DEG:g}] deg, got {o.heading_deg!r}",
        )
        _require(o.radius >= 0.0, src, f"{key}.radius", f"must be >= 0 m, got {o.radius!r}")
        d = math.dist(o.position, r.position)
        _require(
            d >= o.radius + r.radius,
            src,
            f"{key}.position",
            f"overlaps the rover at t = 0 (distance {d:.6g} m < radii sum "
            f"{o.radius + r.radius:.6g} m)",
        )
    return s


def _check_model(r: Rover, src: str) -> None:
    """``rover.model`` and its keys: ``max_speed`` and ``accel_max`` with ``unicycle`` only."""
    _require(
        r.model in MODELS,
        src,
        "rover.model",
        f"must be one of {', '.join(MODELS)}, got {r.model!r}",
    )
    for key in ("max_speed", "accel_max"):
        v = getattr(r, key)
        if r.model != "unicycle":
            _require(v is None, src, f"rover.{key}", 'only with rover.model = "unicycle"')
            continue
        unit = "m/s" if key == "max_speed" else "m/s^2"
        _require(
            v is not None, src, f"rover.{key}", 'missing required key (rover.model = "unicycle")'
        )
        assert v is not None  # for the type checker: _require raised otherwise
        _require(v > 0.0, src, f"rover.{key}", f"must be > 0 {unit}, got {v!r}")
        _require(v >= sys.float_info.min, src, f"rover.{key}", "must be normal (no subnormals)")
    if r.model == "unicycle":
        assert r.max_speed is not None
        _require(
            r.speed <= r.max_speed,
            src,
            "rover.speed",
            f"the initial speed must be <= rover.max_speed = {r.max_speed!r} m/s, got {r.speed!r}",
        )


def coarse_step_message(s: Scenario) -> str | None:
    """Why the step is too coarse for the safety distance, or None when it is not.

    Within one step of ``dt`` the rover (speed ``v``) and the fastest obstacle (``v_o``) can
    close their distance by up to ``(v + v_o) dt``; when that exceeds ``C_s`` the controller,
    which acts once per step, may first see a conflict when it is already inside ``C_s``.
    Recorded tracks count with their fastest piece; scenarios without obstacles never warn.
    """
    speeds = [o.speed for o in s.obstacles] + [t.max_speed() for t in s.tracks]
    speeds += [a.max_speed for a in s.agents]
    if not speeds:
        return None
    v_o = max(speeds)
    v = max(s.rover.speed, s.rover.max_speed or 0.0)  # a braking rover's top speed
    closing = (v + v_o) * s.sim.dt
    if closing <= s.safety.min_separation:
        return None
    return (
        f"{s.source}: sim.dt: one step of {s.sim.dt:g} s closes up to {closing:.4g} m "
        f"(rover {v:g} m/s + fastest obstacle {v_o:g} m/s), more than "
        f"safety.min_separation = {s.safety.min_separation:g} m: the controller acts once per "
        "step and may first react inside the safety distance"
    )


def _warn_coarse(s: Scenario) -> Scenario:
    msg = coarse_step_message(s)
    if msg is not None:
        warnings.warn(msg, CoarseStepWarning, stacklevel=3)
    return s


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        If the file is missing, is not TOML, or breaks the schema.
    """
    data, _ = read_toml(path, ScenarioError)
    return _warn_coarse(parse_scenario(data, str(path)))


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The TOML document of a scenario (inverse of :func:`parse_scenario`)."""
    rover: dict[str, Any] = {
        "position": list(s.rover.position),
        "heading_deg": s.rover.heading_deg,
        "speed": s.rover.speed,
        "c": s.rover.c,
        "radius": s.rover.radius,
    }
    if s.rover.omega_max is not None:
        rover["omega_max"] = s.rover.omega_max
    if s.rover.model != "constant-speed":
        rover |= {
            "model": s.rover.model,
            "max_speed": s.rover.max_speed,
            "accel_max": s.rover.accel_max,
        }
    doc: dict[str, Any] = {}
    if s.name:
        doc["name"] = s.name
    if s.description:
        doc["description"] = s.description
    doc |= {
        "rover": rover,
        "goal": {"position": list(s.goal.position), "radius": s.goal.radius},
        "safety": {"min_separation": s.safety.min_separation},
        "sim": {"dt": s.sim.dt, "t_max": s.sim.t_max},
    }
    if s.obstacles:
        doc["obstacles"] = [
            {
                "position": list(o.position),
                "heading_deg": o.heading_deg,
                "speed": o.speed,
                "radius": o.radius,
            }
            for o in s.obstacles
        ]
    if s.agents:
        doc["agents"] = [agent_to_table(a) for a in s.agents]
    if s.tracks:  # inline samples: a saved scenario does not depend on the track file
        doc["tracks"] = [track_to_table(t) for t in s.tracks]
    return doc


def save_scenario(s: Scenario, path: str | Path) -> None:
    """Write a scenario as TOML that :func:`load_scenario` reads back to an equal scenario."""
    Path(path).write_text(dumps_scenario(s), encoding="utf-8")


_NUMBER_ARRAY = re.compile(r"\[\n((?:[ ]+[-+0-9.eE]+,\n)+)[ ]*\]")  # nested: track samples


def dumps_scenario(s: Scenario) -> str:
    """The TOML text of a scenario (``[x, y]`` pairs and ``[t, x, y]`` samples on one line)."""
    import tomli_w  # lazy: only writers need it

    text = tomli_w.dumps(scenario_to_dict(s))
    return _NUMBER_ARRAY.sub(
        lambda m: "[" + ", ".join(v.strip().rstrip(",") for v in m.group(1).splitlines()) + "]",
        text,
    )


# --------------------------------------------------------------------------- built-ins

BUILTIN_SCENARIOS: tuple[str, ...] = (
    "paper",
    "head-on",
    "crossing",
    "overtaking",
    "converging",
    "swarm",
    "goal-behind",
    "crowd",
    "crowd-orca",
)


def _builtin_resource(name: str):
    return resources.files("avo_verify") / "data" / "scenarios" / f"{name}.toml"


def resolve_scenario(spec: str | Path) -> Scenario:
    """A scenario from a file path or a built-in name.

    A string that names an existing file is read as a file; otherwise it must be a built-in
    name.
    """
    p = Path(spec)
    if str(spec) not in BUILTIN_SCENARIOS or p.is_file():
        if not p.is_file() and p.suffix != ".toml":
            raise ScenarioError(
                str(spec),
                "",
                f"no such file, and not a built-in scenario ({', '.join(BUILTIN_SCENARIOS)})",
            )
        return load_scenario(p)
    res = _builtin_resource(str(spec))
    data = tomllib.loads(res.read_text(encoding="utf-8"))
    return parse_scenario(data, f"builtin:{spec}")
