"""The report of an ``avo-verify estimate`` run: ``report.md`` and ``report.html``.

Drawn from ``estimate.json`` alone: the headline estimate (labelled an estimate, with its
interval and how it is built), the crude-Monte-Carlo equivalent, the table of levels or
iterations, and the level plot: for subset simulation the threshold of each level against the
probability of reaching it (the running product of the conditional probabilities, log
scale); for CE-IS the threshold of each adaptive iteration, then the running estimate of the
final stage with its interval; for crude Monte Carlo the running estimate.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt

from avo_verify.estimate import ESTIMATE_JSON

from .figures_svg import Figure

__all__ = ["level_figure", "write_estimate_report"]


def _g(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "n/a"
    return str(v)


def level_figure(doc: dict[str, Any]) -> Figure:
    """The level plot of the module docstring."""

    def draw(ax: plt.Axes) -> None:
        if doc["algorithm"] == "subset":
            runs: dict[int, list[dict[str, Any]]] = {}
            for lv in doc["levels"]:
                runs.setdefault(lv["run"], []).append(lv)
            for i, lvs in runs.items():
                p, xs, ys = 1.0, [], []
                for lv in lvs:
                    p *= lv["conditional_probability"] or 0.0
                    if p > 0:
                        xs.append(lv["threshold"])
                        ys.append(p)
                ax.plot(xs, ys, "o-", alpha=0.7, label=f"run {i}")
            ax.set_yscale("log")
            ax.set_xlabel("level threshold b_j (robustness)")
            ax.set_ylabel("P(robustness <= b_j)")
            ax.axvline(0.0, color="r", lw=1)
            ax.legend(fontsize=7)
        else:
            est = [s for s in doc["iterations"] if s.get("probability")]
            if est:
                ax.plot([s["samples"] for s in est], [s["probability"] for s in est], "o-")
                ax.axhspan(doc["ci_low"] or 0.0, doc["ci_high"] or 0.0, alpha=0.2)
                ax.set_yscale("log")
                ax.set_xlabel("estimation samples")
                ax.set_ylabel("running estimate")
            else:
                # crude Monte Carlo has no levels: a run without a failure has nothing to plot
                th = [s["threshold"] for s in doc["iterations"] if "threshold" in s]
                if th:
                    ax.plot(range(len(th)), th, "o-")
                    ax.set_xlabel("iteration")
                    ax.set_ylabel("level (robustness)")
                else:
                    msg = f"{doc['algorithm']}: no failure, no levels to plot"
                    ax.text(0.5, 0.5, msg, ha="center", va="center", transform=ax.transAxes)
        ax.grid(alpha=0.3)

    return Figure("levels", "Levels", draw, size=(6, 3.5))


def _rows(doc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    key = "levels" if doc["algorithm"] == "subset" else "iterations"
    steps = doc.get(key) or []
    cols = sorted({k for s in steps for k in s}, key=lambda k: (k != "run", k))
    return cols, [[_g(s.get(c)) for c in cols] for s in steps]


def write_estimate_report(directory: str | Path) -> dict[str, Path]:
    """Render ``report.md`` (with ``levels.png``) and ``report.html`` (inline SVG) from
    ``DIR/estimate.json``; returns their paths."""
    d = Path(directory)
    doc = json.loads((d / ESTIMATE_JSON).read_text(encoding="utf-8"))
    fig = level_figure(doc)
    png = fig.write_png(d)
    head = (
        f"Estimated P({doc['property']} robustness < 0) for `{doc['method']}` on "
        f"`{doc['scenario']}`: **{_g(doc['probability'])}** (an estimate, not a bound), "
        f"{doc['confidence']:.0%} interval [{_g(doc['ci_low'])}, {_g(doc['ci_high'])}] "
        f"({doc['interval']}), relative error {_g(doc['relative_error'])}."
    )
    facts = [
        ("algorithm", doc["algorithm"]),
        ("inputs (dimension of u)", doc["input_dimension"]),
        ("simulations", doc["simulations"]),
        ("crude Monte Carlo for the same relative error", doc["crude_equivalent_simulations"]),
        ("variance reduction", doc["variance_reduction"]),
        ("perturbation acceptance probability", doc["acceptance_probability"]),
        ("failing inputs found", doc["failures_found"]),
        ("seed", doc["seed"]),
    ]
    cols, rows = _rows(doc)
    cx = doc["counterexamples"]
    md = [f"# Rare-event estimate: {doc['method']}", "", head, ""]
    md += ["| | |", "|---|---|", *[f"| {k} | {_g(v)} |" for k, v in facts], ""]
    md += [f"![levels]({png})", ""]
    md += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", "Counterexamples (most likely failure first; `avo-verify replay FILE --out DIR`):"]
    md += [f"- `{c}`" for c in cx] or ["- none found"]
    (d / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    e = html.escape
    page = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>Rare-event estimate: {e(doc['method'])}</title></head><body>",
        f"<h1>Rare-event estimate: {e(doc['method'])}</h1>",
        f"<p>{e(head).replace('**', '')}</p><table>",
        *[f"<tr><th>{e(k)}</th><td>{e(_g(v))}</td></tr>" for k, v in facts],
        "</table>",
        fig.svg,
        "<table><tr>" + "".join(f"<th>{e(c)}</th>" for c in cols) + "</tr>",
        *["<tr>" + "".join(f"<td>{e(v)}</td>" for v in r) + "</tr>" for r in rows],
        "</table><h2>Counterexamples</h2><ul>",
        *[f"<li><code>{e(c)}</code></li>" for c in cx],
        "</ul></body></html>",
    ]
    (d / "report.html").write_text("\n".join(page) + "\n", encoding="utf-8")
    return {"markdown": d / "report.md", "html": d / "report.html", "png": d / png}
