"""The ``avo-verify estimate`` spec (TOML)::

    [estimate]
    method = "avo"              # registered name or module:attr
    scenario = "paper"          # built-in name or file relative to the spec (or family = "...")
    property = "min_separation" # failure = robustness < 0
    seed = 5                    # int >= 0: every random number of the estimate
    budget = 20000              # simulations at most (int >= 100)
    confidence = 0.95           # optional, in (0, 1)
    algorithm = "auto"          # optional: auto | ce-is | subset | crude
    target_relative_error = 0.1 # optional, > 0: stop early when reached
    [noise]                     # optional, the campaign table (default: perfect sensing)
    [perturb]                   # optional, the campaign table (default: none)

``auto`` is ``ce-is`` when only the perturbation is random (perfect sensing) and ``subset``
otherwise. ``family`` (instead of ``scenario``) takes the family's centre scenario; families
and properties beyond :data:`~avo_verify.estimate.inputs.BASIC_PROPERTIES` live in the
``properties`` layer, so they are resolved by callables the CLI passes in. Every error names
the file, the key and the reason (:class:`SpecError`, exit 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..campaign import PerturbConfig, SpecError
from ..scenario import BUILTIN_SCENARIOS, Scenario, read_toml, resolve_scenario
from ..sensing import NoiseConfig
from .inputs import BASIC_PROPERTIES, Robustness, basic_robustness

__all__ = [
    "ALGORITHMS",
    "EstimateSpec",
    "PropertyResolver",
    "SpecError",
    "load_estimate_spec",
    "parse_estimate_spec",
]

ALGORITHMS = ("auto", "ce-is", "subset", "crude")
_KEYS = (
    "method",
    "scenario",
    "family",
    "property",
    "seed",
    "budget",
    "confidence",
    "algorithm",
    "target_relative_error",
)
_REQUIRED = ("method", "property", "seed", "budget")
MIN_BUDGET = 100
CE_IS_MAX_DIM = 2000
"""Most inputs ``ce-is`` accepts: its likelihood ratios degenerate in high dimension (measured:
relative error 30 % at 20,000 samples in 100 dimensions on a linear limit state at 1e-6,
against 7 % at 5,000 in 2)."""

PropertyResolver = Callable[[str], tuple[Robustness, bool]]
"""``name -> (robustness function, needs_trajectory)``; raises ValueError for a bad name."""
FamilyResolver = Callable[[str], Scenario]
"""``name -> the family's centre scenario``; raises ValueError for a bad name."""


def _basic_property(name: str) -> tuple[Robustness, bool]:
    if name not in BASIC_PROPERTIES:
        raise ValueError(
            f"unknown property {name!r} here (this layer knows {', '.join(BASIC_PROPERTIES)}; "
            "the CLI resolves every registered property)"
        )
    return basic_robustness(name), False


@dataclass(frozen=True)
class EstimateSpec:
    """A validated estimate spec (module docstring); ``source`` names the file."""

    source: str
    method: str
    scenario: Scenario
    scenario_ref: str
    property: str
    robustness: Robustness = field(compare=False, repr=False)
    needs_trajectory: bool
    seed: int
    budget: int
    confidence: float = 0.95
    algorithm: str = "auto"
    target_relative_error: float = 0.1
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    text: str = ""

    @property
    def resolved_algorithm(self) -> str:
        """``auto`` resolved: ``ce-is`` with perfect sensing, ``subset`` otherwise."""
        if self.algorithm != "auto":
            return self.algorithm
        return "ce-is" if self.noise.is_perfect else "subset"


def _int(v: Any, source: str, key: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SpecError(source, key, f"expected an integer, got {v!r}")
    if v < lo:
        raise SpecError(source, key, f"must be >= {lo}, got {v!r}")
    return int(v)


def _float(v: Any, source: str, key: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v):
        raise SpecError(source, key, f"expected a number, got {v!r}")
    if not lo < v < hi:
        raise SpecError(source, key, f"must be in ({lo:g}, {hi:g}), got {v!r}")
    return float(v)


def _config(cls: type, raw: Any, table: str, source: str) -> Any:
    if not isinstance(raw, Mapping):
        raise SpecError(source, f"[{table}]", "expected a table")
    names = [f.name for f in fields(cls)]
    for k, v in raw.items():
        if k not in names:
            raise SpecError(source, f"{table}.{k}", f"unknown key (allowed: {', '.join(names)})")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise SpecError(source, f"{table}.{k}", f"expected a number, got {v!r}")
    try:
        return cls(**raw)
    except ValueError as exc:
        key, _, reason = str(exc).partition(": ")
        raise SpecError(source, f"{table}.{key}", reason or str(exc)) from None


def parse_estimate_spec(
    data: Mapping[str, Any],
    source: str = "<memory>",
    base_dir: str | Path = ".",
    text: str = "",
    property_resolver: PropertyResolver | None = None,
    family_resolver: FamilyResolver | None = None,
) -> EstimateSpec:
    """Validate a decoded estimate spec.

    Raises
    ------
    SpecError
        Naming ``source``, the key and the reason.
    """
    for k in data:
        if k not in ("estimate", "noise", "perturb"):
            raise SpecError(source, k, "unknown table (allowed: estimate, noise, perturb)")
    e = data.get("estimate")
    if not isinstance(e, Mapping):
        raise SpecError(source, "[estimate]", "missing required table")
    for k in e:
        if k not in _KEYS:
            raise SpecError(source, f"estimate.{k}", f"unknown key (allowed: {', '.join(_KEYS)})")
    for k in _REQUIRED:
        if k not in e:
            raise SpecError(source, f"estimate.{k}", "missing required key")
    if ("scenario" in e) == ("family" in e):
        raise SpecError(source, "estimate.scenario", "give exactly one of scenario and family")
    method = e["method"]
    if not isinstance(method, str) or not method:
        raise SpecError(source, "estimate.method", f"expected a method name, got {method!r}")
    from ..registry import UnknownController, load_controller

    try:
        load_controller(method)
    except UnknownController as exc:
        raise SpecError(source, "estimate.method", str(exc)) from None
    if "scenario" in e:
        ref = e["scenario"]
        if not isinstance(ref, str) or not ref:
            raise SpecError(source, "estimate.scenario", f"expected a file or name, got {ref!r}")
        path = Path(ref) if Path(ref).is_absolute() else Path(base_dir) / ref
        if path.is_file():
            scenario = resolve_scenario(path)
        elif ref in BUILTIN_SCENARIOS:
            scenario = resolve_scenario(ref)
        else:
            raise SpecError(
                source,
                "estimate.scenario",
                f"{ref!r} is neither a file (looked for {path}) nor a built-in scenario "
                f"({', '.join(BUILTIN_SCENARIOS)})",
            )
    else:
        ref = e["family"]
        if not isinstance(ref, str) or family_resolver is None:
            raise SpecError(source, "estimate.family", "families need the CLI's resolver")
        try:
            scenario = family_resolver(ref)
        except ValueError as exc:
            raise SpecError(source, "estimate.family", str(exc)) from None
    prop = e["property"]
    if not isinstance(prop, str) or not prop:
        raise SpecError(source, "estimate.property", f"expected a property name, got {prop!r}")
    try:
        robustness, needs_traj = (property_resolver or _basic_property)(prop)
    except ValueError as exc:
        raise SpecError(source, "estimate.property", str(exc)) from None
    algorithm = e.get("algorithm", "auto")
    if algorithm not in ALGORITHMS:
        raise SpecError(
            source,
            "estimate.algorithm",
            f"expected one of {', '.join(ALGORITHMS)}, got {algorithm!r}",
        )
    noise = _config(NoiseConfig, data.get("noise", {}), "noise", source)
    perturb = _config(PerturbConfig, data.get("perturb", {}), "perturb", source)
    if noise.is_perfect and perturb.is_zero:
        raise SpecError(
            source, "[perturb]", "nothing is random: give a [noise] or a [perturb] sigma"
        )
    spec = EstimateSpec(
        source=source,
        method=method,
        scenario=scenario,
        scenario_ref=ref,
        property=prop,
        robustness=robustness,
        needs_trajectory=needs_traj,
        seed=_int(e["seed"], source, "estimate.seed", 0),
        budget=_int(e["budget"], source, "estimate.budget", MIN_BUDGET),
        confidence=_float(e.get("confidence", 0.95), source, "estimate.confidence", 0.0, 1.0),
        algorithm=algorithm,
        target_relative_error=_float(
            e.get("target_relative_error", 0.1),
            source,
            "estimate.target_relative_error",
            0.0,
            math.inf,
        ),
        noise=noise,
        perturb=perturb,
        text=text,
    )
    dim = (0 if perturb.is_zero else 5 + 4 * scenario.n_obstacles) + (
        0 if noise.is_perfect else scenario.sim.n_steps * scenario.n_obstacles * 5
    )
    if spec.resolved_algorithm == "ce-is" and dim > CE_IS_MAX_DIM:
        raise SpecError(
            source,
            "estimate.algorithm",
            f"ce-is is for low-dimensional inputs (at most {CE_IS_MAX_DIM}); this spec has "
            f"{dim} (sensor noise of every step): use subset or auto",
        )
    return spec


def load_estimate_spec(
    path: str | Path,
    property_resolver: PropertyResolver | None = None,
    family_resolver: FamilyResolver | None = None,
) -> EstimateSpec:
    """Read and validate an estimate spec file (module docstring)."""
    path = Path(path)
    data, text = read_toml(path, SpecError)
    return parse_estimate_spec(
        data, str(path), path.parent, text, property_resolver, family_resolver
    )
