"""The Monte Carlo part of a gate: each scenario's episodes, simulated and evaluated.

Without ``sequential``, a file or built-in scenario runs as a campaign
(:func:`avo_verify.campaign.run_campaign`, one per scenario, stored under the work directory:
``campaign.sqlite``, ``episodes.csv``, ``summary.json``), so executors, chunking and seeds are
exactly those of ``avo-verify campaign``. Families and sequential runs go through the same chunk
function (:func:`avo_verify.campaign.run_chunk`, or
:func:`~properties.gate.plans.run_family_chunk` for a family) on the one executor
(:class:`avo_verify.campaign.Executor`: restarts a broken local pool, unique Dask keys). A
sequential scenario runs in rounds of ``chunk x workers`` episodes and stops where
:func:`~properties.gate.sequential.sequential_stop` says, so the episodes used depend on the
outcomes only, never on the chunking or the executor. Property robustness is computed from
the per-episode metrics with :mod:`properties.properties`.

With a ``[gate].baseline`` every chunk (and every campaign) runs both controllers on the same
episodes: the same scenario draws and the same sensor streams (``NoisySensor(noise, seed)``
with the episode indices), so episode ``i`` of the two is a pair (common random numbers).
A baseline with the controller's own name is not simulated twice: by the determinism of
every controller its episodes are the controller's.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from avo_verify.campaign import (
    CampaignError,
    CampaignSpec,
    CampaignStore,
    Executor,
    ExecutorError,
    SpecError,
    default_workers,
    run_campaign,
    run_chunk,
)
from avo_verify.scenario import Scenario
from avo_verify.simulator import Batch, SimResult
from properties.properties import PropertyError

from .paired import PairedRule
from .plans import FamilyPlan, entry_episode, entry_plan, run_family_chunk
from .sequential import sequential_rule, sequential_stop
from .spec import (
    DEFAULT_CHUNK,
    RATE_KINDS,
    GateError,
    GateSpec,
    Requirement,
    ScenarioEntry,
    gate_property,
)

__all__ = ["Runner", "ScenarioRun", "failure_indicators", "pair_codes", "safe_name"]


def failure_indicators(
    r: Requirement, cols: Mapping[str, np.ndarray], rob: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Per-episode indicators of the episodes that count against a rate requirement: a
    violated (or NaN-robustness) property, or a solver failure."""
    if r.kind == "max_solver_failure_rate":
        return np.asarray(cols["solver_failures"]) > 0
    assert r.property_name is not None  # the spec gives each property kind its property
    return ~(np.asarray(rob[r.property_name]) >= 0.0)


def pair_codes(candidate: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """Per-episode codes of paired failure indicators: 0 concordant, 1 candidate-only
    failure, 2 baseline-only failure."""
    c, b = np.asarray(candidate, dtype=bool), np.asarray(baseline, dtype=bool)
    return np.where(c & ~b, 1, np.where(b & ~c, 2, 0)).astype(np.int64)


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
    baseline_columns, baseline_robustness : dict or None
        The same for the baseline on the same episodes (None without a baseline).
    """

    entry: ScenarioEntry
    columns: dict[str, np.ndarray]
    robustness: dict[str, np.ndarray]
    episodes_used: int
    episodes_simulated: int
    wall_s: float
    stop: str
    baseline_columns: dict[str, np.ndarray] | None = None
    baseline_robustness: dict[str, np.ndarray] | None = None

    @property
    def stopped_early(self) -> bool:
        """Fewer episodes used than the scenario's count."""
        return self.episodes_used < self.entry.episodes


class Runner:
    """Runs and evaluates the Monte Carlo part of a spec."""

    def __init__(self, spec: GateSpec, work: Path, progress: bool | None) -> None:
        self.spec = spec
        self.work = work
        self.progress = progress
        self.props = {
            r.property_name: gate_property(r.property_name, spec.source, "", monte_carlo=True)
            for r in spec.requirements
            if r.property_name
        }
        self.workers = spec.workers or default_workers()
        self._executor: Executor | None = None
        base = spec.baseline
        self.methods: tuple[str, ...] = (spec.controller,)
        if base is not None and base != spec.controller:
            self.methods = (spec.controller, base)

    def episode(self, entry: ScenarioEntry, e: int) -> tuple[Scenario, tuple[float, ...]]:
        """Episode ``e``'s scenario and family parameters (``()`` for a scenario)."""
        return entry_episode(self.spec, entry, e)

    def executor(self) -> Executor:
        """The one executor of this gate (:class:`avo_verify.campaign.Executor`); a local
        pool of one worker runs in this process (a pool buys nothing but its start-up)."""
        if self._executor is None:
            kind = self.spec.executor
            if kind == "local" and self.workers == 1:
                kind = "serial"
            self._executor = Executor(kind, self.workers)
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
        out = {}
        for name, prop in self.props.items():
            try:
                out[name] = np.asarray(prop.robustness(result), dtype=float).reshape(eps.size)
            except PropertyError as exc:
                raise SpecError(self.spec.source, f"property {name}", str(exc)) from None
        return out

    def _indicators(
        self,
        cols: Mapping[str, np.ndarray],
        rob: Mapping[str, np.ndarray],
        cap: int,
        base_cols: Mapping[str, np.ndarray],
        base_rob: Mapping[str, np.ndarray],
    ) -> tuple[list, list]:
        tests: list[tuple[Any, np.ndarray]] = []  # (SequentialRule or PairedRule, data)
        breaches: list[np.ndarray] = []
        s = self.spec
        for r in s.requirements:
            if r.kind in RATE_KINDS:
                rule = sequential_rule(r.failure_limit, s.confidence, s.indifference, cap)
                if rule is not None:
                    tests.append((rule, failure_indicators(r, cols, rob)))
            elif r.kind == "min_separation_at_least":
                breaches.append(cols["min_separation"] < r.bound)
            elif r.kind == "no_worse_than_baseline":
                rule = PairedRule(r.bound, s.confidence, s.nuisance_share, cap)
                fc = failure_indicators(r, cols, rob)
                fb = failure_indicators(r, base_cols, base_rob)
                tests.append((rule, pair_codes(fc, fb)))
        return tests, breaches

    # ---- running -----------------------------------------------------------------

    def _fixed_campaign(self, entry: ScenarioEntry) -> list[dict[str, np.ndarray]]:
        s = self.spec
        assert entry.scenario is not None
        cspec = CampaignSpec(
            source=s.source,
            text=s.text,
            seed=s.seed,
            episodes=entry.episodes,
            methods=self.methods,
            scenario_ref=entry.ref,
            scenario=entry.scenario,
            confidence=s.confidence,
            noise=s.noise,
            perturb=s.perturb,
        )
        out = self.work / "campaigns" / f"{entry.index:02d}-{safe_name(entry.label)}"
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
            loaded = store.load(list(self.methods))
        out_cols = []
        for m in self.methods:
            data = loaded[m]
            data.pop("seed", None)
            out_cols.append(data)
        return out_cols

    def _chunks(self, entry: ScenarioEntry, lo: int, hi: int) -> list[list[dict[str, np.ndarray]]]:
        """Per chunk, the columns of each of :attr:`methods` (same episodes)."""
        size = self.spec.chunk or DEFAULT_CHUNK
        plan = entry_plan(self.spec, entry)
        fn = run_family_chunk if isinstance(plan, FamilyPlan) else run_chunk
        methods = self.methods
        tasks = [(plan, tuple(range(a, min(a + size, hi))), methods) for a in range(lo, hi, size)]
        try:
            results = self.executor().map(fn, tasks)
        except ExecutorError as exc:
            raise GateError(str(exc)) from None
        out = []
        for res in results:
            per = []
            for m in methods:
                cols = dict(res.results[m])
                cols["episode"] = np.asarray(res.episodes, dtype=np.int64)
                per.append(cols)
            out.append(per)
        return out

    def _finish(
        self,
        entry: ScenarioEntry,
        per_method: Sequence[dict[str, np.ndarray]],
        robs: Sequence[dict[str, np.ndarray]],
        n: int,
        simulated: int,
        t0: float,
        stop: str,
    ) -> ScenarioRun:
        cut = [{k: v[:n] for k, v in c.items()} for c in per_method]
        rcut = [{k: v[:n] for k, v in r.items()} for r in robs]
        base_cols = base_rob = None
        if self.spec.baseline is not None:
            j = len(self.methods) - 1  # the controller itself when the names are equal
            base_cols, base_rob = cut[j], rcut[j]
        return ScenarioRun(
            entry,
            cut[0],
            rcut[0],
            n,
            simulated,
            time.perf_counter() - t0,
            stop,
            base_cols,
            base_rob,
        )

    def run(self, entry: ScenarioEntry) -> ScenarioRun:
        t0 = time.perf_counter()
        k = len(self.methods)
        if not self.spec.sequential:
            if entry.kind == "scenario":
                per_method = self._fixed_campaign(entry)
            else:
                chunks = self._chunks(entry, 0, entry.episodes)
                per_method = [_concat([c[j] for c in chunks]) for j in range(k)]
            robs = [self._robustness(entry, c) for c in per_method]
            n = entry.episodes
            return self._finish(entry, per_method, robs, n, n, t0, "fixed episode count")
        cap = entry.episodes
        per_round = (self.spec.chunk or DEFAULT_CHUNK) * self.executor().parallelism
        parts: list[list[dict[str, np.ndarray]]] = [[] for _ in range(k)]
        rparts: list[list[dict[str, np.ndarray]]] = [[] for _ in range(k)]
        done = 0
        while True:
            hi = min(cap, done + per_round)
            for chunk in self._chunks(entry, done, hi):
                for j, cols in enumerate(chunk):
                    parts[j].append(cols)
                    rparts[j].append(self._robustness(entry, cols))
            done = hi
            per_method = [_concat(p) for p in parts]
            robs = [_concat(r) for r in rparts]
            tests, breaches = self._indicators(
                per_method[0], robs[0], cap, per_method[-1], robs[-1]
            )
            n = sequential_stop(tests, breaches, done, cap)
            if n is not None:
                break
        if n < cap:
            stop = f"sequential: decided after {n} of at most {cap} episodes"
        else:
            stop = f"sequential: ran all {cap} episodes"
        return self._finish(entry, per_method, robs, n, done, t0, stop)


def _concat(parts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not parts:
        return {}
    return {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}


def safe_name(text: str) -> str:
    """``text`` as a file name: runs of other characters than ``A-Za-z0-9_.-`` become ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"
