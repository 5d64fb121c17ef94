"""``avo-verify compare``: a campaign on the same seeds for every method, then its report.

The target is a campaign spec (a TOML file with a ``[campaign]`` table; the options given on
the command line override its values) or a scenario (a file or a built-in name), for which a
spec is built from the options. The spec that ran is written to ``DIR/compare-spec.toml``,
the campaign's files to ``DIR`` and the report beside them.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w

from avo_verify.campaign import parse_spec, run_campaign
from avo_verify.scenario import BUILTIN_SCENARIOS, ScenarioError
from avo_verify.tomlspec import SpecDocument

from .report import render_report

if TYPE_CHECKING:  # annotations only
    from avo_verify.campaign import CampaignOutcome

__all__ = [
    "DEFAULT_EPISODES",
    "DEFAULT_METHODS",
    "DEFAULT_NOISE",
    "DEFAULT_PERTURB",
    "build_compare_spec",
    "compare_chunk_size",
    "run_compare",
]

DEFAULT_METHODS: tuple[str, ...] = (
    "avo",
    "avo-paper",
    "vo",
    "vo-single",
    "mpc",
    "cbf",
    "orca",
    "straight",
)
"""Every built-in method, the reference (AVO) first."""

DEFAULT_EPISODES = 4
"""Episodes per method when the target is a scenario. MPC dominates the cost: under this
sensing IPOPT hits its iteration limit on about 10 % of MPC's steps, and one noisy paper
episode took 25.6 s of CPU for MPC against 3.2 s for the other seven methods together
(measured on the shared 2-core machine); 4 episodes of all eight are about 120 s of CPU plus
the start-up and the report, an estimated minute or so on two free cores.
``--episodes N`` runs more."""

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
            "campaign": {
                "seed": 0,
                "episodes": DEFAULT_EPISODES,
                "scenario": scenario,
                "methods": list(DEFAULT_METHODS),
            },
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
    if methods is not None:
        camp["methods"] = list(methods)
    if episodes is not None:
        camp["episodes"] = int(episodes)
    if seed is not None:
        camp["seed"] = int(seed)
    if noise_sigma is not None:
        doc.setdefault("noise", {})["position_sigma"] = float(noise_sigma)
    return doc, base


def compare_chunk_size(episodes: int, workers: int) -> int:
    """Episodes per chunk of a comparison: about five chunks per worker, 1 to 16.

    A chunk runs every method on its episodes; MPC costs seconds per episode, so small chunks
    keep both workers busy to the end and move the progress bar every few seconds (a new MPC
    controller per chunk costs 0.4 s of CasADi set-up, measured).
    """
    return int(min(16, max(1, math.ceil(episodes / (5 * max(workers, 1))))))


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

    Returns
    -------
    paths : dict
        ``{"html", "markdown", "summary", "spec"}`` paths (and ``"estimates"``).
    outcome : CampaignOutcome
        The campaign that ran (its ``summary_lines()`` for the terminal).
    """
    doc, base = build_compare_spec(
        target, methods=methods, episodes=episodes, noise_sigma=noise_sigma, seed=seed
    )
    text = tomli_w.dumps(doc)
    spec = parse_spec(SpecDocument(doc, f"{target} (compare)", base, text))
    out = Path(out)
    chunk = compare_chunk_size(spec.episodes, workers or os.cpu_count() or 1)
    outcome = run_campaign(
        spec, out, executor=executor, workers=workers, chunk_size=chunk, progress=progress
    )
    (out / "compare-spec.toml").write_text(text, encoding="utf-8")
    extra: dict[str, Path] = {}
    if estimate_budget is not None:
        import json  # lazy: only with --estimate

        from avo_verify.estimate.compare import estimate_rare_rates, write_estimates

        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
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
    paths = render_report(out, out, counterexamples)
    paths = {**paths, **extra, "summary": out / "summary.json", "spec": out / "compare-spec.toml"}
    return paths, outcome
