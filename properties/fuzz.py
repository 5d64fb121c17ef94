"""Fuzzing: search for counterexamples, shrink them, write them as files that replay.

:func:`fuzz` (``avo-verify fuzz``) searches a family's box (:mod:`properties.families`) for
cases that violate a property, with one of three strategies:

``hypothesis``
    Hypothesis drives the search (:func:`properties.strategies.family_cases`: the family's
    parameters, a subset of its obstacles, the noise seed) with ``target(-robustness)``
    guiding generation towards low robustness; the first failure is shrunk by Hypothesis
    (fewer obstacles, simpler parameters). Seeded with ``hypothesis.seed(S)`` and no example
    database, so the same seed gives the same counterexample. One example is one simulation.
``random``
    :func:`properties.falsify.uniform_search`: uniform blocks of the box, batched.
``cem``
    :func:`properties.falsify.cem_search`: the cross-entropy method, batched.
``cmaes``
    :func:`properties.falsify.cmaes_search`: CMA-ES with restarts, batched per generation.

:data:`DEFAULT_STRATEGY` is the default of ``fuzz`` and of the gate's ``[fuzz]``.

The budget (``--budget``) bounds the simulations of the search; shrinking and the final
single-episode verification spend at most ``shrink_budget`` more, and ``fuzz.json`` reports
every simulation spent.

Shrinking
---------
After the search, the failure (for random/CEM the most negative one seen; for Hypothesis its
shrunk example) goes through a deterministic post-hoc shrinker (:func:`shrink_case`):

1. drop obstacles, one at a time, while the case still fails (all candidates of one round are
   one batched simulation; the most negative failing one is kept);
2. replace noisy sensing by perfect sensing, or the noise seed by 0, if it still fails;
3. round every number of the situation (obstacle positions, headings, speeds, radii, the
   rover's heading, the goal) to the fewest significant digits (0, then 1 to 6) that still
   fail; the rover model, ``C_s`` and the simulation settings are the system, not the
   situation, and are left alone.

The shrunk case's robustness is then computed once more by the replay path
(:meth:`properties.falsify.Evaluator.single`: one episode, a fresh controller), and that
number is what the counterexample file records, with the most negative robustness seen for
the failure (``worst_robustness``: shrinking moves a failure towards the threshold and would
otherwise hide how bad it was).

Files
-----
``DIR/counterexamples/NAME.toml`` is a scenario file (``docs/scenario-schema.md``) followed by a
``[replay]`` table (method, property, robustness, worst_robustness, seed, noise and the
provenance: family, params, strategy, fuzz_seed). The scenario loader rejects unknown
top-level keys, so :func:`load_counterexample` strips ``[replay]`` before
:func:`avo_verify.scenario.parse_scenario`. ``DIR/fuzz.json`` has ``simulations``, ``found``
and ``counterexamples`` (``file`` relative to ``DIR``, ``robustness``,
``worst_robustness``), and more detail.

Causes: every failing case the search saw is grouped (:mod:`properties.causes`: single
linkage in the normalised box, cut at ``group_radius``); ``fuzz.json`` gains ``causes`` (per
group its size, most severe member, a representative file ``causes/group-K.toml`` that
replays, and the safe envelope per parameter by bisection) and ``cause_simulations``, and
``DIR/causes.png`` draws them. The representatives are not counterexamples of the run's list
(``counterexamples`` keeps one shrunk case per run, as before).

A corpus (``--corpus DIR``) is replayed first on every run, with the run's method and
property (it holds the *inputs* that once failed; a fixed bug stays fixed only if they pass
now); those that still fail are counterexamples of this run too. New counterexamples are
copied into it. :func:`replay` (``avo-verify replay``) reruns a file and writes
``metrics.json`` and ``trajectory.csv`` through :func:`avo_verify.runner.run_single`; its
robustness equals the recorded one bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from avo_verify.errors import InputError
from avo_verify.exchange import check_plugin, inside_folder
from avo_verify.runner import run_single
from avo_verify.scenario import (
    Scenario,
    ScenarioError,
    dumps_scenario,
    parse_scenario,
    scenario_to_dict,
)
from avo_verify.sensing import NoiseConfig
from avo_verify.tomlspec import Table, read_toml
from properties.causes import (
    CLUSTER_ALGORITHM,
    DEFAULT_RADIUS,
    group_failures,
    plot_groups,
    safe_envelope,
)
from properties.falsify import (
    Evaluator,
    resolve_method,
    run_search,
)
from properties.families import Family, FamilyError, get_family
from properties.properties import PropertyError, get_property
from properties.search import DEFAULT_STRATEGY, STRATEGIES
from properties.search.hypothesis_search import hypothesis_search
from properties.strategies import PERFECT, Case, corner_tags

__all__ = [
    "DEFAULT_STRATEGY",
    "STRATEGIES",
    "Counterexample",
    "FuzzReport",
    "FuzzUsageError",
    "ReplayResult",
    "dumps_counterexample",
    "fuzz",
    "hypothesis_search",
    "load_counterexample",
    "parse_noise",
    "replay",
    "shrink_case",
]


class FuzzUsageError(InputError):
    """Bad ``fuzz`` input (unknown family, property or strategy, bad budget, seed or noise):
    the CLI reports it and exits 2 (no traceback); ``str()`` is the message."""

    def __init__(self, message: str) -> None:
        super().__init__("", "", message)


# --------------------------------------------------------------------------------------
# Counterexample files
# --------------------------------------------------------------------------------------

_NOISE_FIELDS = tuple(NoiseConfig.__dataclass_fields__)
_REPLAY_REQUIRED = ("method", "property", "robustness")
_REPLAY_KEYS = {
    "method",
    "property",
    "robustness",
    "worst_robustness",
    "seed",
    "noise",
    "family",
    "params",
    "strategy",
    "fuzz_seed",
    "note",
    "campaign_seed",
    "inputs",
}


@dataclass(frozen=True)
class Counterexample:
    """A counterexample file's content.

    Attributes
    ----------
    case : Case
        Scenario, noise model and noise seed.
    method : str
        The method it failed (a name :func:`properties.falsify.resolve_method` rebuilds).
    property : str
        The property it violated (a :func:`properties.properties.get_property` spec).
    robustness : float
        Robustness of the case by the replay path (what ``replay`` reproduces exactly).
    worst_robustness : float
        The most negative robustness seen for this failure during the search.
    extra : dict
        Provenance (family, params, strategy, fuzz_seed, note).
    """

    case: Case
    method: str
    property: str
    robustness: float
    worst_robustness: float
    extra: dict[str, Any] = field(default_factory=dict)


def dumps_counterexample(cx: Counterexample) -> str:
    """The TOML text of a counterexample: the scenario file, then the ``[replay]`` table."""
    import tomli_w  # lazy: only writers need it

    replay_table: dict[str, Any] = {
        "method": cx.method,
        "property": cx.property,
        "robustness": float(cx.robustness),
        "worst_robustness": float(cx.worst_robustness),
        "seed": int(cx.case.noise_seed),
        **({"campaign_seed": int(cx.case.campaign_seed)} if cx.case.campaign_seed else {}),
        **{
            k: v
            for k, v in cx.extra.items()
            if k in _REPLAY_KEYS and k != "campaign_seed" and v is not None
        },
        "noise": cx.case.noise.to_dict(),
    }
    return dumps_scenario(cx.case.scenario) + "\n" + tomli_w.dumps({"replay": replay_table})


def load_counterexample(path: str | Path) -> Counterexample:
    """Read a counterexample file (a scenario file with a ``[replay]`` table).

    Raises
    ------
    ScenarioError
        Naming the file, the key and the reason, for a missing or malformed ``[replay]``
        table or a bad scenario.
    """
    path = Path(path)
    source = str(path)
    data, _ = read_toml(path, ScenarioError)
    if "replay" not in data:
        raise ScenarioError(source, "[replay]", "missing table (not a counterexample file)")
    doc = Table(data, source, error=ScenarioError)
    rp = doc.table("replay", allowed=sorted(_REPLAY_KEYS), required=_REPLAY_REQUIRED)
    data.pop("replay")
    for k in ("method", "property"):
        rp.string(k, nonempty=True, what="a non-empty string")
    rob = rp.number("robustness", allow_inf=True)
    worst = rp.number("worst_robustness", allow_inf=True, default=rob)
    seed = rp.integer("seed", 0, 2**63 - 1, default=0)
    noise = NoiseConfig.from_table(rp.table("noise")) if rp.has("noise") else PERFECT
    cseed = rp.integer("campaign_seed", 0, 2**63 - 1, default=0)
    scenario = parse_scenario(data, source)
    inputs = _inputs_file(rp, path, scenario) if "inputs" in rp else None
    extra = {k: rp[k] for k in ("family", "params", "strategy", "fuzz_seed", "note") if k in rp}
    if "params" in extra:  # the family's parameters: numbers, each checked like any number
        extra["params"] = list(rp.number_list("params"))
    case = Case(
        scenario,
        noise,
        int(seed),
        corner_tags(scenario, noise),
        str(extra.get("family", "")),
        tuple(float(v) for v in extra.get("params", ())),
        int(cseed),
        inputs,
    )
    return Counterexample(case, rp["method"], rp["property"], rob, worst, extra)


def _inputs_file(rp: Table, path: Path, scenario: Scenario) -> np.ndarray:
    """``replay.inputs``: a ``.npy`` file (relative to the counterexample) of the episode's
    sensor normals, shape ``(steps, obstacles, 5)`` (written by ``avo-verify estimate``)."""
    ref = rp["inputs"]
    key = "replay.inputs"
    if not isinstance(ref, str) or not ref.endswith(".npy"):
        raise ScenarioError(str(path), key, f"expected a .npy file name, got {ref!r}")
    file = inside_folder(path.parent, ref, str(path), key)
    try:
        arr = np.load(file, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ScenarioError(str(path), key, f"cannot read {file}: {exc}") from None
    want = (scenario.sim.n_steps, scenario.n_obstacles, 5)
    if arr.shape != want or arr.dtype != np.float64:
        raise ScenarioError(
            str(path), key, f"{file} must hold float64 of shape {want}, got {arr.dtype} {arr.shape}"
        )
    return arr


def _file_name(cx: Counterexample) -> str:
    text = dumps_scenario(cx.case.scenario) + repr((cx.case.noise, cx.case.noise_seed))
    digest = hashlib.sha1(text.encode("utf-8")).hexdigest()[:10]
    stem = f"{cx.method}-{cx.extra.get('family') or 'scenario'}-{cx.property}-{digest}"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", stem) + ".toml"


# --------------------------------------------------------------------------------------
# Shrinking
# --------------------------------------------------------------------------------------


def _rebuild(sc: Scenario, doc: dict[str, Any]) -> Scenario | None:
    try:
        return parse_scenario(doc, sc.source)
    except ScenarioError:
        return None


def _simpler_numbers(x: float) -> list[float]:
    """Simpler values than ``x``: 0, then ``x`` to 1..6 significant digits (new ones only)."""
    out: list[float] = []
    for v in [0.0, *(float(f"{x:.{k}g}") for k in range(1, 7))]:
        if v != x and v not in out:
            out.append(v)
    return out


def _number_paths(doc: dict[str, Any]) -> list[tuple[Any, ...]]:
    # speed before heading: a stationary obstacle's heading is free to become 0
    paths: list[tuple[Any, ...]] = []
    for i in range(len(doc.get("obstacles", []))):
        paths += [
            ("obstacles", i, "speed"),
            ("obstacles", i, "radius"),
            ("obstacles", i, "heading_deg"),
            ("obstacles", i, "position", 0),
            ("obstacles", i, "position", 1),
        ]
    return [*paths, ("rover", "heading_deg"), ("goal", "position", 0), ("goal", "position", 1)]


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    for p in path[:-1]:
        doc = doc[p]
    doc[path[-1]] = value


@dataclass
class _Shrinker:
    evaluator: Evaluator
    max_sims: int
    spent: int = 0
    worst: float = math.inf

    def test(self, cases: Sequence[Case]) -> np.ndarray:
        if not cases:
            return np.zeros(0)
        before = self.evaluator.simulations
        rob = self.evaluator.robustness(list(cases))
        self.spent += self.evaluator.simulations - before
        if rob.size:
            self.worst = min(self.worst, float(rob.min()))
        return rob

    @property
    def exhausted(self) -> bool:
        return self.spent >= self.max_sims


def shrink_case(case: Case, evaluator: Evaluator, max_sims: int = 300) -> tuple[Case, int, float]:
    """Deterministic post-hoc shrinking of a failing case (see the module docstring).

    Parameters
    ----------
    case : Case
        A case with negative robustness under ``evaluator``.
    evaluator : Evaluator
        Method and property.
    max_sims : int
        Simulation budget of the shrinker.

    Returns
    -------
    case : Case
        The shrunk case (still failing in batched evaluation).
    spent : int
        Simulations spent.
    worst : float
        The most negative robustness seen while shrinking.
    """
    sh = _Shrinker(evaluator, max_sims)
    original = case
    # 1. fewest obstacles
    while case.scenario.obstacles and not sh.exhausted:  # recorded tracks are kept
        obs = case.scenario.obstacles
        cands = [
            case.with_scenario(case.scenario.with_obstacles(obs[:i] + obs[i + 1 :]))
            for i in range(len(obs))
        ]
        rob = sh.test(cands)
        bad = np.flatnonzero(rob < 0.0)
        if not bad.size:
            break
        case = cands[int(bad[np.argmin(rob[bad])])]
    # 2. the simplest sensing
    if not case.noise.is_perfect and not sh.exhausted:
        cand = replace(case, noise=PERFECT, noise_seed=0)
        cand = cand.with_scenario(cand.scenario)
        if sh.test([cand])[0] < 0.0:
            case = cand
    if case.noise_seed != 0 and not sh.exhausted:
        cand = replace(case, noise_seed=0)
        if sh.test([cand])[0] < 0.0:
            case = cand
    # 3. the simplest numbers, one field at a time, all candidates of a field in one batch
    doc = scenario_to_dict(case.scenario)
    for path in _number_paths(doc):
        if sh.exhausted:
            break
        current = float(_get(doc, path))
        cands, docs = [], []
        for v in _simpler_numbers(current):
            trial = json.loads(json.dumps(doc))
            _set(trial, path, v)
            sc = _rebuild(case.scenario, trial)
            if sc is not None:
                cands.append(case.with_scenario(sc))
                docs.append(trial)
        if not cands:
            continue
        rob = sh.test(cands)
        bad = np.flatnonzero(rob < 0.0)
        if bad.size:  # candidates are ordered simplest first
            case, doc = cands[int(bad[0])], docs[int(bad[0])]
    if case.scenario.description.startswith("family ") and doc != scenario_to_dict(
        original.scenario
    ):
        # the family parameters no longer describe the shrunk scenario: say what it came from
        case = case.with_scenario(
            replace(case.scenario, description="shrunk from " + original.scenario.description)
        )
    return case, sh.spent, sh.worst


# --------------------------------------------------------------------------------------
# The Hypothesis strategy
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# fuzz
# --------------------------------------------------------------------------------------


@dataclass
class FuzzReport:
    """What :func:`fuzz` did (also written to ``DIR/fuzz.json``)."""

    out: Path
    simulations: int
    counterexamples: list[dict[str, Any]]
    detail: dict[str, Any]

    @property
    def found(self) -> bool:
        """Some counterexample (new or from the corpus) was found."""
        return bool(self.counterexamples)

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        d = self.detail
        lines = [
            f"fuzz {d['method']} on {d['family']} for {d['property']} ({d['strategy']}, seed "
            f"{d['seed']}): {self.simulations} simulations",
        ]
        if d["corpus"]:
            still = sum(1 for c in d["corpus"] if c["still_fails"])
            lines.append(f"  corpus: {len(d['corpus'])} replayed, {still} still fail")
        for c in self.counterexamples:
            lines.append(
                f"  COUNTEREXAMPLE {c['file']}: robustness {c['robustness']:+.6g} "
                f"(worst seen {c['worst_robustness']:+.6g})"
            )
        if not self.counterexamples:
            lines.append("  no counterexample found")
        causes = d.get("causes") or {}
        for k, g in enumerate(causes.get("groups", [])[: causes.get("detailed_groups", 0)]):
            lines.append(
                f"  group {k + 1}: {g['size']} failures, worst {g['worst_robustness']:+.6g}"
                + (f", representative {g['file']}" if g["file"] else "")
            )
        if causes.get("n_groups", 0) > causes.get("detailed_groups", 0):
            lines.append(f"  ({causes['n_groups']} groups in all, see fuzz.json)")
        lines.append(f"  wrote {self.out / 'fuzz.json'}")
        return lines


def parse_noise(spec: str | None) -> NoiseConfig:
    """A noise model from ``KEY=VALUE[,KEY=VALUE...]`` (fields of
    :class:`avo_verify.sensing.NoiseConfig`), or ``none`` / empty for perfect sensing.

    Raises
    ------
    FuzzUsageError
        Unknown key or bad value.
    """
    if spec is None or spec.strip().lower() in ("", "none", "perfect"):
        return PERFECT
    kw: dict[str, float] = {}
    for part in spec.split(","):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or key not in _NOISE_FIELDS:
            raise FuzzUsageError(
                f"--noise: bad item {part!r} (KEY=VALUE with KEY in {', '.join(_NOISE_FIELDS)})"
            )
        try:
            kw[key] = float(value)
        except ValueError:
            raise FuzzUsageError(f"--noise: {key}: {value!r} is not a number") from None
    try:
        return NoiseConfig.from_table(Table(kw, "--noise"))
    except InputError as exc:
        raise FuzzUsageError(str(exc)) from None


def _verified(history: list[Case], evaluator: Evaluator) -> tuple[Case, float] | None:
    """The most shrunk case of ``history`` that fails by the replay path, with its robustness."""
    for case in reversed(history):
        rob, _ = evaluator.single(case)
        if rob < 0.0:
            return case, rob
    return None


def _causes(
    fam: Family,
    evaluator: Evaluator,
    failures: list[tuple[Case, float]],
    radius: float,
    budget: int,
    max_groups: int,
    out: Path,
    method: str,
    prop: str,
    strategy: str,
    seed: int,
) -> dict[str, Any]:
    """The failures of the search grouped (:mod:`properties.causes`), for ``fuzz.json``:
    per group its size, most severe member, a representative written to ``causes/`` that
    replays, and its safe envelope; a figure ``causes.png``."""
    groups = group_failures(fam, failures, radius)
    start = evaluator.simulations
    cause_dir = out / "causes"
    for k, g in enumerate(groups[:max_groups]):
        if evaluator.simulations - start >= budget:
            break
        rob, _ = evaluator.single(g.representative)
        g.replay_robustness = rob
        if rob < 0.0:
            cause_dir.mkdir(exist_ok=True)
            cx = Counterexample(
                g.representative, method, prop, rob, g.worst_robustness,
                {"family": fam.name, "params": list(g.worst_params), "strategy": strategy,
                 "fuzz_seed": seed, "note": f"representative of failure group {k + 1}"},
            )  # fmt: skip
            (cause_dir / f"group-{k + 1}.toml").write_text(
                dumps_counterexample(cx), encoding="utf-8"
            )
            g.file = f"causes/group-{k + 1}.toml"
        left = budget - (evaluator.simulations - start)
        if left > 2 * fam.dim and rob < 0.0:
            n0 = evaluator.simulations
            g.envelope = safe_envelope(fam, evaluator, g.representative, max_sims=left)
            g.envelope_simulations = evaluator.simulations - n0
    figure = None
    if groups:
        figure = plot_groups(
            fam, groups[:max_groups], out / "causes.png",
            f"{method} on {fam.name}, {prop}: {len(groups)} groups of {sum(g.size for g in groups)}"
            " failures",
        ).name  # fmt: skip
    return {
        "algorithm": CLUSTER_ALGORITHM,
        "radius": radius,
        "failures": sum(g.size for g in groups),
        "n_groups": len(groups),
        "groups": [g.to_dict(fam.names) for g in groups],
        "detailed_groups": min(len(groups), max_groups),
        "envelope": "per parameter, from the representative towards each end of its range, "
        "the value where the property flips to holding, bisected to 1e-3 of the range "
        "(flip_below / flip_above: the holding end; None: fails to the end)",
        "figure": figure,
    }


def fuzz(
    method: str,
    family: str,
    prop: str,
    budget: int,
    seed: int,
    out: str | Path,
    strategy: str = DEFAULT_STRATEGY,
    corpus: str | Path | None = None,
    batch_size: int = 32,
    noise: NoiseConfig | str | None = None,
    stop_on_first: bool = False,
    shrink_budget: int = 300,
    group_radius: float = DEFAULT_RADIUS,
    envelope_budget: int = 300,
    max_groups: int = 5,
) -> FuzzReport:
    """Search for counterexamples, shrink them and write them (``avo-verify fuzz``).

    Parameters
    ----------
    method : str
        Registered controller, mutant (:data:`properties.falsify.MUTANTS`) or plugin spec.
    family : str
        Family name (:data:`properties.families.FAMILIES`).
    prop : str
        Property spec (:func:`properties.properties.get_property`).
    budget : int
        Simulations for the search (>= 1).
    seed : int
        Seed of the search (>= 0).
    out : path
        Output directory (``counterexamples/`` and ``fuzz.json``).
    strategy : {"hypothesis", "random", "cem", "cmaes"}
        Search (module docstring); :data:`DEFAULT_STRATEGY` by default.
    corpus : path, optional
        Corpus directory: replayed first, new counterexamples copied in.
    batch_size : int
        Block / population size of random and CEM.
    noise : NoiseConfig or str, optional
        Sensor model (:func:`parse_noise` syntax); perfect by default.
    stop_on_first : bool
        Stop at the first counterexample (random, CEM, CMA-ES: after its block; Hypothesis:
        without its own shrinking).
    shrink_budget : int
        Simulations for shrinking and verification.
    group_radius : float
        Distance cut of the grouping of the failures (unit-cube units,
        :func:`properties.causes.group_failures`).
    envelope_budget : int
        Simulations for the groups' representatives (one replay-path episode each) and their
        safe envelopes (bisection, :func:`properties.causes.safe_envelope`); 0: no envelopes.
    max_groups : int
        Most groups given a representative file and an envelope (largest first).

    Returns
    -------
    FuzzReport

    Raises
    ------
    FuzzUsageError
        Bad family, property, strategy, budget, seed or noise.
    avo_verify.registry.UnknownController
        Unknown method.
    ScenarioError
        A bad file in the corpus.
    """
    if strategy not in STRATEGIES:
        raise FuzzUsageError(f"unknown strategy {strategy!r} (choose from {', '.join(STRATEGIES)})")
    for name, v, lo in (
        ("budget", budget, 1),
        ("seed", seed, 0),
        ("batch", batch_size, 1),
        ("shrink budget", shrink_budget, 0),
        ("envelope budget", envelope_budget, 0),
        ("max groups", max_groups, 0),
    ):
        if isinstance(v, bool) or int(v) != v or v < lo:
            raise FuzzUsageError(f"{name} must be an integer >= {lo}, got {v!r}")
    if not (isinstance(group_radius, int | float) and math.isfinite(group_radius)) or not (
        group_radius > 0
    ):
        raise FuzzUsageError(f"group radius must be a number > 0, got {group_radius!r}")
    try:
        fam = get_family(family)
    except FamilyError as exc:
        raise FuzzUsageError(str(exc)) from None
    try:
        property_ = get_property(prop)
    except PropertyError as exc:
        raise FuzzUsageError(str(exc)) from None
    noise_cfg = noise if isinstance(noise, NoiseConfig) else parse_noise(noise)
    meth = resolve_method(method)
    evaluator = Evaluator(meth, property_)
    out = Path(out)
    cx_dir = out / "counterexamples"
    corpus_dir = Path(corpus) if corpus is not None else None
    corpus_files = sorted(corpus_dir.glob("*.toml")) if corpus_dir and corpus_dir.is_dir() else []
    corpus_cx = [load_counterexample(p) for p in corpus_files]  # bad files fail before work
    out.mkdir(parents=True, exist_ok=True)
    cx_dir.mkdir(exist_ok=True)
    written: list[dict[str, Any]] = []
    corpus_report: list[dict[str, Any]] = []

    def write(cx: Counterexample, to_corpus: bool) -> str:
        text = dumps_counterexample(cx)
        name = _file_name(cx)
        (cx_dir / name).write_text(text, encoding="utf-8")
        if to_corpus and corpus_dir is not None:
            corpus_dir.mkdir(parents=True, exist_ok=True)
            target_file = corpus_dir / name
            if not target_file.exists():
                target_file.write_text(text, encoding="utf-8")
        entry: dict[str, Any] = {
            "file": f"counterexamples/{name}",
            "robustness": cx.robustness,
            "worst_robustness": cx.worst_robustness,
        }
        written.append(entry)
        return entry["file"]

    # 1. the corpus, with this run's method and property
    for path, old in zip(corpus_files, corpus_cx, strict=True):
        rob, _ = evaluator.single(old.case)
        row: dict[str, Any] = {"file": str(path), "robustness": rob, "still_fails": rob < 0.0}
        if rob < 0.0:
            extra = {**old.extra, "note": f"corpus file {path.name} still fails"}
            row["counterexample"] = write(
                Counterexample(old.case, meth.name, property_.name, rob, rob, extra), False
            )
        corpus_report.append(row)
    corpus_sims = evaluator.simulations

    # 2. the search
    found: Case | None = None
    worst = math.inf
    if strategy == "hypothesis":
        res, found = hypothesis_search(
            fam, evaluator, int(budget), int(seed), noise_cfg, stop_on_first
        )
    else:
        res = run_search(
            strategy,
            fam,
            evaluator,
            int(budget),
            int(seed),
            int(batch_size),
            noise_cfg,
            stop_on_first,
        )
        if res.found:
            found = res.best
    worst = res.best_robustness if res.found else math.inf
    search_sims = evaluator.simulations - corpus_sims
    sims_to_first = res.sims_to_first

    # 3. shrink, verify by the replay path, write
    shrink_sims = 0
    note = None
    if found is not None:
        before = evaluator.simulations
        shrunk, _, shrink_worst = shrink_case(found, evaluator, max(shrink_budget - 2, 0))
        worst = min(worst, shrink_worst)
        verified = _verified([found, shrunk], evaluator)
        shrink_sims = evaluator.simulations - before
        if verified is None:
            note = "the failure did not reproduce in a single-episode run; nothing written"
        else:
            case, rob = verified
            extra = {
                "family": fam.name,
                "params": list(found.params),
                "strategy": strategy,
                "fuzz_seed": int(seed),
            }
            write(
                Counterexample(case, meth.name, property_.name, rob, min(worst, rob), extra),
                True,
            )

    # 4. group the failures into causes; a representative file and an envelope per group
    before = evaluator.simulations
    causes = _causes(
        fam, evaluator, res.failures, group_radius, envelope_budget, max_groups, out, meth.name,
        property_.name, strategy, int(seed),
    )  # fmt: skip
    cause_sims = evaluator.simulations - before

    detail = {
        "method": meth.name,
        "family": fam.name,
        "property": property_.name,
        "strategy": strategy,
        "seed": int(seed),
        "budget": int(budget),
        "batch_size": int(batch_size),
        "noise": noise_cfg.to_dict(),
        "corpus": corpus_report,
        "corpus_simulations": corpus_sims,
        "search_simulations": search_sims,
        "shrink_simulations": shrink_sims,
        "sims_to_first": sims_to_first,
        "worst_robustness_seen": None if not math.isfinite(worst) else worst,
        "note": note,
        "cause_simulations": cause_sims,
        "causes": causes,
    }
    doc = {
        "simulations": evaluator.simulations,
        "found": bool(written),
        "counterexamples": written,
        **detail,
    }
    (out / "fuzz.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return FuzzReport(out, evaluator.simulations, written, detail)


# --------------------------------------------------------------------------------------
# replay
# --------------------------------------------------------------------------------------


@dataclass
class ReplayResult:
    """What :func:`replay` reproduced."""

    counterexample: Counterexample
    method: str
    robustness: float
    out: Path

    @property
    def reproduced(self) -> bool:
        """The robustness equals the recorded one exactly."""
        return self.robustness == self.counterexample.robustness

    @property
    def holds(self) -> bool:
        """The property holds on the replay (the counterexample no longer fails)."""
        return self.robustness >= 0.0

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        cx = self.counterexample
        return [
            f"replay {cx.property} with {self.method}: robustness {self.robustness!r}",
            f"  recorded {cx.robustness!r}: "
            + ("reproduced exactly" if self.reproduced else "DIFFERENT"),
            f"  property {'holds' if self.holds else 'VIOLATED'}",
            f"  wrote {self.out}",
        ]


def replay(
    path: str | Path, out: str | Path, method: str | None = None, *, allow_plugins: bool = False
) -> ReplayResult:
    """Rerun a counterexample file; write ``metrics.json`` and ``trajectory.csv``.

    The episode runs through :func:`avo_verify.runner.run_single` with the file's method and
    its sensor (noise model, noise seed and the method's sensing delay) in the loop
    (:class:`properties.falsify.SensorInTheLoop`); ``metrics.json`` then names the real
    method and gains a ``replay`` table.

    Parameters
    ----------
    path : path
        Counterexample file.
    out : path
        Output directory.
    method : str, optional
        Replay with another method than the recorded one.
    allow_plugins : bool
        Import a ``module:attr`` method or property the file names (``--allow-plugins``);
        without it such a file is refused (:mod:`avo_verify.exchange`).

    Raises
    ------
    ScenarioError
        Bad file.
    avo_verify.registry.UnknownController
        Unknown method.
    FuzzUsageError
        Unknown property.
    """
    cx = load_counterexample(path)
    if method is None:  # the file's method: data from someone else, never imported unasked
        check_plugin(cx.method, str(path), "replay.method", allow_plugins)
    check_plugin(cx.property, str(path), "replay.property", allow_plugins)
    meth = resolve_method(method or cx.method)
    try:
        prop = get_property(cx.property)
    except PropertyError as exc:
        raise ScenarioError(str(path), "replay.property", str(exc)) from None
    controller = Evaluator(meth, prop).loop_controller(cx.case)
    run = run_single(cx.case.scenario, controller, Path(out))
    rob = float(prop.robustness(run.result)[0])
    metrics_path = Path(out) / "metrics.json"
    doc = json.loads(metrics_path.read_text(encoding="utf-8"))
    doc["method"] = meth.name
    doc["replay"] = {
        "file": str(path),
        "property": prop.name,
        "robustness": rob,
        "recorded_robustness": cx.robustness,
        "reproduced": rob == cx.robustness,
        "noise": cx.case.noise.to_dict(),
        "seed": cx.case.noise_seed,
        "campaign_seed": cx.case.campaign_seed,
        "delay_steps": meth.delay_steps,
    }
    metrics_path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return ReplayResult(cx, meth.name, rob, Path(out))
