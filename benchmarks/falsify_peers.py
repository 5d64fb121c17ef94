"""The falsification benchmark with its peers on a subset of rows (``properties.bench``).

Every toolkit search (Hypothesis, the headline; CEM; CMA-ES; uniform random) and PSY-TaLiRo's
``UniformRandom`` and ``DualAnnealing`` on the same rows, boxes, robustness, budget and runs,
in one run; the rows are two clean rows of ``avo-verify bench falsification`` and their
shifted twins (no simple value is an encounter). ``avo-verify bench falsification --peers``
runs every row; this script is the cut that fits a shared two-core machine.

Usage (from the repository root, after ``sh benchmarks/peers/make_venvs.sh``)::

    PYTHONPATH=$PWD python benchmarks/falsify_peers.py [--runs 10] [--budget 1500]

writes ``benchmarks/results/falsification-peers.json`` (the report, with the command).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from properties.bench import BenchCase, run_falsification_bench

ROWS = (
    ("avo-kmh", "crossing-sparse"),
    ("avo-delay", "crossing-rare"),
    ("avo-kmh", "crossing-sparse-shifted"),
    ("avo-delay", "crossing-rare-shifted"),
)


def main(argv: list[str] | None = None) -> int:
    """Run the rows and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--budget", type=int, default=1500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/falsification-peers.json")
    args = ap.parse_args(argv)
    cases = [BenchCase(m, f, "min_separation", "avo", False) for m, f in ROWS]
    report = run_falsification_bench(
        runs=args.runs,
        budget=args.budget,
        workers=args.workers,
        cases=cases,
        controls=[],
        peers=True,
    )
    report["command"] = "PYTHONPATH=$PWD python benchmarks/falsify_peers.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps({k: report[k] for k in ("clean_ratio", "peer_ratio", "shifted_clean_ratio",
                                              "shifted_peer_ratio", "targets_missed",
                                              "wall_time_s")}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
