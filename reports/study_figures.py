"""The figures of a study report: curves along each swept key with interval bands, the
minimum-separation quantiles with ``C_s``, and heatmaps for 2-D grids.

Each figure is a panel grid (small multiples): one panel per combination of the other grid
axes (the scenario and the other keys' values), every method a curve in the same colour in
every panel. Drawn from the rows given (``study.csv`` read back, and the success intervals
of ``summary.json``); nothing is recomputed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .figures_svg import Figure

__all__ = ["heatmap_figure", "rate_figure", "separation_figure"]

_RATE_LABEL = {
    "violation": "violation rate (min separation < C_s)",
    "collision": "collision rate",
    "success": "success rate (goal reached)",
}


def _panels(ax: plt.Axes, n: int) -> tuple[plt.Figure, list[plt.Axes]]:
    """Replace the figure's single axes with ``n`` panels (at most 4 per row)."""
    fig = ax.figure
    assert isinstance(fig, plt.Figure)  # a SubFigure has no set_size_inches
    ax.remove()
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig.set_size_inches(3.4 * cols + 1.6, 2.7 * rows + 0.6)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for extra in axes[n:]:
        extra.remove()
    return fig, list(axes[:n])


def _context_title(ctx: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{v}" for k, v in ctx.items())


def _style(a: plt.Axes, ctx: Mapping[str, Any], key: str, ylabel: str) -> None:
    a.set_title(_context_title(ctx), fontsize=8)
    a.set_xlabel(key, fontsize=8)
    a.set_ylabel(ylabel, fontsize=8)
    a.tick_params(labelsize=7)
    a.grid(alpha=0.3)


def _finish(fig: plt.Figure, handles: Sequence[Any], labels: Sequence[str], title: str) -> None:
    """One legend for every panel (top) and the caption line (bottom)."""
    fig.legend(handles, list(labels), loc="upper center", ncol=min(len(labels), 8), fontsize=8,
               bbox_to_anchor=(0.5, 1.0), frameon=False)  # fmt: skip
    fig.suptitle(title, fontsize=9, y=0.0, va="bottom")


def _curves(
    ax: plt.Axes,
    lines: Sequence[tuple[Mapping[str, Any], Sequence[Mapping[str, Any]]]],
    methods: Sequence[str],
    key: str,
    ylabel: str,
    caption: str,
    curve: Callable[[plt.Axes, np.ndarray, Sequence[Mapping[str, Any]], str, str], Any],
    after: Callable[[plt.Axes, np.ndarray, Sequence[Mapping[str, Any]]], Any],
) -> None:
    """One panel per line: ``curve(a, x, points, method, colour)`` for every method (it
    returns the legend handle), then ``after(a, x, points)``, the panel style, and one legend
    and ``caption`` for the figure."""
    fig, axes = _panels(ax, len(lines))
    handles = []
    for a, (ctx, pts) in zip(axes, lines, strict=True):
        x = np.array([p["x"] for p in pts], dtype=float)
        handles = [curve(a, x, pts, m, f"C{j % 10}") for j, m in enumerate(methods)]
        after(a, x, pts)
        _style(a, ctx, key, ylabel)
    _finish(fig, handles, methods, caption)


def rate_figure(
    name: str,
    key: str,
    rate: str,
    lines: Sequence[tuple[Mapping[str, Any], Sequence[Mapping[str, Any]]]],
    methods: Sequence[str],
    confidence: float,
) -> Figure:
    """One rate against ``key``: per panel (a line of the grid) every method's curve and its
    two-sided Clopper-Pearson band.

    ``lines`` is ``(context, points)`` with each point a mapping ``{"x": value, method:
    {"rate", "low", "high"}}`` in increasing ``x``.
    """

    def curve(a: plt.Axes, x: np.ndarray, pts: Sequence[Mapping[str, Any]], m: str, c: str) -> Any:
        y = np.array([p[m]["rate"] for p in pts], dtype=float)
        lo = np.array([p[m]["low"] for p in pts], dtype=float)
        hi = np.array([p[m]["high"] for p in pts], dtype=float)
        (h,) = a.plot(x, y, "o-", color=c, ms=3, lw=1.2)
        a.fill_between(x, lo, hi, color=c, alpha=0.15, lw=0)
        return h

    def draw(ax: plt.Axes) -> None:
        band = f"bands: {100 * confidence:g} % Clopper-Pearson"
        _curves(ax, lines, methods, key, rate, f"{_RATE_LABEL[rate]} vs {key}; {band}", curve,
                lambda a, x, pts: a.set_ylim(-0.02, 1.02))  # fmt: skip

    return Figure(f"study_{_slug(key)}_{rate}", f"{_RATE_LABEL[rate]} against {key}", draw)


def separation_figure(
    key: str,
    lines: Sequence[tuple[Mapping[str, Any], Sequence[Mapping[str, Any]]]],
    methods: Sequence[str],
) -> Figure:
    """Minimum-separation quantiles (min dotted, p05 dashed, median solid) against ``key``,
    with ``C_s`` of each point drawn in red.

    Each point of ``lines`` is ``{"x", "cs", method: {"min", "p05", "median"}}``.
    """

    def curve(a: plt.Axes, x: np.ndarray, pts: Sequence[Mapping[str, Any]], m: str, c: str) -> Any:
        (h,) = a.plot(x, [p[m]["median"] for p in pts], "-", color=c, lw=1.2)
        a.plot(x, [p[m]["p05"] for p in pts], "--", color=c, lw=0.9)
        a.plot(x, [p[m]["min"] for p in pts], ":", color=c, lw=0.9)
        return h

    def draw(ax: plt.Axes) -> None:
        _curves(ax, lines, methods, key, "min separation (m)",
                f"minimum separation vs {key}: median (solid), p05 (dashed), min (dotted); "
                "red: C_s", curve,
                lambda a, x, pts: a.plot(x, [p["cs"] for p in pts], color="r", lw=1.4,
                                         drawstyle="default"))  # fmt: skip

    return Figure(f"study_{_slug(key)}_separation", f"minimum separation against {key}", draw)


def heatmap_figure(
    name: str,
    title: str,
    xkey: str,
    ykey: str,
    xs: Sequence[float],
    ys: Sequence[float],
    grids: Mapping[str, np.ndarray],
) -> Figure:
    """Violation rate per method over a 2-D grid: one heatmap panel per method (colour 0 to 1,
    viridis), the rate written in each cell (``grids[method]`` has shape ``(len(ys), len(xs))``)."""

    def draw(ax: plt.Axes) -> None:
        fig, axes = _panels(ax, len(grids))
        for a, (m, g) in zip(axes, grids.items(), strict=True):
            a.imshow(g, origin="lower", vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
            a.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
            a.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
            a.set_xlabel(xkey, fontsize=8)
            a.set_ylabel(ykey, fontsize=8)
            a.set_title(m, fontsize=9)
            for iy in range(len(ys)):
                for ix in range(len(xs)):
                    v = g[iy, ix]
                    a.text(ix, iy, f"{v:.2f}", ha="center", va="center", fontsize=7,
                           color="w" if v < 0.5 else "k")  # fmt: skip
        fig.suptitle(title, fontsize=9)

    return Figure(name, title, draw)


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s)
