"""The report of a study: ``report.html`` and ``report.md`` from a finished study directory.

Every number comes from the directory's files (``study.csv``, ``summary.json``,
``study.sqlite``'s metadata); the statements are the ones the study computed
(:mod:`avo_verify.study.statements`), shown as written in ``summary.json``. Per swept key:
one figure per rate (violation, collision, success) with every method's curve and its
Clopper-Pearson band, and one of the minimum-separation quantiles with ``C_s``; for a grid of
two or more keys, a heatmap of the violation rate per method over the first two keys (one
figure per combination of the other axes). The HTML is self-contained (inline SVG, no
script, autoescaped); the Markdown links the same figures as PNG files in ``figures/``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from avo_verify._version import __version__
from avo_verify.study import STUDY_CSV_NAME, STUDY_DB_NAME, StudyStore, read_study_csv
from avo_verify.study.statements import lines_along

from .report import estimate_cells, fmt, git_commit, pct, read_finished, write_report_files
from .study_figures import heatmap_figure, rate_figure, separation_figure

__all__ = ["build_study_context", "render_study_report"]


def _load(d: Path) -> tuple[list[str], list[dict[str, Any]], dict[str, Any], dict[str, str]]:
    meta, summary = read_finished(
        d, "study", StudyStore, STUDY_DB_NAME, (STUDY_CSV_NAME, "summary.json")
    )
    header, rows = read_study_csv(d / STUDY_CSV_NAME)
    return header, rows, summary, meta


def _grid_of(row: Mapping[str, Any], axes: Sequence[str]) -> tuple[Any, ...]:
    return tuple(row[a] for a in axes)


def build_study_context(study_dir: str | Path) -> dict[str, Any]:
    """Everything the two templates show, computed once from the study's files."""
    d = Path(study_dir)
    _, rows, summary, meta = _load(d)
    info = summary["study"]
    keys = [s["key"] for s in info["sweeps"]]
    axes = list(info["axes"])
    methods = list(info["methods"])
    confidence = float(info["confidence"])
    # one record per point: its grid, its study.csv rows by method, C_s, success intervals
    by_grid: dict[tuple[Any, ...], dict[str, Any]] = {}
    for p in summary["points"]:
        grid = {**p["values"], "scenario": p["scenario"]}
        by_grid[_grid_of(grid, axes)] = {
            "grid": grid,
            "cs": p["safety_distance"],
            "success_ci": {m: p["summary"]["methods"][m]["success_ci"] for m in methods},
            "rows": {},
        }
    for r in rows:
        by_grid[_grid_of(r, axes)]["rows"][r["method"]] = r
    points = list(by_grid.values())
    figures = []
    for key in keys:
        lines = lines_along(points, key, axes)
        for rate in ("violation", "collision", "success"):
            series = []
            for ctx, pts in lines:
                seq = []
                for p in pts:
                    e = {"x": p["grid"][key]}
                    for m in methods:
                        r = p["rows"][m]
                        if rate == "success":
                            lo, hi = p["success_ci"][m]
                        else:
                            lo, hi = r[f"{rate}_ci_low"], r[f"{rate}_ci_high"]
                        e[m] = {"rate": r[f"{rate}_rate"], "low": lo, "high": hi}
                    seq.append(e)
                series.append((ctx, seq))
            figures.append(rate_figure(key, key, rate, series, methods, confidence))
        sep = []
        for ctx, pts in lines:
            seq = []
            for p in pts:
                e = {"x": p["grid"][key], "cs": p["cs"]}
                for m in methods:
                    r = p["rows"][m]
                    e[m] = {q: r[f"min_separation_{q}"] for q in ("min", "p05", "median")}
                seq.append(e)
            sep.append((ctx, seq))
        figures.append(separation_figure(key, sep, methods))
    if len(keys) >= 2:
        xk, yk = keys[0], keys[1]
        xs = sorted({p["grid"][xk] for p in points})
        ys = sorted({p["grid"][yk] for p in points})
        rest = [a for a in axes if a not in (xk, yk)]
        groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
        for p in points:
            groups.setdefault(tuple(p["grid"][a] for a in rest), []).append(p)
        for n, (ctx, pts) in enumerate(groups.items()):
            grids = {m: np.full((len(ys), len(xs)), np.nan) for m in methods}
            for p in pts:
                ix, iy = xs.index(p["grid"][xk]), ys.index(p["grid"][yk])
                for m in methods:
                    grids[m][iy, ix] = p["rows"][m]["violation_rate"]
            where = ", ".join(f"{a} = {v}" for a, v in zip(rest, ctx, strict=True))
            title = f"violation rate over {xk} x {yk}" + (f" ({where})" if where else "")
            figures.append(heatmap_figure(f"study_heatmap_{n}", title, xk, yk, xs, ys, grids))
    table = []
    for r in rows:
        table.append(
            {
                "method": r["method"],
                "grid": [fmt(r[k]) for k in keys] + [r["scenario"]],
                "episodes": r["episodes"],
                "violation": f"{r['violations']}/{r['episodes']} = {fmt(r['violation_rate'])} "
                f"[{fmt(r['violation_ci_low'])}, {fmt(r['violation_ci_high'])}]",
                "collision": f"{r['collisions']}/{r['episodes']} = {fmt(r['collision_rate'])} "
                f"[{fmt(r['collision_ci_low'])}, {fmt(r['collision_ci_high'])}]",
                "success": fmt(r["success_rate"]),
                "min_sep": " / ".join(
                    fmt(r[f"min_separation_{q}"]) for q in ("min", "p05", "median")
                ),
                "ttg": fmt(r["time_to_goal_median"]),
                "efficiency": fmt(r["path_efficiency_median"]),
            }
        )
    versions = json.loads(meta.get("versions", "{}"))
    n_points = len(points)
    sizes = " x ".join(f"{a} ({len({p['grid'][a] for p in points})})" for a in axes)
    return {
        "title": f"Study: {len(methods)} methods over {n_points} grid points",
        "subtitle": (
            f"{info['episodes']} episodes per grid point and method, seed {info['seed']}, "
            f"confidence {pct(confidence)}; avo-verify {__version__}"
        ),
        "grid_sentence": (
            f"Grid: {sizes} = {n_points} points; methods {', '.join(methods)} "
            f"(reference {methods[0]}). "
            "Episode i of every point and method draws its perturbation and sensor noise from "
            "SeedSequence([seed, i]), as a campaign does (common random numbers): neighbouring "
            "points differ only by the swept value, and paired tests are valid."
        ),
        "confidence_pct": pct(confidence),
        "statements": [s["text"] for s in summary["statements"] if s["kind"] != "bounded"],
        "bounded": [s["text"] for s in summary["statements"] if s["kind"] == "bounded"],
        "statement_note": (
            f"Paired: exact McNemar on the violations of the same episodes, p-values "
            f"Holm-adjusted over the methods at each grid point, significant below "
            f"{1 - confidence:g}. Thresholds: the point estimate against "
            f"{pct(info['threshold'])}, and the two-sided {pct(confidence)} Clopper-Pearson "
            "interval wholly above it."
        ),
        "figures": figures,
        "grid_header": [*keys, "scenario"],
        "table": table,
        "provenance": [
            ("toolkit", f"avo-verify {__version__}"),
            ("git commit", git_commit()),
            *((f"version of {k}", v) for k, v in sorted(versions.items())),
            ("study directory", str(d)),
            ("spec", meta.get("spec_path", "")),
            ("seed", meta.get("seed", "")),
            ("started", meta.get("started_at", "")),
            ("finished", meta.get("finished_at", "")),
        ],
        "spec_text": meta.get("spec_text", ""),
        "estimates": _estimates(d, rows, axes),
    }


def _estimates(d: Path, rows: list[dict[str, Any]], axes: Sequence[str]) -> list[dict[str, Any]]:
    """Rows of ``DIR/estimates.json`` (``study --estimate``), beside the crude counts of
    ``study.csv``; empty when the study ran without ``--estimate``."""
    from avo_verify.study.estimates import STUDY_ESTIMATES_JSON  # lazy: most studies have none

    path = d / STUDY_ESTIMATES_JSON
    if not path.is_file():
        return []
    crude = {(*_grid_of(r, axes), r["method"]): r for r in rows}
    out = []
    for point in json.loads(path.read_text(encoding="utf-8"))["points"]:
        grid = tuple(point["grid"][a] for a in axes)
        label = ", ".join(f"{a} = {point['grid'][a]}" for a in axes)
        if point.get("note"):
            out.append({"grid": label, "method": "", "crude": "", "probability": "",
                        "interval": "", "relative_error": "", "simulations": "",
                        "algorithm": point["note"]})  # fmt: skip
        for method, e in point["estimates"].items():
            r = crude.get((*grid, method), {})
            out.append(
                {
                    "grid": label,
                    "method": method,
                    "crude": f"{r.get('violations', '')}/{r.get('episodes', '')} "
                    f"[{fmt(r.get('violation_ci_low'))}, {fmt(r.get('violation_ci_high'))}]",
                    **estimate_cells(e),
                }
            )
    return out


def render_study_report(
    study_dir: str | Path, out_dir: str | Path | None = None
) -> dict[str, Path]:
    """Write ``report.html``, ``report.md`` and ``figures/*.png`` for a finished study.

    Returns
    -------
    dict
        ``{"html": path, "markdown": path}``.

    Raises
    ------
    ReportError
        The directory is not a finished study.
    """
    ctx = build_study_context(study_dir)
    out = Path(out_dir) if out_dir is not None else Path(study_dir)
    out.mkdir(parents=True, exist_ok=True)
    for f in ctx["figures"]:
        f.write_png(out / "figures")
    return write_report_files(out, "study", ctx)
