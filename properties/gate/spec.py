"""The gate spec: its dataclasses and the parser that validates a gate TOML file.

The spec's manual (every table and key, with units and defaults) is ``docs/gate-spec.md``;
``examples/gate/*.toml`` are commented specs that the tests parse. Every error names the file,
the key and the reason (:class:`~avo_verify.campaign.SpecError`, exit 2).

Two seams keep this module's dependence on the campaign code in one place each: the typed
TOML getters (``_int`` ... ``_tables``) and :func:`_noise_and_perturb`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from avo_verify.campaign import CampaignError, PerturbConfig, SpecError, parse_executor, parse_spec
from avo_verify.scenario import BUILTIN_SCENARIOS, Scenario, read_toml, resolve_scenario
from avo_verify.sensing import NoiseConfig

from .sequential import DEFAULT_INDIFFERENCE

__all__ = [
    "DEFAULT_CHUNK",
    "DEFAULT_INDIFFERENCE",
    "DEFAULT_MAX_COUNTEREXAMPLES",
    "EXIT_FAILED",
    "EXIT_OK",
    "KINDS",
    "MC_STRATEGY",
    "PROPERTY_KINDS",
    "RATE_KINDS",
    "FuzzConfig",
    "GateError",
    "GateSpec",
    "Requirement",
    "ScenarioEntry",
    "gate_property",
    "load_gate_spec",
    "parse_gate_spec",
]

EXIT_OK, EXIT_FAILED = 0, 1

KINDS: tuple[str, ...] = (
    "max_violation_rate",
    "min_success_rate",
    "min_separation_at_least",
    "max_solver_failure_rate",
    "max_step_us_p99",
)
"""The requirement kinds of a ``[[requirement]]`` table (each has exactly one)."""
RATE_KINDS = ("max_violation_rate", "min_success_rate", "max_solver_failure_rate")
PROPERTY_KINDS = ("max_violation_rate", "min_success_rate")
_UNITS = {
    "max_violation_rate": "",
    "min_success_rate": "",
    "min_separation_at_least": "m",
    "max_solver_failure_rate": "",
    "max_step_us_p99": "us",
}

_TOP_KEYS = ("gate", "noise", "perturb", "fuzz", "requirement")
_GATE_KEYS = (
    "controller",
    "seed",
    "confidence",
    "sequential",
    "executor",
    "workers",
    "chunk",
    "indifference",
    "max_counterexamples",
    "scenario",
)
_SCENARIO_KEYS = ("scenario", "family", "episodes", "name")
_FUZZ_KEYS = ("family", "budget", "property", "strategy", "corpus", "seed", "noise")
_REQUIREMENT_KEYS = ("name", "property", *KINDS)

DEFAULT_CHUNK = 16
"""Episodes per chunk of a sequential or family run when ``[gate].chunk`` is not given."""
DEFAULT_MAX_COUNTEREXAMPLES = 5
MC_STRATEGY = "gate-monte-carlo"
"""``[replay].strategy`` of the counterexample files written from Monte Carlo episodes."""


class GateError(Exception):
    """The gate cannot run as asked (a work directory in the way, workers that keep dying).
    The CLI reports it and exits 2."""


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class ScenarioEntry:
    """One ``[[gate.scenario]]``.

    Attributes
    ----------
    index : int
        Position in the spec.
    label : str
        Unique name in reports.
    kind : {"scenario", "family"}
    ref : str
        The ``scenario`` or ``family`` value as written.
    episodes : int
        Episodes (sequential: the most).
    scenario : Scenario or None
        The resolved base scenario (``kind == "scenario"``).
    """

    index: int
    label: str
    kind: str
    ref: str
    episodes: int
    scenario: Scenario | None = None


@dataclass(frozen=True)
class FuzzConfig:
    """The ``[fuzz]`` table (see the module docstring)."""

    family: str
    budget: int
    property: str = "min_separation"
    strategy: str = "random"
    corpus: Path | None = None
    seed: int = 0
    noise: bool = False


@dataclass(frozen=True)
class Requirement:
    """One ``[[requirement]]``.

    Attributes
    ----------
    index : int
        Position in the spec (``requirement[index]`` in messages).
    kind : str
        One of :data:`KINDS`.
    bound : float
        Its value (rates dimensionless, ``min_separation_at_least`` in m,
        ``max_step_us_p99`` in us).
    property_name : str or None
        The property name (the two property kinds only).
    name : str
        Label in reports.
    """

    index: int
    kind: str
    bound: float
    property_name: str | None
    name: str

    @property
    def unit(self) -> str:
        """Unit of the bound ("" for rates)."""
        return _UNITS[self.kind]

    @property
    def failure_limit(self) -> float:
        """The largest acceptable failure rate of a rate requirement: ``bound``, or
        ``1 - bound`` for ``min_success_rate``."""
        return 1.0 - self.bound if self.kind == "min_success_rate" else self.bound


@dataclass(frozen=True)
class GateSpec:
    """A validated gate spec (see the module docstring for every field)."""

    source: str
    base_dir: Path
    text: str
    controller: str
    seed: int
    confidence: float
    sequential: bool
    executor: str
    workers: int | None
    chunk: int | None
    indifference: float
    max_counterexamples: int
    scenarios: tuple[ScenarioEntry, ...]
    noise: NoiseConfig
    perturb: PerturbConfig
    fuzz: FuzzConfig | None
    requirements: tuple[Requirement, ...]

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary of the settings."""
        return {
            "spec": self.source,
            "controller": self.controller,
            "seed": self.seed,
            "confidence": self.confidence,
            "sequential": self.sequential,
            "executor": self.executor,
            "workers": self.workers,
            "chunk": self.chunk,
            "indifference": self.indifference,
            "noise": self.noise.to_dict(),
            "perturb": asdict(self.perturb),
            "scenarios": [
                {"name": e.label, "kind": e.kind, "ref": e.ref, "episodes": e.episodes}
                for e in self.scenarios
            ],
            "fuzz": None
            if self.fuzz is None
            else {
                **asdict(self.fuzz),
                "corpus": None if self.fuzz.corpus is None else str(self.fuzz.corpus),
            },
        }


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _int(v: Any, source: str, key: str, lo: int, hi: int = 2**63 - 1) -> int:
    if not _is_int(v):
        raise SpecError(source, key, f"expected an integer, got {type(v).__name__} {v!r}")
    if not lo <= v <= hi:
        what = f">= {lo}" if hi == 2**63 - 1 else f"in [{lo}, {hi}]"
        raise SpecError(source, key, f"must be {what}, got {v!r}")
    return int(v)


def _num(v: Any, source: str, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SpecError(source, key, f"expected a number, got {type(v).__name__} {v!r}")
    f = float(v)
    if not math.isfinite(f):
        raise SpecError(source, key, f"must be finite, got {v!r}")
    return f


def _str(v: Any, source: str, key: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise SpecError(source, key, f"expected a non-empty string, got {v!r}")
    return v


def _bool(v: Any, source: str, key: str) -> bool:
    if not isinstance(v, bool):
        raise SpecError(source, key, f"expected true or false, got {v!r}")
    return v


def _table(raw: Any, source: str, key: str, allowed: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise SpecError(source, key, f"expected a table, got {type(raw).__name__}")
    for k in raw:
        if k not in allowed:
            raise SpecError(source, f"{key}.{k}", f"unknown key (allowed: {', '.join(allowed)})")
    return raw


def _tables(raw: Any, source: str, key: str, header: str) -> list[Mapping[str, Any]]:
    if isinstance(raw, Mapping):
        raise SpecError(source, key, f"expected an array of tables ({header}), got one table")
    if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
        raise SpecError(source, key, f"expected an array of tables ({header})")
    return raw


def _noise_and_perturb(data: Mapping[str, Any], source: str) -> tuple[NoiseConfig, PerturbConfig]:
    """``[noise]`` and ``[perturb]`` validated by the campaign module's own parser."""
    doc: dict[str, Any] = {
        # a stand-in [campaign] table that is valid and cheap; only noise/perturb matter
        "campaign": {"seed": 0, "episodes": 1, "methods": ["straight"], "scenario": "paper"},
        "noise": data.get("noise", {}),
    }
    if "perturb" in data:
        doc["perturb"] = data["perturb"]
    # base_dir is this package: no file there is called "paper", so the built-in is used
    spec = parse_spec(doc, source, Path(__file__).resolve().parent)
    return spec.noise, spec.perturb


def gate_property(name: str, source: str, key: str, *, monte_carlo: bool) -> Any:
    """The property ``name`` (:mod:`properties.properties`), or a :class:`SpecError` naming
    ``key``; with ``monte_carlo``, one computable from per-episode metrics."""
    from properties.properties import PropertyError, get_property

    try:
        prop = get_property(name)
    except PropertyError as exc:
        raise SpecError(source, key, str(exc)) from None
    if monte_carlo and prop.needs_trajectory:
        raise SpecError(
            source,
            key,
            f"property {name!r} needs a recorded trajectory; the gate's Monte Carlo part "
            "records per-episode metrics only (use it in [fuzz])",
        )
    return prop


def _resolve_scenario_ref(ref: str, base_dir: Path, source: str, key: str) -> Scenario:
    p = Path(ref)
    candidate = p if p.is_absolute() else base_dir / p
    if candidate.is_file():
        return resolve_scenario(candidate)
    if ref in BUILTIN_SCENARIOS:
        return resolve_scenario(ref)
    raise SpecError(
        source,
        key,
        f"{ref!r} is neither a file (looked for {candidate}) nor a built-in scenario "
        f"({', '.join(BUILTIN_SCENARIOS)})",
    )


def _parse_scenarios(raw: Any, source: str, base_dir: Path) -> tuple[ScenarioEntry, ...]:
    if raw is None:
        raise SpecError(source, "gate.scenario", "missing: add at least one [[gate.scenario]]")
    tabs = _tables(raw, source, "gate.scenario", "[[gate.scenario]]")
    if not tabs:
        raise SpecError(source, "gate.scenario", "empty: add at least one [[gate.scenario]]")
    out: list[ScenarioEntry] = []
    labels: set[str] = set()
    for i, t in enumerate(tabs):
        key = f"gate.scenario[{i}]"
        _table(t, source, key, _SCENARIO_KEYS)
        if ("scenario" in t) == ("family" in t):
            raise SpecError(
                source, key, "needs exactly one of scenario (a file or built-in name) or family"
            )
        if "episodes" not in t:
            raise SpecError(source, f"{key}.episodes", "missing required key")
        episodes = _int(t["episodes"], source, f"{key}.episodes", 1, 10**9)
        if "scenario" in t:
            ref = _str(t["scenario"], source, f"{key}.scenario")
            scenario = _resolve_scenario_ref(ref, base_dir, source, f"{key}.scenario")
            kind = "scenario"
            default = ref if ref in BUILTIN_SCENARIOS else Path(ref).stem
        else:
            from properties.families import FamilyError, get_family

            ref = _str(t["family"], source, f"{key}.family")
            try:
                get_family(ref)
            except FamilyError as exc:
                raise SpecError(source, f"{key}.family", str(exc)) from None
            scenario, kind, default = None, "family", f"family:{ref}"
        label = _str(t["name"], source, f"{key}.name") if "name" in t else default
        if label in labels:
            raise SpecError(
                source, f"{key}.name", f"scenario label {label!r} used twice: give a distinct name"
            )
        labels.add(label)
        out.append(ScenarioEntry(i, label, kind, ref, episodes, scenario))
    return tuple(out)


def _parse_fuzz(raw: Any, source: str, base_dir: Path, seed: int) -> FuzzConfig:
    from properties.families import FamilyError, get_family
    from properties.fuzz import STRATEGIES

    f = _table(raw, source, "fuzz", _FUZZ_KEYS)
    for k in ("family", "budget"):
        if k not in f:
            raise SpecError(source, f"fuzz.{k}", "missing required key")
    family = _str(f["family"], source, "fuzz.family")
    try:
        get_family(family)
    except FamilyError as exc:
        raise SpecError(source, "fuzz.family", str(exc)) from None
    budget = _int(f["budget"], source, "fuzz.budget", 1, 10**7)
    prop = "min_separation"
    if "property" in f:
        prop = _str(f["property"], source, "fuzz.property")
        gate_property(prop, source, "fuzz.property", monte_carlo=False)
    strategy = "random"
    if "strategy" in f:
        strategy = _str(f["strategy"], source, "fuzz.strategy")
        if strategy not in STRATEGIES:
            raise SpecError(
                source,
                "fuzz.strategy",
                f"unknown strategy {strategy!r} (choose from {', '.join(STRATEGIES)})",
            )
    corpus = None
    if "corpus" in f:
        c = Path(_str(f["corpus"], source, "fuzz.corpus"))
        corpus = c if c.is_absolute() else base_dir / c
        if corpus.exists() and not corpus.is_dir():
            raise SpecError(source, "fuzz.corpus", f"{corpus} exists and is not a directory")
    fuzz_seed = _int(f["seed"], source, "fuzz.seed", 0) if "seed" in f else seed
    noise = _bool(f["noise"], source, "fuzz.noise") if "noise" in f else False
    return FuzzConfig(family, budget, prop, strategy, corpus, fuzz_seed, noise)


def _default_name(kind: str, bound: float, prop: str | None) -> str:
    return {
        "max_violation_rate": f"{prop} violation rate",
        "min_success_rate": f"{prop} success rate",
        "min_separation_at_least": "worst min separation",
        "max_solver_failure_rate": "solver failure rate",
        "max_step_us_p99": "step time p99",
    }[kind]


def _parse_requirement(t: Mapping[str, Any], i: int, source: str) -> Requirement:
    key = f"requirement[{i}]"
    _table(t, source, key, _REQUIREMENT_KEYS)
    kinds = [k for k in KINDS if k in t]
    if len(kinds) != 1:
        got = ", ".join(kinds) if kinds else "none"
        raise SpecError(source, key, f"needs exactly one of {', '.join(KINDS)} (got {got})")
    kind = kinds[0]
    k = f"{key}.{kind}"
    v = _num(t[kind], source, k)
    if kind in ("max_violation_rate", "max_solver_failure_rate"):
        if not 0.0 <= v <= 1.0:
            raise SpecError(source, k, f"a rate must be in [0, 1], got {v!r}")
        if v == 0.0:
            raise SpecError(
                source,
                k,
                "a rate of 0 can never be demonstrated (a Clopper-Pearson upper bound is "
                "never 0): give a small positive rate, or use min_separation_at_least for a "
                "worst case",
            )
    elif kind == "min_success_rate":
        if not 0.0 <= v <= 1.0:
            raise SpecError(source, k, f"a rate must be in [0, 1], got {v!r}")
        if v == 1.0:
            raise SpecError(
                source,
                k,
                "a success rate of 1 can never be demonstrated (a Clopper-Pearson lower "
                "bound is never 1): give a rate below 1",
            )
    elif kind == "min_separation_at_least":
        if v < 0.0:
            raise SpecError(source, k, f"a distance must be >= 0 m, got {v!r}")
    elif kind == "max_step_us_p99" and not v > 0.0:
        raise SpecError(source, k, f"a time must be > 0 us, got {v!r}")
    prop: str | None = None
    if kind in PROPERTY_KINDS:
        if "property" in t:
            prop = _str(t["property"], source, f"{key}.property")
        elif kind == "min_success_rate":
            prop = "reach_goal"
        else:
            raise SpecError(source, f"{key}.property", f"missing: {kind} needs a property")
        prop = gate_property(prop, source, f"{key}.property", monte_carlo=True).name
    elif "property" in t:
        raise SpecError(source, f"{key}.property", f"not used by {kind} (remove it)")
    name = _str(t["name"], source, f"{key}.name") if "name" in t else _default_name(kind, v, prop)
    return Requirement(i, kind, v, prop, name)


def _unique_names(reqs: Sequence[Requirement]) -> tuple[Requirement, ...]:
    seen: dict[str, int] = {}
    for r in reqs:
        seen[r.name] = seen.get(r.name, 0) + 1
    return tuple(replace(r, name=f"{r.name} #{r.index}") if seen[r.name] > 1 else r for r in reqs)


def _episodes_needed(limit: float, confidence: float) -> int:
    """Fewest episodes with which a failure-rate limit can pass at all (zero failures).

    The same for both rules: the fixed rule needs ``(1 - limit)^n <= 1 - confidence``; the
    sequential rule's terminal boundary admits zero failures at a cap ``n`` exactly then too
    (the clean path is the only one that could pass there), and its acceptance threshold is
    reached later (:mod:`properties.gate.sequential`).
    """
    from avo_verify.stats import required_episodes

    return int(required_episodes(limit, confidence))


def _check_feasible(
    reqs: Sequence[Requirement],
    scenarios: Sequence[ScenarioEntry],
    source: str,
    confidence: float,
) -> None:
    """A rate requirement that no controller could pass with a scenario's episode count is
    an error of the spec (even zero failures would fail it)."""
    for r in reqs:
        if r.kind not in RATE_KINDS:
            continue
        limit = r.failure_limit
        if limit >= 1.0:
            continue
        need = _episodes_needed(limit, confidence)
        for e in scenarios:
            if e.episodes < need:
                raise SpecError(
                    source,
                    f"gate.scenario[{e.index}].episodes",
                    f"{e.episodes} episodes can never pass requirement[{r.index}] ({r.name} "
                    f"{'>=' if r.kind == 'min_success_rate' else '<='} {r.bound:g}): even with "
                    f"no failure the {100 * confidence:g} % bound needs at least {need} episodes",
                )


def parse_gate_spec(
    data: Mapping[str, Any],
    source: str = "<memory>",
    base_dir: str | Path = ".",
    text: str = "",
    controller: str | None = None,
) -> GateSpec:
    """Validate a decoded gate TOML document (see the module docstring).

    Parameters
    ----------
    data : mapping
        The decoded TOML.
    source : str
        The file's name, for messages.
    base_dir : path
        Directory relative paths (scenario files, the corpus) are resolved against.
    text : str
        The file's text.
    controller : str, optional
        Overrides ``[gate].controller`` (the ``--controller`` option).

    Raises
    ------
    SpecError
        Naming ``source``, the key and the reason. A scenario file's own errors are raised
        as the :class:`~avo_verify.scenario.ScenarioError` of that file.
    """
    base = Path(base_dir)
    for k in data:
        if k not in _TOP_KEYS:
            raise SpecError(source, k, f"unknown key (allowed tables: {', '.join(_TOP_KEYS)})")
    if "gate" not in data:
        raise SpecError(source, "[gate]", "missing required table")
    g = _table(data["gate"], source, "gate", _GATE_KEYS)
    if "seed" not in g:
        raise SpecError(source, "gate.seed", "missing required key")
    seed = _int(g["seed"], source, "gate.seed", 0)
    confidence = 0.95
    if "confidence" in g:
        confidence = _num(g["confidence"], source, "gate.confidence")
        if not 0.0 < confidence < 1.0:
            raise SpecError(source, "gate.confidence", f"must be in (0, 1), got {confidence!r}")
    sequential = _bool(g["sequential"], source, "gate.sequential") if "sequential" in g else False
    executor = "local"
    if "executor" in g:
        executor = _str(g["executor"], source, "gate.executor")
        try:
            parse_executor(executor)
        except CampaignError as exc:
            reason = str(exc).removeprefix("--executor: ")
            raise SpecError(source, "gate.executor", reason) from None
    workers = _int(g["workers"], source, "gate.workers", 1, 4096) if "workers" in g else None
    chunk = _int(g["chunk"], source, "gate.chunk", 1, 100_000) if "chunk" in g else None
    indifference = DEFAULT_INDIFFERENCE
    if "indifference" in g:
        indifference = _num(g["indifference"], source, "gate.indifference")
        if not 0.0 < indifference < 1.0:
            raise SpecError(
                source, "gate.indifference", f"must be in (0, 1) (p0 / p1), got {indifference!r}"
            )
    max_cx = DEFAULT_MAX_COUNTEREXAMPLES
    if "max_counterexamples" in g:
        max_cx = _int(g["max_counterexamples"], source, "gate.max_counterexamples", 0, 10**6)

    if controller is not None:
        ctrl, ckey = controller, "--controller"
    elif "controller" in g:
        ctrl, ckey = g["controller"], "gate.controller"
    else:
        raise SpecError(source, "gate.controller", "missing required key (or pass --controller)")
    ctrl = _str(ctrl, source, ckey)
    from avo_verify.registry import UnknownController, load_controller

    try:
        load_controller(ctrl)
    except UnknownController as exc:
        raise SpecError(source, ckey, str(exc)) from None

    noise, perturb = _noise_and_perturb(data, source)
    scenarios = _parse_scenarios(g.get("scenario"), source, base)
    fuzz = _parse_fuzz(data["fuzz"], source, base, seed) if "fuzz" in data else None
    reqs = tuple(
        _parse_requirement(t, i, source)
        for i, t in enumerate(
            _tables(data.get("requirement", []), source, "requirement", "[[requirement]]")
        )
    )
    reqs = _unique_names(reqs)
    _check_feasible(reqs, scenarios, source, confidence)
    if not reqs and fuzz is None:
        raise SpecError(
            source, "requirement", "missing: give at least one [[requirement]] (or a [fuzz])"
        )
    return GateSpec(
        source=source,
        base_dir=base,
        text=text,
        controller=ctrl,
        seed=seed,
        confidence=confidence,
        sequential=sequential,
        executor=executor,
        workers=workers,
        chunk=chunk,
        indifference=indifference,
        max_counterexamples=max_cx,
        scenarios=scenarios,
        noise=noise,
        perturb=perturb,
        fuzz=fuzz,
        requirements=reqs,
    )


def load_gate_spec(path: str | Path, controller: str | None = None) -> GateSpec:
    """Read and validate a gate spec file (see :func:`parse_gate_spec`).

    Raises
    ------
    SpecError
        If the file is missing, is not TOML or breaks the schema.
    """
    path = Path(path)
    data, text = read_toml(path, SpecError)
    return parse_gate_spec(data, str(path), path.parent, text, controller)
