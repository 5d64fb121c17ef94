"""Scenarios: the TOML schema of DESIGN section 11, validated into frozen dataclasses.

A scenario file has an optional top-level ``name`` and ``description`` and the tables::

    [rover]      position = [x, y] (m), heading_deg (deg), speed (m/s), c (1/s),
                 radius (m), omega_max (rad/s, optional: no turn-rate bound when absent)
    [goal]       position = [x, y] (m), radius (m)
    [[obstacles]] position = [x, y] (m), heading_deg (deg), speed (m/s), radius (m)  (zero or more)
    [safety]     min_separation (m): the safety distance C_s, centre to centre
    [sim]        dt (s), t_max (s): at most MAX_STEPS = 100,000 steps

Every error names the file, the key and the reason (:class:`ScenarioError`); the CLI turns it
into exit code 2 without a traceback. :func:`save_scenario` writes a file that
:func:`load_scenario` reads back to an equal :class:`Scenario` (floats are written with
``repr``, which round-trips exactly).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "BUILTIN_SCENARIOS",
    "MAX_STEPS",
    "CoarseStepWarning",
    "Goal",
    "Obstacle",
    "Rover",
    "Safety",
    "Scenario",
    "ScenarioError",
    "SimSettings",
    "builtin_names",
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


class CoarseStepWarning(UserWarning):
    """A step so coarse that the separation can shrink by more than ``C_s`` within one step;
    the CLI prints it on stderr (``avo-verify CMD: warning: FILE: sim.dt: ...``)."""


class ScenarioError(ValueError):
    """A scenario that cannot be used: names the source, the key and the reason."""

    def __init__(self, source: str, key: str, reason: str) -> None:
        self.source, self.key, self.reason = source, key, reason
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {reason}")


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

    Position (m), heading (deg), speed (m/s), c (1/s), radius (m), omega_max (rad/s or None).
    """

    position: tuple[float, float]
    heading_deg: float
    speed: float
    c: float
    radius: float
    omega_max: float | None = None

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
    """A validated scenario (DESIGN section 11)."""

    rover: Rover
    goal: Goal
    safety: Safety
    sim: SimSettings
    obstacles: tuple[Obstacle, ...] = ()
    name: str = ""
    description: str = ""
    source: str = field(default="<memory>", compare=False)

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles M."""
        return len(self.obstacles)

    def obstacle_states(self) -> np.ndarray:
        """Initial obstacle states ``(M, 4)``: x, y, vx, vy (m, m/s)."""
        rows = [(*o.position, *o.velocity) for o in self.obstacles]
        return np.asarray(rows, dtype=float).reshape(len(rows), 4)

    def with_obstacles(self, obstacles: tuple[Obstacle, ...]) -> Scenario:
        """A copy with other obstacles (validated)."""
        return _check_semantics(replace(self, obstacles=tuple(obstacles)))


# --------------------------------------------------------------------------- parsing

_SCHEMA: dict[str, dict[str, tuple[str, bool]]] = {
    # table -> key -> (kind, required)
    "rover": {
        "position": ("point", True),
        "heading_deg": ("number", True),
        "speed": ("number", True),
        "c": ("number", True),
        "radius": ("number", True),
        "omega_max": ("number", False),
    },
    "goal": {"position": ("point", True), "radius": ("number", True)},
    "obstacles": {
        "position": ("point", True),
        "heading_deg": ("number", True),
        "speed": ("number", True),
        "radius": ("number", True),
    },
    "safety": {"min_separation": ("number", True)},
    "sim": {"dt": ("number", True), "t_max": ("number", True)},
}
_TOP_LEVEL = {"name", "description", "rover", "goal", "obstacles", "safety", "sim"}
_REQUIRED_TABLES = ("rover", "goal", "safety", "sim")


def _number(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(source, key, f"expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(source, key, f"must be finite, got {value!r}")
    return v


def _point(value: Any, source: str, key: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ScenarioError(source, key, f"expected [x, y] (two numbers, m), got {value!r}")
    return (_number(value[0], source, f"{key}[0]"), _number(value[1], source, f"{key}[1]"))


def _table(raw: Any, table: str, source: str, key: str) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise ScenarioError(source, key, f"expected a table, got {type(raw).__name__}")
    schema = _SCHEMA[table]
    for k in raw:
        if k not in schema:
            allowed = ", ".join(schema)
            raise ScenarioError(source, f"{key}.{k}", f"unknown key (allowed: {allowed})")
    out: dict[str, Any] = {}
    for k, (kind, required) in schema.items():
        if k not in raw:
            if required:
                raise ScenarioError(source, f"{key}.{k}", "missing required key")
            continue
        out[k] = (_point if kind == "point" else _number)(raw[k], source, f"{key}.{k}")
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
    for k in data:
        if k not in _TOP_LEVEL:
            raise ScenarioError(
                source, k, f"unknown key (allowed: {', '.join(sorted(_TOP_LEVEL))})"
            )
    for k in ("name", "description"):
        if k in data and not isinstance(data[k], str):
            raise ScenarioError(source, k, f"expected a string, got {type(data[k]).__name__}")
    tables: dict[str, dict[str, Any]] = {}
    for t in _REQUIRED_TABLES:  # in file order, so the first problem is the one reported
        if t not in data:
            raise ScenarioError(source, f"[{t}]", "missing required table")
        tables[t] = _table(data[t], t, source, t)
    rover = Rover(**tables["rover"])
    goal = Goal(**tables["goal"])
    safety = Safety(**tables["safety"])
    sim = SimSettings(**tables["sim"])
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(source, "obstacles", "expected an array of tables ([[obstacles]])")
    obstacles = tuple(
        Obstacle(**_table(o, "obstacles", source, f"obstacles[{i}]")) for i, o in enumerate(raw_obs)
    )
    scenario = Scenario(
        rover=rover,
        goal=goal,
        safety=safety,
        sim=sim,
        obstacles=obstacles,
        name=data.get("name", ""),
        description=data.get("description", ""),
        source=source,
    )
    return _check_semantics(scenario)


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
    _require(s.goal.radius > 0.0, src, "goal.radius", f"must be > 0 m, got {s.goal.radius!r}")
    _require(
        s.safety.min_separation >= 0.0,
        src,
        "safety.min_separation",
        f"must be >= 0 m, got {s.safety.min_separation!r}",
    )
    _require(s.sim.dt > 0.0, src, "sim.dt", f"must be > 0 s, got {s.sim.dt!r}")
    _require(s.sim.t_max >= s.sim.dt, src, "sim.t_max", f"must be >= sim.dt, got {s.sim.t_max!r}")
    _require(
        s.sim.n_steps <= MAX_STEPS,
        src,
        "sim.t_max",
        f"{s.sim.n_steps} steps of dt = {s.sim.dt:g} s, more than the {MAX_STEPS} allowed: "
        "use a larger dt or a shorter t_max",
    )
    for i, o in enumerate(s.obstacles):
        key = f"obstacles[{i}]"
        _require(o.speed >= 0.0, src, f"{key}.speed", f"must be >= 0 m/s, got {o.speed!r}")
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


def coarse_step_message(s: Scenario) -> str | None:
    """Why the step is too coarse for the safety distance, or None when it is not.

    Within one step of ``dt`` the rover (speed ``v``) and the fastest obstacle (``v_o``) can
    close their distance by up to ``(v + v_o) dt``; when that exceeds ``C_s`` the controller,
    which acts once per step, may first see a conflict when it is already inside ``C_s``.
    Scenarios without obstacles never warn.
    """
    if not s.obstacles:
        return None
    v_o = max(o.speed for o in s.obstacles)
    closing = (s.rover.speed + v_o) * s.sim.dt
    if closing <= s.safety.min_separation:
        return None
    return (
        f"{s.source}: sim.dt: one step of {s.sim.dt:g} s closes up to {closing:.4g} m "
        f"(rover {s.rover.speed:g} m/s + fastest obstacle {v_o:g} m/s), more than "
        f"safety.min_separation = {s.safety.min_separation:g} m: the controller acts once per "
        "step and may first react inside the safety distance"
    )


def _warn_coarse(s: Scenario) -> Scenario:
    import warnings

    msg = coarse_step_message(s)
    if msg is not None:
        warnings.warn(msg, CoarseStepWarning, stacklevel=3)
    return s


def read_toml(
    path: str | Path, error: type[ScenarioError] = ScenarioError
) -> tuple[dict[str, Any], str]:
    """Read a TOML file: ``(document, text)``.

    The one reader of the toolkit's input files (scenarios, campaign and gate specs,
    counterexamples): an unreadable file, bytes that are not UTF-8 and text that is not TOML
    each raise ``error(path, "", reason)``.
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise error(source, "", f"cannot read file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text), text
    except UnicodeDecodeError as exc:
        raise error(source, "", f"not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(source, "", f"not valid TOML ({exc})") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        If the file is missing, is not TOML, or breaks the schema.
    """
    data, _ = read_toml(path)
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
    return doc


def save_scenario(s: Scenario, path: str | Path) -> None:
    """Write a scenario as TOML that :func:`load_scenario` reads back to an equal scenario."""
    Path(path).write_text(dumps_scenario(s), encoding="utf-8")


_NUMBER_ARRAY = re.compile(r"\[\n((?:[ ]+[-+0-9.eE]+,\n)+)\]")


def dumps_scenario(s: Scenario) -> str:
    """The TOML text of a scenario (``[x, y]`` pairs kept on one line)."""
    import tomli_w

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
)


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in scenarios."""
    return BUILTIN_SCENARIOS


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
