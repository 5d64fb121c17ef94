"""Falsification benchmark (ARCH-COMP style): how fast does the search find known bugs?

``avo-verify bench falsification --json FILE`` runs :func:`run_falsification_bench`.

Protocol
--------
Each *mutant* (a weakened controller, :data:`properties.falsify.MUTANTS`, or ``straight``)
is paired with a family and a property (:data:`BENCH_CASES`) on which a violation exists but
is rare under uniform sampling. For every mutant, ``runs`` seeded runs (seeds ``0 ..
runs - 1``) of each strategy search for a counterexample with a budget of ``budget``
simulations and stop at the first one:

* ``random``: :func:`properties.falsify.uniform_search`, uniform blocks of the box;
* ``search``: :func:`properties.falsify.cem_search`, the cross-entropy method.

Both use the same harness (:class:`properties.falsify.Evaluator`), the same family box, the
same block size (``batch_size``: a random block and a CEM population are one batched
simulation each) and the same accounting: the simulations spent up to and including the block
that held the first counterexample; a run that found none counts at the budget. Run ``r`` of
both strategies uses seed ``r``, so the CEM's uniform first generation is the random
baseline's first block (a paired comparison). Reported per mutant: runs that found one, the
median simulations to the first one, and in how many runs the same search broke the
unweakened controller (``base_also_fails``). ``random_median_sims`` and
``search_median_sims`` are medians over all mutants and runs. The negative control runs both
strategies on ``receding-fast``, where no counterexample can exist
(:mod:`properties.families`), with the full budget.

What the rows mean. The families are the *clear* ones (:mod:`properties.families`:
``crossing-clear``, ``converging-clear``; rover 0.8 km/h, slow obstacles), in which the
unweakened ``avo`` and ``vo`` survive the same search: every mutant with a base controller is
also searched as its base (same seed, same budget), and ``base_also_fails`` counts the runs in
which that broke the base. Only rows with ``base_also_fails == 0`` measure finding an injected
bug; ``clean_ratio`` pools their runs (random median over search median; random runs censored
at the budget make it a lower bound, and the report says how many). At 1.6 km/h (the former
``crossing-wide``) the base VO and AVO were falsifiable themselves (overshoot of ``C_s`` by a
step, and crossings at the goal), so no row there was clean. ``straight`` has no base (its
``base_also_fails`` is null) and ``cbf-aggressive``'s base (``cbf``) fails in these families
too: both rows are reported but not clean. Measured (10 runs, budget 1500, 2 workers, load
about 8): ``clean_ratio`` 6.7 over 3 clean rows (``vo-short``, ``avo-delay``, ``avo-delay1``
on ``crossing-clear``; a lower bound: 18 of the 30 random runs found nothing), in 450 s; the
unweakened ``avo`` failed once in 10 runs on ``converging-clear``, so its two rows there are
not clean. The MPC mutant is not in the rows: an IPOPT solve per step and episode makes a
base-MPC search of 10 x 1500 simulations cost hours.
"""

from __future__ import annotations

import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

__all__ = ["BENCH_CASES", "NEGATIVE_CONTROLS", "ROW_KEYS", "BenchCase", "run_falsification_bench"]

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


BENCH_CASES: tuple[BenchCase, ...] = (
    BenchCase("straight", "crossing-clear", "min_separation", None, True),
    BenchCase("vo-short", "crossing-clear", "min_separation", "vo", True),
    BenchCase("avo-delay", "crossing-clear", "min_separation", "avo", True),
    BenchCase("avo-delay1", "crossing-clear", "min_separation", "avo", False),
    BenchCase("avo-delay", "converging-clear", "min_separation", "avo", False),
    BenchCase("avo-delay1", "converging-clear", "min_separation", "avo", False),
    BenchCase("cbf-aggressive", "crossing-clear", "min_separation", "cbf", False),
)
"""Mutant, family, property, base controller, part of ``--quick``."""

NEGATIVE_CONTROLS: tuple[BenchCase, ...] = (
    BenchCase("straight", "receding-fast", "min_separation", None, True),
    BenchCase("avo-delay", "receding-fast", "min_separation", None, False),
)
"""Runs on the negative control (no counterexample may be reported)."""


def _task(case: BenchCase, strategy: str, seed: int, budget: int, batch: int) -> dict[str, Any]:
    from properties.falsify import Evaluator, cem_search, uniform_search  # slow: hypothesis

    t0 = time.perf_counter()
    # "base": the same search, same seed and budget, on the unweakened controller
    method = case.base if strategy == "base" else case.mutant
    ev = Evaluator(method, case.property)
    search = uniform_search if strategy == "random" else cem_search
    res = search(case.family, ev, budget, seed, batch, stop_on_first=True)
    return {
        "mutant": case.mutant,
        "family": case.family,
        "strategy": strategy,
        "seed": seed,
        "found": res.found,
        "sims": res.sims_to_first if res.found else budget,
        "simulations": res.simulations,
        "best_robustness": res.best_robustness,
        "wall_s": time.perf_counter() - t0,
    }


def _clean_note(budget: int, censored: int, search_censored: int) -> str:
    """What ``clean_ratio`` is, and which way its censored runs bias it."""
    text = (
        "clean_ratio = median simulations to the first counterexample of uniform random over "
        "that of the search, pooled over the runs of the rows whose unweakened controller "
        f"survived the same search (base_also_fails == 0); a run that finds none counts at "
        f"the budget ({budget}). "
    )
    if censored:
        text += (
            f"{censored} random runs found none: the random median, and so the ratio, are "
            "lower bounds."
        )
    else:
        text += "No random run was censored (a censored one would make the ratio a lower bound)."
    if search_censored:
        text += (
            f" {search_censored} search runs found none either: counted at the budget, they "
            "understate the search's median, so the ratio is then no bound either way."
        )
    return text


def _median(xs: list[int]) -> float | None:
    return float(np.median(xs)) if xs else None


def run_falsification_bench(
    quick: bool = False,
    runs: int | None = None,
    budget: int = 1500,
    batch_size: int = 32,
    workers: int | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready report (keys in the module docstring).

    Parameters
    ----------
    quick : bool
        3 runs of the cheap mutants (and one negative control) instead of 10 of all.
    runs : int, optional
        Override the number of runs per mutant and strategy.
    budget : int
        Simulation budget per run.
    batch_size : int
        Block / population size.
    workers : int, optional
        Worker processes (default: 2, or 1 on a single CPU).

    Returns
    -------
    dict
        ``rows`` (one per mutant and family, and per negative control, with exactly the
        keys of :data:`ROW_KEYS`), ``clean_ratio`` (the headline), ``clean_rows``,
        ``clean_ratio_is_lower_bound``, the per-mutant table ``mutants``,
        ``negative_control``, ``targets`` and the settings.
    """
    from properties.falsify import resolve_method  # slow import: hypothesis
    from properties.families import get_family

    n_runs = runs if runs is not None else (3 if quick else 10)
    cases = [c for c in BENCH_CASES if c.cheap or not quick]
    negatives = [c for c in NEGATIVE_CONTROLS if c.cheap or not quick]
    tasks = [
        (c, s, r, budget, batch_size)
        for c in cases + negatives
        for s in ("search", "random", "base")
        for r in range(n_runs)
        if s != "base" or c.base is not None
    ]
    # the slowest first, so that two workers finish together
    cost = {"cbf-aggressive": 0, "vo-short": 1}
    tasks.sort(key=lambda t: (cost.get(t[0].mutant, 2), t[0].family.startswith("receding")))
    n_workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    if n_workers > 1:
        with ProcessPoolExecutor(n_workers, mp_context=get_context("fork")) as pool:
            results = list(pool.map(_task, *zip(*tasks, strict=True)))
    else:
        results = [_task(*t) for t in tasks]
    wall = time.perf_counter() - t0

    def rows_of(c: BenchCase, strategy: str) -> list[dict[str, Any]]:
        out = [
            r
            for r in results
            if r["mutant"] == c.mutant and r["family"] == c.family and r["strategy"] == strategy
        ]
        return sorted(out, key=lambda r: r["seed"])

    table = []
    rows: list[dict[str, Any]] = []
    all_random: list[int] = []
    all_search: list[int] = []
    clean_random: list[int] = []
    clean_search: list[int] = []
    for c in cases + negatives:
        negative = c in negatives
        entry: dict[str, Any] = {
            "mutant": c.mutant,
            "doc": resolve_method(c.mutant).doc or "LOS law, no avoidance",
            "family": c.family,
            "property": c.property,
        }
        for strategy in ("search", "random"):
            rs = rows_of(c, strategy)
            entry[strategy] = {
                "found": sum(r["found"] for r in rs),
                "runs": len(rs),
                "median_sims": _median([int(r["sims"]) for r in rs]),
                "sims": [int(r["sims"]) for r in rs],
                "wall_s": round(sum(r["wall_s"] for r in rs), 2),
            }
        base = rows_of(c, "base")
        entry["base"] = c.base
        entry["base_also_fails"] = sum(r["found"] for r in base) if c.base else None
        s, rnd = entry["search"]["median_sims"], entry["random"]["median_sims"]
        entry["ratio"] = round(rnd / s, 2) if s else None
        entry["random_censored"] = sum(not x for x in (r["found"] for r in rows_of(c, "random")))
        rows.append(
            {
                "mutant": c.mutant,
                "family": c.family,
                "runs": n_runs,
                "search_found": entry["search"]["found"],
                "search_median_sims": s,
                "random_found": entry["random"]["found"],
                "random_median_sims": rnd,
                "base_also_fails": entry["base_also_fails"],
                "negative_control": negative,
            }
        )
        if negative:
            continue
        table.append(entry)
        all_search.extend(entry["search"]["sims"])
        all_random.extend(entry["random"]["sims"])
        if entry["base_also_fails"] == 0:
            clean_search.extend(entry["search"]["sims"])
            clean_random.extend(entry["random"]["sims"])
    negative_table = []
    for c in negatives:
        rs = rows_of(c, "search") + rows_of(c, "random")
        negative_table.append(
            {
                "method": c.mutant,
                "family": c.family,
                "property": c.property,
                "search_found": sum(r["found"] for r in rows_of(c, "search")),
                "random_found": sum(r["found"] for r in rows_of(c, "random")),
                "runs": n_runs,
                "simulations": sum(r["simulations"] for r in rs),
                "lowest_robustness": min(r["best_robustness"] for r in rs),
            }
        )
    rmed, smed = _median(all_random), _median(all_search)
    speedup = rmed / smed if rmed and smed else None
    crmed, csmed = _median(clean_random), _median(clean_search)
    clean_ratio = round(crmed / csmed, 2) if crmed and csmed else None
    clean = [e for e in table if e["base_also_fails"] == 0]
    censored = sum(e["random_censored"] for e in clean)
    search_censored = sum(e["search"]["runs"] - e["search"]["found"] for e in clean)
    return {
        "quick": quick,
        "runs": n_runs,
        "budget": budget,
        "batch_size": batch_size,
        "rows": rows,
        "clean_ratio": clean_ratio,
        "clean_rows": len(clean),
        "clean_random_median_sims": crmed,
        "clean_search_median_sims": csmed,
        "clean_random_runs_censored": censored,
        "clean_search_runs_censored": search_censored,
        "clean_ratio_is_lower_bound": bool(censored),
        "clean_ratio_note": _clean_note(budget, censored, search_censored),
        "random_median_sims": rmed,
        "search_median_sims": smed,
        "speedup": None if speedup is None else round(speedup, 2),
        "mutants": table,
        "negative_control": negative_table,
        "targets": {
            "clean_ratio_at_least_12_over_4_rows": bool(
                clean_ratio is not None and clean_ratio >= 12.0 and len(clean) >= 4
            ),
            "search_finds_every_run_on_every_mutant": all(
                e["search"]["found"] == e["search"]["runs"] for e in table
            ),
            "negative_control_never_fails": all(
                n["search_found"] == 0 and n["random_found"] == 0 for n in negative_table
            ),
        },
        "families": {
            name: get_family(name).describe()
            for name in sorted({c.family for c in cases + negatives})
        },
        "search": "cross-entropy method: elite fraction 0.2, rank-weighted elites, smoothing 0.7, "
        "min std 0.02, restart on collapse",
        "wall_time_s": round(wall, 1),
        "workers": n_workers,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "total_simulations": int(sum(r["simulations"] for r in results)),
        "notes": [
            "sims: simulations up to and including the block with the first counterexample "
            "(whole blocks); runs without one count at the budget",
            "run r of every strategy uses seed r: the CEM's first generation is the random "
            "baseline's first block",
            "base_also_fails: runs of the same search (same seed, budget) on the unweakened "
            "controller that found a counterexample; null for straight (no base controller)",
        ],
    }


def print_mutant_table(report: dict[str, Any]) -> None:
    """The per-mutant rows of :func:`run_falsification_bench` as a terminal table."""
    from rich.console import Console  # slow import: rich
    from rich.table import Table

    t = Table(title=f"Per mutant ({report['runs']} seeded runs, budget {report['budget']})")
    for col in ("mutant", "family", "search found", "search median", "random found",
                "random median", "ratio", "base also fails"):  # fmt: skip
        t.add_column(col)
    for m in report["mutants"]:
        s, r = m["search"], m["random"]
        t.add_row(
            m["mutant"], m["family"], f"{s['found']}/{s['runs']}", f"{s['median_sims']:g}",
            f"{r['found']}/{r['runs']}", f"{r['median_sims']:g}", f"{m['ratio']:.3g}",
            "-" if m["base_also_fails"] is None else f"{m['base_also_fails']}/{s['runs']}",
        )  # fmt: skip
    Console().print(t)
    for n in report.get("negative_control") or []:
        Console().print(
            f"negative control {n['method']} on {n['family']}: found {n['search_found']}/"
            f"{n['runs']} (search), {n['random_found']}/{n['runs']} (random) in "
            f"{n['simulations']} simulations; lowest robustness {n['lowest_robustness']:.6g} m"
        )
