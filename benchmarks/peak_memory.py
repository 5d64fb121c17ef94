"""Peak memory against episodes, obstacles and grid size (docs/limits-and-safety.md).

Each case runs the command line in a fresh process and samples the resident set size of that
process (the parent, where task lists and stores live) and of its whole process tree every
20 ms; the peak of each is reported in MiB. Cases:

- ``episodes``: ``campaign`` of ``straight`` on the paper scenario, serial, noise-free, for
  growing episode counts; and a 10^9-episode campaign on the local pool (one worker) stopped
  after ``--billion-s`` seconds of running (it must neither grow nor wait to start);
- ``obstacles``: ``run`` of ``avo`` on a scenario of M static obstacles in a row (200 steps);
- ``grid``: ``study`` refused or validated: a study spec of G grid points is loaded
  (``avo_verify.study.load_study``), which builds and validates one campaign per point.

    python benchmarks/peak_memory.py [--quick] [--json benchmarks/results/peak_memory.json]

The JSON holds the command that made it, the cases and each case's peaks and wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parents[1]


def _campaign(path: Path, episodes: int) -> None:
    path.write_text(
        f'[campaign]\nseed = 1\nepisodes = {episodes}\nmethods = ["straight"]\n'
        'scenario = "paper"\n[noise]\n',
        encoding="utf-8",
    )


def _scenario(path: Path, obstacles: int) -> None:
    rows = "".join(
        f"[[obstacles]]\nposition = [{20.0 + 3.0 * (i % 100)}, {8.0 + 3.0 * (i // 100)}]\n"
        "heading_deg = 0.0\nspeed = 0.0\nradius = 0.5\n"
        for i in range(obstacles)
    )
    path.write_text(
        "[rover]\nposition = [0.0, 0.0]\nheading_deg = 0.0\nspeed = 1.0\nc = 0.5\nradius = 0.5\n"
        "[goal]\nposition = [100.0, 0.0]\nradius = 0.5\n[safety]\nmin_separation = 1.0\n"
        "[sim]\ndt = 0.5\nt_max = 100.0\n" + rows,
        encoding="utf-8",
    )


def _study(path: Path, points: int) -> None:
    values = ", ".join(f"{0.001 * i:.3f}" for i in range(points))
    path.write_text(
        '[study]\nseed = 1\nepisodes = 1\nmethods = ["straight"]\nscenario = ["paper"]\n'
        f'[noise]\n[[sweep]]\nkey = "noise.position_sigma"\nvalues = [{values}]\n',
        encoding="utf-8",
    )


def measure(cmd: list[str], stop_after: float | None = None) -> dict[str, Any]:
    """Run ``cmd``; the peak RSS (MiB) of the process and of its tree, and the wall time.
    With ``stop_after`` the process group is killed after that many seconds."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("CI", None)
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    parent = psutil.Process(proc.pid)
    peak = tree = 0.0
    try:
        while proc.poll() is None:
            if stop_after is not None and time.perf_counter() - t0 > stop_after:
                break
            try:
                own = parent.memory_info().rss
                kids = sum(c.memory_info().rss for c in parent.children(recursive=True))
            except psutil.Error:
                break
            peak, tree = max(peak, own / 2**20), max(tree, (own + kids) / 2**20)
            time.sleep(0.02)  # sampling interval
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    return {
        "command": " ".join(cmd[1:]),
        "exit": proc.returncode,
        "peak_rss_mib": round(peak, 1),
        "peak_tree_rss_mib": round(tree, 1),
        "wall_s": round(time.perf_counter() - t0, 2),
        "stderr_tail": err.strip().splitlines()[-1][:200] if err.strip() else "",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer and smaller cases")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--billion-s", type=float, default=15.0, help="seconds of the 10^9 case")
    args = ap.parse_args()
    py = [sys.executable, "-m", "avo_verify.cli"]
    episodes = [100, 1000] if args.quick else [100, 1000, 4000]
    obstacles = [10, 100] if args.quick else [10, 100, 1000]
    grid = [100, 1000] if args.quick else [100, 1000, 10000]
    cases: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for n in episodes:
            _campaign(d / f"c{n}.toml", n)
            cmd = [*py, "campaign", str(d / f"c{n}.toml"), "--out", str(d / f"c{n}")]
            cmd += ["--executor", "serial"]
            cases.append({"axis": "episodes", "episodes": n, **measure(cmd)})
        _campaign(d / "billion.toml", 10**9)
        cmd = [*py, "campaign", str(d / "billion.toml"), "--out", str(d / "billion")]
        cmd += ["--executor", "local", "--workers", "1"]
        cases.append(
            {
                "axis": "episodes",
                "episodes": 10**9,
                "stopped_after_s": args.billion_s,
                **measure(cmd, args.billion_s),
            }
        )
        for m in obstacles:
            _scenario(d / f"s{m}.toml", m)
            cmd = [*py, "run", str(d / f"s{m}.toml"), "--method", "avo", "--out", str(d / f"r{m}")]
            cases.append({"axis": "obstacles", "obstacles": m, **measure([*cmd, "--no-figures"])})
        for g in grid:
            _study(d / f"g{g}.toml", g)
            code = (
                "from avo_verify.study import load_study; "
                f"s = load_study({str(d / f'g{g}.toml')!r}); print(len(s.points))"
            )
            cases.append(
                {"axis": "grid", "grid_points": g, **measure([sys.executable, "-c", code])}
            )
    for c in cases:
        size = {k: c[k] for k in ("episodes", "obstacles", "grid_points") if k in c}
        peak, tree = c["peak_rss_mib"], c["peak_tree_rss_mib"]
        print(
            f"{c['axis']:9s} {size} peak {peak} MiB (tree {tree}), {c['wall_s']} s, "
            f"exit {c['exit']}"
        )
    if args.json:
        doc = {
            "command": "python benchmarks/peak_memory.py " + " ".join(sys.argv[1:]),
            "python": platform.python_version(),
            "cpus": len(os.sched_getaffinity(0)),
            "cases": cases,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
