"""Comparative figures for reports, rendered to inline SVG (and PNG for Markdown).

Every figure is drawn from the numbers it illustrates (the campaign's episodes or a replayed
representative episode); none is decoration. SVG ids are made deterministic
(``svg.hashsalt``) so the same campaign renders to the same bytes.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, FancyArrow

from avo_verify.scenario import Scenario

__all__ = [
    "Figure",
    "compute_time_figure",
    "ecdf_figure",
    "rates_figure",
    "scenario_figure",
]

plt.rcParams["svg.hashsalt"] = "avo-verify"
plt.rcParams["svg.fonttype"] = "none"  # text stays text (selectable, small files)


class Figure:
    """A drawn figure: inline SVG text for HTML and a PNG file for Markdown."""

    def __init__(
        self,
        name: str,
        title: str,
        draw: Callable[[plt.Axes], None],
        size: tuple[float, float] = (7, 4),
    ) -> None:
        self.name, self.title = name, title
        self.png_name = f"{name}.png"
        fig, ax = plt.subplots(figsize=size, dpi=100)
        draw(ax)
        fig.tight_layout()
        buf = io.StringIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
        svg = buf.getvalue()
        self.svg = svg[svg.index("<svg") :]
        png = io.BytesIO()
        fig.savefig(png, format="png")
        self.png = png.getvalue()
        plt.close(fig)

    def write_png(self, directory: Path) -> str:
        """Write ``NAME.png`` into ``directory``; return its file name."""
        directory.mkdir(parents=True, exist_ok=True)
        (directory / self.png_name).write_bytes(self.png)
        return self.png_name


def scenario_figure(scenario: Scenario) -> Figure:
    """The scenario to scale: start, heading, waypoint, obstacles with velocity arrows."""

    def draw(ax: plt.Axes) -> None:
        r = scenario.rover
        ax.add_patch(Circle(r.position, r.radius, color="k", alpha=0.6))
        hx, hy = np.cos(r.heading), np.sin(r.heading)
        span = max(
            10.0,
            float(np.hypot(*np.subtract(scenario.goal.position, r.position))),
        )
        ax.add_patch(
            FancyArrow(
                *r.position, hx * span * 0.08, hy * span * 0.08, width=span * 0.004, color="k"
            )
        )
        ax.plot(*scenario.goal.position, "g*", ms=14, label="waypoint")
        ax.plot(
            [r.position[0], scenario.goal.position[0]],
            [r.position[1], scenario.goal.position[1]],
            "k:",
            lw=0.8,
            label="LOS at t = 0",
        )
        for i, o in enumerate(scenario.obstacles):
            vx, vy = o.velocity
            ax.add_patch(Circle(o.position, o.radius, color=f"C{i % 10}", alpha=0.6))
            ax.add_patch(
                Circle(
                    o.position,
                    scenario.safety.min_separation,
                    fill=False,
                    color=f"C{i % 10}",
                    ls=":",
                    lw=0.8,
                )
            )
            t = 600.0  # arrow: 10 minutes of motion
            ax.add_patch(
                FancyArrow(
                    *o.position,
                    vx * t,
                    vy * t,
                    width=span * 0.003,
                    color=f"C{i % 10}",
                    length_includes_head=True,
                )
            )
            ax.annotate(str(i), o.position, textcoords="offset points", xytext=(4, 4), fontsize=8)
        _draw_tracks(ax, scenario, len(scenario.obstacles) + len(scenario.agents))
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(
            "Scenario to scale (arrows: 10 min of obstacle motion; dotted: C_s"
            + (
                "\ntracks: recorded path, o appears, x leaves (present, s)"
                if scenario.tracks
                else ""
            )
            + ")"
        )
        ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)

    return Figure("scenario", "Scenario", draw, size=(7, 5))


def _draw_tracks(ax: plt.Axes, scenario: Scenario, first: int) -> None:
    """Recorded paths (solid), where each appears (o) and leaves (x), with the times (s)."""
    for j, tr in enumerate(scenario.tracks):
        color = f"C{(first + j) % 10}"
        p, tau = tr.scenario_xy(), tr.scenario_times()
        ax.plot(p[:, 0], p[:, 1], "-", color=color, lw=1.2, label=f"{first + j}: track {tr.id}")
        ax.plot(*p[0], "o", color=color, ms=5)
        ax.plot(*p[-1], "x", color=color, ms=6)
        ax.annotate(
            f"{first + j}: {tau[0]:.4g}-{tau[-1]:.4g} s",
            p[0],
            textcoords="offset points",
            xytext=(4, 4),
            fontsize=7,
        )
        now = tr.position_at(0.0)
        if now is not None:
            ax.add_patch(Circle(now, tr.radius, color=color, alpha=0.6))


def ecdf_figure(min_sep: Mapping[str, np.ndarray], safety: float) -> Figure:
    """Empirical CDF of the minimum separation per method, with ``C_s`` marked (episodes
    without obstacles, separation ``+inf``, are left out; with none left the plot says so)."""

    def draw(ax: plt.Axes) -> None:
        drawn = 0
        for name, x in min_sep.items():
            x = np.sort(np.asarray(x, dtype=float)[np.isfinite(x)])
            if x.size:
                drawn += 1
                ax.step(x, np.arange(1, x.size + 1) / x.size, where="post", label=name)
        if not drawn:  # no obstacle in any episode: every separation is +inf
            ax.text(0.5, 0.5, "no obstacle: every separation is +inf", ha="center",
                    transform=ax.transAxes)  # fmt: skip
        ax.axvline(safety, color="r", ls="--", label=f"C_s = {safety:g} m")
        ax.set_xlabel("minimum separation over the episode (m)")
        ax.set_ylabel("fraction of episodes")
        ax.set_ylim(0, 1.02)
        ax.set_title("Distribution of the minimum separation (ECDF)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    return Figure("ecdf_min_separation", "Minimum separation", draw)


def rates_figure(rows: Sequence[Mapping], confidence: float) -> Figure:
    """Violation, collision and success rates with their Clopper-Pearson intervals."""
    kinds = (
        ("violation", "violation of C_s"),
        ("collision", "collision"),
        ("success", "goal reached"),
    )

    def draw(ax: plt.Axes) -> None:
        n = len(rows)
        width = 0.8 / len(kinds)
        for j, (key, label) in enumerate(kinds):
            rate = np.array([r[f"{key}_rate"] for r in rows])
            lo = np.array([r[f"{key}_ci"][0] for r in rows])
            hi = np.array([r[f"{key}_ci"][1] for r in rows])
            x = np.arange(n) + (j - 1) * width
            ax.bar(x, rate, width, label=label, color=f"C{j}", alpha=0.8)
            ax.errorbar(x, rate, yerr=[rate - lo, hi - rate], fmt="none", ecolor="k", capsize=3)
        ax.set_xticks(np.arange(n), [r["method"] for r in rows], rotation=20)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("rate")
        ax.set_title(f"Rates with {100 * confidence:g} % Clopper-Pearson intervals")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")

    return Figure("rates", "Rates", draw)


def compute_time_figure(rows: Sequence[Mapping]) -> Figure:
    """Per-step controller compute time per method: median and p99 (wall clock, log scale)."""

    def draw(ax: plt.Axes) -> None:
        names = [r["method"] for r in rows]
        med = [r["compute_median_us"] or np.nan for r in rows]
        p99 = [r["compute_p99_us"] or np.nan for r in rows]
        x = np.arange(len(rows))
        ax.bar(x - 0.2, med, 0.4, label="median")
        ax.bar(x + 0.2, p99, 0.4, label="p99")
        ax.set_yscale("log")
        ax.set_xticks(x, names, rotation=20)
        ax.set_ylabel("us per step per episode (wall clock)")
        ax.set_title("Controller compute time per step")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y", which="both")

    return Figure("compute_time", "Compute time", draw)
