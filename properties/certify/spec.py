"""The ``certify`` spec: ``[certify]`` and one or more ``[[box]]`` tables.

A box key is a dotted path to a number of the scenario's TOML document
(``obstacles.0.position.1``, ``rover.heading_deg``); the scenario's own value is replaced by
every value of ``[low, high]``. Every problem raises :class:`CertifyError` naming the file,
the key and the reason (exit 2).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from avo_verify.errors import InputError
from avo_verify.scenario import (
    BUILTIN_SCENARIOS,
    Scenario,
    ScenarioError,
    cos_sin_deg,
    parse_scenario,
    resolve_scenario,
    scenario_to_dict,
)
from avo_verify.simulator import Batch
from avo_verify.tomlspec import Table, read_toml

__all__ = [
    "BOXABLE",
    "CERTIFIABLE",
    "CERTIFY_KEYS",
    "BoxRange",
    "CertifyError",
    "CertifySpec",
    "apply_point",
    "load_certify_spec",
    "parse_certify_spec",
]

CERTIFIABLE = ("straight", "avo", "avo-ua", "avo-paper", "vo", "vo-single", "vo-ua")
"""The compiled laws whose closed loop :mod:`properties.certify` encloses."""

BOXABLE = (
    r"rover\.position\.[01]",
    r"rover\.heading_deg",
    r"rover\.speed",
    r"goal\.position\.[01]",
    r"obstacles\.\d+\.position\.[01]",
    r"obstacles\.\d+\.heading_deg",
    r"obstacles\.\d+\.speed",
)
"""The keys a box may range over (regular expressions). Other numbers of a scenario
(``rover.c``, ``sim.dt``, radii, ``safety.min_separation``) fix the enclosure's constants and
are refused with that reason."""

CERTIFY_KEYS = ("method", "scenario", "threshold", "max_cells", "time_limit_s", "seed", "samples")
"""The keys of the ``[certify]`` table."""


class CertifyError(InputError):
    """A certify spec that cannot be used: ``FILE: KEY: REASON``."""


@dataclass(frozen=True)
class BoxRange:
    """One ``[[box]]``: a scenario key and its range ``[low, high]`` (absolute values)."""

    key: str
    low: float
    high: float


@dataclass(frozen=True)
class CertifySpec:
    """A validated certify spec.

    Attributes
    ----------
    method : str
        One of :data:`CERTIFIABLE`.
    scenario : Scenario
        The scenario (its boxed values are replaced point by point).
    scenario_ref : str
        As written in the spec.
    threshold : float
        The separation to prove (m).
    box : tuple of BoxRange
    max_cells : int
        Cells evaluated at most.
    time_limit_s : float
        Wall-time budget (s); ``inf`` for none.
    seed : int
        Seed of the counterexample search's draws inside cells.
    samples : int
        Points simulated per cell that is split or left (besides its centre).
    source : str
        The spec file.
    """

    method: str
    scenario: Scenario
    scenario_ref: str
    threshold: float
    box: tuple[BoxRange, ...]
    max_cells: int
    time_limit_s: float
    seed: int
    samples: int
    source: str = "<memory>"

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(b.key for b in self.box)

    @property
    def low(self) -> np.ndarray:
        return np.array([b.low for b in self.box])

    @property
    def high(self) -> np.ndarray:
        return np.array([b.high for b in self.box])


def _lookup(doc: Any, key: str) -> Any:
    node = doc
    for part in key.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            raise KeyError(key)
    return node


def _set(doc: Any, key: str, value: float) -> None:
    parts = key.split(".")
    node = doc
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def apply_point(scenario: Scenario, point: dict[str, float]) -> Scenario:
    """The scenario with each key of ``point`` set to its value (validated again)."""
    doc = scenario_to_dict(scenario)
    for k, v in point.items():
        _set(doc, k, float(v))
    return parse_scenario(doc, scenario.source)


def parse_certify_spec(
    data: dict[str, Any], source: str, base_dir: str | Path = "."
) -> CertifySpec:
    """Validate a decoded certify spec (module docstring)."""
    doc = Table(data, source, allowed=("certify", "box"), error=CertifyError)
    t = doc.table("certify", allowed=CERTIFY_KEYS, required=("method", "scenario"))
    method = t.string("method", nonempty=True, what="a method name")
    if method not in CERTIFIABLE:
        t.fail(
            "method",
            f"{method!r} cannot be certified: only the compiled laws ({', '.join(CERTIFIABLE)}) "
            "are enclosed (solver-based comparators and user plugins have no interval form)",
        )
    ref = t.string("scenario", nonempty=True, what="a scenario file or built-in name")
    path = Path(base_dir) / ref
    try:
        scenario = resolve_scenario(path if path.is_file() or ref not in BUILTIN_SCENARIOS else ref)
    except ScenarioError as exc:
        raise CertifyError(source, t.key("scenario"), str(exc)) from None
    if scenario.tracks:
        t.fail("scenario", "recorded tracks are not enclosed (constant-velocity obstacles only)")
    if scenario.rover.omega_max is not None and math.isfinite(scenario.rover.omega_max):
        t.fail("scenario", "rover.omega_max: the turn-rate saturation is not enclosed")
    threshold = t.number("threshold", lo=0.0, lo_open=True, default=scenario.safety.min_separation)
    max_cells = t.integer("max_cells", 1, 10**9, default=20000)
    time_limit = t.number("time_limit_s", lo=0.0, lo_open=True, default=math.inf)
    seed = t.integer("seed", 0, 2**63 - 1, default=0)
    samples = t.integer("samples", 0, 10000, default=2)
    boxes = doc.tables("box", allowed=("key", "low", "high"), required=("key", "low", "high"))
    if not boxes:
        doc.fail("box", "at least one [[box]] is required")
    sdoc = scenario_to_dict(scenario)
    out: list[BoxRange] = []
    for b in boxes:
        key = b.string("key", nonempty=True, what="a dotted scenario key")
        try:
            v = _lookup(sdoc, key)
        except KeyError:
            b.fail("key", f"unknown key {key!r}: not a number of the scenario")
        if isinstance(v, bool) or not isinstance(v, int | float):
            b.fail("key", f"{key!r} is not a number of the scenario")
        if not any(re.fullmatch(p, key) for p in BOXABLE):
            b.fail(
                "key",
                f"{key!r} cannot be boxed: the enclosure treats it as a constant (boxable: "
                "positions, headings and speeds of the rover and the obstacles, the goal)",
            )
        if key in (r.key for r in out):
            b.fail("key", f"{key!r} boxed twice")
        low, high = b.number("low"), b.number("high")
        if not high > low:
            b.fail("high", f"empty or inverted range [{low!r}, {high!r}]")
        try:
            apply_point(scenario, {key: low})
            apply_point(scenario, {key: high})
        except ScenarioError as exc:
            b.fail("low", f"the range leaves the scenario's schema: {exc.reason}")
        out.append(BoxRange(key, float(low), float(high)))
    return CertifySpec(
        method, scenario, ref, float(threshold), tuple(out), max_cells, float(time_limit),
        seed, samples, source,
    )  # fmt: skip


def load_certify_spec(path: str | Path) -> CertifySpec:
    """Read and validate a certify spec file (a scenario path in it is relative to it)."""
    data, _ = read_toml(path, CertifyError)
    return parse_certify_spec(data, str(path), Path(path).parent)


def batch_values(spec: CertifySpec, points: np.ndarray):
    """A :class:`avo_verify.simulator.Batch` of the scenario at each row of ``points`` (n, d).

    The arrays are those :meth:`Batch.from_scenarios` builds from :func:`apply_point`'s
    scenarios (the same radians and velocity functions), without building n scenarios.
    """
    n = points.shape[0]
    b = Batch.repeat(spec.scenario, n)
    obs = spec.scenario.obstacles
    heading = {i: np.full(n, o.heading_deg) for i, o in enumerate(obs)}
    speed = {i: np.full(n, o.speed) for i, o in enumerate(obs)}
    touched: set[int] = set()
    for j, key in enumerate(spec.keys):
        col = points[:, j]
        parts = key.split(".")
        if parts[0] == "rover":
            if parts[1] == "position":
                b.rover0[:, int(parts[2])] = col
            elif parts[1] == "heading_deg":
                b.rover0[:, 2] = [math.radians(float(h)) for h in col]
            else:
                b.speed[:] = col
        elif parts[0] == "goal":
            b.goal[:, int(parts[2])] = col
        else:
            i = int(parts[1])
            if parts[2] == "position":
                b.obstacles0[:, i, int(parts[3])] = col
            else:
                (heading if parts[2] == "heading_deg" else speed)[i][:] = col
                touched.add(i)
    for i in touched:
        for r in range(n):
            c, s = cos_sin_deg(float(heading[i][r]))
            b.obstacles0[r, i, 2] = speed[i][r] * c
            b.obstacles0[r, i, 3] = speed[i][r] * s
    return b
