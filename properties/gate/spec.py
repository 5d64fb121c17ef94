"""The gate spec: its dataclasses and the parser that validates a gate TOML file.

The spec's manual (every table and key, with units and defaults) is ``docs/gate-spec.md``;
``examples/gate/*.toml`` are commented specs that the tests parse. Every error names the file,
the key and the reason (:class:`~avo_verify.campaign.SpecError`, exit 2).

Validation goes through :class:`avo_verify.tomlspec.Table` (typed getters, unknown and
missing keys) and the one parser of ``[noise]`` and ``[perturb]``
(:meth:`~avo_verify.sensing.NoiseConfig.from_table`, :meth:`PerturbConfig.from_table`), as
for scenarios and campaign specs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from avo_verify.campaign import (
    CampaignError,
    PerturbConfig,
    SpecError,
    parse_executor,
    resolve_scenario_ref,
)
from avo_verify.errors import InputError
from avo_verify.registry import UnknownController, load_controller
from avo_verify.scenario import BUILTIN_SCENARIOS, Scenario
from avo_verify.sensing import NoiseConfig
from avo_verify.simulator import METRIC_NAMES, WALL_METRIC_NAMES
from avo_verify.stats import required_episodes
from avo_verify.tomlspec import SpecDocument, Table, load_spec_file
from properties.families import FamilyError, get_family
from properties.properties import PropertyError, get_property
from properties.search import DEFAULT_STRATEGY, STRATEGIES

from .paired import DEFAULT_NUISANCE_SHARE, lower_order_index, upper_order_index
from .sequential import DEFAULT_INDIFFERENCE

__all__ = [
    "BASELINE_KINDS",
    "DEFAULT_CHUNK",
    "DEFAULT_INDIFFERENCE",
    "DEFAULT_MAX_COUNTEREXAMPLES",
    "EXIT_FAILED",
    "EXIT_OK",
    "KINDS",
    "MC_STRATEGY",
    "MEDIAN_METHODS",
    "METRIC_KINDS",
    "PROPERTY_KINDS",
    "QUANTILE_KINDS",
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
    "no_worse_than_baseline",
    "median_no_worse_than_baseline",
    "at_least",
    "at_most",
)
"""The requirement kinds of a ``[[requirement]]`` table (each has exactly one; ``at_least``
and ``at_most`` go with ``quantile``)."""
RATE_KINDS = ("max_violation_rate", "min_success_rate", "max_solver_failure_rate")
PROPERTY_KINDS = ("max_violation_rate", "min_success_rate")
BASELINE_KINDS = ("no_worse_than_baseline", "median_no_worse_than_baseline")
"""Kinds that compare the controller with ``[gate].baseline`` on the same episodes."""
QUANTILE_KINDS = ("at_least", "at_most")
METRIC_KINDS = ("median_no_worse_than_baseline", *QUANTILE_KINDS)
"""Kinds on a per-episode metric (``metric``, a column of ``episodes.csv``)."""
MEDIAN_METHODS = ("order-statistics", "sign-test")
"""``median_method`` of ``median_no_worse_than_baseline`` (the first is the default)."""
_UNITS = {
    "max_violation_rate": "",
    "min_success_rate": "",
    "min_separation_at_least": "m",
    "max_solver_failure_rate": "",
    "max_step_us_p99": "us",
    "no_worse_than_baseline": "",
    "median_no_worse_than_baseline": "",
}

_METRIC_UNITS = {
    "min_separation": "m",
    "min_separation_time": "s",
    "time_to_goal": "s",
    "path_length": "m",
    "goal_distance_min": "m",
    "max_turn_rate": "rad/s",
    "step_compute_us_median_wall": "us",
    "step_compute_us_p99_wall": "us",
}
GATE_METRICS: tuple[str, ...] = (*METRIC_NAMES, *WALL_METRIC_NAMES)
"""The per-episode metrics a ``metric`` key may name (columns of ``episodes.csv``)."""

_TOP_KEYS = ("gate", "noise", "perturb", "fuzz", "requirement")
_GATE_KEYS = (
    "controller",
    "baseline",
    "nuisance_share",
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
_REQUIREMENT_KEYS = ("name", "property", "metric", "quantile", "better", "median_method", *KINDS)

DEFAULT_CHUNK = 16
"""Episodes per chunk of a sequential or family run when ``[gate].chunk`` is not given."""
DEFAULT_MAX_COUNTEREXAMPLES = 5
MC_STRATEGY = "gate-monte-carlo"
"""``[replay].strategy`` of the counterexample files written from Monte Carlo episodes."""

MAX_GATE_EPISODES = 1_000_000
"""Episodes per gate scenario at most: the gate holds every episode's metrics of the candidate
(and the baseline) in memory for its order statistics and paired tests, about 0.6 KB an
episode, so a million is about 0.6 GB; a larger gate is refused before any episode runs."""


class GateError(InputError):
    """The gate cannot run as asked (a work directory in the way, workers that keep dying).
    The CLI reports it and exits 2; ``str()`` is the message."""

    def __init__(self, message: str) -> None:
        super().__init__("", "", message)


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
    strategy: str = DEFAULT_STRATEGY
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
        The property name (the two property kinds and ``no_worse_than_baseline``).
    name : str
        Label in reports.
    metric : str or None
        The per-episode metric (``median_no_worse_than_baseline``, ``at_least``,
        ``at_most``).
    quantile : float or None
        The quantile level of ``at_least`` / ``at_most``, in (0, 1).
    better : {"lower", "higher"}
        Which direction of ``metric`` is better (``median_no_worse_than_baseline``).
    median_method : str
        :data:`MEDIAN_METHODS` (``median_no_worse_than_baseline``).
    """

    index: int
    kind: str
    bound: float
    property_name: str | None
    name: str
    metric: str | None = None
    quantile: float | None = None
    better: str = "lower"
    median_method: str = MEDIAN_METHODS[0]

    @property
    def unit(self) -> str:
        """Unit of the bound ("" for rates and relative margins)."""
        if self.kind in QUANTILE_KINDS:
            return _METRIC_UNITS.get(self.metric or "", "")
        return _UNITS[self.kind]

    @property
    def failure_limit(self) -> float:
        """The largest acceptable failure rate of a rate requirement: ``bound``, or
        ``1 - bound`` for ``min_success_rate``."""
        return 1.0 - self.bound if self.kind == "min_success_rate" else self.bound


@dataclass(frozen=True)
class GateSpec:
    """A validated gate spec (see the module docstring for every field; ``baseline`` is
    None without one, ``nuisance_share`` the share of ``1 - confidence`` the paired rate
    test spends on bounding the discordant rate)."""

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
    baseline: str | None = None
    nuisance_share: float = DEFAULT_NUISANCE_SHARE

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary of the settings."""
        return {
            "spec": self.source,
            "controller": self.controller,
            "baseline": self.baseline,
            "nuisance_share": self.nuisance_share,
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


def _text(t: Table, name: str, default: str | None = None) -> str:
    """A non-empty, not blank string (``default`` when the key is absent and not None)."""
    if default is not None and not t.has(name):
        return default
    v = t.string(name, nonempty=True, what="a non-empty string")
    if not v.strip():
        t.fail(name, f"expected a non-empty string, got {v!r}")
    return v


def gate_property(name: str, source: str, key: str, *, monte_carlo: bool) -> Any:
    """The property ``name`` (:mod:`properties.properties`), or a :class:`SpecError` naming
    ``key``; with ``monte_carlo``, one computable from per-episode metrics."""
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


def _parse_scenarios(g: Table, base_dir: Path) -> tuple[ScenarioEntry, ...]:
    source = g.source
    if not g.has("scenario"):
        raise SpecError(source, "gate.scenario", "missing: add at least one [[gate.scenario]]")
    tabs = g.tables("scenario", allowed=_SCENARIO_KEYS)
    if not tabs:
        raise SpecError(source, "gate.scenario", "empty: add at least one [[gate.scenario]]")
    out: list[ScenarioEntry] = []
    labels: set[str] = set()
    for i, t in enumerate(tabs):
        if t.has("scenario") == t.has("family"):
            raise SpecError(
                source, t.path, "needs exactly one of scenario (a file or built-in name) or family"
            )
        episodes = t.integer("episodes", 1, MAX_GATE_EPISODES)
        if t.has("scenario"):
            ref = _text(t, "scenario")
            scenario = resolve_scenario_ref(ref, base_dir, source, t.key("scenario"))
            kind = "scenario"
            default = ref if ref in BUILTIN_SCENARIOS else Path(ref).stem
        else:
            ref = _text(t, "family")
            try:
                get_family(ref)
            except FamilyError as exc:
                t.fail("family", str(exc))
            scenario, kind, default = None, "family", f"family:{ref}"
        label = _text(t, "name", default)
        if label in labels:
            t.fail("name", f"scenario label {label!r} used twice: give a distinct name")
        labels.add(label)
        out.append(ScenarioEntry(i, label, kind, ref, episodes, scenario))
    return tuple(out)


def _parse_fuzz(f: Table, base_dir: Path, seed: int) -> FuzzConfig:
    family = _text(f, "family")
    try:
        get_family(family)
    except FamilyError as exc:
        f.fail("family", str(exc))
    budget = f.integer("budget", 1, 10**7)
    prop = _text(f, "property", "min_separation")
    if f.has("property"):
        gate_property(prop, f.source, "fuzz.property", monte_carlo=False)
    strategy = _text(f, "strategy", DEFAULT_STRATEGY)
    if strategy not in STRATEGIES:
        f.fail("strategy", f"unknown strategy {strategy!r} (choose from {', '.join(STRATEGIES)})")
    corpus = None
    if f.has("corpus"):
        c = Path(_text(f, "corpus"))
        corpus = c if c.is_absolute() else base_dir / c
        if corpus.exists() and not corpus.is_dir():
            f.fail("corpus", f"{corpus} exists and is not a directory")
    fuzz_seed = f.integer("seed", 0, 2**63 - 1, default=seed)
    noise = f.boolean("noise", default=False)
    return FuzzConfig(family, budget, prop, strategy, corpus, fuzz_seed, noise)


def _default_name(
    kind: str, bound: float, prop: str | None, metric: str | None = None, q: float = 0.0
) -> str:
    if kind in QUANTILE_KINDS:
        return f"{metric} {100 * q:g} % quantile"
    return {
        "no_worse_than_baseline": f"{prop} violation rate vs baseline",
        "median_no_worse_than_baseline": f"{metric} median vs baseline",
        "max_violation_rate": f"{prop} violation rate",
        "min_success_rate": f"{prop} success rate",
        "min_separation_at_least": "worst min separation",
        "max_solver_failure_rate": "solver failure rate",
        "max_step_us_p99": "step time p99",
    }[kind]


def _parse_metric_requirement(t: Table, i: int, kind: str, baseline: str | None) -> Requirement:
    """``median_no_worse_than_baseline``, ``at_least`` or ``at_most`` (on ``metric``)."""
    if t.has("property"):
        t.fail("property", f"not used by {kind} (it takes metric = a column of episodes.csv)")
    if not t.has("metric"):
        t.fail("metric", f"missing: {kind} needs a metric ({', '.join(GATE_METRICS)})")
    metric = _text(t, "metric")
    if metric not in GATE_METRICS:
        t.fail("metric", f"unknown metric {metric!r} (choose from {', '.join(GATE_METRICS)})")
    v = t.number(kind)
    if not math.isfinite(v):
        t.fail(kind, f"expected a finite number, got {v!r}")
    q = None
    better, method = "lower", MEDIAN_METHODS[0]
    if kind in QUANTILE_KINDS:
        if not t.has("quantile"):
            t.fail("quantile", f"missing: {kind} needs quantile = a level in (0, 1)")
        q = t.number("quantile", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        for key in ("better", "median_method"):
            if t.has(key):
                t.fail(key, f"not used by {kind} (remove it)")
    else:
        if t.has("quantile"):
            t.fail("quantile", f"not used by {kind} (remove it)")
        if baseline is None:
            t.fail(kind, "needs a baseline: set [gate].baseline or pass --baseline")
        if v < 0.0:
            t.fail(kind, f"a relative margin must be >= 0, got {v!r}")
        better = _text(t, "better", "lower")
        if better not in ("lower", "higher"):
            t.fail("better", f"expected 'lower' or 'higher', got {better!r}")
        if better == "higher" and v >= 1.0:
            t.fail(kind, f"with better = 'higher' the margin must be < 1, got {v!r}")
        method = _text(t, "median_method", MEDIAN_METHODS[0])
        if method not in MEDIAN_METHODS:
            t.fail("median_method", f"unknown {method!r} (choose from {', '.join(MEDIAN_METHODS)})")
    name = _text(t, "name", _default_name(kind, v, None, metric, q or 0.0))
    return Requirement(i, kind, v, None, name, metric, q, better, method)


def _parse_requirement(t: Table, i: int, baseline: str | None = None) -> Requirement:
    kinds = [k for k in KINDS if t.has(k)]
    if len(kinds) != 1:
        got = ", ".join(kinds) if kinds else "none"
        raise SpecError(t.source, t.path, f"needs exactly one of {', '.join(KINDS)} (got {got})")
    kind = kinds[0]
    if kind in METRIC_KINDS:
        return _parse_metric_requirement(t, i, kind, baseline)
    for key in ("metric", "quantile", "better", "median_method"):
        if t.has(key):
            t.fail(key, f"not used by {kind} (remove it)")
    v = t.number(kind)
    if kind == "no_worse_than_baseline":
        if baseline is None:
            t.fail(kind, "needs a baseline: set [gate].baseline or pass --baseline")
        if not 0.0 <= v < 1.0:
            t.fail(kind, f"a margin on a rate difference must be in [0, 1), got {v!r}")
        if not t.has("property"):
            t.fail("property", f"missing: {kind} needs a property")
        gp = gate_property(_text(t, "property"), t.source, t.key("property"), monte_carlo=True)
        name = _text(t, "name", _default_name(kind, v, gp.name))
        return Requirement(i, kind, v, gp.name, name)
    if kind in RATE_KINDS:
        if not 0.0 <= v <= 1.0:
            t.fail(kind, f"a rate must be in [0, 1], got {v!r}")
        if kind == "min_success_rate" and v == 1.0:
            t.fail(
                kind,
                "a success rate of 1 can never be demonstrated (a Clopper-Pearson lower "
                "bound is never 1): give a rate below 1",
            )
        if kind != "min_success_rate" and v == 0.0:
            t.fail(
                kind,
                "a rate of 0 can never be demonstrated (a Clopper-Pearson upper bound is "
                "never 0): give a small positive rate, or use min_separation_at_least for a "
                "worst case",
            )
    elif kind == "min_separation_at_least":
        if v < 0.0:
            t.fail(kind, f"a distance must be >= 0 m, got {v!r}")
    elif kind == "max_step_us_p99" and not v > 0.0:
        t.fail(kind, f"a time must be > 0 us, got {v!r}")
    prop: str | None = None
    if kind in PROPERTY_KINDS:
        if t.has("property"):
            prop = _text(t, "property")
        elif kind == "min_success_rate":
            prop = "reach_goal"
        else:
            t.fail("property", f"missing: {kind} needs a property")
        prop = gate_property(prop, t.source, t.key("property"), monte_carlo=True).name
    elif t.has("property"):
        t.fail("property", f"not used by {kind} (remove it)")
    name = _text(t, "name", _default_name(kind, v, prop))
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
        if r.kind in QUANTILE_KINDS:
            assert r.quantile is not None
            for e in scenarios:
                find = lower_order_index if r.kind == "at_least" else upper_order_index
                if find(e.episodes, r.quantile, confidence) == 0:
                    raise SpecError(
                        source,
                        f"gate.scenario[{e.index}].episodes",
                        f"{e.episodes} episodes are too few for requirement[{r.index}] "
                        f"({r.name}): no order statistic is a {100 * confidence:g} % "
                        f"{'lower' if r.kind == 'at_least' else 'upper'} bound of the "
                        f"{r.quantile:g} quantile",
                    )
            continue
        if r.kind == "median_no_worse_than_baseline":
            for e in scenarios:
                if r.median_method == "order-statistics":
                    ok = upper_order_index(e.episodes, 0.5, 1 - (1 - confidence) / 2) > 0
                else:
                    ok = 0.5**e.episodes <= 1 - confidence
                if not ok:
                    raise SpecError(
                        source,
                        f"gate.scenario[{e.index}].episodes",
                        f"{e.episodes} episodes are too few for requirement[{r.index}] "
                        f"({r.name}, {r.median_method}) at {100 * confidence:g} %",
                    )
            continue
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


def _load(name: str, source: str, key: str) -> None:
    try:
        load_controller(name)
    except UnknownController as exc:
        raise SpecError(source, key, str(exc)) from None


def parse_gate_spec(
    document: SpecDocument, controller: str | None = None, baseline: str | None = None
) -> GateSpec:
    """Validate a decoded gate TOML document (see the module docstring).

    Parameters
    ----------
    document : SpecDocument
        The decoded TOML (its ``base_dir`` resolves relative scenario files and the fuzz
        corpus).
    controller : str, optional
        Overrides ``[gate].controller`` (the ``--controller`` option).
    baseline : str, optional
        Overrides ``[gate].baseline`` (the ``--baseline`` option).

    Raises
    ------
    SpecError
        Naming ``source``, the key and the reason. A scenario file's own errors are raised
        as the :class:`~avo_verify.scenario.ScenarioError` of that file.
    """
    data, source, text = document.data, document.source, document.text
    base = Path(document.base_dir)
    doc = Table(data, source, allowed=_TOP_KEYS, error=SpecError, allowed_label="allowed tables")
    g = doc.table("gate", allowed=_GATE_KEYS, required=("seed",))
    seed = g.integer("seed", 0, 2**63 - 1)
    confidence = g.number("confidence", lo=0.0, hi=1.0, lo_open=True, hi_open=True, default=0.95)
    sequential = g.boolean("sequential", default=False)
    executor = _text(g, "executor", "local")
    try:
        parse_executor(executor)
    except CampaignError as exc:
        g.fail("executor", str(exc).removeprefix("--executor: "))
    workers = g.integer("workers", 1, 4096) if g.has("workers") else None
    chunk = g.integer("chunk", 1, 100_000) if g.has("chunk") else None
    indifference = g.number(
        "indifference",
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
        default=DEFAULT_INDIFFERENCE,
        what="p0 / p1",
    )
    max_cx = g.integer("max_counterexamples", 0, 10**6, default=DEFAULT_MAX_COUNTEREXAMPLES)

    if controller is not None:
        ctrl = controller
        if not ctrl.strip():
            raise SpecError(source, "--controller", f"expected a non-empty string, got {ctrl!r}")
        ckey = "--controller"
    elif g.has("controller"):
        ctrl, ckey = _text(g, "controller"), "gate.controller"
    else:
        raise SpecError(source, "gate.controller", "missing required key (or pass --controller)")
    _load(ctrl, source, ckey)
    base_name: str | None = None
    if baseline is not None:
        if not baseline.strip():
            raise SpecError(source, "--baseline", f"expected a non-empty string, got {baseline!r}")
        base_name = baseline
        _load(base_name, source, "--baseline")
    elif g.has("baseline"):
        base_name = _text(g, "baseline")
        _load(base_name, source, "gate.baseline")
    share = g.number("nuisance_share", lo=0.0, hi=1.0, hi_open=True, default=DEFAULT_NUISANCE_SHARE)

    noise = NoiseConfig.from_table(doc.table("noise", optional=True))
    perturb = PerturbConfig.from_table(doc.table("perturb", optional=True))
    scenarios = _parse_scenarios(g, base)
    fuzz = None
    if doc.has("fuzz"):
        ftab = doc.table("fuzz", allowed=_FUZZ_KEYS, required=("family", "budget"))
        fuzz = _parse_fuzz(ftab, base, seed)
    reqs = tuple(
        _parse_requirement(t, i, base_name)
        for i, t in enumerate(doc.tables("requirement", allowed=_REQUIREMENT_KEYS))
    )
    reqs = _unique_names(reqs)
    for r in reqs:
        if sequential and r.kind in METRIC_KINDS:
            raise SpecError(
                source,
                f"requirement[{r.index}].{r.kind}",
                "not with [gate].sequential = true: an order-statistic bound is exact on a "
                "fixed episode count, not on a count that other requirements stopped early",
            )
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
        baseline=base_name,
        nuisance_share=share,
    )


def load_gate_spec(
    path: str | Path, controller: str | None = None, baseline: str | None = None
) -> GateSpec:
    """Read and validate a gate spec file (see :func:`parse_gate_spec`).

    Raises
    ------
    SpecError
        If the file is missing, is not TOML or breaks the schema.
    """
    return load_spec_file(path, SpecError, parse_gate_spec, controller, baseline)
