"""``run_gate``: Monte Carlo episodes, fuzzing, checks, counterexamples and every output;
``run_characteristic``: the exact operating characteristic of a spec, without an episode."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from contextlib import ExitStack
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from .characteristic import (
    Characteristic,
    characteristic_lines,
    characteristics,
    plot_characteristics,
)
from .checks import Check, corpus_check, evaluate, run_fuzz_check
from .counterexamples import copy_fuzz_counterexamples, write_counterexamples
from .junit import write_junit
from .montecarlo import Runner
from .outcome import GateOutcome
from .spec import GateError, GateSpec, load_gate_spec

__all__ = ["run_characteristic", "run_gate"]


def run_gate(
    spec: str | Path | GateSpec,
    *,
    controller: str | None = None,
    baseline: str | None = None,
    junit: str | Path | None = None,
    json_path: str | Path | None = None,
    counterexamples: str | Path | None = None,
    work: str | Path | None = None,
    stream: TextIO | None = None,
    step_summary: str | Path | None = None,
    progress: bool | None = None,
) -> GateOutcome:
    """Run a gate: Monte Carlo episodes, fuzzing, checks, counterexamples and every output.

    Parameters
    ----------
    spec : path or GateSpec
        The spec file (or a loaded spec).
    controller : str, optional
        Overrides ``[gate].controller`` (only with a path).
    baseline : str, optional
        Overrides ``[gate].baseline`` (only with a path): the controller (registered name or
        ``module:attr``) the comparison requirements hold the controller against, on the
        same episodes.
    junit, json_path : path, optional
        Where to write the JUnit XML and the JSON report.
    counterexamples : path, optional
        Directory for the replayable counterexample files (created).
    work : path, optional
        Where the per-scenario campaign stores and the fuzz output go (kept); default a
        temporary directory, removed at the end.
    stream : text stream, optional
        Where the verdict is printed (default ``sys.stdout``).
    step_summary : path, optional
        Markdown is appended there; default ``$GITHUB_STEP_SUMMARY`` when it is set.
    progress : bool, optional
        Campaign progress bars (default: on a TTY outside CI).

    Returns
    -------
    GateOutcome
        ``exit_code`` is 0 when every requirement passed and 1 otherwise.

    Raises
    ------
    SpecError
        Bad spec (exit 2).
    GateError
        The gate cannot run as asked (exit 2).
    """
    t0 = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    if not isinstance(spec, GateSpec):
        spec = load_gate_spec(spec, controller, baseline)
    stream = stream or sys.stdout
    cx_dir = Path(counterexamples) if counterexamples is not None else None
    with ExitStack() as stack:
        if work is None:
            root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="avo-gate-")))
        else:
            root = Path(work)
            if root.exists() and (not root.is_dir() or any(root.iterdir())):
                raise GateError(f"--work {root}: exists and is not empty; choose another")
            root.mkdir(parents=True, exist_ok=True)
        runner = Runner(spec, root, progress)
        stack.callback(runner.close)
        runs = {e.label: runner.run(e) for e in spec.scenarios}
        checks: list[Check] = []
        fuzz_result = None
        if spec.fuzz is not None:
            fuzz_result = run_fuzz_check(spec, root)
        for r in spec.requirements:
            for run in runs.values():
                checks.append(evaluate(spec, r, run))
            if r.kind == "min_separation_at_least":
                corpus = corpus_check(spec, r)
                if corpus is not None:
                    checks.append(corpus)
        files: list[dict[str, Any]] = []
        fuzz_summary = None
        if fuzz_result is not None:
            fuzz_check, fuzz_summary, fuzz_out = fuzz_result
            checks.append(fuzz_check)
        if cx_dir is not None:
            files += write_counterexamples(spec, runner, runs, checks, cx_dir)
            for c in checks:
                if c.kind == "min_separation_at_least" and c.scenario == "corpus":
                    files += c.counterexamples
            if fuzz_result is not None:
                assert fuzz_summary is not None  # unpacked from fuzz_result above
                files += copy_fuzz_counterexamples(fuzz_summary, fuzz_out, cx_dir, fuzz_check)
        outcome = GateOutcome(
            spec=spec,
            checks=checks,
            runs=list(runs.values()),
            fuzz=fuzz_summary,
            counterexamples=files,
            counterexample_dir=cx_dir,
            wall_s=0.0,
            started_at=started,
        )
    outcome.wall_s = time.perf_counter() - t0
    for line in outcome.verdict_lines():
        print(line, file=stream)
    if junit is not None:
        write_junit(junit, outcome.junit_suites(), name=f"avo-verify gate {spec.source}")
    if json_path is not None:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(outcome.to_dict(), indent=2) + "\n", encoding="utf-8")
    summary = step_summary if step_summary is not None else os.environ.get("GITHUB_STEP_SUMMARY")
    if summary:
        figure = None
        chars = characteristics(spec)
        if chars:
            png = Path(summary).with_name(Path(summary).stem + "-characteristic.png")
            figure = plot_characteristics(chars, png).name
        with open(summary, "a", encoding="utf-8") as fh:
            fh.write(outcome.markdown(figure) + "\n")
    return outcome


def run_characteristic(
    spec: str | Path | GateSpec,
    *,
    controller: str | None = None,
    json_path: str | Path | None = None,
    stream: TextIO | None = None,
    baseline: str | None = None,
) -> list[Characteristic]:
    """``avo-verify gate SPEC --characteristic``: the exact operating characteristic of
    every ``max_violation_rate``, ``min_success_rate``, comparison with the baseline and
    quantile requirement on every scenario (``baseline`` overrides ``[gate].baseline``).

    Runs no episode. Prints one line per requirement and scenario (P(PASS) at the limit, the
    rate at which a controller passes with 90 % probability, a few points of the curve) and
    writes ``{"characteristics": [...]}`` (:meth:`Characteristic.to_dict`) to ``json_path``.

    Raises
    ------
    SpecError
        Bad spec (exit 2).
    """
    if not isinstance(spec, GateSpec):
        spec = load_gate_spec(spec, controller, baseline)
    chars = characteristics(spec)
    for line in characteristic_lines(spec, chars):
        print(line, file=stream or sys.stdout)
    if json_path is not None:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        doc = {"characteristics": [c.to_dict() for c in chars]}
        p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return chars
