"""One scenario, one method: simulate, judge the basic properties, write the files.

``DIR/metrics.json`` (a contract): the per-episode metrics, the properties with their
signed robustness (positive: satisfied with that margin), the scenario and the controller's
parameters. ``DIR/trajectory.csv``: ``t,x,y,psi,tau,mode`` and ``obs{i}_x,obs{i}_y,obs{i}_dist``
per obstacle ``i`` (true states; ``obs{i}_dist`` is the sampled centre distance; empty while a
recorded track is absent).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .contract import min_separation_robustness, no_collision_robustness, reach_goal_robustness
from .controller import Controller
from .jsonio import atomic_write_text, json_ready
from .registry import load_controller
from .scenario import Scenario, resolve_scenario, scenario_to_dict
from .sensing import NoiseConfig, NoisySensor
from .simulator import SimResult, Trajectory, simulate

__all__ = [
    "NO_OBSTACLE_NOTE",
    "RunResult",
    "basic_properties",
    "execute",
    "run_single",
    "trajectory_table",
    "write_run",
    "write_trajectory_csv",
]

NO_OBSTACLE_NOTE = (
    "no obstacle: min_separation and the robustness of min_separation and no_collision are "
    "+inf, written as null; min_separation_time is null and min_separation_obstacle -1"
)
"""The note ``metrics.json`` carries (key ``notes``) for a scenario without obstacles."""


def basic_properties(result: SimResult, b: int = 0) -> dict[str, dict[str, Any]]:
    """The run's pass/fail properties with signed robustness (m).

    ``min_separation``: ``min_t min_i |p_r - p_oi| - C_s`` (continuous minimum);
    ``no_collision``: ``min_i (min_t |p_r - p_oi| - (R_r + R_oi))``;
    ``reach_goal``: ``r_goal - min_t |p_r - p_goal|``.
    """
    sep = float(min_separation_robustness(result)[b])
    col = float(no_collision_robustness(result)[b])
    goal = float(reach_goal_robustness(result)[b])
    return {
        "min_separation": {"holds": bool(sep >= 0.0), "robustness": sep},
        "no_collision": {"holds": bool(col >= 0.0), "robustness": col},
        "reach_goal": {"holds": bool(result.metrics["reached_goal"][b]), "robustness": goal},
    }


@dataclass
class RunResult:
    """One simulated episode: what ``avo-verify run`` writes, held in memory.

    Attributes
    ----------
    scenario : Scenario
    method : str
        The registered name, plugin spec or the controller's ``name``.
    result : SimResult
        The batch of one episode, with its trajectory.
    metrics : dict
        The episode's metrics (:meth:`SimResult.episode_metrics`).
    properties : dict
        :func:`basic_properties`.
    controller : dict
        The controller's own ``describe()`` (empty when it has none).
    sensing : dict
        ``{"noise": ..., "seed": ..., "episode": ...}`` when the run was noisy, else empty.
    out : Path or None
        Where the files were written (None until :func:`write_run`).
    """

    scenario: Scenario
    method: str
    result: SimResult
    metrics: dict[str, Any]
    properties: dict[str, dict[str, Any]]
    controller: dict[str, Any] = field(default_factory=dict)
    sensing: dict[str, Any] = field(default_factory=dict)
    out: Path | None = None

    @property
    def all_hold(self) -> bool:
        """Every property holds."""
        return all(p["holds"] for p in self.properties.values())

    def document(self) -> dict[str, Any]:
        """The content of ``metrics.json`` (JSON-ready: infinities as null)."""
        doc = {
            **self.metrics,
            "properties": self.properties,
            "method": self.method,
            "controller": self.controller,
            "scenario": scenario_to_dict(self.scenario),
            "scenario_source": self.scenario.source,
            "avo_verify_version": __version__,
        }
        if self.sensing:
            doc["sensing"] = self.sensing
        if not self.scenario.n_obstacles:
            doc["notes"] = [NO_OBSTACLE_NOTE]
        return json_ready(doc)

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        m = self.metrics
        ttg = m["time_to_goal"]
        sep = (
            f"  min separation {m['min_separation']:.3f} m at t = {m['min_separation_time']:.1f} s"
            if m["min_separation"] is not None
            else "  min separation: no obstacle (+inf)"
        )
        lines = [
            f"scenario {self.scenario.name or self.scenario.source}, method {self.method}",
            f"{sep} (safety distance {self.scenario.safety.min_separation:g} m)",
            f"  reached goal: {m['reached_goal']}"
            + (f" at t = {ttg:.1f} s" if ttg is not None else ""),
        ]
        for name, p in self.properties.items():
            verdict = "holds" if p["holds"] else "VIOLATED"
            lines.append(f"  {name:15s} {verdict:8s} robustness {p['robustness']:+.6g} m")
        if self.out is not None:
            lines.append(f"  wrote {self.out}")
        return lines


def trajectory_table(traj: Trajectory, b: int = 0) -> tuple[list[str], list[list[float | int]]]:
    """``(header, rows)`` of episode ``b``'s samples while it ran (see the module docstring).

    Values are floats (NaN where ``trajectory.csv`` has an empty cell) except ``mode``.
    """
    rows_k = np.flatnonzero(traj.active[b])
    M = traj.obstacles.shape[2]
    header = ["t", "x", "y", "psi", "tau", "mode"]
    for i in range(M):
        header += [f"obs{i}_x", f"obs{i}_y", f"obs{i}_dist"]
    rows: list[list[float | int]] = []
    nan = math.nan
    for k in rows_k:
        x, y, psi = (float(v) for v in traj.rover[b, k])
        tau = float(traj.tau[b, k])
        row: list[float | int] = [float(traj.t[k]), x, y, psi]
        row += [tau if math.isfinite(tau) else nan, int(traj.mode[b, k])]
        for i in range(M):
            ox, oy = (float(v) for v in traj.obstacles[b, k, i, :2])
            if math.isnan(ox):  # a recorded track that is absent: empty cells
                row += [nan, nan, nan]
                continue
            row += [ox, oy, math.hypot(ox - x, oy - y)]
        rows.append(row)
    return header, rows


def write_trajectory_csv(path: Path, traj: Trajectory, b: int = 0) -> None:
    """Write episode ``b``'s samples (floats with ``repr``, empty cells for NaN)."""
    header, rows = trajectory_table(traj, b)
    mode_col = header.index("mode")
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow(
                [
                    str(v) if j == mode_col else ("" if math.isnan(v) else repr(v))
                    for j, v in enumerate(row)
                ]
            )


def execute(
    scenario: str | Path | Scenario,
    method: str | Controller,
    *,
    noise: NoiseConfig | None = None,
    seed: int = 0,
    episode: int = 0,
) -> RunResult:
    """Simulate one episode in memory (nothing is written).

    Parameters
    ----------
    scenario : path, built-in name or Scenario
    method : str or Controller
        A registered name or ``package.module:attribute`` (loaded fresh), or a controller
        object (used as is; ``metrics.json`` names it by its ``name`` attribute).
    noise : NoiseConfig, optional
        Noisy sensing through the Kalman tracker; None (or all-zero noise) senses perfectly.
    seed, episode : int
        The sensor's numbers are those of episode ``episode`` of a campaign seeded ``seed``
        (``SeedSequence([seed, episode])``), so a noisy run here reproduces that episode.

    Raises
    ------
    ScenarioError, UnknownController, ControllerError
        Bad input (the CLI exits 2).
    """
    sc = scenario if isinstance(scenario, Scenario) else resolve_scenario(scenario)
    if isinstance(method, str):
        name, controller = method, load_controller(method)
    else:
        name, controller = str(getattr(method, "name", type(method).__name__)), method
    sensing: dict[str, Any] = {}
    if noise is not None and not noise.is_perfect:
        sensor = NoisySensor(noise, int(seed))
        result = simulate(
            sc, controller, sensor=sensor, seeds=np.array([episode], dtype=np.int64), record=True
        )
        sensing = {"noise": noise.to_dict(), "seed": int(seed), "episode": int(episode)}
    else:
        result = simulate(sc, controller, record=True)
    describe = getattr(controller, "describe", None)
    return RunResult(
        sc,
        name,
        result,
        result.episode_metrics(0),
        basic_properties(result),
        controller=describe() if callable(describe) else {},
        sensing=sensing,
    )


def write_run(run: RunResult, out: Path) -> RunResult:
    """Write ``metrics.json`` and ``trajectory.csv`` of ``run`` into ``out`` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "metrics.json", json.dumps(run.document(), indent=2) + "\n")
    assert run.result.trajectory is not None
    write_trajectory_csv(out / "trajectory.csv", run.result.trajectory)
    run.out = out
    return run


def run_single(
    scenario: str | Path | Scenario,
    method: str | Controller,
    out: Path,
    *,
    noise: NoiseConfig | None = None,
    seed: int = 0,
) -> RunResult:
    """Simulate one episode (:func:`execute`) and write its files into ``out``
    (:func:`write_run`)."""
    return write_run(execute(scenario, method, noise=noise, seed=seed), out)
