"""``avo-verify compare``: a campaign on the same seeds for every method, then its report.

The target is a campaign spec (a TOML file with a ``[campaign]`` table; the options given on
the command line override its values) or a scenario (a file or a built-in name), for which a
spec is built from the options. The spec that ran is written to ``DIR/compare-spec.toml``,
the campaign's files to ``DIR`` and the report beside them.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import tomli_w

from avo_verify.campaign import parse_spec, run_campaign
from avo_verify.scenario import BUILTIN_SCENARIOS, ScenarioError

from .report import render_report

__all__ = ["DEFAULT_METHODS", "build_compare_spec", "run_compare"]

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
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        base = path.parent
    elif path.is_file() or target in BUILTIN_SCENARIOS:
        scenario = str(path.resolve()) if path.is_file() else target
        doc = {"campaign": {"seed": 0, "episodes": 100, "scenario": scenario,
                            "methods": list(DEFAULT_METHODS)}, "noise": {}}  # fmt: skip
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
) -> dict[str, Path]:
    """Run the comparison campaign into ``out`` and render its report there.

    Returns
    -------
    dict
        ``{"html", "markdown", "summary", "spec"}`` paths.
    """
    doc, base = build_compare_spec(
        target, methods=methods, episodes=episodes, noise_sigma=noise_sigma, seed=seed
    )
    text = tomli_w.dumps(doc)
    spec = parse_spec(doc, f"{target} (compare)", base, text)
    out = Path(out)
    run_campaign(spec, out, executor=executor, workers=workers)
    (out / "compare-spec.toml").write_text(text, encoding="utf-8")
    paths = render_report(out, out, counterexamples)
    return {**paths, "summary": out / "summary.json", "spec": out / "compare-spec.toml"}
