"""The ``cbf`` filter on the paper's constant-speed rover against a rover that can brake.

For each built-in named (default ``head-on``, ``overtaking``, ``crossing``), one noise-free
episode of: ``cbf`` on the constant-speed rover; the same scenario with
``rover.model = "unicycle"`` (``max_speed`` = the scenario's speed, ``accel_max`` =
``--accel-max``) and ``cbf`` with ``brake = "after"`` (steer, then brake for the slack: the
default) and ``brake = "first"`` (brake, then steer). Records the minimum separation against
``C_s``, whether the goal was reached and when, the path length, the largest distance from the
start-goal line (how far it swerved), the slack steps and the lowest speed.

Usage::

    python benchmarks/braking_cbf.py --json benchmarks/results/braking-cbf.json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from avo_verify.scenario import Scenario, resolve_scenario
from avo_verify.simulator import simulate
from comparators.cbf import CBFQP


def braking(s: Scenario, accel_max: float) -> Scenario:
    """``s`` with a rover that can brake (top speed: the scenario's speed)."""
    rover = replace(s.rover, model="unicycle", max_speed=s.rover.speed, accel_max=accel_max)
    return replace(s, rover=rover)


def row(s: Scenario, brake: str) -> dict:
    """One episode's figures."""
    res = simulate(s, CBFQP(brake=brake), record=True)
    tr = res.trajectory
    assert tr is not None
    m = res.metrics
    (x0, y0), (gx, gy) = s.rover.position, s.goal.position
    n = np.hypot(gx - x0, gy - y0)
    xy = tr.rover[0, tr.active[0], :2]
    off = np.abs((gx - x0) * (xy[:, 1] - y0) - (gy - y0) * (xy[:, 0] - x0)) / n
    steps = np.diff(xy, axis=0)
    speeds = np.hypot(steps[:, 0], steps[:, 1]) / s.sim.dt
    return {
        "rover_model": s.rover.model,
        "brake": brake,
        "min_separation_m": float(m["min_separation"][0]),
        "safety_distance_m": s.safety.min_separation,
        "keeps_safety_distance": bool(m["min_separation"][0] >= s.safety.min_separation),
        "reached_goal": bool(m["reached_goal"][0]),
        "time_to_goal_s": float(m["time_to_goal"][0]),
        "path_length_m": float(m["path_length"][0]),
        "max_offset_from_line_m": float(off.max()),
        "slack_steps": int(m["slack_steps"][0]),
        "min_chord_speed_m_s": float(speeds.min()),
    }


def main(argv: list[str] | None = None) -> dict:
    """Run every case, print a table, optionally write JSON."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["head-on", "overtaking", "crossing"])
    ap.add_argument("--accel-max", type=float, default=0.002, help="m/s^2")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    out: dict = {
        "command": "python benchmarks/braking_cbf.py " + " ".join(argv or sys.argv[1:]),
        "accel_max_m_s2": args.accel_max,
        "rows": {},
    }
    for name in args.scenarios:
        s = resolve_scenario(name)
        u = braking(s, args.accel_max)
        rows = [row(s, "none"), row(u, "after"), row(u, "first")]
        out["rows"][name] = rows
        for r in rows:
            print(
                f"{name:11s} {r['rover_model']:15s} brake={r['brake']:5s} "
                f"min sep {r['min_separation_m']:7.3f} m (C_s {r['safety_distance_m']:g})  "
                f"goal {r['reached_goal']!s:5s} at {r['time_to_goal_s']:7.1f} s  "
                f"offset {r['max_offset_from_line_m']:6.3f} m  slack {r['slack_steps']}"
            )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    main()
