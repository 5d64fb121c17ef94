"""The ``avo-verify estimate`` spec (TOML)::

    [estimate]
    method = "avo"              # registered name or module:attr
    scenario = "paper"          # built-in name or file relative to the spec (or family = "...")
    property = "min_separation" # failure = robustness < 0
    seed = 5                    # int >= 0: every random number of the estimate
    budget = 20000              # simulations at most (int >= 100)
    confidence = 0.95           # optional, in (0, 1)
    algorithm = "auto"          # optional: auto | ce-is | subset | crude | ams
    ams_replicas = 100          # optional (ams): replicas N per run, int >= 10
    ams_kill = 10               # optional (ams): rank k of the level, 1 <= k < N
    ams_score = "predicted"     # optional (ams): predicted | separation
    target_relative_error = 0.1 # optional, > 0: stop early when reached
    [noise]                     # optional, the campaign table (default: perfect sensing)
    [perturb]                   # optional, the campaign table (default: none)

``auto`` is ``ce-is`` when only the perturbation is random (perfect sensing) and ``subset``
with sensor noise; ``ams`` (adaptive multilevel splitting, :mod:`.ams_spec`) runs when named,
for a fused controller (AVO, VO or straight) and ``min_separation`` or ``no_collision``.
``family`` (instead of ``scenario``) takes the family's centre scenario; families
and properties beyond :data:`~avo_verify.estimate.inputs.BASIC_PROPERTIES` live in the
``properties`` layer, so they are resolved by callables the CLI passes in. Every error names
the file, the key and the reason (:class:`EstimateSpecError`, an
:class:`~avo_verify.errors.InputError`: exit 2).
"""

from __future__ import annotations

import builtins
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..campaign import PerturbConfig, resolve_scenario_ref
from ..errors import InputError
from ..scenario import Scenario
from ..sensing import NoiseConfig
from ..tomlspec import SpecDocument, Table, load_spec_file
from .inputs import BASIC_PROPERTIES, Robustness, basic_robustness

__all__ = [
    "ALGORITHMS",
    "EstimateSpec",
    "EstimateSpecError",
    "PropertyResolver",
    "load_estimate_spec",
    "parse_estimate_spec",
]

ALGORITHMS = ("auto", "ce-is", "subset", "crude", "ams")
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
    "ams_replicas",
    "ams_kill",
    "ams_score",
)
_REQUIRED = ("method", "property", "seed", "budget")
MIN_BUDGET = 100
CE_IS_MAX_DIM = 2000
"""Most inputs ``ce-is`` accepts: its likelihood ratios degenerate in high dimension (measured:
relative error 30 % at 20,000 samples in 100 dimensions on a linear limit state at 1e-6,
against 7 % at 5,000 in 2)."""


class EstimateSpecError(InputError):
    """An estimate spec that cannot be used: names the file, the key and the reason."""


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
    property_ref: tuple[PropertyResolver, str] | None = field(default=None, compare=False)
    ams_replicas: int = 100
    ams_kill: int = 10
    ams_score: str = "predicted"

    @builtins.property  # a type checker reads a bare ``property`` here as the field above
    def resolved_algorithm(self) -> str:
        """``auto`` resolved: ``ce-is`` with perfect sensing, ``subset`` with sensor noise.

        ``ams`` (adaptive multilevel splitting) runs only when named: on the noise-driven
        cases of ``benchmarks/ams_rare.py`` most of its runs died out with either score, so
        it needed more simulations than subset simulation for the same error (the figures
        are in ``benchmarks/results/ams-rare.json``), and ``auto`` keeps the better one."""
        if self.algorithm != "auto":
            return self.algorithm
        return "ce-is" if self.noise.is_perfect else "subset"


def parse_estimate_spec(
    document: SpecDocument,
    property_resolver: PropertyResolver | None = None,
    family_resolver: FamilyResolver | None = None,
) -> EstimateSpec:
    """Validate a decoded estimate spec (a :class:`~avo_verify.tomlspec.SpecDocument`).

    Raises
    ------
    EstimateSpecError
        Naming ``source``, the key and the reason.
    """
    data, source, base_dir, text = document.data, document.source, document.base_dir, document.text
    doc = Table(
        data,
        source,
        allowed=("estimate", "noise", "perturb"),
        error=EstimateSpecError,
        allowed_label="allowed tables",
    )
    e = doc.table("estimate", allowed=_KEYS, required=_REQUIRED)
    if e.has("scenario") == e.has("family"):
        e.fail("scenario", "give exactly one of scenario and family")
    method = e.string("method", nonempty=True, what="a method name")
    from ..registry import UnknownController, load_controller  # lazy: plugin entry points

    try:
        load_controller(method)
    except UnknownController as exc:
        e.fail("method", str(exc))
    if e.has("scenario"):
        ref = e.string("scenario", nonempty=True, what="a file or built-in name")
        scenario = resolve_scenario_ref(
            ref, Path(base_dir), source, e.key("scenario"), EstimateSpecError
        )
    else:
        ref = e.string("family", nonempty=True, what="a family name")
        if family_resolver is None:
            e.fail("family", "families need the CLI's resolver (the properties layer)")
        try:
            scenario = family_resolver(ref)
        except ValueError as exc:
            e.fail("family", str(exc))
    prop = e.string("property", nonempty=True, what="a property name")
    try:
        robustness, needs_traj = (property_resolver or _basic_property)(prop)
    except ValueError as exc:
        e.fail("property", str(exc))
    algorithm = e.string("algorithm", "auto")
    if algorithm not in ALGORITHMS:
        e.fail("algorithm", f"expected one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    noise = NoiseConfig.from_table(doc.table("noise", optional=True))
    perturb = PerturbConfig.from_table(doc.table("perturb", optional=True))
    if noise.is_perfect and perturb.is_zero:
        raise EstimateSpecError(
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
        property_ref=(property_resolver or _basic_property, prop),
        seed=e.integer("seed", 0, 2**63 - 1),
        budget=e.integer("budget", MIN_BUDGET, 10**9),
        confidence=e.number("confidence", lo=0.0, hi=1.0, lo_open=True, hi_open=True, default=0.95),
        algorithm=algorithm,
        target_relative_error=e.number("target_relative_error", lo=0.0, lo_open=True, default=0.1),
        noise=noise,
        perturb=perturb,
        text=text,
        ams_replicas=e.integer("ams_replicas", 10, 10**6, default=100),
        ams_kill=e.integer("ams_kill", 1, 10**6, default=10),
        ams_score=e.string("ams_score", "predicted"),
    )
    if spec.ams_kill >= spec.ams_replicas:
        e.fail("ams_kill", f"must be below ams_replicas ({spec.ams_replicas})")
    from .ams_episodes import SCORES  # lazy: the fused loop's modules, for ams specs only

    if spec.ams_score not in SCORES:
        e.fail("ams_score", f"expected one of {', '.join(SCORES)}, got {spec.ams_score!r}")
    if spec.algorithm == "ams":
        from .ams_spec import ams_applies  # lazy: loads the controller

        why = ams_applies(spec.method, spec.property, spec.noise)
        if why:
            e.fail("algorithm", why)
    dim = (0 if perturb.is_zero else 5 + 4 * scenario.n_obstacles) + (
        0 if noise.is_perfect else scenario.sim.n_steps * scenario.n_obstacles * 5
    )
    if spec.resolved_algorithm == "ce-is" and dim > CE_IS_MAX_DIM:
        raise EstimateSpecError(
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
    return load_spec_file(
        path, EstimateSpecError, parse_estimate_spec, property_resolver, family_resolver
    )
