"""One scenario, one method: simulate, judge the basic properties, write the files.

``DIR/metrics.json`` (DESIGN section 11): the per-episode metrics, the properties with their
signed robustness (positive: satisfied with that margin), the scenario and the controller's
parameters. ``DIR/trajectory.csv``: ``t,x,y,psi,tau,mode`` and ``obs{i}_x,obs{i}_y,obs{i}_dist``
per obstacle ``i`` (true states; ``obs{i}_dist`` is the sampled centre distance).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .contract import min_separation_robustness, no_collision_robustness, reach_goal_robustness
from .controller import Controller
from .jsonio import json_ready
from .registry import load_controller
from .scenario import Scenario, resolve_scenario, scenario_to_dict
from .simulator import SimResult, Trajectory, simulate

__all__ = ["RunResult", "basic_properties", "run_single", "write_trajectory_csv"]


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
    """What ``avo-verify run`` produced."""

    scenario: Scenario
    method: str
    result: SimResult
    metrics: dict[str, Any]
    properties: dict[str, dict[str, Any]]
    out: Path

    @property
    def all_hold(self) -> bool:
        """Every property holds."""
        return all(p["holds"] for p in self.properties.values())

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        m = self.metrics
        ttg = m["time_to_goal"]
        lines = [
            f"scenario {self.scenario.name or self.scenario.source}, method {self.method}",
            f"  min separation {m['min_separation']:.3f} m at t = {m['min_separation_time']:.1f} s"
            f" (safety distance {self.scenario.safety.min_separation:g} m)",
            f"  reached goal: {m['reached_goal']}"
            + (f" at t = {ttg:.1f} s" if ttg is not None else ""),
        ]
        for name, p in self.properties.items():
            verdict = "holds" if p["holds"] else "VIOLATED"
            lines.append(f"  {name:15s} {verdict:8s} robustness {p['robustness']:+.6g} m")
        lines.append(f"  wrote {self.out}")
        return lines


def write_trajectory_csv(path: Path, traj: Trajectory, b: int = 0) -> None:
    """Write episode ``b``'s samples while it ran (see module docstring for columns)."""
    rows = np.flatnonzero(traj.active[b])
    M = traj.obstacles.shape[2]
    header = ["t", "x", "y", "psi", "tau", "mode"]
    for i in range(M):
        header += [f"obs{i}_x", f"obs{i}_y", f"obs{i}_dist"]
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k in rows:
            x, y, psi = traj.rover[b, k]
            row: list[Any] = [
                repr(float(traj.t[k])),
                repr(float(x)),
                repr(float(y)),
                repr(float(psi)),
            ]
            tau = traj.tau[b, k]
            row += ["" if not np.isfinite(tau) else repr(float(tau)), int(traj.mode[b, k])]
            for i in range(M):
                ox, oy = traj.obstacles[b, k, i, :2]
                row += [repr(float(ox)), repr(float(oy)), repr(float(math.hypot(ox - x, oy - y)))]
            w.writerow(row)


def run_single(
    scenario: str | Path | Scenario,
    method: str | Controller,
    out: Path,
) -> RunResult:
    """Simulate one episode and write ``metrics.json`` and ``trajectory.csv`` into ``out``.

    Parameters
    ----------
    scenario : path, built-in name or Scenario
    method : str or Controller
        A registered name or ``package.module:attribute`` (loaded fresh), or a controller
        object (used as is; ``metrics.json`` names it by its ``name`` attribute).
    out : path
        Output directory (created).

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
    result = simulate(sc, controller, record=True)
    metrics = result.episode_metrics(0)
    props = basic_properties(result)
    out.mkdir(parents=True, exist_ok=True)
    describe = getattr(controller, "describe", None)
    doc = {
        **metrics,
        "properties": props,
        "method": name,
        "controller": describe() if callable(describe) else {},
        "scenario": scenario_to_dict(sc),
        "scenario_source": sc.source,
        "avo_verify_version": __version__,
    }
    (out / "metrics.json").write_text(
        json.dumps(json_ready(doc), indent=2) + "\n", encoding="utf-8"
    )
    assert result.trajectory is not None
    write_trajectory_csv(out / "trajectory.csv", result.trajectory)
    return RunResult(sc, name, result, metrics, props, out)
