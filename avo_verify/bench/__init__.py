"""``avo-verify bench``: every benchmark of the toolkit, in one place.

Each figure is measured in the run that reports it, beside the reference it is compared with,
and written as JSON under ``benchmarks/results/`` by ``avo-verify bench --json FILE`` (the
scripts under ``benchmarks/`` drive the longer runs). The package sits at the top of the
layers, beside the CLI and the public API, since it measures every other package:

- :mod:`~avo_verify.bench.core`: the per-step costs (AVO, RVO2's ``do_step``, the tracker,
  tracks) and the campaign path (``avo-verify bench``);
- :mod:`~avo_verify.bench.campaign`: campaign throughput and start-up;
- :mod:`~avo_verify.bench.study`: a study's overhead over its plain campaigns;
- :mod:`~avo_verify.bench.comparators`: the comparators' per-step costs and the MPC
  (``avo-verify bench mpc``);
- :mod:`~avo_verify.bench.rare`: rare-event estimation against closed forms and crude Monte
  Carlo (``avo-verify bench rare``);
- :mod:`~avo_verify.bench.falsification`: simulations to the first counterexample, beside
  uniform random and the peers (``avo-verify bench falsification``).
"""

from __future__ import annotations

from .core import (
    print_figures,
    ring_scenario,
    run_bench,
    time_avo_batched,
    time_avo_decision,
    time_orca_pyrvo,
    tracks_scenario,
    write_json,
)

__all__ = [
    "print_figures",
    "ring_scenario",
    "run_bench",
    "time_avo_batched",
    "time_avo_decision",
    "time_orca_pyrvo",
    "tracks_scenario",
    "write_json",
]
