"""``study --estimate N``: rare-event estimates of the violation probability per grid point.

A grid point is a plain campaign (:mod:`avo_verify.study.run`), so each point gets exactly what
``compare --estimate`` gives a campaign: for every method with fewer than
:data:`avo_verify.estimate.compare.MIN_FAILURES` violations among the point's episodes, an
estimate of its violation probability from at most ``N`` simulations
(:func:`avo_verify.estimate.compare.estimate_rare_rates`: the point's scenario, noise,
perturbation and the study's seed), labelled as an estimate, never as a bound. Points of a
``family`` entry draw a new scenario per episode, which the estimators' input model does not
cover: they are listed as not estimated, with the reason.

The estimates go to ``DIR/estimates.json`` (:data:`STUDY_ESTIMATES_JSON`) as
``{"points": [{"point", "grid", "estimates": {method: {...}}, "note"?}]}``; the study report
shows them beside the crude counts.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..estimate.compare import estimate_rare_rates
from ..jsonio import atomic_write_text, json_ready
from .spec import StudySpec, point_label

__all__ = ["STUDY_ESTIMATES_JSON", "estimate_study_points"]

STUDY_ESTIMATES_JSON = "estimates.json"
"""The file ``study --estimate`` writes in the study directory."""


def estimate_study_points(
    spec: StudySpec,
    summary: Mapping[str, Any],
    budget: int,
    out: str | Path,
    *,
    executor: Any = None,
) -> Path:
    """Estimate the rare violation probabilities of every grid point and write them.

    Parameters
    ----------
    spec : StudySpec
        The study that ran.
    summary : mapping
        Its ``summary.json`` document (:func:`avo_verify.study.run_study`'s ``summary``): the
        crude violation counts per point and method.
    budget : int
        Simulations per method and point at most (>= 1).
    out : path
        The study directory.
    executor : avo_verify.campaign.Executor, optional
        Where the simulations run; the numbers do not depend on it.

    Returns
    -------
    Path
        ``out / estimates.json``.
    """
    points_doc = {int(p["point"]): p for p in summary["points"]}
    entries: list[dict[str, Any]] = []
    for p in spec.points:
        entry: dict[str, Any] = {"point": p.index, "grid": point_label(spec, p)}
        if p.family:
            entry["estimates"] = {}
            entry["note"] = (
                f"family {p.family!r}: each episode draws its own scenario, which the "
                "estimators' input model does not cover; not estimated"
            )
        else:
            methods = points_doc[p.index]["summary"]["methods"]
            violations = {m: int(methods[m]["violations"]) for m in spec.methods}
            entry["estimates"] = estimate_rare_rates(
                p.spec.scenario,
                p.spec.noise,
                p.spec.perturb,
                violations,
                seed=spec.seed,
                budget=budget,
                confidence=spec.confidence,
                source=f"{spec.source} (grid point {p.index})",
                executor=executor,
            )
        entries.append(entry)
    path = Path(out) / STUDY_ESTIMATES_JSON
    atomic_write_text(path, json.dumps(json_ready({"points": entries}), indent=2) + "\n")
    return path
