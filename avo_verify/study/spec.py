"""The study spec (TOML) and its grid: conditions x scenarios, each point a plain campaign.

::

    [study]                     # required
    seed = 17                   # as [campaign].seed
    episodes = 200              # per grid point and method
    methods = ["avo", "vo"]     # the first is the reference of the paired tests
    scenario = "paper"          # a built-in name or a file relative to the spec; or
                                # family = "head-on"; or several [[study.scenario]] tables
                                # (each with scenario = ... or family = ...): one more axis
    confidence = 0.95           # optional, in (0, 1)
    threshold = 0.05            # optional: the rate the report's "first exceeds" refers to

    [noise]                     # optional: the base condition, exactly as in campaigns
    [perturb]                   # optional, exactly as in campaigns

    [[sweep]]                   # zero or more; the grid is their product
    key = "noise.position_sigma"        # see avo_verify.study.sweep for the keys
    values = [0.0, 0.5, 1.0]            # distinct numbers

The base of every scenario entry is validated by the campaign parser
(:func:`avo_verify.campaign.parse_spec`) itself, so ``[noise]``, ``[perturb]``, ``methods`` and
``scenario`` accept exactly what a campaign accepts; its errors are re-raised under the
study's key names (``study.methods[1]``, ``study.scenario[2].scenario``). Every grid point is
then built with :func:`~avo_verify.study.sweep.apply_sweep` at parse time, so a value that
makes an invalid point exits 2 before anything runs, naming the sweep key and the value.

Grid order: scenarios outermost, then the sweeps in file order, the last varying fastest
(``itertools.product``); point ``i`` of the grid is :attr:`StudySpec.points` ``[i]``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from ..campaign import CampaignSpec, SpecError, parse_spec
from ..campaign.spec import canonical_head
from ..scenario import ScenarioError, dumps_scenario
from ..tomlspec import SpecDocument, Table, load_spec_file
from .sweep import SweepValueError, apply_sweep, is_scenario_key, unknown_key_reason

__all__ = [
    "MAX_GRID_POINTS",
    "FamilySupport",
    "GridPoint",
    "StudyError",
    "StudySpec",
    "Sweep",
    "grid_axes",
    "load_study",
    "parse_study",
    "point_label",
]

MAX_GRID_POINTS = 10_000
"""The most grid points (scenario entries x the product of the sweeps' values) a study may
have: each point is a validated campaign spec held in memory and a report row; a larger grid
is refused (exit 2) before any point is built."""

_TABLES = ("study", "noise", "perturb", "sweep")
_STUDY_KEYS = ("seed", "episodes", "methods", "scenario", "family", "confidence", "threshold")
_ENTRY_KEYS = ("scenario", "family")
_SWEEP_KEYS = ("key", "values")


class StudyError(SpecError):
    """A study spec that cannot be used: names the file, the key and the reason (exit 2)."""


class FamilySupport(Protocol):
    """How a study runs ``family = NAME`` entries (families live in ``properties``, which
    ``avo_verify`` does not import; the command line passes ``properties.gate``'s).

    ``check(name)`` raises ``ValueError`` for an unknown family; ``example(name)`` is one
    scenario of the family (its obstacle count fixes the store's columns);
    ``plan(name, spec)`` is the picklable plan of ``chunk(plan, episodes, methods)``, which
    returns a :class:`~avo_verify.campaign.ChunkResult`.
    """

    chunk: Callable[..., Any]

    def check(self, name: str) -> None: ...
    def example(self, name: str) -> Any: ...
    def plan(self, name: str, spec: CampaignSpec) -> Any: ...


@dataclass(frozen=True)
class Sweep:
    """One ``[[sweep]]``: a key and its distinct values (in file order)."""

    key: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class GridPoint:
    """One point of the grid: a campaign with its scenario and swept values.

    Attributes
    ----------
    index : int
        Position in the grid (the store's ``point`` column).
    scenario : str
        The scenario entry as written (a built-in name, a file, or ``family:NAME``).
    values : tuple of float
        The swept values, aligned with :attr:`StudySpec.sweeps`.
    spec : CampaignSpec
        The plain campaign of this point (same seed, episodes, methods and confidence).
    family : str or None
        The family name of a ``family`` entry (then ``spec.scenario`` is only an example).
    """

    index: int
    scenario: str
    values: tuple[float, ...]
    spec: CampaignSpec
    family: str | None = None


@dataclass(frozen=True)
class StudySpec:
    """A validated study: its settings and every grid point."""

    source: str
    text: str
    seed: int
    episodes: int
    methods: tuple[str, ...]
    confidence: float
    threshold: float
    scenarios: tuple[str, ...]
    sweeps: tuple[Sweep, ...]
    points: tuple[GridPoint, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept keys, in file order (the grid columns of the CSV files)."""
        return tuple(s.key for s in self.sweeps)

    @property
    def total_runs(self) -> int:
        """(point, method, episode) triples of the whole study."""
        return len(self.points) * len(self.methods) * self.episodes

    def canonical(self) -> dict[str, Any]:
        """Everything that determines the results, JSON-ready (the resume check)."""
        return {
            **canonical_head(self),
            "threshold": self.threshold,
            "sweeps": [{"key": s.key, "values": list(s.values)} for s in self.sweeps],
            "points": [
                {
                    "scenario": p.scenario,
                    "family": p.family,
                    "values": list(p.values),
                    "scenario_toml": None if p.family else dumps_scenario(p.spec.scenario),
                    "noise": p.spec.noise.to_dict(),
                    "perturb": asdict(p.spec.perturb),
                }
                for p in self.points
            ],
        }


def _rekey(exc: ScenarioError, source: str, entry_key: str) -> ScenarioError:
    """A campaign-parser error under the study's key names."""
    if exc.source != source:  # a scenario file's own error: keep it as it is
        return exc
    key = exc.key
    if key == "campaign.scenario":
        key = entry_key
    elif key.startswith("campaign."):
        key = "study." + key[len("campaign.") :]
    elif key == "[campaign]":
        key = "[study]"
    return StudyError(source, key, exc.reason)


def _entries(study: Mapping[str, Any], source: str) -> list[tuple[str, str, str]]:
    """``(kind, ref, key)`` of every scenario entry, in file order."""
    has_s, has_f = "scenario" in study, "family" in study
    if has_s == has_f:
        raise StudyError(
            source, "study.scenario", "needs exactly one of scenario (or [[study.scenario]]) "
            "and family"
        )  # fmt: skip
    kind = "scenario" if has_s else "family"
    raw = study[kind]
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise StudyError(source, f"study.{kind}", "expected at least one entry")
    out: list[tuple[str, str, str]] = []
    for j, item in enumerate(items):
        key = f"study.{kind}" if not isinstance(raw, list) else f"study.{kind}[{j}]"
        k, ref = kind, item
        if isinstance(item, Mapping):
            for x in item:
                if x not in _ENTRY_KEYS:
                    raise StudyError(
                        source, f"{key}.{x}", "unknown key (allowed: scenario, family)"
                    )
            if ("scenario" in item) == ("family" in item):
                raise StudyError(source, key, "needs exactly one of scenario and family")
            k = "scenario" if "scenario" in item else "family"
            ref, key = item[k], f"{key}.{k}"
        if not isinstance(ref, str) or not ref:
            raise StudyError(source, key, f"expected a file or built-in name, got {ref!r}")
        label = ref if k == "scenario" else f"family:{ref}"
        if label in (lbl for _, lbl, _ in out):
            raise StudyError(source, key, f"{label!r} listed twice")
        out.append((k, label, key))
    return out


def _sweeps(tables: Sequence[Table], source: str) -> tuple[Sweep, ...]:
    out: list[Sweep] = []
    for i, t in enumerate(tables):
        where = f"sweep[{i}]"
        key = t["key"]
        reason = unknown_key_reason(key)
        if reason:
            raise StudyError(source, f"{where}.key", reason)
        if key in (s.key for s in out):
            raise StudyError(source, f"{where}.key", f"{key!r} is swept twice")
        vals = t["values"]
        if not isinstance(vals, list) or not vals:
            raise StudyError(
                source, f"{where}.values", f"{key}: expected a non-empty array, got {vals!r}"
            )
        clean: list[float] = []
        for j, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v):
                raise StudyError(
                    source, f"{where}.values[{j}]", f"{key} = {v!r}: expected a number"
                )
            if float(v) in clean:
                raise StudyError(source, f"{where}.values[{j}]", f"{key} = {v!r} listed twice")
            clean.append(float(v))
        out.append(Sweep(key, tuple(clean)))
    return tuple(out)


def parse_study(document: SpecDocument, families: FamilySupport | None = None) -> StudySpec:
    """Validate a decoded study TOML document and build its grid.

    Parameters
    ----------
    document : SpecDocument
        The decoded TOML (relative scenario files of every entry are resolved against its
        ``base_dir``; its ``text`` is stored with the results).
    families : FamilySupport, optional
        Needed for ``family`` entries (without it they are refused with a reason).

    Raises
    ------
    StudyError
        Naming ``source``, the key (``sweep[0].values[3]`` for a bad value, with the sweep key
        and the value in the reason) and the reason.
    """
    data, source, text = document.data, document.source, document.text
    doc = Table(data, source, allowed=_TABLES, error=StudyError, allowed_label="allowed tables")
    study = doc.table("study", allowed=_STUDY_KEYS)
    threshold = study.number("threshold", lo=0.0, hi=1.0, lo_open=True, hi_open=True, default=0.05)
    entries = _entries(study, source)
    sweeps = _sweeps(doc.tables("sweep", allowed=_SWEEP_KEYS, required=_SWEEP_KEYS), source)
    campaign = {k: study[k] for k in ("seed", "episodes", "methods", "confidence") if k in study}
    bases: list[tuple[str, str | None, CampaignSpec, str]] = []
    for kind, label, key in entries:
        ref = label if kind == "scenario" else "paper"
        doc = {"campaign": {**campaign, "scenario": ref}, "noise": data.get("noise", {})}
        if "perturb" in data:
            doc["perturb"] = data["perturb"]
        try:
            base = parse_spec(replace(document, data=doc))
        except ScenarioError as exc:
            raise _rekey(exc, source, key) from None
        family = None
        if kind == "family":
            family = label.removeprefix("family:")
            if families is None:
                raise StudyError(source, key, "family entries need the command line's families")
            try:
                families.check(family)
            except ValueError as exc:
                raise StudyError(source, key, str(exc)) from None
            scen = next((s.key for s in sweeps if is_scenario_key(s.key)), None)
            if scen is not None:
                raise StudyError(
                    source, key, f"a family builds its own scenarios: sweep key {scen!r} "
                    "applies only to scenario entries"
                )  # fmt: skip
            base = replace(base, scenario=families.example(family))
        bases.append((label, family, base, key))
    n_points = len(bases) * math.prod(len(s.values) for s in sweeps)
    if n_points > MAX_GRID_POINTS:
        raise StudyError(
            source,
            "[[sweep]]",
            f"{len(bases)} scenarios x {' x '.join(str(len(s.values)) for s in sweeps)} values "
            f"= {n_points} grid points, more than the {MAX_GRID_POINTS} allowed "
            "(docs/limits-and-safety.md): sweep fewer values",
        )
    points: list[GridPoint] = []
    for label, family, base, _ in bases:
        for values in itertools.product(*(s.values for s in sweeps)):
            spec = base
            for i, (s, v) in enumerate(zip(sweeps, values, strict=True)):
                try:
                    spec = apply_sweep(spec, s.key, v)
                except SweepValueError as exc:
                    j = s.values.index(v)
                    raise StudyError(
                        source, f"sweep[{i}].values[{j}]", f"{s.key} = {v!r} (scenario {label}): "
                        f"{exc}"
                    ) from None  # fmt: skip
            points.append(GridPoint(len(points), label, tuple(values), spec, family))
    first = bases[0][2]
    return StudySpec(
        source=source,
        text=text,
        seed=first.seed,
        episodes=first.episodes,
        methods=first.methods,
        confidence=first.confidence,
        threshold=float(threshold),
        scenarios=tuple(lbl for lbl, _, _, _ in bases),
        sweeps=sweeps,
        points=tuple(points),
    )


def load_study(path: str | Path, families: FamilySupport | None = None) -> StudySpec:
    """Read and validate a study spec file (see the module docstring).

    Raises
    ------
    StudyError
        If the file is missing, is not TOML or breaks the schema.
    """
    return load_spec_file(path, StudyError, parse_study, families)


def point_label(spec: StudySpec, point: GridPoint) -> dict[str, Any]:
    """The grid columns of a point: ``{key: value, ..., "scenario": label}``."""
    return {**dict(zip(spec.keys, point.values, strict=True)), "scenario": point.scenario}


def grid_axes(spec: StudySpec) -> Sequence[tuple[str, tuple[Any, ...]]]:
    """``(name, values)`` of every axis: the sweeps, then ``scenario`` if there are several."""
    axes: list[tuple[str, tuple[Any, ...]]] = [(s.key, s.values) for s in spec.sweeps]
    if len(spec.scenarios) > 1:
        axes.append(("scenario", spec.scenarios))
    return axes
