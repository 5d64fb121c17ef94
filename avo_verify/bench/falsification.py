"""Falsification benchmark (ARCH-COMP style): how fast does a search find injected bugs?

``avo-verify bench falsification [--peers] --json FILE`` runs :func:`run_falsification_bench`.

Protocol
--------
Each *row* pairs a mutant (a weakened controller, :data:`properties.falsify.MUTANTS`, or
``straight``) with a family and a property (:data:`BENCH_CASES`). For every row, ``runs``
seeded runs (seeds ``0 .. runs - 1``) of each searcher look for a counterexample with a
budget of ``budget`` simulations and stop at the first one:

* ``hypothesis``: ``fuzz``'s Hypothesis strategy
  (:func:`~properties.search.hypothesis_search.hypothesis_search`), one case per simulation,
  stopped at the first failure;
* ``random``: uniform blocks of ``batch_size`` points of the box;
* ``cem``: the cross-entropy method (:mod:`properties.falsify`), population ``batch_size``;
* ``cmaes``: CMA-ES through the ``cma`` library, its default population, local restarts;
* with ``peers``: PSY-TaLiRo's ``UniformRandom`` and ``DualAnnealing`` (:data:`PEERS`), in
  their own virtual environment (:data:`PEER_VENV_COMMAND`), seeds ``r + 1``.

The headline ``search`` of ``rows``, ``clean_ratio`` and ``peer_ratio`` is ``fuzz``'s default
(:data:`properties.search.DEFAULT_STRATEGY`); every searcher's figure is reported
(``clean_ratio_by_search``, the per-row table ``mutants``). All searchers use the same
harness (:class:`properties.falsify.Evaluator`), the same family box, the same robustness
objective and the same budget. A run's count is the number of simulations up to and
including its first counterexample in the order the points were drawn
(:attr:`properties.falsify.SearchResult.first_at`; for Hypothesis and the peers, which
simulate one case at a time, the count of distinct simulations up to the failing one): the
points of a block are drawn before any of them is simulated, so this is what a sequential run
of the same points would have spent, and it does not depend on the block size. A run that
found none counts at the budget: it is censored, and a median over censored runs is a lower
bound (the report says how many, per row and pooled).

Base check. Every row with a base controller is also searched as its base, by every toolkit
search, with the same seeds and budget; ``base_also_fails`` counts the runs in which the
headline search broke the base. Only rows with ``base_also_fails == 0`` measure finding an
injected bug; ``clean_ratio`` pools their runs: the median of all their random runs over the
median of all their headline-search runs; ``peer_ratio`` is the best peer's pooled median
over the headline's.

Shifted rows (families ``*-shifted``, :func:`properties.families.shifted`): the same
scenarios with the ``timing`` axis shifted so that no simple value (0, a bound) is an
encounter; they are pooled apart (``shifted_clean_ratio``, ``shifted_peer_ratio``), so that
the unshifted figure can be read against one that measures the search, not the
parametrisation.

Negative controls (``negative_control`` true): ``receding-fast``, where no counterexample can
exist (:mod:`properties.families`), and rows whose "mutant" is the base controller itself
(``avo``, ``vo``), searched with seeds :data:`CONTROL_SEED_OFFSET` + ``r`` that the base check
did not use: a find there would be the base's, so these rows must report none. No negative
control counts towards ``clean_ratio``; the peers do not run on them.

Measured: ``benchmarks/results/falsification-peers.json`` (every searcher and both
PSY-TaLiRo optimizers on a cut of the rows, ``benchmarks/falsify_peers.py``; the file has the
command, wall time and the targets missed) and ``benchmarks/results/falsification-10runs.json``
(every row, with CMA-ES as the headline, before Hypothesis was among the searchers).
"""

from __future__ import annotations

import copy
import json
import os
import platform
import subprocess
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "BENCH_CASES",
    "CONTROL_SEED_OFFSET",
    "NEGATIVE_CONTROLS",
    "ROW_KEYS",
    "BenchCase",
    "run_falsification_bench",
]

ROW_KEYS: tuple[str, ...] = (
    "mutant",
    "family",
    "runs",
    "search_found",
    "search_median_sims",
    "random_found",
    "random_median_sims",
    "base_also_fails",
    "negative_control",
)
"""The keys of every entry of the report's ``rows`` (a contract of the benchmark's JSON)."""

CONTROL_SEED_OFFSET = 1000
"""Run ``r`` of a mutant == base control row uses seed ``CONTROL_SEED_OFFSET + r``: seeds the
base check of the other rows did not use, so the control is a fresh test of the base."""


@dataclass(frozen=True)
class BenchCase:
    """One row of the benchmark.

    Attributes
    ----------
    mutant : str
        Method under test (:func:`properties.falsify.resolve_method`).
    family : str
        Family searched.
    property : str
        Property falsified.
    base : str or None
        The unweakened controller, for the "also fails the base" check.
    cheap : bool
        Part of ``--quick``.
    """

    mutant: str
    family: str
    property: str
    base: str | None
    cheap: bool


_SEP = "min_separation"
BENCH_CASES: tuple[BenchCase, ...] = (
    BenchCase("straight", "crossing-clear", _SEP, None, True),
    BenchCase("vo-short", "crossing-clear", _SEP, "vo", True),
    BenchCase("avo-delay", "crossing-clear", _SEP, "avo", True),
    BenchCase("avo-delay1", "crossing-clear", _SEP, "avo", False),
    BenchCase("vo-short", "crossing-rare", _SEP, "vo", False),
    BenchCase("avo-delay", "crossing-rare", _SEP, "avo", False),
    BenchCase("avo-delay1", "crossing-rare", _SEP, "avo", False),
    BenchCase("avo-delay", "converging-clear", _SEP, "avo", False),
    BenchCase("avo-delay1", "converging-clear", _SEP, "avo", False),
    BenchCase("cbf-aggressive", "crossing-clear", _SEP, "cbf", False),
    # perception bugs of the unmodified avo (properties.perception), in the three families
    # where the base avo survived the previous pass
    BenchCase("avo-blind", "crossing-clear", _SEP, "avo", False),
    BenchCase("avo-blind", "crossing-rare", _SEP, "avo", False),
    BenchCase("avo-blind", "crossing-sparse", _SEP, "avo", False),
    BenchCase("avo-kmh", "crossing-clear", _SEP, "avo", False),
    BenchCase("avo-kmh", "crossing-rare", _SEP, "avo", False),
    BenchCase("avo-kmh", "crossing-sparse", _SEP, "avo", False),
    # the same scenarios on shifted boxes: no simple value is an encounter (pooled apart)
    BenchCase("avo-delay", "crossing-rare-shifted", _SEP, "avo", False),
    BenchCase("avo-blind", "crossing-clear-shifted", _SEP, "avo", False),
    BenchCase("avo-kmh", "crossing-sparse-shifted", _SEP, "avo", False),
)
"""Mutant, family, property, base controller, part of ``--quick``."""

NEGATIVE_CONTROLS: tuple[BenchCase, ...] = (
    BenchCase("straight", "receding-fast", _SEP, None, True),
    BenchCase("avo-delay", "receding-fast", _SEP, None, False),
    BenchCase("avo", "crossing-rare", _SEP, "avo", True),
    BenchCase("vo", "crossing-clear", _SEP, "vo", False),
    BenchCase("avo", "crossing-sparse", _SEP, "avo", False),
)
"""Rows on which no find may be reported: the receding family (no counterexample exists) and
rows whose "mutant" is the base controller itself (a find would be the base's, not an
injected bug's), searched with seeds of their own (:data:`CONTROL_SEED_OFFSET`)."""


def _task(
    method: str, family: str, prop: str, strategy: str, seed: int, budget: int, batch: int
) -> dict[str, Any]:
    from properties.falsify import Evaluator, run_search  # slow import: hypothesis
    from properties.search.hypothesis_search import hypothesis_search  # slow: hypothesis

    t0 = time.perf_counter()
    evaluator = Evaluator(method, prop)
    if strategy == "hypothesis":
        res, _ = hypothesis_search(family, evaluator, budget, seed, stop_on_first=True)
    else:
        res = run_search(strategy, family, evaluator, budget, seed, batch, stop_on_first=True)
    return {
        "found": res.found,
        # the counterexample's own index in draw order (module docstring), or the budget
        "sims": res.first_at if res.found else budget,
        "simulations": res.simulations,
        "best_robustness": res.best_robustness,
        "wall_s": time.perf_counter() - t0,
    }


PEERS: dict[str, tuple[str, str]] = {
    "staliro-uniform": ("staliro", "UniformRandom"),
    "staliro-annealing": ("staliro", "DualAnnealing"),
}
"""Peer searchers of ``--peers``: name -> (peer tool, its optimizer). PSY-TaLiRo 3.2.0 through
its public ``staliro.staliro`` API (``benchmarks/peers/staliro_runner.py``)."""

PEER_SEED_OFFSET = 1
"""Run ``r`` of a peer uses seed ``r + PEER_SEED_OFFSET`` (PSY-TaLiRo requires seeds > 0)."""

PEER_VENV_COMMAND = "sh benchmarks/peers/make_venvs.sh"
"""The command that creates the peers' virtual environments (``docs/falsification.md``)."""


def peer_python(tool: str) -> Path:
    """The interpreter of a peer's virtual environment: ``$AVO_VERIFY_PEER_<TOOL>`` or
    ``~/.cache/avo-verify/peers/<tool>/bin/python`` (what :data:`PEER_VENV_COMMAND` creates)."""
    env = os.environ.get(f"AVO_VERIFY_PEER_{tool.upper()}")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "avo-verify" / "peers" / tool / "bin" / "python"


def _repo_root() -> Path:
    """The checkout this module runs from (avo_verify/bench/ is two levels below it): the
    peers' runner is a script of its ``benchmarks/`` folder, not of the installed package."""
    return Path(__file__).resolve().parents[2]


def _peer_task(
    method: str, family: str, prop: str, peer: str, seeds: tuple[int, ...], budget: int
) -> list[dict[str, Any]]:
    """Every seed of one peer on one row, in the peer's own interpreter (one process)."""
    tool, optimizer = PEERS[peer]
    root = _repo_root()
    task = {
        "method": method,
        "family": family,
        "property": prop,
        "optimizer": optimizer,
        "seeds": [s + PEER_SEED_OFFSET for s in seeds],
        "budget": budget,
    }
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(
        [str(peer_python(tool)), str(root / "benchmarks" / "peers" / f"{tool}_runner.py"),
         json.dumps(task)],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"peer {peer} failed on {method}/{family}: {done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _clean_note(budget: int, censored: int, search_censored: int, n: int) -> str:
    """What ``clean_ratio`` is, and which way its censored runs bias it."""
    text = (
        "clean_ratio = median simulations to the first counterexample of uniform random over "
        "that of the search, pooled over the runs of the rows whose unweakened controller "
        f"survived the same search (base_also_fails == 0); a run that finds none counts at "
        f"the budget ({budget}). "
    )
    if censored:
        text += (
            f"{censored} of the {n} random runs found none: censored at the budget, the random "
            "median, and so the ratio, are lower bounds."
        )
    else:
        text += "No random run was censored (a censored one would make the ratio a lower bound)."
    if search_censored:
        text += (
            f" {search_censored} of the {n} search runs found none either: counted at the "
            "budget, they overstate the search's median, so the ratio is then no bound either "
            "way."
        )
    return text


def _median(xs: list[int]) -> float | None:
    return float(np.median(xs)) if xs else None


def _ratio(random_sims: list[int], search_sims: list[int]) -> float | None:
    r, s = _median(random_sims), _median(search_sims)
    return round(r / s, 2) if r and s else None


def _run_tasks(tasks: list[tuple], n_workers: int) -> dict[tuple, dict[str, Any]]:
    """Every distinct task once (rows that share a base share its runs), by key."""
    unique = sorted(set(tasks), key=lambda t: (t[0] in ("cbf", "cbf-aggressive"), t))
    if n_workers > 1:
        with ProcessPoolExecutor(n_workers, mp_context=get_context("fork")) as pool:
            out = list(pool.map(_task, *zip(*unique, strict=True)))
    else:
        out = [_task(*t) for t in unique]
    return dict(zip(unique, out, strict=True))


def _searcher_entry(rs: list[dict[str, Any]]) -> dict[str, Any]:
    sims = [int(r["sims"]) for r in rs]
    found = sum(bool(r["found"]) for r in rs)
    return {
        "found": found,
        "runs": len(rs),
        "median_sims": _median(sims),
        "censored": len(rs) - found,
        "median_is_lower_bound": found < len(rs),
        "sims": sims,
        "lowest_robustness": min(float(r["best_robustness"]) for r in rs),
        "wall_s": round(sum(r["wall_s"] for r in rs), 2),
    }


def _peer_ratio(peer_sims: dict[str, list[int]], ours: list[int]) -> tuple[float | None, str]:
    """The best peer's pooled median over ours, and which peer that is."""
    meds = {p: _median(x) for p, x in peer_sims.items() if x}
    if not meds or not ours:
        return None, ""
    best = min(meds, key=lambda p: (meds[p], p))
    return _ratio(peer_sims[best], ours), best


def _is_clean(e: dict[str, Any], shifted: bool) -> bool:
    return not e["negative_control"] and e["base_also_fails"] == 0 and e["shifted"] == shifted


def summarise(
    table: list[dict[str, Any]],
    headline: str,
    searches: Sequence[str],
    peer_names: Sequence[str],
    budget: int,
    n_runs: int,
) -> dict[str, Any]:
    """The headline-dependent part of the report, from the per-row table ``mutants``.

    Sets every entry's ``base_also_fails`` (the headline's base check), ``peer_ratio`` and
    ``best_peer`` in place, and returns ``search``, ``rows``, ``clean_ratio``, ``peer_ratio``,
    the ``shifted_*`` figures, the pooled medians, censoring, ``targets`` and
    ``targets_missed``. :func:`rescore` calls it again with another headline on a stored
    report (the runs are the same; only the pooling changes).
    """
    strategies = (*searches, "random")
    rows: list[dict[str, Any]] = []
    pooled: dict[bool, dict[str, list[int]]] = {
        sh: {s: [] for s in (*strategies, *peer_names)} for sh in (False, True)
    }
    for e in table:
        negative = e["negative_control"]
        if e["base"] is None:
            base_fails = None
        elif negative:  # the mutant is the base: its own search runs are the base's
            base_fails = e[headline]["found"]
        else:
            base_fails = e["base_fails_by_search"][headline]
        e["base_also_fails"] = base_fails
        row_peers = [p for p in peer_names if p in e]
        ratio, best = _peer_ratio({p: e[p]["sims"] for p in row_peers}, e[headline]["sims"])
        e["peer_ratio"], e["best_peer"] = ratio, best or None
        rows.append(
            {
                "mutant": e["mutant"],
                "family": e["family"],
                "runs": n_runs,
                "search_found": e[headline]["found"],
                "search_median_sims": e[headline]["median_sims"],
                "random_found": e["random"]["found"],
                "random_median_sims": e["random"]["median_sims"],
                "base_also_fails": base_fails,
                "negative_control": negative,
            }
        )
        if not negative and base_fails == 0:
            for s in (*strategies, *row_peers):
                pooled[e["shifted"]][s].extend(e[s]["sims"])
    clean = [e for e in table if _is_clean(e, False)]
    clean_shifted = [e for e in table if _is_clean(e, True)]
    censored = sum(e["random"]["censored"] for e in clean)
    search_censored = sum(e[headline]["censored"] for e in clean)
    clean_ratio = _ratio(pooled[False]["random"], pooled[False][headline])
    peer_ratio, best_peer = _peer_ratio(
        {p: pooled[False][p] for p in peer_names}, pooled[False][headline]
    )
    shifted_ratio = _ratio(pooled[True]["random"], pooled[True][headline])
    shifted_peer_ratio, shifted_best_peer = _peer_ratio(
        {p: pooled[True][p] for p in peer_names}, pooled[True][headline]
    )
    negative_ok = all(
        e[s]["found"] == 0 for e in table if e["negative_control"] for s in strategies
    )
    targets: dict[str, Any] = {
        "clean_ratio_at_least_12_over_4_rows": bool(
            clean_ratio is not None and clean_ratio >= 12.0 and len(clean) >= 4
        ),
        "search_finds_every_run_on_every_clean_row": all(
            e[headline]["found"] == e[headline]["runs"] for e in clean
        ),
        "negative_controls_never_fail": negative_ok,
    }
    misses: list[str] = []
    if not clean:
        misses.append(f"no clean row: {headline} broke the unweakened controller on every row")
    if clean_ratio is None or clean_ratio < 12.0:
        misses.append(f"clean_ratio {clean_ratio} < 12")
    if peer_names:
        row_ratios = [(e["mutant"], e["family"], e["peer_ratio"]) for e in clean + clean_shifted]
        targets["peer_ratio_at_least_3"] = bool(peer_ratio is not None and peer_ratio >= 3.0)
        targets["peer_ratio_at_least_1_5_on_every_clean_row"] = bool(row_ratios) and all(
            r is not None and r >= 1.5 for *_, r in row_ratios
        )
        if not targets["peer_ratio_at_least_3"]:
            misses.append(f"peer_ratio {peer_ratio} < 3")
        misses += [
            f"{m} / {f}: peer_ratio {r} < 1.5" for m, f, r in row_ratios if not (r and r >= 1.5)
        ]
    return {
        "search": headline,
        "rows": rows,
        "clean_ratio": clean_ratio,
        "clean_rows": len(clean),
        "peer_ratio": peer_ratio,
        "best_peer": best_peer or None,
        "peer_ratio_note": (
            "peer_ratio = pooled median simulations to the first counterexample of the best "
            "peer (the one with the lowest pooled median) over the headline search's, over the "
            "clean unshifted rows; censored runs count at the budget"
        ),
        "shifted_clean_rows": len(clean_shifted),
        "shifted_clean_ratio": shifted_ratio,
        "shifted_peer_ratio": shifted_peer_ratio,
        "shifted_best_peer": shifted_best_peer or None,
        "shifted_clean_ratio_by_search": {
            s: _ratio(pooled[True]["random"], pooled[True][s]) for s in searches
        },
        "clean_random_median_sims": _median(pooled[False]["random"]),
        "clean_search_median_sims": _median(pooled[False][headline]),
        "clean_median_sims_by_searcher": {
            s: _median(pooled[False][s]) for s in (*strategies, *peer_names)
        },
        "shifted_median_sims_by_searcher": {
            s: _median(pooled[True][s]) for s in (*strategies, *peer_names)
        },
        "clean_random_runs_censored": censored,
        "clean_search_runs_censored": search_censored,
        "clean_ratio_is_lower_bound": bool(censored) and not search_censored,
        "clean_ratio_note": _clean_note(budget, censored, search_censored, n_runs * len(clean)),
        "clean_ratio_by_search": {
            s: _ratio(pooled[False]["random"], pooled[False][s]) for s in searches
        },
        "clean_search_runs_censored_by_search": {
            s: sum(e[s]["censored"] for e in clean) for s in (*searches, *peer_names)
        },
        "targets": targets,
        "targets_missed": misses,
    }


def headline_by_search(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Every toolkit search as if it were the headline (its own base check decides which
    rows are clean), from the stored runs: ``clean_rows``, ``clean_ratio``, ``peer_ratio``,
    the shifted ones and ``targets_missed``."""

    out = {}
    keys = ("clean_rows", "clean_ratio", "peer_ratio", "best_peer", "shifted_clean_rows",
            "shifted_clean_ratio", "shifted_peer_ratio", "clean_search_runs_censored",
            "targets_missed")  # fmt: skip
    for s in report["searches"]:
        table = copy.deepcopy(report["mutants"])
        summ = summarise(
            table, s, report["searches"], report["peers"], report["budget"], report["runs"]
        )
        out[s] = {k: summ[k] for k in keys}
    return out


def rescore(report: dict[str, Any], headline: str) -> dict[str, Any]:
    """A stored report with another headline search (no simulation: the runs are the
    report's own; the headline-dependent fields are recomputed by :func:`summarise`)."""
    if headline not in report["searches"]:
        raise ValueError(f"headline must be one of {report['searches']}, got {headline!r}")
    out = dict(report)
    out["mutants"] = [dict(e) for e in report["mutants"]]
    out.update(
        summarise(
            out["mutants"], headline, report["searches"], report["peers"], report["budget"],
            report["runs"],
        )
    )  # fmt: skip
    out["headline_by_search"] = headline_by_search(out)
    return out


def run_falsification_bench(
    quick: bool = False,
    runs: int | None = None,
    budget: int = 1500,
    batch_size: int = 32,
    workers: int | None = None,
    searches: tuple[str, ...] | None = None,
    cases: Sequence[BenchCase] | None = None,
    controls: Sequence[BenchCase] | None = None,
    peers: bool | Sequence[str] = False,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready report (module docstring).

    Parameters
    ----------
    quick : bool
        3 runs of the cheap rows (and one negative control) instead of 10 of all.
    runs : int, optional
        Override the number of runs per row and strategy.
    budget : int
        Simulation budget per run.
    batch_size : int
        Block size of ``random`` and population of ``cem`` (CMA-ES uses its own default
        population, :class:`properties.falsify.CMASettings`; Hypothesis simulates one case
        at a time).
    workers : int, optional
        Worker processes (default: 2, or 1 on a single CPU).
    searches : tuple of str, optional
        The toolkit's searches run beside ``random`` (default: every strategy of
        ``fuzz``, :data:`properties.fuzz.STRATEGIES`, :data:`properties.fuzz.DEFAULT_STRATEGY`
        first); the first is the headline ``search`` of ``rows``, ``clean_ratio`` and
        ``peer_ratio``, every one is reported in ``clean_ratio_by_search`` and per row.
    cases, controls : sequence of BenchCase, optional
        Rows and negative-control rows to run instead of :data:`BENCH_CASES` and
        :data:`NEGATIVE_CONTROLS` (then ``quick`` only sets the number of runs).
    peers : bool or sequence of str
        Also run the peer searchers (:data:`PEERS`; True for all) on every row that is not
        a negative control, each in its own virtual environment (:data:`PEER_VENV_COMMAND`).

    Returns
    -------
    dict
        ``rows`` (one per mutant and family, and per negative control, with exactly the
        keys of :data:`ROW_KEYS`), ``clean_ratio`` (the headline), ``clean_rows``,
        ``peer_ratio``, the same over the shifted rows (``shifted_*``),
        ``clean_ratio_is_lower_bound``, ``clean_ratio_by_search``, the same over the rows
        whose base survived every search (``clean_rows_every_search``,
        ``clean_ratio_every_search``), the per-row table ``mutants`` (an entry per searcher:
        ``found``, ``runs``, ``median_sims``, ``censored``), ``targets`` and the settings.
    """
    from properties.falsify import SEARCHES, resolve_method  # slow import: hypothesis
    from properties.families import get_family
    from properties.search import DEFAULT_STRATEGY, STRATEGIES  # with the searches above

    known = [s for s in (*STRATEGIES, *SEARCHES) if s != "random"]
    if searches is None:
        searches = (DEFAULT_STRATEGY, *(s for s in known if s != DEFAULT_STRATEGY))
        searches = tuple(dict.fromkeys(searches))
    if not searches or any(s not in known for s in searches):
        raise ValueError(f"searches must name some of {sorted(set(known))}")
    peer_names = tuple(PEERS) if peers is True else tuple(peers) if peers else ()
    if any(p not in PEERS for p in peer_names):
        raise ValueError(f"peers must name some of {list(PEERS)}")
    for p in peer_names:
        if not peer_python(PEERS[p][0]).exists():
            raise ValueError(
                f"peer {p}: no interpreter at {peer_python(PEERS[p][0])}; create the peers' "
                f"virtual environments with `{PEER_VENV_COMMAND}`"
            )
    headline = searches[0]
    n_runs = runs if runs is not None else (3 if quick else 10)
    cases = list(cases) if cases is not None else [c for c in BENCH_CASES if c.cheap or not quick]
    negatives = (
        list(controls)
        if controls is not None
        else [c for c in NEGATIVE_CONTROLS if c.cheap or not quick]
    )
    strategies = (*searches, "random")

    def seeds(c: BenchCase) -> range:
        offset = CONTROL_SEED_OFFSET if c.base == c.mutant else 0
        return range(offset, offset + n_runs)

    def key(method: str, c: BenchCase, strategy: str, seed: int) -> tuple:
        return (method, c.family, c.property, strategy, seed, budget, batch_size)

    tasks = [
        key(c.mutant, c, s, r) for c in cases + negatives for s in strategies for r in seeds(c)
    ]
    tasks += [
        key(c.base, c, s, r)
        for c in cases
        if c.base is not None
        for s in searches
        for r in seeds(c)
    ]
    peer_jobs = sorted({(c.mutant, c.family, c.property, p) for c in cases for p in peer_names})
    n_workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    done = _run_tasks(tasks, n_workers)
    t_toolkit = time.perf_counter() - t0
    peer_done: dict[tuple, list[dict[str, Any]]] = {}
    if peer_jobs:
        seed_tuple = tuple(range(n_runs))
        args = [(*j, seed_tuple, budget) for j in peer_jobs]
        if n_workers > 1:
            with ProcessPoolExecutor(n_workers, mp_context=get_context("fork")) as pool:
                outs = list(pool.map(_peer_task, *zip(*args, strict=True)))
        else:
            outs = [_peer_task(*a) for a in args]
        peer_done = dict(zip(peer_jobs, outs, strict=True))
    wall = time.perf_counter() - t0

    def runs_of(method: str, c: BenchCase, strategy: str) -> list[dict[str, Any]]:
        return [done[key(method, c, strategy, r)] for r in seeds(c)]

    table: list[dict[str, Any]] = []
    for c in cases + negatives:
        negative = c in negatives
        shifted = c.family.endswith("-shifted")
        entry: dict[str, Any] = {
            "mutant": c.mutant,
            "doc": resolve_method(c.mutant).doc or ("LOS law, no avoidance" if c.mutant ==
                                                    "straight" else "the unweakened controller"),
            "family": c.family,
            "property": c.property,
            "seeds": [seeds(c).start, seeds(c).stop - 1],
            "negative_control": negative,
            "shifted": shifted,
        }  # fmt: skip
        for s in strategies:
            entry[s] = _searcher_entry(runs_of(c.mutant, c, s))
        row_peers = [p for p in peer_names if not negative]
        for p in row_peers:
            entry[p] = _searcher_entry(peer_done[(c.mutant, c.family, c.property, p)])
            entry[p]["seeds"] = [PEER_SEED_OFFSET, n_runs - 1 + PEER_SEED_OFFSET]
        entry["searchers"] = [*strategies, *row_peers]
        entry["base"] = c.base
        entry["base_fails_by_search"] = (
            None
            if c.base is None or negative
            else {s: sum(r["found"] for r in runs_of(c.base, c, s)) for s in searches}
        )
        entry["ratio"] = {s: _ratio(entry["random"]["sims"], entry[s]["sims"]) for s in searches}
        table.append(entry)
    summary = summarise(table, headline, searches, peer_names, budget, n_runs)
    clean = [e for e in table if _is_clean(e, False)]
    # stricter: the base survived every search, not only the headline one
    strict = [e for e in clean if not any(e["base_fails_by_search"].values())]
    strict_random = [x for e in strict for x in e["random"]["sims"]]
    report = {
        "quick": quick,
        "runs": n_runs,
        "budget": budget,
        "batch_size": batch_size,
        "searches": list(searches),
        "peers": list(peer_names),
        **summary,
        "headline_by_search": None,  # below: every search as the headline
        "clean_rows_every_search": len(strict),
        "clean_ratio_every_search": {
            s: _ratio(strict_random, [x for e in strict for x in e[s]["sims"]]) for s in searches
        },
        "mutants": table,
        "families": {
            name: get_family(name).describe()
            for name in sorted({c.family for c in cases + negatives})
        },
        "search_settings": {
            "hypothesis": "fuzz's hypothesis strategy (properties.fuzz.hypothesis_search): "
            "family_cases with target(-robustness), no example database, hypothesis.seed(r), "
            "one case per simulation, stopped at the first failure (no shrinking)",
            "cem": "cross-entropy method: population batch_size, elite fraction 0.2, "
            "rank-weighted elites, smoothing 0.7, min std 0.02, restart on collapse",
            "cmaes": "CMA-ES (library cma), population 4 + floor(3 ln d), sigma0 0.25 of the "
            "unit box, started at the best of one uniform generation, local restarts",
            **{
                p: f"PSY-TaLiRo {PEERS[p][1]}(min_cost=0.0) through staliro.staliro, box in the "
                "family's units (TestOptions.static_inputs), one simulation per cost call, seed "
                f"r + {PEER_SEED_OFFSET}"
                for p in peer_names
            },
        },
        "wall_time_s": round(wall, 1),
        "wall_time_toolkit_s": round(t_toolkit, 1),
        "workers": n_workers,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "total_simulations": int(sum(r["simulations"] for r in done.values()))
        + int(sum(r["simulations"] for rs in peer_done.values() for r in rs)),
        "notes": [
            "sims: simulations up to and including the first counterexample in the order the "
            "points were drawn (SearchResult.first_at; Hypothesis and the peers: the count of "
            "distinct simulations up to the first failing one); runs without one count at the "
            "budget (censored)",
            "run r of every strategy uses seed r (mutant == base controls: "
            f"{CONTROL_SEED_OFFSET} + r): the batched searches' first generation is the random "
            f"baseline's first block; peers use seed r + {PEER_SEED_OFFSET}",
            "base_also_fails: runs of the headline search (same seed, budget) on the "
            "unweakened controller that found a counterexample; base_fails_by_search gives "
            "every search's count; null for straight (no base controller)",
            "shifted rows (family *-shifted, properties.families.shifted): the same scenarios "
            "with the timing axis shifted so that no simple value (0, a bound) is an "
            "encounter; pooled apart (shifted_*)",
            "peers run on every row but the negative controls",
        ],
    }
    report["headline_by_search"] = headline_by_search(report)
    return report


def print_mutant_table(report: dict[str, Any]) -> None:
    """The rows of :func:`run_falsification_bench` as a terminal table."""
    from rich.console import Console  # slow import: rich
    from rich.table import Table

    head = report.get("search", "cem")
    t = Table(
        title=f"Per row ({report['runs']} seeded runs, budget {report['budget']}, "
        f"search {head}; >= : censored at the budget)"
    )
    for col in ("mutant", "family", "search found", "search median", "random found",
                "random median", "ratio", "base also fails", "control"):  # fmt: skip
        t.add_column(col)

    def med(m: dict[str, Any]) -> str:
        x = m["median_sims"]
        return "-" if x is None else (">= " if m["median_is_lower_bound"] else "") + f"{x:g}"

    for m in report["mutants"]:
        s, r = m[head], m["random"]
        ratio = m["ratio"][head]
        t.add_row(
            m["mutant"], m["family"], f"{s['found']}/{s['runs']}", med(s),
            f"{r['found']}/{r['runs']}", med(r), "-" if ratio is None else f"{ratio:.3g}",
            "-" if m["base_also_fails"] is None else f"{m['base_also_fails']}/{s['runs']}",
            "yes" if m["negative_control"] else "",
        )  # fmt: skip
    Console().print(t)
