"""Comparative safety reports from a stored campaign: ``report.html`` and ``report.md``.

Every number comes from the campaign directory (``summary.json``, ``episodes.csv``,
``campaign.sqlite``); nothing is re-estimated here. The HTML and the Markdown are rendered
from one context (the same formatted strings), so they show the same numbers as
``summary.json``. Representative episodes are re-simulated from their seeds for the figures,
and the replay is checked against the stored metrics (a mismatch is reported in the page,
never hidden).

The report opens with the verdict (:mod:`reports.verdict`): the ranked table and the
safety-against-efficiency figure; the details follow. Every sentence about a method comes from
its own ``describe()`` (``description`` and ``sensing``), none from fixed prose here.

The HTML is one self-contained file: figures are inline SVG, the encounter player
(:mod:`reports.animation`) is an inline script with inline data, there is no network fetch,
and the jinja2 environment autoescapes, so a scenario called ``<script>alert(1)</script>``
shows as text.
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

from .animation import episode_frames, player_html
from .figures_svg import Figure, compute_time_figure, ecdf_figure, rates_figure, scenario_figure
from .verdict import RANK_RULE, safety_efficiency_figure, verdict_rows

__all__ = ["ReportError", "build_context", "highlight_episodes", "render_report"]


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


def pct(x: float) -> str:
    """A fraction as a percentage with three significant digits (``0.0123`` -> ``1.23 %``)."""
    return f"{100.0 * x:.3g} %"


def _rate_text(k: int, n: int, rate: float, ci: Sequence[float]) -> str:
    return f"{k}/{n} = {pct(rate)} [{pct(ci[0])}, {pct(ci[1])}]"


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
    goal = p.get("mcnemar_reached_goal") or {}
    ttg = p.get("wilcoxon_time_to_goal") or {}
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
        "goal_b01": goal.get("b01", "n/a"),
        "goal_b10": goal.get("b10", "n/a"),
        "goal_holm": fmt(goal.get("pvalue_holm")),
        "ttg_difference": fmt(ttg.get("median_difference")),
        "ttg_holm": fmt(ttg.get("pvalue_holm")),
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
    out.append(
        "What each method is, as it ran, is its own description (Methods that ran, and "
        "every parameter under Provenance); solver failures, fallbacks and slack use are "
        "counted per method in the table of details."
    )
    if "RECONSTRUCTED" in scenario.description:
        out.append(
            "The paper scenario is reconstructed: the paper does not print the obstacles' "
            "start points, the rover's c, the radii, C_s or the step."
        )
    if not any(float(v or 0) for k, v in noise.items() if k.endswith("sigma")):
        out.append("The campaign ran without measurement noise.")
    return out


def git_commit() -> str:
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


def highlight_episodes(
    data: Mapping[str, Mapping[str, np.ndarray]], methods: Sequence[str]
) -> dict[str, dict[str, int]]:
    """Per method ``{"representative": e, "worst": w}``: ``e`` the episode of the reference's
    (the first method's) median minimum separation, the same for every method so that the
    player compares them on one encounter; ``w`` the method's episode of smallest minimum
    separation (the first such episode on a tie)."""
    ref = data[methods[0]]
    order = np.argsort(ref["min_separation"], kind="stable")
    pick = int(ref["episode"][order[(len(order) - 1) // 2]])
    out = {}
    for m in methods:
        d = data[m]
        worst = int(d["episode"][int(np.argmin(d["min_separation"]))])
        out[m] = {"representative": pick, "worst": worst}
    return out


class _Replays:
    """Episodes of a stored campaign re-simulated from their seeds, recorded, each once."""

    def __init__(self, c: Campaign) -> None:
        canonical = json.loads(c.meta["canonical"])
        self.plan = CampaignPlan(
            source=c.meta.get("spec_path", str(c.directory)),
            seed=int(c.meta["seed"]),
            scenario=c.scenario,
            noise=NoiseConfig.from_table(Table(canonical["noise"], str(c.directory), "noise")),
            perturb=PerturbConfig.from_table(
                Table(canonical["perturb"], str(c.directory), "perturb")
            ),
        )
        self.c = c
        self._done: dict[tuple[str, int], Any] = {}
        self.mismatches: list[str] = []

    def scenario(self, episode: int) -> Scenario:
        return episode_scenario(self.plan, episode)

    def __call__(self, method: str, episode: int) -> Any:
        key = (method, episode)
        if key not in self._done:
            res = simulate(
                Batch.from_scenarios([self.scenario(episode)]),
                load_controller(method),
                sensor=NoisySensor(self.plan.noise, self.plan.seed),
                seeds=np.array([episode]),
                record=True,
            )
            stored = self.c.data[method]
            row = int(np.flatnonzero(stored["episode"] == episode)[0])
            again = float(res.metrics["min_separation"][0])
            if again != float(stored["min_separation"][row]):
                self.mismatches.append(
                    f"{method} episode {episode}: stored "
                    f"{stored['min_separation'][row]!r}, replayed {again!r}"
                )
            self._done[key] = res
        return self._done[key]


def _player(c: Campaign, replays: _Replays, highlights: Mapping[str, Mapping[str, int]]) -> str:
    """The encounter player over every method's representative and worst episode."""
    episodes = []
    for m in c.methods:
        for kind in ("representative", "worst"):
            e = highlights[m][kind]
            res = replays(m, e)
            episodes.append(
                episode_frames(
                    res.trajectory,
                    replays.scenario(e),
                    method=m,
                    kind=kind,
                    episode=e,
                    metrics=res.episode_metrics(0),
                )
            )
    return player_html(episodes)


def _representative(
    c: Campaign, reference: str, replays: _Replays, pick: int
) -> tuple[int, list[dict[str, Any]], str]:
    """The episode whose reference min separation is the median, replayed for each method."""
    from .figures import plot_distances, plot_heading, plot_paths  # slow import: matplotlib

    scenario = replays.scenario(pick)
    out = []
    for m in c.methods:
        res = replays(m, pick)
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
        "seed for every method."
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


def _forms_and_sentence(c: Campaign, outcome: Any) -> tuple[list[dict[str, Any]], str, str]:
    """The methods' own descriptions, why this set ran, and the budget sentence (from the
    outcome of ``compare``, else from ``compare.json`` beside the campaign, else the spec)."""
    if outcome is not None:
        forms, sentence, budget = outcome.forms, outcome.methods_sentence, outcome.budget
    else:
        doc: dict[str, Any] = {}
        path = Path(c.directory) / "compare.json"
        if path.is_file():
            doc = json.loads(path.read_text(encoding="utf-8"))
        sentence = doc.get("methods_sentence", "The methods of the campaign spec, in its order.")
        budget = doc.get("budget")
        forms = []
        for m in c.methods:
            describe = getattr(load_controller(m), "describe", None)
            d = describe() if callable(describe) else {}
            forms.append(
                {
                    "method": m,
                    "sensing": str(d.get("sensing", "not stated")),
                    "description": str(d.get("description", "no description given")),
                }
            )
    budget_sentence = ""
    if budget:
        budget_sentence = (
            f"--budget {budget['budget_s']:g} s: a pilot of {budget['pilot_episodes']} "
            f"episodes took {budget['pilot_wall_s']:.3g} s of wall time, which gave "
            f"{budget['episodes']} episodes per method ({budget['rule']})."
        )
    return forms, sentence, budget_sentence


def build_context(
    campaign_dir: str | Path,
    counterexamples_dir: str | Path | None = None,
    outcome: Any = None,
) -> dict[str, Any]:
    """Everything the templates show, computed once (both formats render this).

    ``outcome`` is the :class:`reports.compare.CompareOutcome` of a comparison that just ran
    (its descriptions, method sentence and highlighted episodes), or None for a stored
    campaign."""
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
    highlights = (
        outcome.highlights if outcome is not None else highlight_episodes(c.data, c.methods)
    )
    replays = _Replays(c)
    pick = highlights[reference]["representative"]
    pick, representative, rep_sentence = _representative(c, reference, replays, pick)
    player = _player(c, replays, highlights)
    if replays.mismatches:
        rep_sentence += " WARNING: the replay did NOT reproduce the stored numbers: " + "; ".join(
            replays.mismatches
        )
    else:
        rep_sentence += (
            " Every replay (here and in the player) reproduced the stored minimum separation "
            "exactly."
        )
    verdict = verdict_rows(summary, c.methods, c.data)
    forms, methods_sentence, budget_sentence = _forms_and_sentence(c, outcome)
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
            f"{pct(confidence)}; avo-verify {__version__}"
        ),
        "confidence_pct": pct(confidence),
        "episodes_sentence": (
            f"{n} episodes of scenario '{c.scenario.name or c.scenario.source}' per method "
            f"(seed {c.meta.get('seed')}; noise {json.dumps(noise, sort_keys=True)}; "
            f"perturbation {json.dumps(info.get('perturb', {}), sort_keys=True)})."
        ),
        "rows": rows,
        "verdict": verdict,
        "verdict_figure": safety_efficiency_figure(verdict, confidence),
        "rank_rule": RANK_RULE,
        "forms": forms,
        "methods_sentence": methods_sentence,
        "budget_sentence": budget_sentence,
        "player": player,
        "highlights": [{"method": m, **highlights[m]} for m in c.methods],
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
            ("git commit", git_commit()),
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
    outcome: Any = None,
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
    outcome : reports.compare.CompareOutcome, optional
        The comparison that just ran (see :func:`build_context`).

    Returns
    -------
    dict
        ``{"html": path, "markdown": path}``.
    """
    ctx = build_context(campaign_dir, counterexamples_dir, outcome)
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / "figures"
    ctx["verdict_figure"].write_png(fig_dir)
    for f in ctx["summary_figures"]:
        f.write_png(fig_dir)
    for m in ctx["representative"]:
        for f in m["figures"]:
            f.write_png(fig_dir)
    return write_report_files(out, "report", ctx)
