"""The paper's Figs. 4-6 for one episode, drawn with matplotlib (Agg, no display needed).

- Fig. 4, :func:`plot_paths`: the rover's and the obstacles' paths to scale, the start, the
  waypoint, each body drawn at the time of the minimum separation. A recorded track is drawn
  whole (thin: its recorded path; dashed: the part the episode saw), marked where it appears
  (o) and leaves (x).
- Fig. 5, :func:`plot_distances`: centre distance to each obstacle over time, with the safety
  distance ``C_s`` and the collision distances drawn; a recorded track's curve exists only
  while it is present (its presence interval is in the legend).
- Fig. 6, :func:`plot_heading`: the heading ``psi`` and the command ``tau`` over time (deg),
  with the avoidance-mode intervals shaded.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from avo_verify.scenario import Scenario
from avo_verify.simulator import SimResult

__all__ = ["plot_distances", "plot_heading", "plot_paths", "write_run_figures"]


def _rows(result: SimResult, b: int) -> np.ndarray:
    assert result.trajectory is not None, "figures need a recorded trajectory"
    return np.flatnonzero(result.trajectory.active[b])


def plot_paths(result: SimResult, scenario: Scenario, ax: plt.Axes, b: int = 0) -> None:
    """Fig. 4: paths of the rover and the obstacles (m, equal axes)."""
    tr = result.trajectory
    assert tr is not None, "figures need a recorded trajectory"
    k = _rows(result, b)
    ax.plot(tr.rover[b, k, 0], tr.rover[b, k, 1], "k-", lw=2, label="rover")
    t_min = result.metrics["min_separation_time"][b]  # NaN without obstacles: the last sample
    j = int(np.clip(np.searchsorted(tr.t[k], t_min), 0, k.size - 1)) if np.isfinite(t_min) else -1
    kk = k[j]
    radii = result.batch.obstacle_radii[b]
    n_cv = len(scenario.obstacles) + len(scenario.agents)  # the rows before the tracks
    for i in range(tr.obstacles.shape[2]):
        (line,) = ax.plot(
            tr.obstacles[b, k, i, 0], tr.obstacles[b, k, i, 1], "--", label=_label(scenario, i)
        )
        ax.plot(*tr.obstacles[b, k[0], i, :2], "o", color=line.get_color(), ms=4)
        if i >= n_cv:
            track = scenario.tracks[i - n_cv]
            p = track.scenario_xy()
            ax.plot(p[:, 0], p[:, 1], "-", color=line.get_color(), lw=0.6, alpha=0.6)
            ax.plot(*p[0], "o", color=line.get_color(), ms=5, mfc="none")
            ax.plot(*p[-1], "x", color=line.get_color(), ms=6)
        if np.isnan(tr.obstacles[b, kk, i, 0]):
            continue  # absent at the time of the minimum
        ax.add_patch(
            Circle(tuple(tr.obstacles[b, kk, i, :2]), radii[i], color=line.get_color(), alpha=0.5)
        )
        ax.add_patch(
            Circle(
                tuple(tr.obstacles[b, kk, i, :2]),
                scenario.safety.min_separation,
                fill=False,
                color=line.get_color(),
                lw=0.8,
                ls=":",
            )
        )
    ax.add_patch(Circle(tuple(tr.rover[b, kk, :2]), scenario.rover.radius, color="k", alpha=0.5))
    ax.plot(*scenario.rover.position, "ks", label="start")
    ax.add_patch(Circle(scenario.goal.position, scenario.goal.radius, color="g", alpha=0.6))
    ax.plot(*scenario.goal.position, "g*", ms=12, label="waypoint")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"Paths (bodies at t = {t_min:.0f} s, minimum separation)"
        if np.isfinite(t_min)
        else "Paths (no obstacle; rover at the end)"
    )
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)


def _label(scenario: Scenario, i: int) -> str:
    n_cv = len(scenario.obstacles)
    if i < n_cv:
        return f"obstacle {i}"
    if i < n_cv + len(scenario.agents):  # reactive agents (avo_verify.agents)
        a = scenario.agents[i - n_cv]
        return f"obstacle {i} (agent, {a.policy}{'' if a.sees_rover else ', blind'})"
    n_cv += len(scenario.agents)
    tr = scenario.tracks[i - n_cv]
    tau = tr.scenario_times()
    return f"obstacle {i} (track {tr.id}, present {tau[0]:.4g}-{tau[-1]:.4g} s)"


def plot_distances(result: SimResult, scenario: Scenario, ax: plt.Axes, b: int = 0) -> None:
    """Fig. 5: centre distance to each obstacle (m) over time (s)."""
    tr = result.trajectory
    assert tr is not None, "figures need a recorded trajectory"
    k = _rows(result, b)
    for i in range(tr.obstacles.shape[2]):
        d = np.hypot(*(tr.obstacles[b, k, i, :2] - tr.rover[b, k, :2]).T)
        ax.plot(tr.t[k], d, label=_label(scenario, i))
    ax.axhline(scenario.safety.min_separation, color="r", ls="--", label="safety distance $C_s$")
    radii = {scenario.rover.radius + r for r in result.batch.obstacle_radii[b]}
    for r in sorted(radii):
        ax.axhline(r, color="k", ls=":", lw=0.8)
    if tr.obstacles.shape[2]:
        ax.plot(
            result.metrics["min_separation_time"][b],
            result.metrics["min_separation"][b],
            "rv",
            label=f"min {result.metrics['min_separation'][b]:.2f} m (continuous)",
        )
    else:
        ax.text(0.5, 0.5, "no obstacle: separation +inf", ha="center", transform=ax.transAxes)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_ylim(bottom=0)
    ax.set_title("Distance to the obstacles")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_heading(result: SimResult, scenario: Scenario, ax: plt.Axes, b: int = 0) -> None:
    """Fig. 6: heading and heading command (deg) over time (s)."""
    tr = result.trajectory
    assert tr is not None, "figures need a recorded trajectory"
    k = _rows(result, b)
    ax.plot(tr.t[k], np.degrees(tr.rover[b, k, 2]), "k-", label=r"heading $\psi$")
    ax.step(
        tr.t[k],
        np.degrees(tr.tau[b, k]),
        where="post",
        color="tab:blue",
        lw=0.8,
        label=r"command $\tau$",
    )
    avoid = tr.mode[b, k] == 1
    if avoid.any():
        ax.fill_between(
            tr.t[k],
            0,
            1,
            where=avoid,
            step="post",
            transform=ax.get_xaxis_transform(),
            color="orange",
            alpha=0.2,
            label="avoidance mode",
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("angle (deg)")
    ax.set_title("Heading and command")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def write_run_figures(
    result: SimResult, scenario: Scenario, out: Path, title: str = ""
) -> list[Path]:
    """Write ``fig4_paths.png``, ``fig5_distances.png``, ``fig6_heading.png`` into ``out``."""
    paths = []
    for name, fn, size in (
        ("fig4_paths.png", plot_paths, (7, 6)),
        ("fig5_distances.png", plot_distances, (7, 4)),
        ("fig6_heading.png", plot_heading, (7, 4)),
    ):
        fig, ax = plt.subplots(figsize=size, dpi=110)
        fn(result, scenario, ax)
        if title:
            fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        p = out / name
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths
