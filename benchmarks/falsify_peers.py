"""The falsification benchmark with its peers on a subset of rows
(``avo_verify.bench.falsification``).

Every toolkit search (Hypothesis, the headline; CEM; CMA-ES; uniform random) and PSY-TaLiRo's
``UniformRandom`` and ``DualAnnealing`` on the same rows, boxes, robustness, budget and runs,
in one run; the rows are three rows of ``avo-verify bench falsification`` and their
shifted twins (no simple value is an encounter). ``avo-verify bench falsification --peers``
runs every row; this script is the cut that fits a shared two-core machine.

Usage (from the repository root, after ``sh benchmarks/peers/make_venvs.sh``)::

    PYTHONPATH=$PWD python benchmarks/falsify_peers.py [--runs 10] [--budget 1500]

writes ``benchmarks/results/falsification-peers.json`` (the report, with the command).
``--rescore`` recomputes a written report's headline-dependent fields for the current
``properties.search.DEFAULT_STRATEGY`` from the runs it holds (no simulation;
``avo_verify.bench.falsification.rescore``) and records that command beside the first.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from avo_verify.bench.falsification import BenchCase, rescore, run_falsification_bench
from properties.search import DEFAULT_STRATEGY

ROWS = (
    ("avo-kmh", "crossing-sparse"),
    ("avo-delay", "crossing-rare"),
    ("avo-blind", "crossing-clear"),
    ("avo-kmh", "crossing-sparse-shifted"),
    ("avo-delay", "crossing-rare-shifted"),
    ("avo-blind", "crossing-clear-shifted"),
)


def main(argv: list[str] | None = None) -> int:
    """Run the rows and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--budget", type=int, default=1500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/falsification-peers.json")
    ap.add_argument("--rescore", action="store_true", help="re-pool --out for the default")
    args = ap.parse_args(argv)
    command = "PYTHONPATH=$PWD python benchmarks/falsify_peers.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    if args.rescore:
        old = json.loads(Path(args.out).read_text(encoding="utf-8"))
        report = rescore(old, DEFAULT_STRATEGY)
        report["rescored_by"] = command
        Path(args.out).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        _show(report)
        return 0
    cases = [BenchCase(m, f, "min_separation", "avo", False) for m, f in ROWS]
    report = run_falsification_bench(
        runs=args.runs,
        budget=args.budget,
        workers=args.workers,
        cases=cases,
        controls=[],
        peers=True,
    )
    report["command"] = command
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _show(report)
    return 0


def _show(report: dict) -> None:
    keys = ("search", "clean_ratio", "peer_ratio", "shifted_clean_ratio", "shifted_peer_ratio",
            "targets_missed", "wall_time_s")  # fmt: skip
    print(json.dumps({k: report[k] for k in keys}, indent=2))


if __name__ == "__main__":
    raise SystemExit(main())
