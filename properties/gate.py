"""The CI gate: ``avo-verify gate SPEC`` passes or fails a controller on stated requirements.

``avo-verify gate SPEC [--controller NAME|module:attr] [--junit FILE] [--json FILE]
[--counterexamples DIR] [--work DIR]`` runs :func:`run_gate` and exits 0 when every
requirement passed, 1 when any failed, 2 on a bad spec or usage (the message names the file,
the key and the reason; no traceback).

The spec (TOML; paths relative to the spec file)
------------------------------------------------
::

    [gate]
    controller = "avo"            # registered name or package.module:attribute
                                  # (--controller overrides it)
    seed = 0                      # int >= 0: episode i of every scenario draws everything
                                  # from SeedSequence([seed, i]), as in campaigns
    confidence = 0.95             # optional, in (0, 1): of every bound, and 1 - the SPRT's
                                  # error probabilities
    sequential = false            # optional: Wald's SPRT stops each scenario early
    executor = "local"            # optional: local | serial | dask | dask://HOST:PORT
    workers = 2                   # optional, >= 1 (default: the CPUs available)
    chunk = 16                    # optional: episodes per chunk (sequential: per SPRT step)
    indifference = 0.5            # optional, in (0, 1): the SPRT's p0 = indifference * p1
    max_counterexamples = 5       # optional, >= 0: Monte Carlo files per requirement/scenario

    [[gate.scenario]]             # one or more: the distributions the rates are about
    scenario = "paper"            # a scenario file or a built-in name ...
    episodes = 300                # int >= 1 (sequential: the most episodes)
    # name = "paper"              # optional label (default: built-in name, file stem,
                                  # or "family:NAME")
    [[gate.scenario]]
    family = "head-on"            # ... or a family (properties.families): each episode
    episodes = 100                # draws its parameters uniformly from the family's box

    [noise]                       # optional, exactly as in campaigns (default: no noise)
    position_sigma = 0.2
    [perturb]                     # optional, exactly as in campaigns
    obstacle_position_sigma = 1.0

    [fuzz]                        # optional, and itself a requirement: no counterexample
    family = "head-on"            # a family (properties.families)
    budget = 64                   # simulations of the search, >= 1
    property = "min_separation"   # optional (default min_separation)
    strategy = "random"           # optional: random (default) | cem | hypothesis
    corpus = "corpus"             # optional directory, replayed first, new cases added
    seed = 0                      # optional (default [gate].seed)
    noise = false                 # optional: search with the [noise] sensor (default perfect)

    [[requirement]]               # each has exactly one of the keys below
    property = "min_separation"   # a property name (properties.properties)
    max_violation_rate = 0.05     # passes when the one-sided Clopper-Pearson upper bound of
                                  # the rate of episodes violating the property <= this
    [[requirement]]
    min_success_rate = 0.95       # the lower bound of the rate at which `property`
                                  # (default reach_goal) holds >= this
    [[requirement]]
    min_separation_at_least = 3.0 # m: the worst (smallest) centre-to-centre separation over
                                  # every episode, and over every file of the fuzz corpus
    [[requirement]]
    max_solver_failure_rate = 0.01 # upper bound of the rate of episodes with a solver failure
    [[requirement]]
    max_step_us_p99 = 5000.0      # us: the worst episode's 99th percentile of the per-step
                                  # compute time (wall clock, as the simulator measures it)

Every requirement but the fuzz one is checked on every scenario: one check (one JUnit
testcase) per requirement and scenario, plus one for the corpus (``min_separation_at_least``)
and one for ``[fuzz]``.

Statistics
----------
Rates come only from the Monte Carlo episodes, which are drawn from the stated scenario
distribution (never from fuzzing, whose samples are chosen adaptively). A rate requirement
compares the one-sided exact (Clopper-Pearson) bound at ``confidence`` with its limit: zero
failures in ``n`` episodes give an upper bound of about ``3/n`` at 95 %, never "safe". A
``max_violation_rate`` (or ``max_solver_failure_rate``) of 0 and a ``min_success_rate`` of 1
can never be demonstrated and are rejected as impossible.

Sequential testing (``sequential = true``)
------------------------------------------
Each rate requirement of a scenario with limit ``r`` (a failure rate; ``1 - min_success_rate``
for a success requirement) is tested by Wald's SPRT (:class:`avo_verify.stats.SPRT`) of
``H0: p <= p0`` against ``H1: p >= p1`` with

- ``p1 = r``: a controller *at* the limit must fail; the probability that it passes is
  ``beta = 1 - confidence`` (the error a gate must control);
- ``p0 = indifference * r`` (default ``r / 2``): a controller at half the limit must pass;
  the probability that it fails is ``alpha = 1 - confidence``;
- between ``p0`` and ``p1`` (the indifference region) either verdict is acceptable.

Wald's bounds make the real error rates at most about ``alpha / (1 - beta)`` and
``beta / (1 - alpha)``. Episodes run in chunks (``chunk`` episodes each, ``workers`` chunks at
a time) and are fed to the tests in episode order. A scenario stops at the first episode ``N``
at which (a) some SPRT rejected or some episode breached ``min_separation_at_least`` (the gate
fails: nothing can undo it), or (b) every SPRT of the scenario has decided; or at its
``episodes`` (the cap). Every check of the scenario then uses episodes ``0 .. N-1`` exactly (the
rest of the last round is simulated and discarded), so the verdict and ``N`` depend on the
episodes only, never on the chunk size, the workers or the executor. An SPRT still undecided at
the cap falls back to the fixed-sample Clopper-Pearson rule on the cap's episodes and says so;
one still undecided when another requirement stopped the scenario early is reported
``UNDECIDED`` (a skipped JUnit testcase): it has no verdict, and the gate has failed anyway.
A spec whose rate limit no controller could pass with a scenario's episode count (even with
zero failures) is rejected as a bad spec.
The Clopper-Pearson bound printed next to a sequential decision is descriptive only (a bound
computed after optional stopping is not exact); the SPRT's error rates are the guarantee.

A perfectly safe controller needs about ``log((1 - alpha) / beta) / -log((1 - p1) / (1 - p0))``
clean episodes to be accepted (114 for ``r = 0.05``, 95 %, ``indifference = 0.5``; the fixed
rule needs 59): the SPRT pays off on controllers that fail (``straight`` is rejected after 5
episodes) and on limits far from the true rate, and ``indifference`` closer to 0 accepts safe
controllers sooner at the price of a wider indifference region.

Execution
---------
Without ``sequential``, a file or built-in scenario runs as a campaign
(:func:`avo_verify.campaign.run_campaign`, one per scenario, stored under the work directory:
``campaign.sqlite``, ``episodes.csv``, ``summary.json``), so executors, chunking and seeds are
exactly those of ``avo-verify campaign``. Families and sequential runs go through the same chunk
function (:func:`avo_verify.campaign.run_chunk`, or :func:`run_family_chunk` for a family, which
draws episode ``i``'s family parameters from the perturbation stream of
``SeedSequence([seed, i])`` and then applies ``[perturb]`` from the same stream) on a serial,
local-process or Dask executor of their own. Property robustness is computed from the
per-episode metrics with :mod:`properties.properties` (properties that need a recorded
trajectory, such as ``no_chattering``, are rejected for the Monte Carlo part; use them in
``[fuzz]``).

Like the CLI, this module is at the top of the dependency graph: it imports ``properties``
lazily, when a spec is validated or run.

Counterexamples
---------------
With ``--counterexamples DIR`` the gate writes, for every property-based requirement and
scenario, the worst (lowest robustness first, at most ``max_counterexamples``) Monte Carlo
episodes that violated the property (whether or not the rate stayed within its limit), the
worst episodes below ``min_separation_at_least`` (as ``min_separation`` counterexamples), and
every fuzz counterexample, all as counterexample files of :mod:`properties.fuzz`: the
episode's perturbed scenario (:func:`avo_verify.campaign.episode_scenario`) as a scenario
TOML followed by a ``[replay]`` table (method, property, robustness, worst_robustness, seed =
the episode index, noise, strategy ``gate-monte-carlo``, a note with the spec, scenario,
episode and gate seed; family and params for a family), which
``avo-verify replay FILE --out DIR`` reruns. The recorded ``robustness`` is computed by the
replay path itself, so ``replay`` reproduces it exactly; ``worst_robustness`` is the smaller
of that and the Monte Carlo value. The file records the gate's seed as ``campaign_seed``, so
``replay`` draws the sensor noise from ``SeedSequence([gate seed, episode])`` like the Monte
Carlo run: the same measurements (the replay path runs the episode alone; the JSON report
still says whether the failure reproduced).

Outputs
-------
The verdict on ``stream`` (plain aligned text, one line per check: requirement, scenario,
measured value, bound, margin, PASS/FAIL), ``--junit`` (:mod:`avo_verify.junit`: one testsuite
per scenario, one testcase per requirement, failures carrying the numbers and the replay
commands), ``--json`` (:meth:`GateOutcome.to_dict`), and Markdown appended to the file named by
``$GITHUB_STEP_SUMMARY`` when that variable is set.
"""

from __future__ import annotations

import builtins
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from avo_verify.campaign import (
    CampaignError,
    CampaignPlan,
    CampaignSpec,
    ChunkResult,
    PerturbConfig,
    SpecError,
    episode_scenario,
    parse_executor,
    parse_spec,
    perturb_scenario,
    run_campaign,
    run_chunk,
    single_threaded_children,
)
from avo_verify.junit import JUnitCase, JUnitSuite, write_junit
from avo_verify.scenario import BUILTIN_SCENARIOS, Scenario, read_toml, resolve_scenario
from avo_verify.sensing import NoiseConfig, perturb_seed_sequence
from avo_verify.simulator import Batch, SimResult
from avo_verify.stats import SPRT, clopper_pearson_upper

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "KINDS",
    "Check",
    "FamilyPlan",
    "FuzzConfig",
    "GateError",
    "GateOutcome",
    "GateSpec",
    "Requirement",
    "ScenarioEntry",
    "ScenarioRun",
    "family_episode_scenario",
    "load_gate_spec",
    "parse_gate_spec",
    "run_family_chunk",
    "run_gate",
    "sequential_stop",
    "sprt_parameters",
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
_RATE_KINDS = ("max_violation_rate", "min_success_rate", "max_solver_failure_rate")
_PROPERTY_KINDS = ("max_violation_rate", "min_success_rate")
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
DEFAULT_INDIFFERENCE = 0.5
"""``p0 = DEFAULT_INDIFFERENCE * p1`` of the SPRTs."""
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
    property : str or None
        The property name (the two property kinds only).
    name : str
        Label in reports.
    """

    index: int
    kind: str
    bound: float
    property: str | None
    name: str

    @property
    def unit(self) -> str:
        """Unit of the bound ("" for rates)."""
        return _UNITS[self.kind]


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


def _get_property(name: str, source: str, key: str, *, monte_carlo: bool) -> Any:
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
        _get_property(prop, source, "fuzz.property", monte_carlo=False)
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
    if kind in _PROPERTY_KINDS:
        if "property" in t:
            prop = _str(t["property"], source, f"{key}.property")
        elif kind == "min_success_rate":
            prop = "reach_goal"
        else:
            raise SpecError(source, f"{key}.property", f"missing: {kind} needs a property")
        prop = _get_property(prop, source, f"{key}.property", monte_carlo=True).name
    elif "property" in t:
        raise SpecError(source, f"{key}.property", f"not used by {kind} (remove it)")
    name = _str(t["name"], source, f"{key}.name") if "name" in t else _default_name(kind, v, prop)
    return Requirement(i, kind, v, prop, name)


def _unique_names(reqs: Sequence[Requirement]) -> tuple[Requirement, ...]:
    seen: dict[str, int] = {}
    for r in reqs:
        seen[r.name] = seen.get(r.name, 0) + 1
    return tuple(replace(r, name=f"{r.name} #{r.index}") if seen[r.name] > 1 else r for r in reqs)


def _episodes_needed(limit: float, confidence: float, sequential: bool, ind: float) -> int:
    """Fewest episodes with which a failure-rate limit can pass at all (zero failures)."""
    from avo_verify.stats import required_episodes

    need = required_episodes(limit, confidence)
    if sequential:
        p0, p1, alpha, beta = sprt_parameters(limit, confidence, ind) or (0, 0, 0, 0)
        llr = math.log1p(-p1) - math.log1p(-p0)
        need = min(need, math.ceil(math.log(beta / (1.0 - alpha)) / llr - 1e-9))
    return int(need)


def _check_feasible(
    reqs: Sequence[Requirement],
    scenarios: Sequence[ScenarioEntry],
    source: str,
    confidence: float,
    sequential: bool,
    indifference: float,
) -> None:
    """A rate requirement that no controller could pass with a scenario's episode count is
    an error of the spec (even zero failures would fail it)."""
    for r in reqs:
        if r.kind not in _RATE_KINDS:
            continue
        limit = 1.0 - r.bound if r.kind == "min_success_rate" else r.bound
        if limit >= 1.0:
            continue
        need = _episodes_needed(limit, confidence, sequential, indifference)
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
    _check_feasible(reqs, scenarios, source, confidence, sequential, indifference)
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


# --------------------------------------------------------------------------- families


@dataclass(frozen=True)
class FamilyPlan:
    """What a worker needs to run episodes of a family scenario (small and picklable)."""

    source: str
    seed: int
    family: str
    noise: NoiseConfig
    perturb: PerturbConfig


def family_episode_scenario(plan: FamilyPlan, episode: int) -> tuple[Scenario, tuple[float, ...]]:
    """Episode ``episode`` of a family: its scenario and its family parameter vector.

    The parameters are uniform on the family's box, drawn from the perturbation stream of
    ``SeedSequence([seed, episode])`` (:func:`avo_verify.sensing.perturb_seed_sequence`);
    ``[perturb]`` is then applied from the same stream (:func:`~avo_verify.campaign.
    perturb_scenario`).
    """
    from properties.families import get_family

    fam = get_family(plan.family)
    rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(plan.seed, episode)))
    x = fam.from_unit(rng.random(fam.dim))
    sc = fam.scenario(x)
    if not plan.perturb.is_zero:
        sc = perturb_scenario(sc, plan.perturb, rng, plan.source)
    return sc, tuple(float(v) for v in x)


def run_family_chunk(
    plan: FamilyPlan, episodes: Sequence[int], methods: Sequence[str]
) -> ChunkResult:
    """:func:`avo_verify.campaign.run_chunk` for a family: the same metric columns, the same
    sensor streams (``NoisySensor(noise, seed)`` with the episode indices)."""
    from avo_verify.campaign import simulate_chunk

    eps = np.asarray(episodes, dtype=np.int64)
    scenarios = [family_episode_scenario(plan, int(e))[0] for e in eps]
    return simulate_chunk(scenarios, eps, methods, plan.noise, plan.seed)


# --------------------------------------------------------------------------- executors


class _Executor:
    """Runs chunk functions in order: in this process, a local spawn pool, or Dask."""

    def __init__(self, executor: str, workers: int) -> None:
        self.kind, self.address = parse_executor(executor)
        self.workers = max(1, int(workers))
        if self.kind == "local" and self.workers == 1:
            self.kind = "serial"  # one worker process buys nothing but its start-up
        self._stack = ExitStack()
        self._pool: Any = None
        self._client: Any = None

    @property
    def parallelism(self) -> int:
        return 1 if self.kind == "serial" else self.workers

    def map(self, fn: Callable[..., ChunkResult], tasks: Sequence[tuple]) -> list[ChunkResult]:
        if self.kind == "serial":
            return [fn(*t) for t in tasks]
        if self.kind == "local":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            if self._pool is None:
                with single_threaded_children():
                    self._pool = self._stack.enter_context(
                        ProcessPoolExecutor(
                            max_workers=self.workers,
                            mp_context=multiprocessing.get_context("spawn"),
                        )
                    )
            with single_threaded_children():
                futures = [self._pool.submit(fn, *t) for t in tasks]
            try:
                return [f.result() for f in futures]
            except BrokenProcessPool:
                raise GateError(
                    "a worker process died; rerun, or use executor = 'serial'"
                ) from None
        if self._client is None:
            import logging

            import dask
            from distributed import Client, LocalCluster

            if self.address is None:
                self._stack.enter_context(
                    dask.config.set({"distributed.worker.profile.enabled": False})
                )
                cluster = self._stack.enter_context(
                    LocalCluster(
                        n_workers=self.workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                )
                self._client = self._stack.enter_context(Client(cluster))
            else:
                self._client = self._stack.enter_context(Client(self.address, timeout="30s"))
        futures = [self._client.submit(fn, *t, pure=False) for t in tasks]
        return list(self._client.gather(futures))

    def close(self) -> None:
        self._stack.close()


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------- SPRT


def sprt_parameters(
    limit: float, confidence: float, indifference: float = DEFAULT_INDIFFERENCE
) -> tuple[float, float, float, float] | None:
    """``(p0, p1, alpha, beta)`` of the SPRT of a failure-rate limit (module docstring).

    Parameters
    ----------
    limit : float
        The largest acceptable failure rate ``r`` (dimensionless).
    confidence : float
        The gate's confidence; ``alpha = beta = 1 - confidence``.
    indifference : float
        ``p0 / p1``, in (0, 1).

    Returns
    -------
    tuple or None
        ``(indifference * r, r, 1 - confidence, 1 - confidence)``; None when ``r >= 1``
        (every controller passes: nothing to test).
    """
    if limit >= 1.0:
        return None
    a = 1.0 - confidence
    return indifference * limit, limit, a, a


def sequential_stop(
    tests: Sequence[tuple[tuple[float, float, float, float], np.ndarray]],
    breaches: Sequence[np.ndarray],
    n_done: int,
    cap: int,
) -> int | None:
    """Where a sequential scenario stops, given its first ``n_done`` episodes.

    Parameters
    ----------
    tests : sequence of ((p0, p1, alpha, beta), failures)
        One SPRT per rate requirement, with its per-episode failure indicators (bool,
        length ``>= n_done``, in episode order).
    breaches : sequence of ndarray of bool
        Per-episode indicators that end the gate at once (an episode below
        ``min_separation_at_least``).
    n_done : int
        Episodes evaluated so far.
    cap : int
        The scenario's episode count.

    Returns
    -------
    int or None
        The stopping episode count ``N <= n_done``: the first ``n`` at which some SPRT
        rejected or some breach occurred, or at which every SPRT had decided (if there is at
        least one); ``cap`` when ``n_done >= cap`` without either; None to go on. ``N``
        depends on the indicator sequences only, not on how they were cut into chunks.
    """
    t_reject = math.inf
    t_all = -math.inf if tests else math.inf
    for (p0, p1, alpha, beta), failures in tests:
        s = SPRT(p0, p1, alpha, beta)
        s.update(np.asarray(failures[:n_done], dtype=bool))
        if s.decision == "reject":
            t_reject = min(t_reject, s.n)
        if s.decision == "continue":
            t_all = math.inf
        else:
            t_all = max(t_all, s.n)
    for b in breaches:
        hit = np.flatnonzero(np.asarray(b[:n_done], dtype=bool))
        if hit.size:
            t_reject = min(t_reject, int(hit[0]) + 1)
    stop = min(t_reject, t_all)
    if stop <= n_done:
        return int(stop)
    if n_done >= cap:
        return int(cap)
    return None


# --------------------------------------------------------------------------- Monte Carlo


@dataclass
class ScenarioRun:
    """The Monte Carlo episodes of one scenario.

    Attributes
    ----------
    entry : ScenarioEntry
    columns : dict of str to ndarray
        ``episode`` and every metric column, for the episodes used (``0 .. N-1``).
    robustness : dict of str to ndarray
        Per property name, the robustness of each episode used (units of the property).
    episodes_used : int
        ``N``: the episodes every check of this scenario is computed on.
    episodes_simulated : int
        Episodes simulated (``>= N``: a sequential run finishes its last round).
    wall_s : float
        Wall time of the simulation and evaluation (s).
    stop : str
        Why the scenario stopped.
    """

    entry: ScenarioEntry
    columns: dict[str, np.ndarray]
    robustness: dict[str, np.ndarray]
    episodes_used: int
    episodes_simulated: int
    wall_s: float
    stop: str

    @property
    def stopped_early(self) -> bool:
        """Fewer episodes used than the scenario's count."""
        return self.episodes_used < self.entry.episodes


class _Runner:
    """Runs and evaluates the Monte Carlo part of a spec."""

    def __init__(self, spec: GateSpec, work: Path, progress: bool | None) -> None:
        self.spec = spec
        self.work = work
        self.progress = progress
        self.props = {
            r.property: _get_property(r.property, spec.source, "", monte_carlo=True)
            for r in spec.requirements
            if r.property
        }
        self.workers = spec.workers or _default_workers()
        self._executor: _Executor | None = None

    # ---- plans -------------------------------------------------------------------

    def plan(self, entry: ScenarioEntry) -> CampaignPlan | FamilyPlan:
        s = self.spec
        if entry.kind == "family":
            return FamilyPlan(s.source, s.seed, entry.ref, s.noise, s.perturb)
        assert entry.scenario is not None
        return CampaignPlan(s.source, s.seed, entry.scenario, s.noise, s.perturb)

    def episode(self, entry: ScenarioEntry, e: int) -> tuple[Scenario, tuple[float, ...]]:
        """Episode ``e``'s scenario and family parameters (``()`` for a scenario)."""
        plan = self.plan(entry)
        if isinstance(plan, FamilyPlan):
            return family_episode_scenario(plan, e)
        return episode_scenario(plan, e), ()

    def executor(self) -> _Executor:
        if self._executor is None:
            self._executor = _Executor(self.spec.executor, self.workers)
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()

    # ---- evaluation --------------------------------------------------------------

    def _robustness(self, entry: ScenarioEntry, cols: Mapping[str, np.ndarray]) -> dict:
        eps = cols["episode"]
        if not self.props or eps.size == 0:
            return {name: np.zeros(eps.size) for name in self.props}
        batch = Batch.from_scenarios([self.episode(entry, int(e))[0] for e in eps])
        m = batch.n_obstacles
        metrics = {k: np.asarray(v) for k, v in cols.items()}
        metrics["per_obstacle_min_separation"] = (
            np.stack([cols[f"obs{i}_min_separation"] for i in range(m)], axis=1)
            if m
            else np.zeros((eps.size, 0))
        )
        result = SimResult(metrics=metrics, trajectory=None, batch=batch)
        from properties.properties import PropertyError

        out = {}
        for name, prop in self.props.items():
            try:
                out[name] = np.asarray(prop.robustness(result), dtype=float).reshape(eps.size)
            except PropertyError as exc:
                raise SpecError(self.spec.source, f"property {name}", str(exc)) from None
        return out

    def _indicators(
        self, cols: Mapping[str, np.ndarray], rob: Mapping[str, np.ndarray]
    ) -> tuple[list, list]:
        tests, breaches = [], []
        s = self.spec
        for r in s.requirements:
            if r.kind in _PROPERTY_KINDS:
                limit = r.bound if r.kind == "max_violation_rate" else 1.0 - r.bound
                params = sprt_parameters(limit, s.confidence, s.indifference)
                if params is not None:
                    tests.append((params, ~(rob[r.property] >= 0.0)))
            elif r.kind == "max_solver_failure_rate":
                params = sprt_parameters(r.bound, s.confidence, s.indifference)
                if params is not None:
                    tests.append((params, cols["solver_failures"] > 0))
            elif r.kind == "min_separation_at_least":
                breaches.append(cols["min_separation"] < r.bound)
        return tests, breaches

    # ---- running -----------------------------------------------------------------

    def _fixed_campaign(self, entry: ScenarioEntry) -> dict[str, np.ndarray]:
        from avo_verify.storage import CampaignStore

        s = self.spec
        assert entry.scenario is not None
        cspec = CampaignSpec(
            source=s.source,
            text=s.text,
            seed=s.seed,
            episodes=entry.episodes,
            methods=(s.controller,),
            scenario_ref=entry.ref,
            scenario=entry.scenario,
            confidence=s.confidence,
            noise=s.noise,
            perturb=s.perturb,
        )
        out = self.work / "campaigns" / f"{entry.index:02d}-{_safe(entry.label)}"
        try:
            run_campaign(
                cspec,
                out,
                executor=s.executor,
                workers=self.workers,
                chunk_size=s.chunk,
                progress=self.progress,
            )
        except CampaignError as exc:
            raise GateError(str(exc)) from None
        with CampaignStore.open(out) as store:
            data = store.load([s.controller])[s.controller]
        data.pop("seed", None)
        return data

    def _chunks(self, entry: ScenarioEntry, lo: int, hi: int) -> list[dict[str, np.ndarray]]:
        size = self.spec.chunk or DEFAULT_CHUNK
        plan = self.plan(entry)
        fn = run_family_chunk if isinstance(plan, FamilyPlan) else run_chunk
        method = self.spec.controller
        tasks = [(plan, tuple(range(a, min(a + size, hi))), (method,)) for a in range(lo, hi, size)]
        out = []
        for res in self.executor().map(fn, tasks):
            cols = dict(res.results[method])
            cols["episode"] = np.asarray(res.episodes, dtype=np.int64)
            out.append(cols)
        return out

    def run(self, entry: ScenarioEntry) -> ScenarioRun:
        t0 = time.perf_counter()
        if not self.spec.sequential:
            if entry.kind == "scenario":
                cols = self._fixed_campaign(entry)
            else:
                cols = _concat(self._chunks(entry, 0, entry.episodes))
            rob = self._robustness(entry, cols)
            n = entry.episodes
            return ScenarioRun(
                entry, cols, rob, n, n, time.perf_counter() - t0, "fixed episode count"
            )
        cap = entry.episodes
        per_round = (self.spec.chunk or DEFAULT_CHUNK) * self.executor().parallelism
        parts: list[dict[str, np.ndarray]] = []
        robs: list[dict[str, np.ndarray]] = []
        done = 0
        while True:
            hi = min(cap, done + per_round)
            for cols in self._chunks(entry, done, hi):
                parts.append(cols)
                robs.append(self._robustness(entry, cols))
            done = hi
            cols_all, rob_all = _concat(parts), _concat(robs)
            tests, breaches = self._indicators(cols_all, rob_all)
            n = sequential_stop(tests, breaches, done, cap)
            if n is not None:
                break
        cols_all = {k: v[:n] for k, v in cols_all.items()}
        rob_all = {k: v[:n] for k, v in rob_all.items()}
        if n < cap:
            stop = f"sequential: decided after {n} of at most {cap} episodes"
        else:
            stop = f"sequential: ran all {cap} episodes"
        return ScenarioRun(entry, cols_all, rob_all, n, done, time.perf_counter() - t0, stop)


def _concat(parts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not parts:
        return {}
    return {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


# --------------------------------------------------------------------------- checks


@dataclass
class Check:
    """The verdict of one requirement on one scenario (one JUnit testcase).

    Attributes
    ----------
    requirement : str
        The requirement's label (``"fuzz ..."`` for the fuzz requirement).
    kind : str
        A :data:`KINDS` value or ``"fuzz"``.
    scenario : str
        Scenario label (``"corpus"`` for the fuzz corpus, ``"fuzz:FAMILY"`` for fuzzing).
    passed : bool
    measured : float or None
        The compared value (a bound for rates, m, us, or a count for fuzz).
    bound : float
        The requirement's limit.
    relation : str
        ``"<="`` or ``">="``: passes when ``measured relation bound``.
    unit : str
    margin : float or None
        Signed distance to the limit in ``unit``: positive passes with that margin.
    statistic : str
        What ``measured`` is.
    detail : str
        Counts and the decision rule, one line.
    episodes : int or None
        Episodes the check used.
    failures : int or None
        Episodes that counted against the requirement.
    decided_by : str
        ``"clopper-pearson"``, ``"sprt"``, ``"undecided"``, ``"worst case"``, ``"fuzz"``, ...
    sprt : dict or None
        The SPRT's parameters, decision and the episode it decided at.
    counterexamples : list of dict
        Counterexample files written for this check (``file``, ``replay``, ...).
    failing_episodes : list of int
        The worst episodes that counted against it (at most 20).
    property : str or None
    time_s : float
        Wall time attributed to the check (s).
    undecided : bool
        No verdict (see :attr:`status`); ``passed`` is then False.
    """

    requirement: str
    kind: str
    scenario: str
    passed: bool
    measured: float | None
    bound: float
    relation: str
    unit: str
    margin: float | None
    statistic: str
    detail: str
    episodes: int | None = None
    failures: int | None = None
    decided_by: str = ""
    sprt: dict[str, Any] | None = None
    counterexamples: list[dict[str, Any]] = field(default_factory=list)
    failing_episodes: list[int] = field(default_factory=list)
    property: str | None = None
    time_s: float = 0.0
    undecided: bool = False

    @builtins.property  # the field `property` shadows the built-in in this class body
    def status(self) -> str:
        """``"PASS"``, ``"FAIL"`` or ``"UNDECIDED"`` (a sequential rate check whose scenario
        stopped because another requirement failed: no verdict, and the gate fails anyway)."""
        if self.passed:
            return "PASS"
        return "UNDECIDED" if self.undecided else "FAIL"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {**{f.name: getattr(self, f.name) for f in fields(self)}, "status": self.status}


def _lower_bound(successes: int, n: int, confidence: float) -> float:
    return 1.0 - float(clopper_pearson_upper(n - successes, n, confidence))


def _worst(values: np.ndarray, bad: np.ndarray, k: int = 20) -> list[int]:
    idx = np.flatnonzero(bad)
    return [int(i) for i in idx[np.argsort(values[idx], kind="stable")][:k]]


def _rate_check(
    r: Requirement, run: ScenarioRun, spec: GateSpec, fail: np.ndarray, order: np.ndarray
) -> Check:
    n = run.episodes_used
    k = int(np.count_nonzero(fail))
    conf = spec.confidence
    pct = f"{100 * conf:g} %"
    if r.kind == "min_success_rate":
        measured, relation = _lower_bound(n - k, n, conf), ">="
        passed_cp = measured >= r.bound
        margin = measured - r.bound
        statistic = f"one-sided {pct} Clopper-Pearson lower bound of the success rate"
        counts = f"{n - k}/{n} episodes satisfy {r.property}"
        limit = 1.0 - r.bound
    else:
        measured, relation = float(clopper_pearson_upper(k, n, conf)), "<="
        passed_cp = measured <= r.bound
        margin = r.bound - measured
        solver = r.kind == "max_solver_failure_rate"
        what = "solver failure" if solver else f"{r.property} violation"
        statistic = f"one-sided {pct} Clopper-Pearson upper bound of the {what} rate"
        counts = f"{k}/{n} episodes with a {what}"
        limit = r.bound
    passed, decided_by, sprt_info = passed_cp, "clopper-pearson", None
    undecided = False
    if spec.sequential:
        params = sprt_parameters(limit, conf, spec.indifference)
        if params is not None:
            p0, p1, alpha, beta = params
            s = SPRT(p0, p1, alpha, beta)
            s.update(fail)
            sprt_info = {
                "p0": p0,
                "p1": p1,
                "alpha": alpha,
                "beta": beta,
                "decision": s.decision,
                "decided_at": s.n if s.decision != "continue" else None,
                "llr": s.llr,
                "thresholds": [s.lower, s.upper],
            }
            if s.decision != "continue":
                passed = s.decision == "accept"
                decided_by = "sprt"
                statistic += " (descriptive; the SPRT decided)"
            elif n < run.entry.episodes:
                undecided = True
                passed = False
                decided_by = "undecided"
            else:
                decided_by = f"clopper-pearson (SPRT undecided after all {n} episodes)"
    if decided_by == "sprt":
        assert sprt_info is not None
        rule = (
            f"SPRT {sprt_info['decision']}ed H0 p <= {sprt_info['p0']:.3g} vs H1 p >= "
            f"{sprt_info['p1']:.3g} after {sprt_info['decided_at']} episodes"
        )
    elif undecided:
        rule = (
            f"the SPRT had not decided when the scenario stopped after {n} episodes because "
            "another requirement failed"
        )
    else:
        rule = f"{decided_by}, {n} episodes"
    return Check(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        passed=bool(passed),
        measured=measured,
        bound=r.bound,
        relation=relation,
        unit="",
        margin=margin,
        statistic=statistic,
        detail=f"{counts}; {rule}",
        episodes=n,
        failures=k,
        decided_by=decided_by,
        sprt=sprt_info,
        failing_episodes=_worst(order, fail),
        property=r.property,
        undecided=undecided,
    )


def _evaluate(spec: GateSpec, r: Requirement, run: ScenarioRun) -> Check:
    cols = run.columns
    n = run.episodes_used
    if r.kind in _PROPERTY_KINDS:
        rob = run.robustness[r.property]
        return _rate_check(r, run, spec, ~(rob >= 0.0), np.where(np.isnan(rob), -np.inf, rob))
    if r.kind == "max_solver_failure_rate":
        sf = cols["solver_failures"]
        return _rate_check(r, run, spec, sf > 0, -sf.astype(float))
    if r.kind == "min_separation_at_least":
        sep = cols["min_separation"]
        worst = float(np.min(sep)) if sep.size else math.inf
        bad = sep < r.bound
        k = int(np.count_nonzero(bad))
        at = int(np.argmin(sep)) if sep.size else -1
        return Check(
            requirement=r.name,
            kind=r.kind,
            scenario=run.entry.label,
            passed=worst >= r.bound,
            measured=worst,
            bound=r.bound,
            relation=">=",
            unit="m",
            margin=worst - r.bound,
            statistic="smallest continuous centre-to-centre separation over the episodes",
            detail=f"worst episode {at}; {k}/{n} episodes below {r.bound:g} m",
            episodes=n,
            failures=k,
            decided_by="worst case",
            failing_episodes=_worst(sep, bad),
            property="min_separation",
        )
    # max_step_us_p99
    p99 = cols.get("step_compute_us_p99_wall", np.zeros(0))
    finite = p99[np.isfinite(p99)]
    worst = float(finite.max()) if finite.size else 0.0
    med = float(np.median(finite)) if finite.size else 0.0
    return Check(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        passed=worst <= r.bound,
        measured=worst,
        bound=r.bound,
        relation="<=",
        unit="us",
        margin=r.bound - worst,
        statistic="largest per-episode 99th percentile of the per-step compute time (wall clock)",
        detail=f"median over episodes {med:.4g} us; {n} episodes",
        episodes=n,
        failures=int(np.count_nonzero(finite > r.bound)),
        decided_by="worst case",
    )


# --------------------------------------------------------------------------- fuzz, corpus


def _run_fuzz(spec: GateSpec, work: Path) -> tuple[Check, dict[str, Any], Path]:
    from properties.fuzz import FuzzUsageError
    from properties.fuzz import fuzz as run_fuzz

    f = spec.fuzz
    assert f is not None
    t0 = time.perf_counter()
    out = work / "fuzz"
    try:
        report = run_fuzz(
            method=spec.controller,
            family=f.family,
            prop=f.property,
            budget=f.budget,
            seed=f.seed,
            out=out,
            strategy=f.strategy,
            corpus=f.corpus,
            noise=spec.noise if f.noise else None,
        )
    except FuzzUsageError as exc:
        raise SpecError(spec.source, "fuzz", str(exc)) from None
    d = report.detail
    found = len(report.counterexamples)
    still = sum(1 for c in d["corpus"] if c["still_fails"])
    corpus_txt = f"; corpus: {len(d['corpus'])} replayed, {still} still fail" if d["corpus"] else ""
    worst = min((c["robustness"] for c in report.counterexamples), default=None)
    check = Check(
        requirement=f"fuzz {d['property']}: no counterexample",
        kind="fuzz",
        scenario=f"fuzz:{f.family}",
        passed=found == 0,
        measured=float(found),
        bound=0.0,
        relation="<=",
        unit="",
        margin=-float(found) if found else 0.0,
        statistic="counterexamples found (new and from the corpus)",
        detail=f"{report.simulations} simulations ({f.strategy}, seed {f.seed}, budget "
        f"{f.budget}){corpus_txt}" + ("" if worst is None else f"; worst robustness {worst:+.4g}"),
        episodes=report.simulations,
        failures=found,
        decided_by="fuzz",
        property=d["property"],
        time_s=time.perf_counter() - t0,
    )
    summary = {
        "simulations": report.simulations,
        "found": found,
        "family": f.family,
        "property": d["property"],
        "strategy": f.strategy,
        "seed": f.seed,
        "budget": f.budget,
        "corpus": None if f.corpus is None else str(f.corpus),
        "corpus_replayed": len(d["corpus"]),
        "corpus_still_failing": still,
        "counterexamples": report.counterexamples,
    }
    return check, summary, out


def _corpus_check(spec: GateSpec, r: Requirement) -> Check | None:
    f = spec.fuzz
    if f is None or f.corpus is None or not f.corpus.is_dir():
        return None
    files = sorted(f.corpus.glob("*.toml"))
    if not files:
        return None
    from properties.falsify import Evaluator
    from properties.fuzz import load_counterexample

    t0 = time.perf_counter()
    ev = Evaluator(spec.controller, "min_separation")
    seps = []
    for p in files:
        _, result = ev.single(load_counterexample(p).case)
        seps.append(float(result.metrics["min_separation"][0]))
    sep = np.asarray(seps)
    at = int(np.argmin(sep))
    bad = sep < r.bound
    return Check(
        requirement=r.name,
        kind=r.kind,
        scenario="corpus",
        passed=bool(sep[at] >= r.bound),
        measured=float(sep[at]),
        bound=r.bound,
        relation=">=",
        unit="m",
        margin=float(sep[at] - r.bound),
        statistic="smallest separation over the fuzz corpus, each file replayed with the "
        "controller",
        detail=f"worst {files[at].name}; {int(bad.sum())}/{len(files)} files below {r.bound:g} m",
        episodes=len(files),
        failures=int(bad.sum()),
        decided_by="worst case",
        failing_episodes=[],
        property="min_separation",
        counterexamples=[
            {"file": str(files[i]), "replay": _replay_cmd(files[i]), "source": "corpus"}
            for i in np.flatnonzero(bad)
        ],
        time_s=time.perf_counter() - t0,
    )


# --------------------------------------------------------------------------- counterexamples


def _replay_cmd(path: Path) -> str:
    return f"avo-verify replay {path} --out out/replay/{path.stem}"


def _write_counterexamples(
    spec: GateSpec,
    runner: _Runner,
    runs: Mapping[str, ScenarioRun],
    checks: Sequence[Check],
    directory: Path,
) -> list[dict[str, Any]]:
    """Write the Monte Carlo counterexamples of ``checks`` into ``directory``."""
    from properties.falsify import Evaluator
    from properties.fuzz import Counterexample, dumps_counterexample
    from properties.strategies import Case, corner_tags

    directory.mkdir(parents=True, exist_ok=True)
    written: dict[tuple[str, int, str], dict[str, Any]] = {}
    evaluators: dict[str, Any] = {}
    for c in checks:
        if c.property is None or c.scenario not in runs or not c.failing_episodes:
            continue
        if c.kind not in (*_PROPERTY_KINDS, "min_separation_at_least"):
            continue
        run = runs[c.scenario]
        entry = run.entry
        prop = c.property
        if prop not in run.robustness:
            sep = run.columns["min_separation"]
            safety = np.asarray(
                [runner.episode(entry, int(e))[0].safety.min_separation for e in c.failing_episodes]
            )
            mc = dict(zip(c.failing_episodes, sep[c.failing_episodes] - safety, strict=True))
        else:
            mc = {i: float(run.robustness[prop][i]) for i in c.failing_episodes}
        for i in c.failing_episodes[: spec.max_counterexamples]:
            e = int(run.columns["episode"][i])
            key = (entry.label, e, prop)
            if key not in written:
                sc, params = runner.episode(entry, e)
                fam = entry.ref if entry.kind == "family" else ""
                case = Case(sc, spec.noise, e, corner_tags(sc, spec.noise), fam, params, spec.seed)
                ev = evaluators.setdefault(prop, Evaluator(spec.controller, prop))
                rob, _ = ev.single(case)
                rob_mc = float(mc[i])
                note = (
                    f"avo-verify gate {spec.source}: scenario {entry.label!r} episode {e} of "
                    f"seed {spec.seed} (SeedSequence([{spec.seed}, {e}])); Monte Carlo "
                    f"robustness {rob_mc!r}"
                )
                extra: dict[str, Any] = {"strategy": MC_STRATEGY, "note": note}
                if entry.kind == "family":
                    extra["family"] = entry.ref
                    extra["params"] = list(params)
                cx = Counterexample(case, spec.controller, prop, rob, min(rob, rob_mc), extra)
                name = _safe(f"{spec.controller}-{entry.label}-{prop}-ep{e}") + ".toml"
                path = directory / name
                path.write_text(dumps_counterexample(cx), encoding="utf-8")
                written[key] = {
                    "file": str(path),
                    "replay": _replay_cmd(path),
                    "source": "monte-carlo",
                    "scenario": entry.label,
                    "episode": e,
                    "property": prop,
                    "monte_carlo_robustness": rob_mc,
                    "replay_robustness": rob,
                    "replay_fails": rob < 0.0,
                    "exact": rob == rob_mc,
                }
            c.counterexamples.append(written[key])
    return list(written.values())


def _copy_fuzz_counterexamples(
    summary: dict[str, Any], fuzz_out: Path, directory: Path, check: Check
) -> list[dict[str, Any]]:
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for c in summary["counterexamples"]:
        src = fuzz_out / c["file"]
        dst = directory / Path(c["file"]).name
        shutil.copyfile(src, dst)
        entry = {
            "file": str(dst),
            "replay": _replay_cmd(dst),
            "source": "fuzz",
            "robustness": c["robustness"],
            "worst_robustness": c["worst_robustness"],
        }
        out.append(entry)
        check.counterexamples.append(entry)
    fj = fuzz_out / "fuzz.json"
    if fj.is_file():
        shutil.copyfile(fj, directory / "fuzz.json")
    return out


# --------------------------------------------------------------------------- outcome


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, Path):
        return str(o)
    return o


def _number(v: float, significant: int) -> str:
    """``v`` to ``significant`` digits in positional notation (no exponent in [1e-4, 1e7))."""
    if v == 0.0:
        return "0"
    a = abs(v)
    if a >= 1e7 or a < 1e-4:
        return f"{v:.{significant - 1}e}"
    digits = max(0, significant - 1 - math.floor(math.log10(a)))
    text = f"{v:.{digits}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _g(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a" if v is None else f"{v}"
    s = _number(v, 4)
    return f"{s} {unit}" if unit else s


def _signed(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a" if v is None else f"{v:+}"
    s = _number(v, 3)
    s = s if v <= 0.0 else "+" + s
    return f"{s} {unit}" if unit else s


@dataclass
class GateOutcome:
    """What :func:`run_gate` found.

    Attributes
    ----------
    spec : GateSpec
    checks : list of Check
        In spec order: every requirement on every scenario (and the corpus), then fuzz.
    runs : list of ScenarioRun
    fuzz : dict or None
        Simulations, counterexamples and corpus figures of the ``[fuzz]`` search.
    counterexamples : list of dict
        Every counterexample file written (``file``, ``replay`` command, ``source``, ...).
    counterexample_dir : Path or None
    wall_s : float
        Wall time of the whole gate (s).
    started_at : str
        ISO 8601 UTC.
    """

    spec: GateSpec
    checks: list[Check]
    runs: list[ScenarioRun]
    fuzz: dict[str, Any] | None
    counterexamples: list[dict[str, Any]]
    counterexample_dir: Path | None
    wall_s: float
    started_at: str

    @property
    def passed(self) -> bool:
        """Every check passed."""
        return all(c.passed for c in self.checks)

    @property
    def exit_code(self) -> int:
        """0 when every check passed, 1 otherwise."""
        return EXIT_OK if self.passed else EXIT_FAILED

    @property
    def n_failed(self) -> int:
        """Checks that failed (undecided ones not counted)."""
        return sum(1 for c in self.checks if c.status == "FAIL")

    @property
    def n_undecided(self) -> int:
        """Sequential checks left without a verdict because another one failed."""
        return sum(1 for c in self.checks if c.undecided)

    # ---- terminal ----------------------------------------------------------------

    def _rows(self) -> list[tuple[str, ...]]:
        rows = []
        for c in self.checks:
            measured = _g(c.measured, c.unit)
            if c.kind in _RATE_KINDS and c.failures is not None and c.episodes:
                bad = c.failures if c.kind != "min_success_rate" else c.episodes - c.failures
                measured += f" ({bad}/{c.episodes})"
            if c.decided_by == "sprt" and c.sprt:
                measured += f" SPRT {c.sprt['decision']} @ {c.sprt['decided_at']}"
            rows.append(
                (
                    c.requirement,
                    c.scenario,
                    measured,
                    f"{c.relation} {_g(c.bound, c.unit)}",
                    _signed(c.margin, c.unit),
                    c.status,
                )
            )
        return rows

    def verdict_lines(self) -> list[str]:
        """The terminal verdict: one screen of plain, aligned text."""
        s = self.spec
        mode = "sequential (SPRT)" if s.sequential else "fixed episode count"
        lines = [
            f"avo-verify gate {s.source}",
            f"  controller {s.controller} | seed {s.seed} | confidence {100 * s.confidence:g} % "
            f"| {mode} | executor {s.executor}",
        ]
        for r in self.runs:
            used = f"{r.episodes_used} episodes"
            if s.sequential:
                used += f" of at most {r.entry.episodes}"
                if r.episodes_simulated != r.episodes_used:
                    used += f" ({r.episodes_simulated} simulated)"
            lines.append(f"  scenario {r.entry.label}: {used}, {r.wall_s:.1f} s; {r.stop}")
        if self.fuzz is not None:
            f = self.fuzz
            lines.append(
                f"  fuzz {f['family']}/{f['property']} ({f['strategy']}): {f['simulations']} "
                f"simulations, {f['found']} counterexamples"
            )
        header = ("REQUIREMENT", "SCENARIO", "MEASURED", "BOUND", "MARGIN", "RESULT")
        rows = [header, *self._rows()]
        widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
        lines.append("")
        for r in rows:
            lines.append(
                "  " + "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()
            )
        failed = [c for c in self.checks if c.status == "FAIL"]
        if failed:
            lines.append("")
            lines.append("  failed:")
            for c in failed:
                lines.append(f"    {c.requirement} [{c.scenario}]: {c.detail}")
        if self.counterexamples:
            lines.append("")
            lines.append(f"  counterexamples in {self.counterexample_dir} (replay each with):")
            shown = self.counterexamples[:8]
            for cx in shown:
                lines.append(f"    {cx['replay']}")
            if len(self.counterexamples) > len(shown):
                lines.append(f"    ... and {len(self.counterexamples) - len(shown)} more")
        elif failed and self.counterexample_dir is None:
            lines.append("  (pass --counterexamples DIR to write replayable counterexample files)")
        lines.append("")
        n = len(self.checks)
        if self.passed:
            lines.append(f"GATE PASSED: {n} of {n} checks passed ({self.wall_s:.1f} s)")
        else:
            undecided = f", {self.n_undecided} undecided" if self.n_undecided else ""
            lines.append(
                f"GATE FAILED: {self.n_failed} of {n} checks failed{undecided} "
                f"({self.wall_s:.1f} s)"
            )
        return lines

    # ---- JSON --------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document (strict JSON: non-finite numbers become null)."""
        return _jsonable(
            {
                "passed": self.passed,
                "exit_code": self.exit_code,
                "checks_total": len(self.checks),
                "checks_failed": self.n_failed,
                "checks_undecided": self.n_undecided,
                "gate": self.spec.describe(),
                "started_at": self.started_at,
                "wall_s": self.wall_s,
                "scenarios": [
                    {
                        "name": r.entry.label,
                        "kind": r.entry.kind,
                        "ref": r.entry.ref,
                        "episodes_requested": r.entry.episodes,
                        "episodes_used": r.episodes_used,
                        "episodes_simulated": r.episodes_simulated,
                        "stopped_early": r.stopped_early,
                        "stop": r.stop,
                        "wall_s": r.wall_s,
                    }
                    for r in self.runs
                ],
                "checks": [c.to_dict() for c in self.checks],
                "fuzz": self.fuzz,
                "counterexamples": self.counterexamples,
                "counterexample_dir": self.counterexample_dir,
            }
        )

    # ---- Markdown ----------------------------------------------------------------

    def markdown(self) -> str:
        """The GitHub step summary: a heading, the checks as a table, the counterexamples."""
        s = self.spec
        verdict = "PASSED" if self.passed else "FAILED"
        mode = "sequential (SPRT)" if s.sequential else "fixed episode count"
        out = [
            f"## avo-verify gate {verdict}: `{s.source}`",
            "",
            f"Controller `{s.controller}`, seed {s.seed}, confidence {100 * s.confidence:g} %, "
            f"{mode}; {sum(c.passed for c in self.checks)} of {len(self.checks)} checks passed "
            f"in {self.wall_s:.1f} s.",
            "",
            "| requirement | scenario | measured | bound | margin | result |",
            "|---|---|---|---|---|---|",
        ]
        for row in self._rows():
            cells = [v.replace("|", "\\|") for v in row]
            cells[-1] = f"**{cells[-1]}**" if cells[-1] == "FAIL" else cells[-1]
            out.append("| " + " | ".join(cells) + " |")
        if self.runs:
            out.append("")
            for r in self.runs:
                out.append(f"- `{r.entry.label}`: {r.episodes_used} episodes, {r.stop}")
        if self.counterexamples:
            out.append("")
            out.append(f"Counterexamples (artifact `{self.counterexample_dir}`):")
            out.append("")
            out.append("```")
            out.extend(cx["replay"] for cx in self.counterexamples[:20])
            out.append("```")
        return "\n".join(out) + "\n"

    # ---- JUnit -------------------------------------------------------------------

    def junit_suites(self) -> list[JUnitSuite]:
        """One testsuite per scenario (and for the corpus and fuzzing), one testcase per
        requirement."""
        s = self.spec
        props = {
            "spec": s.source,
            "controller": s.controller,
            "seed": str(s.seed),
            "confidence": f"{s.confidence:g}",
            "sequential": str(s.sequential).lower(),
        }
        walls = {r.entry.label: r.wall_s for r in self.runs}
        suites: dict[str, JUnitSuite] = {}
        stem = _safe(Path(s.source).stem)
        for c in self.checks:
            suite = suites.get(c.scenario)
            if suite is None:
                suite = JUnitSuite(
                    name=f"gate {s.source} [{c.scenario}]",
                    timestamp=self.started_at.removesuffix("+00:00"),
                    properties=props,
                    time_s=walls.get(c.scenario, c.time_s),
                )
                suites[c.scenario] = suite
            numbers = (
                f"measured {_g(c.measured, c.unit)}, required {c.relation} "
                f"{_g(c.bound, c.unit)}, margin {_signed(c.margin, c.unit)} ({c.status}): "
                f"{c.statistic}\n{c.detail}"
            )
            case = JUnitCase(
                name=c.requirement,
                classname=f"properties.gate.{stem}.{_safe(c.scenario)}",
                system_out=numbers,
            )
            if c.undecided:
                case.skipped = f"undecided: {c.detail}"
            elif not c.passed:
                case.failure = (
                    f"{c.requirement} [{c.scenario}]: measured {_g(c.measured, c.unit)}, "
                    f"required {c.relation} {_g(c.bound, c.unit)}"
                )
                text = [numbers]
                if c.counterexamples:
                    text.append("counterexamples (replay with):")
                    text.extend(f"  {cx['replay']}" for cx in c.counterexamples)
                elif c.failing_episodes:
                    text.append(
                        "failing episodes: "
                        + ", ".join(str(e) for e in c.failing_episodes)
                        + " (pass --counterexamples DIR to write replayable files)"
                    )
                case.failure_text = "\n".join(text)
            suite.cases.append(case)
        for suite in suites.values():
            n = max(len(suite.cases), 1)
            for case in suite.cases:
                case.time_s = suite.time_s / n
        return list(suites.values())


# --------------------------------------------------------------------------- run_gate


def run_gate(
    spec: str | Path | GateSpec,
    *,
    controller: str | None = None,
    junit: str | Path | None = None,
    json_path: str | Path | None = None,
    counterexamples: str | Path | None = None,
    work: str | Path | None = None,
    stream: TextIO | None = None,
    step_summary: str | Path | None = None,
    progress: bool | None = None,
) -> GateOutcome:
    """Run a gate: Monte Carlo episodes, fuzzing, checks, counterexamples and every output.

    Parameters
    ----------
    spec : path or GateSpec
        The spec file (or a loaded spec).
    controller : str, optional
        Overrides ``[gate].controller`` (only with a path).
    junit, json_path : path, optional
        Where to write the JUnit XML and the JSON report.
    counterexamples : path, optional
        Directory for the replayable counterexample files (created).
    work : path, optional
        Where the per-scenario campaign stores and the fuzz output go (kept); default a
        temporary directory, removed at the end.
    stream : text stream, optional
        Where the verdict is printed (default ``sys.stdout``).
    step_summary : path, optional
        Markdown is appended there; default ``$GITHUB_STEP_SUMMARY`` when it is set.
    progress : bool, optional
        Campaign progress bars (default: on a TTY outside CI).

    Returns
    -------
    GateOutcome
        ``exit_code`` is 0 when every requirement passed and 1 otherwise.

    Raises
    ------
    SpecError
        Bad spec (exit 2).
    GateError
        The gate cannot run as asked (exit 2).
    """
    t0 = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    if not isinstance(spec, GateSpec):
        spec = load_gate_spec(spec, controller)
    stream = stream or sys.stdout
    cx_dir = Path(counterexamples) if counterexamples is not None else None
    with ExitStack() as stack:
        if work is None:
            root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="avo-gate-")))
        else:
            root = Path(work)
            if root.exists() and (not root.is_dir() or any(root.iterdir())):
                raise GateError(f"--work {root}: exists and is not empty; choose another")
            root.mkdir(parents=True, exist_ok=True)
        runner = _Runner(spec, root, progress)
        stack.callback(runner.close)
        runs = {e.label: runner.run(e) for e in spec.scenarios}
        checks: list[Check] = []
        fuzz_result = None
        if spec.fuzz is not None:
            fuzz_result = _run_fuzz(spec, root)
        for r in spec.requirements:
            for run in runs.values():
                checks.append(_evaluate(spec, r, run))
            if r.kind == "min_separation_at_least":
                corpus = _corpus_check(spec, r)
                if corpus is not None:
                    checks.append(corpus)
        files: list[dict[str, Any]] = []
        fuzz_summary = None
        if fuzz_result is not None:
            fuzz_check, fuzz_summary, fuzz_out = fuzz_result
            checks.append(fuzz_check)
        if cx_dir is not None:
            files += _write_counterexamples(spec, runner, runs, checks, cx_dir)
            for c in checks:
                if c.kind == "min_separation_at_least" and c.scenario == "corpus":
                    files += c.counterexamples
            if fuzz_result is not None:
                files += _copy_fuzz_counterexamples(fuzz_summary, fuzz_out, cx_dir, fuzz_check)
        outcome = GateOutcome(
            spec=spec,
            checks=checks,
            runs=list(runs.values()),
            fuzz=fuzz_summary,
            counterexamples=files,
            counterexample_dir=cx_dir,
            wall_s=0.0,
            started_at=started,
        )
    outcome.wall_s = time.perf_counter() - t0
    for line in outcome.verdict_lines():
        print(line, file=stream)
    if junit is not None:
        write_junit(junit, outcome.junit_suites(), name=f"avo-verify gate {spec.source}")
    if json_path is not None:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(outcome.to_dict(), indent=2) + "\n", encoding="utf-8")
    summary = step_summary if step_summary is not None else os.environ.get("GITHUB_STEP_SUMMARY")
    if summary:
        with open(summary, "a", encoding="utf-8") as fh:
            fh.write(outcome.markdown() + "\n")
    return outcome
