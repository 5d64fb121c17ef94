"""The CI gate: ``avo-verify gate SPEC`` passes or fails a controller on stated requirements.

``avo-verify gate SPEC [--controller NAME|module:attr] [--baseline NAME|module:attr]
[--junit FILE] [--json FILE] [--counterexamples DIR] [--work DIR]`` runs :func:`run_gate` and
exits 0 when every requirement passed, 1 when any failed, 2 on a bad spec or usage (the
message names the file, the key and the reason; no traceback).
``avo-verify gate SPEC --characteristic [--json FILE]`` runs :func:`run_characteristic`: the
exact probability that each rate, comparison or quantile requirement passes, without running
an episode.

The spec's manual is ``docs/gate-spec.md``. What the gate guarantees: for every rate
requirement, fixed-sample or sequential and whatever the episode count,
``P(PASS | true rate at or beyond the limit) <= 1 - confidence``, computed exactly and shown
with every verdict (:mod:`properties.gate.characteristic`); for ``no_worse_than_baseline``,
``P(PASS | rate difference at or beyond the margin) <= 1 - confidence`` whatever the
concordant rate (:mod:`properties.gate.paired`).

Modules, one concept each:

- :mod:`~properties.gate.spec`: the spec's dataclasses and validation;
- :mod:`~properties.gate.plans`: episode ``i`` of a family scenario;
- :mod:`~properties.gate.montecarlo`: the Monte Carlo runner (on the one executor,
  :class:`avo_verify.campaign.Executor`);
- :mod:`~properties.gate.sequential`: the truncated SPRT and where a scenario stops;
- :mod:`~properties.gate.paired`: the exact paired non-inferiority test against a baseline,
  its sequential looks, and order-statistic bounds of quantiles;
- :mod:`~properties.gate.comparisons`: the checks of ``no_worse_than_baseline``,
  ``median_no_worse_than_baseline`` and ``at_least`` / ``at_most`` (with ``quantile``);
- :mod:`~properties.gate.characteristic`: the exact operating characteristic and its plot;
- :mod:`~properties.gate.checks`: one verdict per requirement and scenario, fuzz, corpus;
- :mod:`~properties.gate.counterexamples`: replayable counterexample files;
- :mod:`~properties.gate.outcome`: the verdict text, JSON and Markdown;
- :mod:`~properties.gate.junit`: the JUnit XML writer;
- :mod:`~properties.gate.run`: :func:`run_gate` and :func:`run_characteristic`.

Like the CLI, this package is at the top of the ``properties`` layer: it imports the fuzzing
modules (and with them Hypothesis) only when a spec has a ``[fuzz]`` table or writes
counterexamples.
"""

from __future__ import annotations

from .characteristic import (
    Characteristic,
    characteristics,
    pass_probability,
    rate_at_pass_probability,
)
from .checks import Check, Status
from .montecarlo import ScenarioRun
from .outcome import GateOutcome
from .paired import PairedRule, noninferiority_pass_probability, noninferiority_passes
from .plans import FamilyPlan, family_episode_scenario, run_family_chunk
from .run import run_characteristic, run_gate
from .sequential import (
    SequentialRule,
    TruncatedSPRT,
    sequential_rule,
    sequential_stop,
    sprt_parameters,
)
from .spec import (
    EXIT_FAILED,
    EXIT_OK,
    KINDS,
    FuzzConfig,
    GateError,
    GateSpec,
    Requirement,
    ScenarioEntry,
    load_gate_spec,
    parse_gate_spec,
)

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "KINDS",
    "Characteristic",
    "Check",
    "FamilyPlan",
    "FuzzConfig",
    "GateError",
    "GateOutcome",
    "GateSpec",
    "PairedRule",
    "Requirement",
    "ScenarioEntry",
    "ScenarioRun",
    "SequentialRule",
    "Status",
    "TruncatedSPRT",
    "characteristics",
    "family_episode_scenario",
    "load_gate_spec",
    "noninferiority_pass_probability",
    "noninferiority_passes",
    "parse_gate_spec",
    "pass_probability",
    "rate_at_pass_probability",
    "run_characteristic",
    "run_family_chunk",
    "run_gate",
    "sequential_rule",
    "sequential_stop",
    "sprt_parameters",
]
