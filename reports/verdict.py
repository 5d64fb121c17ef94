"""The verdict a comparison opens with: one ranked table and one safety-against-efficiency figure.

Every number comes from ``summary.json`` (rates with their Clopper-Pearson intervals, the
severity and efficiency distributions, the Holm-adjusted paired tests) and the episodes
(the time to goal's median interval). The ranking rule is stated in the page: methods are
ordered by their point estimates of the collision rate, then the violation rate, then the
mean violation depth, then the success rate (higher first), then the median time to goal; an
order of point estimates is not a significance statement, so each cell whose paired test
against the reference is significant after Holm carries a mark and the direction.

The median's interval is the distribution-free one from order statistics: the ranks ``k`` and
``n - k + 1`` with the largest ``k`` such that ``2 P(Binomial(n, 1/2) <= k - 1) <= 1 -
confidence``, which covers the median with probability at least ``confidence`` for any
continuous distribution (exact binomial tail, :mod:`scipy.stats`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .figures_svg import Figure

__all__ = ["RANK_RULE", "median_interval", "safety_efficiency_figure", "verdict_rows"]

RANK_RULE = (
    "Ranked by point estimates: collision rate, then violation rate, then mean violation "
    "depth (lower first), then success rate (higher first), then median time to goal. "
    "A mark † after a number: its paired test against the reference is significant after "
    "Holm at the stated confidence (worse or better: the direction against the reference)."
)


def median_interval(x: np.ndarray, confidence: float) -> tuple[float, float, float]:
    """Distribution-free interval of the median of ``x`` (finite values): ``(low, high,
    coverage)``; NaN bounds when ``x`` is too short for any interval at ``confidence``."""
    from scipy.stats import binom  # slow import: only for reports

    x = np.sort(np.asarray(x, dtype=float)[np.isfinite(x)])
    n = x.size
    alpha = 1.0 - confidence
    best = 0
    for k in range(1, n // 2 + 1):
        if 2.0 * binom.cdf(k - 1, n, 0.5) <= alpha:
            best = k
        else:
            break
    if best == 0:
        return math.nan, math.nan, math.nan
    coverage = 1.0 - 2.0 * float(binom.cdf(best - 1, n, 0.5))
    return float(x[best - 1]), float(x[n - best]), coverage


def _pct(x: float) -> str:
    return f"{100.0 * x:.3g} %"


def _num(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{float(x):.{digits}g}"


def _mark(pair: Mapping[str, Any] | None, test: str, alpha: float, worse_if: str) -> str:
    """`` †worse`` / `` †better`` when ``test`` of ``pair`` is significant after Holm."""
    t = (pair or {}).get(test)
    if not t or t.get("pvalue_holm") is None or not t["pvalue_holm"] < alpha:
        return ""
    if "b01" in t:  # McNemar: b01 = the reference fine and the method failed
        worse = t["b01"] > t["b10"]
    else:  # Wilcoxon on reference minus method
        d = t.get("median_difference", 0.0)
        worse = d > 0 if worse_if == "smaller" else d < 0
    return f" †{'worse' if worse else 'better'} (p_Holm {t['pvalue_holm']:.2g})"


def verdict_rows(
    summary: Mapping[str, Any],
    methods: Sequence[str],
    episodes: Mapping[str, Mapping[str, np.ndarray]],
) -> list[dict[str, Any]]:
    """The verdict table's rows, ranked (see the module docstring); every entry a string
    except ``rank``, ``method`` and the numbers the figure draws (``violation_rate``,
    ``violation_ci``, ``ttg_median``, ``ttg_ci``)."""
    conf = float(summary["confidence"])
    alpha = 1.0 - conf
    pairs = {p["method"]: p for p in summary.get("pairs", [])}
    rows = []
    for m in methods:
        s = summary["methods"][m]
        n = s["episodes"]
        pair = pairs.get(m)
        reached = np.asarray(episodes[m]["reached_goal"], dtype=bool)
        ttg = np.asarray(episodes[m]["time_to_goal"], dtype=float)[reached]
        lo, hi, _ = median_interval(ttg, conf)
        med = float(np.median(ttg)) if ttg.size else math.nan
        depth = s.get("violation_depth") or {}
        inside = s.get("time_inside_cs") or {}
        eff = s.get("path_efficiency") or {}
        cpa = s.get("cpa_relative_speed") or {}
        rows.append(
            {
                "method": m,
                "sort": (
                    s["collision_rate"],
                    s["violation_rate"],
                    depth.get("mean") or 0.0,
                    -s["success_rate"],
                    med if math.isfinite(med) else math.inf,
                ),
                "violation_rate": s["violation_rate"],
                "violation_ci": s["violation_ci"],
                "ttg_median": med,
                "ttg_ci": (lo, hi),
                "violations": (
                    f"{s['violations']}/{n} = {_pct(s['violation_rate'])} "
                    f"[{_pct(s['violation_ci'][0])}, {_pct(s['violation_ci'][1])}]"
                    + _mark(pair, "mcnemar_violations", alpha, "")
                ),
                "collisions": (
                    f"{s['collisions']}/{n} = {_pct(s['collision_rate'])} "
                    f"[{_pct(s['collision_ci'][0])}, {_pct(s['collision_ci'][1])}]"
                ),
                "depth": f"{_num(depth.get('mean'), 3)} / {_num(depth.get('max'), 3)}",
                "inside": _num(inside.get("mean"), 3),
                "cpa_speed": _num(cpa.get("median"), 3),
                "min_sep": (
                    _num((s.get("min_separation") or {}).get("min"), 4)
                    + _mark(pair, "wilcoxon_min_separation", alpha, "smaller")
                ),
                "success": (
                    f"{s['reached']}/{n} = {_pct(s['success_rate'])} "
                    f"[{_pct(s['success_ci'][0])}, {_pct(s['success_ci'][1])}]"
                    + _mark(pair, "mcnemar_reached_goal", alpha, "")
                ),
                "ttg": (
                    f"{_num(med, 5)} [{_num(lo, 5)}, {_num(hi, 5)}]"
                    + _mark(pair, "wilcoxon_time_to_goal", alpha, "larger")
                ),
                "efficiency": _num(eff.get("median"), 3),
            }
        )
    rows.sort(key=lambda r: r["sort"])
    for i, r in enumerate(rows, 1):
        r["rank"] = i
    return rows


def safety_efficiency_figure(rows: Sequence[Mapping[str, Any]], confidence: float) -> Figure:
    """Each method a point: median time to goal (its distribution-free interval) against the
    violation rate (its Clopper-Pearson interval)."""
    import matplotlib.pyplot as plt  # noqa: F401  (figures_svg set the backend)

    def draw(ax: Any) -> None:
        drawn = 0
        for i, r in enumerate(rows):
            x, (xl, xh) = r["ttg_median"], r["ttg_ci"]
            y, (yl, yh) = r["violation_rate"], r["violation_ci"]
            color = f"C{i % 10}"
            if not math.isfinite(x):
                ax.annotate(f"{r['method']}: never reached", (0.02, 0.96 - 0.05 * i),
                            xycoords="axes fraction", fontsize=8, color=color)  # fmt: skip
                continue
            drawn += 1
            xerr = [[x - xl], [xh - x]] if math.isfinite(xl) else None
            ax.errorbar(x, y, xerr=xerr, yerr=[[y - yl], [yh - y]], fmt="o", color=color,
                        capsize=3, label=r["method"])  # fmt: skip
            ax.annotate(r["method"], (x, y), textcoords="offset points", xytext=(5, 5),
                        fontsize=8, color=color)  # fmt: skip
        ax.set_xlabel("median time to goal (s), reached episodes; bars: distribution-free CI")
        ax.set_ylabel("violation rate of C_s; bars: Clopper-Pearson")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(
            f"Safety against efficiency ({100 * confidence:g} % intervals; lower left is better)"
        )
        if drawn:
            ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)

    return Figure("safety_efficiency", "Safety against efficiency", draw, size=(7, 4.5))
