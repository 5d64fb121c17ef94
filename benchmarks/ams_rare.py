"""Adaptive multilevel splitting on noise-driven failures: ``benchmarks/results/ams-rare.json``.

Runs :func:`avo_verify.bench.rare.run_ams_bench` (the ``ams`` part of ``avo-verify bench
rare``) and writes its figures with the command that made them::

    PYTHONPATH=. python benchmarks/ams_rare.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from avo_verify.bench.rare import run_ams_bench
from avo_verify.jsonio import json_ready

OUT = Path(__file__).resolve().parent / "results" / "ams-rare.json"


def main() -> None:
    """Run and write the figures."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    doc = {"command": "python benchmarks/ams_rare.py" + (" --quick" if args.quick else "")}
    doc.update(run_ams_bench(quick=args.quick))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(json_ready(doc), indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
