"""Every built-in scenario with every nominal method, one noiseless episode each.

Writes ``benchmarks/results/builtins.json``, which the results page renders at build time::

    python docs/scripts/builtins_table.py

Each entry is what ``avo-verify run SCENARIO --method METHOD`` computes (perfect sensing,
deterministic: the same numbers on any machine with the same code); only the ``metrics``
fields below are kept. The uncertainty-aware variants (``avo-ua``, ``vo-ua``, ``cbf-cc``,
``mpc-cc``) equal their nominal methods without covariance (a test), so they are left out.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "benchmarks" / "results" / "builtins.json"
METHODS = [
    "avo",
    "avo-paper",
    "vo",
    "vo-single",
    "mpc",
    "mpc-ipopt",
    "mpc-naive",
    "cbf",
    "cbf-naive",
    "orca",
    "orca-full",
    "straight",
]
KEYS = ["min_separation", "collided", "violated", "reached_goal", "time_to_goal", "steps"]


def outcome(m: dict) -> str:
    """``collision``, ``violation`` (of ``C_s``) or ``ok``."""
    return "collision" if m["collided"] else "violation" if m["violated"] else "ok"


def cell(m: dict) -> str:
    """``min separation (m), outcome, time to goal (s)``; 4 decimals so sub-mm dips show."""
    sep = m["min_separation"]
    sep_text = "inf" if sep is None or math.isinf(sep) else f"{sep:.4f}"
    ttg = m["time_to_goal"]
    ttg_text = "not reached" if ttg is None else f"{ttg:.0f} s"
    return f"{sep_text}, {outcome(m)}, {ttg_text}"


def main() -> int:
    sys.path.insert(0, str(ROOT))
    import avo_verify as av

    rows = []
    for scenario in av.scenarios():
        row: dict = {"scenario": scenario, "metrics": {}}
        for method in METHODS:
            metrics = av.simulate(scenario, method).metrics
            row[method] = cell(metrics)
            row["metrics"][method] = {k: metrics[k] for k in KEYS}
            print(f"{scenario:12s} {method:10s} {row[method]}", flush=True)
        rows.append(row)
    doc = {
        "command": "python docs/scripts/builtins_table.py",
        "what": "one noiseless episode of every built-in scenario with every nominal method "
        "(avo-verify run SCENARIO --method METHOD); cell: min separation (m), outcome "
        "(ok, violation of C_s, collision), time to goal",
        "avo_verify_version": av.__version__,
        "methods": METHODS,
        "rows": rows,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
