"""``avo-verify compare``: a campaign on the same seeds for every method, then its report.

The target is a campaign spec (a TOML file with a ``[campaign]`` table; the options given on
the command line override its values) or a scenario (a file or a built-in name), for which a
spec is built from the options. The spec that ran is written to ``DIR/compare-spec.toml``,
the campaign's files to ``DIR`` and the report beside them.

Two steps: :func:`compute_compare` runs the campaign and returns a :class:`CompareOutcome`
(everything the report shows, in memory); :func:`render_compare` writes ``report.html``,
``report.md`` and ``summary.json`` from it. :func:`run_compare` is the two in a row.

Which methods run by default
----------------------------
For a scenario target without ``--methods``, the set depends on the sensing: under noisy
sensing (any noise, dropout or range limit) every family runs in the form a practitioner
deploys under that sensing (:data:`NOISY_METHODS`: the uncertainty-aware ``vo-ua``,
``cbf-cc``, ``mpc-cc``; ORCA, which has no uncertainty-aware form, as ``orca-full``, the rover
taking the whole avoidance, since the obstacles do not react), beside ``avo``, ``avo-ua``, the
paper's literal ``avo-paper`` and ``straight``; under perfect sensing the nominal forms
(:data:`PERFECT_METHODS`; the uncertainty-aware forms equal them there: zero covariance, zero
margin). Every other registered form runs by name (``--methods vo,cbf,mpc,orca``). The
report says which set ran and why, and describes each method from its own ``describe()``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomli_w

from avo_verify.campaign import parse_spec, read_episodes_csv, run_campaign
from avo_verify.campaign.summary import PAIRED_TESTS
from avo_verify.registry import load_controller
from avo_verify.scenario import BUILTIN_SCENARIOS, ScenarioError
from avo_verify.sensing import NoiseConfig
from avo_verify.study.table import study_row
from avo_verify.tomlspec import SpecDocument, Table

from .report import highlight_episodes, render_report

if TYPE_CHECKING:  # annotations only
    from avo_verify.campaign import CampaignOutcome

__all__ = [
    "DEFAULT_EPISODES",
    "DEFAULT_METHODS",
    "DEFAULT_NOISE",
    "DEFAULT_PERTURB",
    "NOISY_METHODS",
    "PERFECT_METHODS",
    "CompareOutcome",
    "build_compare_spec",
    "compare_chunk_size",
    "compute_compare",
    "default_methods",
    "render_compare",
    "run_compare",
]

NOISY_METHODS: tuple[str, ...] = (
    "avo",
    "avo-ua",
    "avo-paper",
    "vo-ua",
    "cbf-cc",
    "mpc-cc",
    "orca-full",
    "straight",
)
"""The default under noisy sensing: each family's form for that sensing (reference first)."""

PERFECT_METHODS: tuple[str, ...] = (
    "avo",
    "avo-paper",
    "vo",
    "cbf",
    "mpc",
    "orca-full",
    "straight",
)
"""The default under perfect sensing: the nominal forms (reference first)."""

DEFAULT_METHODS = NOISY_METHODS
"""The default of a scenario target (its sensing, :data:`DEFAULT_NOISE`, is noisy)."""

DEFAULT_EPISODES = 30
"""Episodes per method when the target is a scenario: enough paired episodes for the exact
tests to separate methods that differ on about a third of them, within the budget of a
first run (``benchmarks/results/compare-cost.json`` has each method's cost per episode).
``--episodes N`` runs more; ``--budget SECONDS`` fits the count to a time budget."""

MIN_BUDGET_EPISODES = 2
"""``--budget`` never runs fewer episodes per method than this (the pilot's count)."""

DEFAULT_NOISE: dict[str, float] = {
    "position_sigma": 0.5,
    "detection_range": 40.0,
    "detection_probability": 0.9,
    "accel_sigma": 0.001,
}
"""The sensing of a scenario target (that of ``examples/campaign.toml``): m, m, 1, m/s^2."""

DEFAULT_PERTURB: dict[str, float] = {
    "obstacle_position_sigma": 1.0,
    "obstacle_heading_sigma_deg": 5.0,
    "obstacle_speed_sigma": 0.002,
    "rover_heading_sigma_deg": 2.0,
}
"""The per-episode scenario variation of a scenario target (``examples/campaign.toml``'s):
m, deg, m/s, deg."""


def default_methods(noise: dict[str, Any]) -> tuple[tuple[str, ...], str]:
    """The default method set for a ``[noise]`` table and the sentence that says why."""
    cfg = NoiseConfig.from_table(Table(dict(noise), "<compare>", "noise"))
    if cfg.is_perfect:
        return PERFECT_METHODS, (
            "Perfect sensing: the nominal form of every method (an uncertainty-aware form "
            "would equal it: zero covariance gives a zero margin)."
        )
    return NOISY_METHODS, (
        "Noisy sensing: every family runs in the form a practitioner deploys under this "
        "sensing, the uncertainty-aware one where it exists, beside both AVO forms, the "
        "paper's literal AVO and the straight line; the nominal forms run by name "
        "(--methods)."
    )


def _is_spec(path: Path) -> bool:
    if not path.is_file():
        return False
    try:
        return "campaign" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False


def build_compare_spec(
    target: str,
    *,
    methods: Sequence[str] | None = None,
    episodes: int | None = None,
    noise_sigma: float | None = None,
    seed: int | None = None,
) -> tuple[dict[str, Any], Path]:
    """The campaign document ``compare`` runs, and the directory relative paths refer to.

    Raises
    ------
    ScenarioError
        A target that is neither a spec, a scenario file nor a built-in name.
    """
    path = Path(target)
    if _is_spec(path):
        doc: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
        base = path.parent
    elif path.is_file() or target in BUILTIN_SCENARIOS:
        scenario = str(path.resolve()) if path.is_file() else target
        doc = {
            "campaign": {"seed": 0, "episodes": DEFAULT_EPISODES, "scenario": scenario},
            "noise": dict(DEFAULT_NOISE),
            "perturb": dict(DEFAULT_PERTURB),
        }
        base = Path.cwd()
    else:
        raise ScenarioError(
            target,
            "",
            "neither a campaign spec, a scenario file nor a built-in scenario "
            f"({', '.join(BUILTIN_SCENARIOS)})",
        )
    camp = doc.setdefault("campaign", {})
    if noise_sigma is not None:
        doc.setdefault("noise", {})["position_sigma"] = float(noise_sigma)
    if methods is not None:
        camp["methods"] = list(methods)
    elif "methods" not in camp:
        camp["methods"] = list(default_methods(doc.get("noise", {}))[0])
    if episodes is not None:
        camp["episodes"] = int(episodes)
    if seed is not None:
        camp["seed"] = int(seed)
    return doc, base


def compare_chunk_size(episodes: int, workers: int) -> int:
    """Episodes per chunk of a comparison: about five chunks per worker, 1 to 16.

    A chunk runs every method on its episodes; MPC costs seconds per episode, so small chunks
    keep both workers busy to the end and move the progress bar every few seconds, and not so
    small that a new MPC controller's CasADi set-up per chunk dominates.
    """
    return int(min(16, max(1, math.ceil(episodes / (5 * max(workers, 1))))))


@dataclass
class CompareOutcome:
    """Everything a comparison's report shows, in memory (:func:`compute_compare`).

    Attributes
    ----------
    directory : Path
        The campaign directory (``episodes.csv``, ``campaign.sqlite``, ``summary.json``).
    methods : list of str
        In the order given; the first is the reference of the paired tests.
    methods_sentence : str
        Which method set ran and why (the default for the sensing, or the user's).
    forms : list of dict
        Per method ``{"method", "sensing", "description"}``, from its ``describe()``.
    summary : dict
        The ``summary.json`` document.
    table : list of dict
        One row per method in order: ``method`` and study.csv's metric columns
        (:func:`avo_verify.study.table.study_row`; no grid columns).
    paired : list of dict
        One row per (method, test) against the reference: ``method``, ``reference``, ``test``
        (:data:`avo_verify.campaign.summary.PAIRED_TESTS`), ``episodes``, ``pvalue``,
        ``pvalue_holm``, ``significant`` (Holm-adjusted p below ``1 - confidence``) and the
        test's own numbers (``b01``/``b10`` or ``median_difference``).
    episodes : dict
        ``method -> column -> array``: episodes.csv's rows.
    highlights : dict
        ``method -> {"representative": episode, "worst": episode}``
        (:func:`reports.report.highlight_episodes`).
    campaign : CampaignOutcome
        The campaign that ran (its ``summary_lines()`` for the terminal).
    budget : dict or None
        With ``--budget``: the budget (s), the pilot's cost and the episode count it gave.
    extra : dict
        Further files (``"estimates"``) and the spec text.
    """

    directory: Path
    methods: list[str]
    methods_sentence: str
    forms: list[dict[str, Any]]
    summary: dict[str, Any]
    table: list[dict[str, Any]]
    paired: list[dict[str, Any]]
    episodes: dict[str, dict[str, np.ndarray]]
    highlights: dict[str, dict[str, int]]
    campaign: CampaignOutcome
    budget: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def paired_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """The paired tests of ``summary.json`` as flat rows (see :class:`CompareOutcome`)."""
    alpha = 1.0 - float(summary["confidence"])
    rows = []
    for p in summary.get("pairs", []):
        for test in PAIRED_TESTS:
            t = p.get(test)
            row: dict[str, Any] = {
                "method": p["method"],
                "reference": p["reference"],
                "test": test,
                "episodes": p["episodes"],
                "pvalue": None if t is None else t.get("pvalue"),
                "pvalue_holm": None if t is None else t.get("pvalue_holm"),
            }
            row["significant"] = row["pvalue_holm"] is not None and row["pvalue_holm"] < alpha
            for k in ("b01", "b10", "median_difference"):
                if t is not None and k in t:
                    row[k] = t[k]
            rows.append(row)
    return rows


def _forms(methods: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for m in methods:
        describe = getattr(load_controller(m), "describe", None)
        d = describe() if callable(describe) else {}
        out.append(
            {
                "method": m,
                "sensing": str(d.get("sensing", "not stated")),
                "description": str(d.get("description", "no description given")),
            }
        )
    return out


def _pilot_budget(
    spec: Any, budget: float, workers: int, executor: str, scratch: Path
) -> tuple[int, dict[str, Any]]:
    """Episodes per method that fit ``budget`` seconds: a pilot campaign of
    :data:`MIN_BUDGET_EPISODES` episodes measures the wall time per episode of all methods
    together, and the rest of the budget is divided by it (less a 15 % reserve for the report
    and the imbalance of the last chunks)."""
    t0 = time.perf_counter()
    pilot = replace(spec, episodes=MIN_BUDGET_EPISODES)
    run_campaign(pilot, scratch, executor=executor, workers=workers, chunk_size=1, progress=False)
    spent = time.perf_counter() - t0
    per_episode = spent / MIN_BUDGET_EPISODES
    left = 0.85 * budget - spent
    n = max(MIN_BUDGET_EPISODES, int(left / per_episode)) if per_episode > 0 else spec.episodes
    return n, {
        "budget_s": budget,
        "pilot_episodes": MIN_BUDGET_EPISODES,
        "pilot_wall_s": spent,
        "pilot_wall_s_per_episode": per_episode,
        "episodes": n,
        "rule": "episodes = max(2, (0.85 budget - pilot wall) / pilot wall per episode); "
        "the pilot's episodes are the campaign's first and run again in it",
    }


def compute_compare(
    target: str,
    out: str | Path,
    *,
    methods: Sequence[str] | None = None,
    episodes: int | None = None,
    noise_sigma: float | None = None,
    seed: int | None = None,
    executor: str = "local",
    workers: int | None = None,
    estimate_budget: int | None = None,
    progress: bool | None = None,
    budget: float | None = None,
) -> CompareOutcome:
    """Run the comparison campaign into ``out`` and collect what its report shows.

    Parameters are those of :func:`run_compare` (less ``counterexamples``).
    """
    doc, base = build_compare_spec(
        target, methods=methods, episodes=episodes, noise_sigma=noise_sigma, seed=seed
    )
    if methods is not None:
        sentence = "The methods given (--methods), in that order."
    elif (
        Path(target).is_file()
        and _is_spec(Path(target))
        and "methods"
        in (tomllib.loads(Path(target).read_text(encoding="utf-8")).get("campaign", {}))
    ):
        sentence = "The methods of the campaign spec, in its order."
    else:
        sentence = default_methods(doc.get("noise", {}))[1]
    out = Path(out)
    n_workers = workers or os.cpu_count() or 1
    budget_info = None
    if budget is not None:
        spec0 = parse_spec(SpecDocument(doc, f"{target} (compare)", base, tomli_w.dumps(doc)))
        pilot_dir = out.with_name(out.name + ".pilot")
        n, budget_info = _pilot_budget(spec0, float(budget), n_workers, executor, pilot_dir)
        shutil.rmtree(pilot_dir, ignore_errors=True)
        if episodes is None:
            doc["campaign"]["episodes"] = n
        else:
            budget_info["episodes"] = int(episodes)
            budget_info["rule"] += "; --episodes given: it wins"
    text = tomli_w.dumps(doc)
    spec = parse_spec(SpecDocument(doc, f"{target} (compare)", base, text))
    chunk = compare_chunk_size(spec.episodes, n_workers)
    campaign = run_campaign(
        spec, out, executor=executor, workers=workers, chunk_size=chunk, progress=progress
    )
    (out / "compare-spec.toml").write_text(text, encoding="utf-8")
    extra: dict[str, Any] = {"spec_text": text}
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    if estimate_budget is not None:
        from avo_verify.estimate.compare import (  # lazy: only with --estimate
            estimate_rare_rates,
            write_estimates,
        )

        violations = {m: int(summary["methods"][m]["violations"]) for m in spec.methods}
        est = estimate_rare_rates(
            spec.scenario,
            spec.noise,
            spec.perturb,
            violations,
            seed=spec.seed,
            budget=estimate_budget,
            confidence=spec.confidence,
            source=spec.source,
        )
        extra["estimates"] = write_estimates(est, out)
    data = read_episodes_csv(out / "episodes.csv")
    methods_ran = list(spec.methods)
    compare_doc = {"methods_sentence": sentence, "budget": budget_info}
    (out / "compare.json").write_text(json.dumps(compare_doc, indent=2), encoding="utf-8")
    return CompareOutcome(
        directory=out,
        methods=methods_ran,
        methods_sentence=sentence,
        forms=_forms(methods_ran),
        summary=summary,
        table=[study_row(m, {}, summary["methods"][m]) for m in methods_ran],
        paired=paired_rows(summary),
        episodes=data,
        highlights=highlight_episodes(data, methods_ran),
        campaign=campaign,
        budget=budget_info,
        extra=extra,
    )


def render_compare(
    outcome: CompareOutcome,
    out_dir: str | Path | None = None,
    counterexamples: str | Path | None = None,
) -> dict[str, Path]:
    """Write ``report.html``, ``report.md`` (and ``figures/``) and ``summary.json`` of a
    comparison into ``out_dir`` (default: its campaign directory).

    Returns
    -------
    dict
        ``{"html", "markdown", "summary"}`` paths.
    """
    out = Path(out_dir) if out_dir is not None else outcome.directory
    paths = render_report(outcome.directory, out, counterexamples, outcome=outcome)
    summary = out / "summary.json"
    if summary.resolve() != (outcome.directory / "summary.json").resolve():
        summary.write_text(json.dumps(outcome.summary, indent=2), encoding="utf-8")
    return {**paths, "summary": summary}


def run_compare(
    target: str,
    out: str | Path,
    *,
    methods: Sequence[str] | None = None,
    episodes: int | None = None,
    noise_sigma: float | None = None,
    seed: int | None = None,
    executor: str = "local",
    workers: int | None = None,
    counterexamples: str | Path | None = None,
    estimate_budget: int | None = None,
    progress: bool | None = None,
    budget: float | None = None,
) -> tuple[dict[str, Path], CampaignOutcome]:
    """Run the comparison campaign into ``out`` and render its report there.

    Parameters
    ----------
    estimate_budget : int, optional
        ``--estimate N``: for each method with fewer than 10 violations, a rare-event estimate
        of its violation probability of at most ``N`` simulations
        (:func:`avo_verify.estimate.compare.estimate_rare_rates`), written to
        ``DIR/estimates.json`` and shown in the report beside the Clopper-Pearson interval.
    progress : bool, optional
        The progress bar over all (method, episode) runs: default on when stderr is a
        terminal and ``CI`` is unset.
    budget : float, optional
        ``--budget SECONDS``: fit the episode count to about this wall time (a pilot measures
        the cost per episode; the count and the rule are in ``compare.json`` and the report).
        An explicit ``episodes`` wins.

    Returns
    -------
    paths : dict
        ``{"html", "markdown", "summary", "spec"}`` paths (and ``"estimates"``).
    outcome : CampaignOutcome
        The campaign that ran (its ``summary_lines()`` for the terminal).
    """
    outcome = compute_compare(
        target,
        out,
        methods=methods,
        episodes=episodes,
        noise_sigma=noise_sigma,
        seed=seed,
        executor=executor,
        workers=workers,
        estimate_budget=estimate_budget,
        progress=progress,
        budget=budget,
    )
    paths = render_compare(outcome, counterexamples=counterexamples)
    extra = {"estimates": outcome.extra["estimates"]} if "estimates" in outcome.extra else {}
    paths = {**paths, **extra, "spec": outcome.directory / "compare-spec.toml"}
    return paths, outcome.campaign
