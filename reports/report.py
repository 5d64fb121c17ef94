"""Comparative safety reports from a stored campaign: ``report.html`` and ``report.md``.

Every number comes from the campaign directory (``summary.json``, ``episodes.csv``,
``campaign.sqlite``); nothing is re-estimated here. The HTML and the Markdown are rendered
from one context (the same formatted strings), so they show the same numbers as
``summary.json``. Representative episodes are re-simulated from their seeds for the figures,
and the replay is checked against the stored metrics (a mismatch is reported in the page,
never hidden).

The HTML is one self-contained file: figures are inline SVG, there is no script and no
network fetch, and the jinja2 environment autoescapes, so a scenario called
``<script>alert(1)</script>`` shows as text.
"""

from __future__ import annotations

import json
import math
import subprocess
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape

from avo_verify._version import __version__
from avo_verify.campaign import (
    CampaignPlan,
    CampaignStore,
    PerturbConfig,
    episode_scenario,
    read_episodes_csv,
)
from avo_verify.errors import InputError
from avo_verify.exchange import inside_folder, read_json
from avo_verify.registry import load_controller
from avo_verify.sanitize import for_markdown_cell
from avo_verify.scenario import Scenario, parse_scenario
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import Batch, simulate
from avo_verify.tomlspec import Table

from .figures_svg import Figure, compute_time_figure, ecdf_figure, rates_figure, scenario_figure

__all__ = ["ReportError", "build_context", "render_report"]


class ReportError(InputError):
    """The directory is not a finished campaign (or is unreadable); ``str()`` is the
    message."""

    def __init__(self, message: str) -> None:
        super().__init__("", "", message)


# --------------------------------------------------------------------------- formatting


def fmt(x: Any, digits: int = 4) -> str:
    """A number as the report prints it (``n/a`` for missing or NaN, ``+inf``/``-inf``)."""
    if x is None:
        return "n/a"
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):  # e.g. the separation of an episode without obstacles
        return "+inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


def _pct(x: float) -> str:
    return f"{100.0 * x:.3g} %"


def _rate_text(k: int, n: int, rate: float, ci: Sequence[float]) -> str:
    return f"{k}/{n} = {_pct(rate)} [{_pct(ci[0])}, {_pct(ci[1])}]"


def _dist(d: Mapping[str, Any] | None, key: str) -> Any:
    return None if not d else d.get(key)


def _md_escape(text: Any) -> str:
    """Markdown-safe text: HTML neutralised, then control characters, backslashes, table
    pipes and newlines escaped (:func:`avo_verify.sanitize.for_markdown_cell`), so a name
    or a description never breaks a table row."""
    s = str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return for_markdown_cell(s)


# --------------------------------------------------------------------------- loading


@dataclass
class Campaign:
    """What a report needs from a campaign directory."""

    directory: Path
    summary: dict[str, Any]
    data: dict[str, dict[str, np.ndarray]]
    meta: dict[str, str]
    scenario: Scenario
    methods: list[str]


def read_finished(
    d: Path, kind: str, store_class: Any, db_name: str, files: Sequence[str]
) -> tuple[dict[str, str], dict[str, Any]]:
    """Check that ``d`` holds a finished campaign or study and read its store's metadata and
    its ``summary.json``.

    Parameters
    ----------
    d : Path
        The directory.
    kind : str
        ``"campaign"`` or ``"study"``, for messages.
    store_class : type
        The store (``CampaignStore`` or ``StudyStore``); its ``open(d)`` is a context manager
        with a ``meta()`` method.
    db_name : str
        The store's file name inside ``d``.
    files : sequence of str
        The other files that must be there (``summary.json`` among them).

    Raises
    ------
    ReportError
        If a file is missing or the store cannot be read.
    """
    for name in (db_name, *files):
        if not (d / name).is_file():
            raise ReportError(f"{d}: no {name} (not a finished {kind} directory)")
    try:
        with store_class.open(d) as store:
            store.check_integrity()  # a damaged store is an error, never a report
            meta = store.meta()
    except Exception as exc:  # sqlite errors, a foreign file
        raise ReportError(f"{d / db_name}: cannot read ({exc})") from None
    return meta, json.loads((d / "summary.json").read_text(encoding="utf-8"))


def write_report_files(out: Path, template: str, ctx: Mapping[str, Any]) -> dict[str, Path]:
    """Render ``TEMPLATE.html.j2`` and ``TEMPLATE.md.j2`` with ``ctx`` into ``out/report.html``
    and ``out/report.md``; return their paths (keys ``html``, ``markdown``)."""
    env = _environment()
    html = env.get_template(f"{template}.html.j2").render(**ctx)
    md = env.get_template(f"{template}.md.j2").render(**ctx)
    (out / "report.html").write_text(html, encoding="utf-8")
    (out / "report.md").write_text(md, encoding="utf-8")
    return {"html": out / "report.html", "markdown": out / "report.md"}


def load_campaign(directory: str | Path) -> Campaign:
    """Read a finished campaign directory.

    Raises
    ------
    ReportError
        If a file is missing or the campaign did not finish.
    """
    d = Path(directory)
    meta, summary = read_finished(
        d, "campaign", CampaignStore, "campaign.sqlite", ("episodes.csv", "summary.json")
    )
    scenario = parse_scenario(tomllib.loads(meta["scenario_toml"]), f"{d}: stored scenario")
    methods = list(json.loads(meta["methods"]))
    return Campaign(d, summary, read_episodes_csv(d / "episodes.csv"), meta, scenario, methods)


# --------------------------------------------------------------------------- context


def _method_row(name: str, s: Mapping[str, Any]) -> dict[str, Any]:
    n = s["episodes"]
    ms = s.get("min_separation")
    compute = s.get("step_compute_us_median_wall")
    compute99 = s.get("step_compute_us_p99_wall")
    row = {
        "method": name,
        "episodes": n,
        "violations": s["violations"],
        "collisions": s["collisions"],
        "violation_rate": s["violation_rate"],
        "violation_ci": s["violation_ci"],
        "collision_rate": s["collision_rate"],
        "collision_ci": s["collision_ci"],
        "success_rate": s["success_rate"],
        "success_ci": s["success_ci"],
        "success_text": _rate_text(s["reached"], n, s["success_rate"], s["success_ci"]),
        "violation_text": _rate_text(s["violations"], n, s["violation_rate"], s["violation_ci"]),
        "collision_text": _rate_text(s["collisions"], n, s["collision_rate"], s["collision_ci"]),
        "violation_statement": s.get("violation_statement", ""),
        "collision_statement": s.get("collision_statement", ""),
        "min_sep_text": (
            " / ".join(fmt(_dist(ms, k)) for k in ("min", "p05", "median"))
            if not (ms and ms.get("n") == 0 and ms.get("no_obstacle"))
            else "+inf (no obstacle)"
        ),
        "ttg_text": fmt(_dist(s.get("time_to_goal"), "median")),
        "efficiency_text": fmt(_dist(s.get("path_efficiency"), "median")),
        "effort_text": fmt(_dist(s.get("control_effort"), "median")),
        "switches_text": fmt(_dist(s.get("mode_switches"), "median")),
        "compute_median_us": _dist(compute, "median"),
        "compute_p99_us": _dist(compute99, "median"),
        "solver_failures": s.get("solver_failures", 0),
        "fallback_steps": s.get("fallback_steps", 0),
        "slack_steps": s.get("slack_steps", 0),
    }
    row["compute_text"] = f"{fmt(row['compute_median_us'], 3)} / {fmt(row['compute_p99_us'], 3)}"
    return row


def _pair_row(p: Mapping[str, Any]) -> dict[str, Any]:
    mc = p.get("mcnemar_violations") or {}
    wx = p.get("wilcoxon_min_separation") or {}
    return {
        "method": p["method"],
        "episodes": p["episodes"],
        "b01": mc.get("b01", "n/a"),
        "b10": mc.get("b10", "n/a"),
        "mcnemar_p": fmt(mc.get("pvalue")),
        "mcnemar_holm": fmt(mc.get("pvalue_holm")),
        "median_difference": fmt(wx.get("median_difference")),
        "wilcoxon_p": fmt(wx.get("pvalue")),
        "wilcoxon_holm": fmt(wx.get("pvalue_holm")),
    }


def _limitations(methods: Sequence[str], scenario: Scenario, noise: Mapping[str, Any]) -> list[str]:
    out = [
        "Rates and intervals come only from this campaign's episodes, sampled from the scenario "
        "distribution its spec states (base scenario, [perturb], [noise]); they say nothing "
        "about other scenarios. Counterexamples from fuzzing are searched for, not sampled, "
        "and never enter a rate.",
        "A method with no failure in n episodes has a failure rate below the stated upper "
        "bound (about 3/n at 95 %) at that confidence; that is a bound, not a proof of safety.",
        "Compute times are wall clock on the machine that ran the campaign (columns ending in "
        "_wall); every other number is deterministic for the campaign's seed.",
        "Separation is measured centre to centre, as the continuous-time minimum over each "
        "step (the rover's arc between samples is approximated by its chord: error below "
        "v dt |dpsi| / 8).",
    ]
    if any(m.startswith("avo") for m in methods):
        out.append(
            "AVO resolves the paper's gaps as documented in avo_verify.adaptive_vo "
            "(AdaptiveVOParams); 'avo' runs the defended reading and 'avo-paper' the literal "
            "one. The parameters of each variant that ran are listed under Provenance."
        )
    if "orca" in methods:
        out.append(
            "ORCA (RVO2) assumes reciprocal agents that each take half of the avoidance; the "
            "obstacles here do not react, so ORCA's rover takes only its half. It is the "
            "reference users already have, not a straw man, but it is used outside its "
            "assumptions."
        )
    if "cbf" in methods:
        out.append(
            "The CBF-QP loses authority when the heading points along the line to an "
            "obstacle (the tau coefficient 2 c v (p - p_o).e_perp vanishes): head-on and "
            "overtaking encounters are then held only by the slack, which is counted."
        )
    if "mpc" in methods:
        out.append(
            "The MPC is a local solver (IPOPT) over a 20-step horizon; failed or "
            "non-converged solves are counted and fall back to the shifted plan or the LOS law."
        )
    if any(m.startswith("vo") for m in methods):
        out.append("VO chooses among a grid of headings (2 deg resolution by default).")
    if "RECONSTRUCTED" in scenario.description:
        out.append(
            "The paper scenario is reconstructed: the paper does not print the obstacles' "
            "start points, the rover's c, the radii, C_s or the step."
        )
    if not any(float(v or 0) for k, v in noise.items() if k.endswith("sigma")):
        out.append("The campaign ran without measurement noise.")
    return out


def _git_commit() -> str:
    try:
        r = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unavailable"
    return r.stdout.strip() if r.returncode == 0 else "unavailable"


def _representative(c: Campaign, reference: str) -> tuple[int, list[dict[str, Any]], str]:
    """Re-simulate the episode whose reference min separation is the median, for each method."""
    from .figures import plot_distances, plot_heading, plot_paths  # slow import: matplotlib

    ref = c.data[reference]
    ms = ref["min_separation"]
    order = np.argsort(ms, kind="stable")
    pick = int(ref["episode"][order[(len(order) - 1) // 2]])
    canonical = json.loads(c.meta["canonical"])
    plan = CampaignPlan(
        source=c.meta.get("spec_path", str(c.directory)),
        seed=int(c.meta["seed"]),
        scenario=c.scenario,
        noise=NoiseConfig.from_table(Table(canonical["noise"], str(c.directory), "noise")),
        perturb=PerturbConfig.from_table(Table(canonical["perturb"], str(c.directory), "perturb")),
    )
    scenario = episode_scenario(plan, pick)
    out = []
    mismatches = []
    for m in c.methods:
        res = simulate(
            Batch.from_scenarios([scenario]),
            load_controller(m),
            sensor=NoisySensor(plan.noise, plan.seed),
            seeds=np.array([pick]),
            record=True,
        )
        stored = c.data[m]
        row = int(np.flatnonzero(stored["episode"] == pick)[0])
        again = float(res.metrics["min_separation"][0])
        if again != float(stored["min_separation"][row]):
            mismatches.append(f"{m}: stored {stored['min_separation'][row]!r}, replayed {again!r}")
        figs = []
        for key, title, draw, size in (
            ("paths", "Paths (paper Fig. 4)", plot_paths, (6, 5)),
            ("distances", "Distance to each obstacle (paper Fig. 5)", plot_distances, (6, 4)),
            ("heading", "Heading and command (paper Fig. 6)", plot_heading, (6, 4)),
        ):
            f = Figure(
                f"episode{pick}_{_slug(m)}_{key}",
                f"{m}: {title}",
                partial(draw, res, scenario),
                size=size,
            )
            figs.append(f)
        em = res.episode_metrics(0)
        out.append(
            {
                "method": m,
                "figures": figs,
                "min_sep": fmt(float(res.metrics["min_separation"][0])),  # +inf: no obstacle
                "min_sep_time": fmt(em["min_separation_time"]),
                "reached": em["reached_goal"],
                "ttg": fmt(em["time_to_goal"]),
            }
        )
    sentence = (
        f"Episode {pick} (the median minimum separation of {reference}), re-simulated from its "
        "seed for every method; the replay reproduced the stored minimum separation exactly."
    )
    if mismatches:
        sentence = (
            f"Episode {pick}, re-simulated from its seed. WARNING: the replay did NOT reproduce "
            "the stored numbers: " + "; ".join(mismatches)
        )
    return pick, out, sentence


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s)


def _counterexamples(directory: Path | None) -> list[dict[str, Any]]:
    """The rows of an ``avo-verify fuzz --out`` folder's ``fuzz.json``: its files are read
    as data only (:mod:`avo_verify.exchange`: a file named there stays inside the folder, a
    malformed entry is an error naming its key, nothing is imported)."""
    if directory is None:
        return []
    fuzz = directory / "fuzz.json"
    if not fuzz.is_file():
        raise ReportError(f"{directory}: no fuzz.json (not an `avo-verify fuzz` output)")
    doc = read_json(fuzz, "fuzz.json")
    listed = doc.get("counterexamples", []) if isinstance(doc, dict) else None
    if not isinstance(listed, list):
        raise InputError(str(fuzz), "counterexamples", "expected a list of counterexamples")
    rows = []
    for i, ce in enumerate(listed):
        key = f"counterexamples[{i}]"
        if not isinstance(ce, dict):
            raise InputError(str(fuzz), key, f"expected an object, got {type(ce).__name__}")
        path = inside_folder(directory, ce.get("file"), str(fuzz), f"{key}.file")
        replay: dict[str, Any] = {}
        if path.is_file():
            try:
                replay = tomllib.loads(path.read_text(encoding="utf-8")).get("replay", {})
            except (UnicodeDecodeError, tomllib.TOMLDecodeError):
                raise InputError(str(path), "", "not a counterexample file (not TOML)") from None
        rob = ce.get("robustness")
        if not (rob is None or (isinstance(rob, int | float) and not isinstance(rob, bool))):
            raise InputError(str(fuzz), f"{key}.robustness", "expected a number or null")
        if not isinstance(replay, dict):
            raise InputError(str(path), "replay", "expected a table")
        rows.append(
            {
                "file": str(ce["file"]),
                "method": str(replay.get("method", "?")),
                "property": str(replay.get("property", "?")),
                "robustness": fmt(rob),
                "replay": f"avo-verify replay {path} --out replay-{_slug(path.stem)}",
            }
        )
    return rows


def _estimates(directory: Path, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Rows of ``DIR/estimates.json`` (``compare --estimate``), beside the crude counts."""
    from avo_verify.estimate.compare import ESTIMATES_JSON  # lazy: reports without estimates

    path = directory / ESTIMATES_JSON
    if not path.is_file():
        return []
    doc = json.loads(path.read_text(encoding="utf-8"))
    crude = {r["method"]: r["violation_text"] for r in rows}
    return [
        {"method": method, "crude": crude.get(method, ""), **estimate_cells(e, 3, 2)}
        for method, e in doc.items()
    ]


def estimate_cells(
    e: Mapping[str, Any], interval_digits: int = 4, error_digits: int = 4
) -> dict[str, Any]:
    """The columns of one rare-event estimate (an entry of an ``estimates.json``) as the
    campaign and study reports print them: ``probability`` (``not reached`` for null),
    ``interval`` (``[low, high]``, ``interval_digits``), ``relative_error`` (``error_digits``),
    ``algorithm`` and ``simulations``."""
    p = e.get("probability")
    low, high = fmt(e.get("ci_low"), interval_digits), fmt(e.get("ci_high"), interval_digits)
    return {
        "probability": "not reached" if p is None else f"{p:.3g}",
        "interval": f"[{low}, {high}]",
        "relative_error": fmt(e.get("relative_error"), error_digits),
        "algorithm": e.get("algorithm", ""),
        "simulations": e.get("simulations", ""),
    }


def build_context(
    campaign_dir: str | Path, counterexamples_dir: str | Path | None = None
) -> dict[str, Any]:
    """Everything the templates show, computed once (both formats render this)."""
    c = load_campaign(campaign_dir)
    summary = c.summary
    reference = c.methods[0]
    rows = [_method_row(m, summary["methods"][m]) for m in c.methods]
    confidence = float(summary["confidence"])
    info = summary.get("campaign", {})
    noise = info.get("noise", {})
    figs = [
        scenario_figure(c.scenario),
        ecdf_figure(
            {m: c.data[m]["min_separation"] for m in c.methods}, c.scenario.safety.min_separation
        ),
        rates_figure(rows, confidence),
        compute_time_figure(rows),
    ]
    pick, representative, rep_sentence = _representative(c, reference)
    versions = json.loads(c.meta.get("versions", "{}"))
    controllers = []
    for m in c.methods:
        ctrl = load_controller(m)
        describe = getattr(ctrl, "describe", None)
        controllers.append(
            (m, json.dumps(describe() if callable(describe) else {}, indent=2, default=str))
        )
    n = rows[0]["episodes"] if rows else 0
    ces = _counterexamples(Path(counterexamples_dir) if counterexamples_dir else None)
    title = f"Safety report: {c.scenario.name or 'scenario'}, {len(c.methods)} methods"
    return {
        "title": title,
        "subtitle": (
            f"{n} episodes per method, seed {c.meta.get('seed')}, confidence "
            f"{_pct(confidence)}; avo-verify {__version__}"
        ),
        "confidence_pct": _pct(confidence),
        "episodes_sentence": (
            f"{n} episodes of scenario '{c.scenario.name or c.scenario.source}' per method "
            f"(seed {c.meta.get('seed')}; noise {json.dumps(noise, sort_keys=True)}; "
            f"perturbation {json.dumps(info.get('perturb', {}), sort_keys=True)})."
        ),
        "rows": rows,
        "estimates": _estimates(Path(c.directory), rows),
        "estimates_sentence": (
            "Methods with fewer than 10 violations: the probability of a violation on the same "
            "episode distribution, by rare-event estimation (`compare --estimate`; "
            "ce-is with perfect sensing, else subset simulation), with the estimator's "
            "log-normal interval. An estimate with a stated relative error, not a bound; the "
            "crude count and its Clopper-Pearson interval stay the campaign's result."
        ),
        "reference": reference,
        "pairs": [_pair_row(p) for p in summary.get("pairs", [])],
        "summary_figures": figs,
        "representative": representative,
        "representative_episode": pick,
        "representative_sentence": rep_sentence,
        "counterexamples": ces,
        "counterexample_note": (
            "No fuzzing results were given (`avo-verify report DIR --counterexamples FUZZ_DIR`); "
            "counterexamples come from `avo-verify fuzz`, never from the campaign's sampling."
        ),
        "limitations": _limitations(c.methods, c.scenario, noise),
        "provenance": [
            ("toolkit", f"avo-verify {__version__}"),
            ("git commit", _git_commit()),
            *((f"version of {k}", v) for k, v in sorted(versions.items())),
            ("campaign directory", str(c.directory)),
            ("spec", c.meta.get("spec_path", "")),
            ("seed", c.meta.get("seed", "")),
            ("started", c.meta.get("started_at", "")),
            ("finished", c.meta.get("finished_at", "")),
            ("methods (reference first)", ", ".join(c.methods)),
            ("scenario", c.scenario.name or c.scenario.source),
            ("scenario description", c.scenario.description),
        ],
        "controllers": controllers,
        "spec_text": c.meta.get("spec_text", ""),
    }


def _environment() -> Environment:
    env = Environment(
        loader=PackageLoader("reports", "templates"),
        autoescape=select_autoescape(["html", "html.j2"]),
        undefined=StrictUndefined,
        trim_blocks=False,
        keep_trailing_newline=True,
    )
    env.filters["md"] = _md_escape
    return env


def render_report(
    campaign_dir: str | Path,
    out_dir: str | Path | None = None,
    counterexamples_dir: str | Path | None = None,
) -> dict[str, Path]:
    """Write ``report.html``, ``report.md`` and ``figures/*.png`` for a stored campaign.

    Parameters
    ----------
    campaign_dir : path
        A finished campaign (``avo-verify campaign`` or ``compare`` output).
    out_dir : path, optional
        Where to write (default: the campaign directory).
    counterexamples_dir : path, optional
        An ``avo-verify fuzz --out`` directory whose counterexamples the report lists.

    Returns
    -------
    dict
        ``{"html": path, "markdown": path}``.
    """
    ctx = build_context(campaign_dir, counterexamples_dir)
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / "figures"
    for f in ctx["summary_figures"]:
        f.write_png(fig_dir)
    for m in ctx["representative"]:
        for f in m["figures"]:
            f.write_png(fig_dir)
    return write_report_files(out, "report", ctx)
