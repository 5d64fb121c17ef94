"""The ablation of AVO's gap resolutions as JSON, for the paper's-gaps page.

Writes ``benchmarks/results/ablation.json``, which the page renders at build time::

    python docs/scripts/ablation_table.py

The rows are those of ``python benchmarks/ablation.py`` (its ``summarise``: the defended
defaults, one resolution at a time switched to the paper's literal reading, the exact tangent,
then every literal reading), computed over the seven constant-velocity built-ins: ``crowd``,
the recorded-track built-in, is left out because its ``C_s`` (1 m) is not the others' (5 m),
so its worst separation would not compare. Deterministic.
"""

from __future__ import annotations

import json
import sys
from dataclasses import fields, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "benchmarks" / "results" / "ablation.json"
COLUMNS = [
    "worst_min_separation_m",
    "violations",
    "collisions",
    "mode_switches_sum",
    "mean_time_to_goal_s",
]


def main() -> int:
    sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
    from ablation import summarise

    from avo_verify.adaptive_vo import AdaptiveVOParams
    from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario

    names = [n for n in BUILTIN_SCENARIOS if n != "crowd"]
    scenarios = [resolve_scenario(n) for n in names]
    defaults, paper = AdaptiveVOParams(), AdaptiveVOParams.paper()
    readings = [("defended defaults (`avo`)", defaults)]
    for f in fields(defaults):
        value = getattr(paper, f.name)
        if value != getattr(defaults, f.name):
            changed = replace(defaults, **{f.name: value})
            readings.append((f"only `{f.name}` = `{value!r}`", changed))
    readings.append(
        (
            "only `cone_angle` = `'tangent'` (exact tangent to the circle)",
            replace(defaults, cone_angle="tangent"),
        )
    )
    readings.append(("paper's literal reading (`avo-paper`)", paper))
    rows = []
    for label, params in readings:
        cells = [c.strip() for c in summarise(params, scenarios).split("|")]
        values = [float(c) if "." in c else int(c) for c in cells]
        rows.append({"reading": label, **dict(zip(COLUMNS, values, strict=True))})
        print(label, cells, flush=True)
    doc = {
        "command": "python docs/scripts/ablation_table.py",
        "scenarios": names,
        "columns": COLUMNS,
        "rows": rows,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
