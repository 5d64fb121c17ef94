"""How much of a box ``avo-verify certify`` decides, and what stops it.

Runs the specs of ``examples/certify/`` (the closed-form ``straight`` box that straddles the
threshold, ``avo`` on ``paper`` and on ``crossing`` with obstacle 0's start boxed +-1 m, and
``vo`` on the same ``crossing`` box) with one budget, one process, and writes per run the
volume fractions, the cells, the wall time and the undecided volume by cause (what limited
it) to ``benchmarks/results/certify.json`` with the command that made it::

    python benchmarks/certify.py                       # 120 s and 4000 cells per spec
    python benchmarks/certify.py --time-limit 600      # the issue's 10-minute budget
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

from properties.certify import certify

ROOT = Path(__file__).resolve().parents[1]
SPECS = ("straight-parallel", "avo-paper", "avo-crossing", "vo-crossing")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=120.0, help="s per spec")
    ap.add_argument("--max-cells", type=int, default=4000, help="cells per spec")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "certify.json"))
    args = ap.parse_args(argv)
    rows = []
    for name in SPECS:
        tmp = Path(tempfile.mkdtemp(prefix="certify-bench-"))
        try:
            o = certify(
                ROOT / "examples" / "certify" / f"{name}.toml",
                tmp,
                max_cells=args.max_cells,
                time_limit_s=args.time_limit,
            )
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        d = o.document
        keep = (
            "verdict", "method", "scenario", "box", "threshold", "certified_fraction",
            "counterexample_fraction", "undecided_fraction", "bound_min", "cells",
            "cells_evaluated", "wall_time_s", "undecided_causes", "undecided_steps", "enclosed",
            "code_hash",
        )  # fmt: skip
        row = {"spec": f"examples/certify/{name}.toml", **{k: d[k] for k in keep}}
        row["decided_fraction"] = d["certified_fraction"] + d["counterexample_fraction"]
        rows.append(row)
        print(
            f"{name:18s} {d['verdict']:14s} decided {100 * row['decided_fraction']:6.2f} % "
            f"(certified {100 * d['certified_fraction']:.2f} %) in {d['wall_time_s']:.0f} s, "
            f"{d['cells_evaluated']} cells"
        )
    doc = {
        "command": "python benchmarks/certify.py "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "time_limit_s": args.time_limit,
        "max_cells": args.max_cells,
        "runs": rows,
    }
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
