"""``avo-verify study SPEC --out DIR``: run (or resume) a study and write its files.

Execution
---------
The missing (point, method, episode) triples are cut into chunks of one grid point's episodes
(``chunk_size`` of them, all of the point's missing methods); a chunk is exactly a campaign
chunk of that point's campaign (:func:`avo_verify.campaign.run_chunk` on the point's
:class:`~avo_verify.campaign.CampaignPlan`), so episode ``i`` of every point and method draws
its perturbation and sensor noise from the same ``SeedSequence([seed, i])`` streams as the
plain campaign does (common random numbers), and a point's numbers are the campaign's.
Every chunk of the whole grid goes to one executor with one worker pool, and the parent
writes each finished chunk to the one store (:class:`~avo_verify.study.store.StudyStore`) in
one transaction; a resume runs only what is not stored. One progress bar counts the whole
study (points x methods x episodes) with its rate.

Outputs (``DIR``)
-----------------
``study.sqlite`` (the store), ``episodes.csv`` (every episode as a campaign writes it, with the
grid columns -- one per swept key, then ``scenario`` -- after ``method``), ``study.csv``
(:mod:`avo_verify.study.table`) and ``summary.json``: the study's settings, per grid point its
grid values and its campaign summary (:func:`avo_verify.campaign.summarize`: rates with
Clopper-Pearson intervals, distributions, and the paired tests of every method against the
reference: exact McNemar on violations, Wilcoxon signed-rank on the minimum separation, each
Holm-adjusted over the methods of the point), and the computed statements
(:mod:`avo_verify.study.statements`). The report (``report.html``, ``report.md``) is rendered
from these files by :mod:`reports.study`.

Seam for rare-event estimates: a point's summary is made by :func:`summarize_point` from its
stored rows; an estimator that adds an estimate per point adds it there, beside the
campaign summary, without touching the runner.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from ..campaign import (
    CampaignError,
    ChunkResult,
    Executor,
    ExecutorError,
    default_chunk_size,
    default_workers,
    run_chunk,
    summarize,
    write_summary_json,
)
from ..campaign.progress import ProgressBar
from ..campaign.run import (
    _campaign_info,
    _check_chunk_size,
    _executor_message,
    _now,
    _versions,
    lock_output,
    reopen_store,
    require_new_directory,
)
from ..outpaths import atomic_writer
from .spec import FamilySupport, GridPoint, StudySpec, grid_axes, load_study, point_label
from .statements import compute_statements
from .store import StudyStore
from .table import STUDY_CSV_NAME, study_row, write_study_csv

__all__ = [
    "EPISODES_CSV_NAME",
    "SUMMARY_JSON_NAME",
    "PointChunk",
    "StudyOutcome",
    "run_point_chunk",
    "run_study",
    "summarize_point",
]

EPISODES_CSV_NAME = "episodes.csv"
SUMMARY_JSON_NAME = "summary.json"


@dataclass
class PointChunk:
    """A finished chunk of grid point ``point``."""

    point: int
    result: ChunkResult


def run_point_chunk(
    fn: Any, plan: Any, point: int, episodes: tuple[int, ...], methods: tuple[str, ...]
) -> PointChunk:
    """Run ``fn(plan, episodes, methods)`` (a campaign chunk) and tag it with its point."""
    return PointChunk(point, fn(plan, episodes, methods))


@dataclass
class StudyOutcome:
    """What :func:`run_study` did."""

    out: Path
    spec: StudySpec
    summary: dict[str, Any]
    runs: int
    """(point, method, episode) triples simulated by this call."""
    wall_s: float
    chunks: int

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        s = self.spec
        lines = [
            f"study: {len(s.points)} grid points x {len(s.methods)} methods x {s.episodes} "
            f"episodes = {s.total_runs} runs ({self.runs} simulated now, {self.wall_s:.1f} s)"
        ]
        lines += [st["text"] for st in self.summary["statements"] if st["kind"] != "bounded"]
        lines.append(
            f"wrote {self.out / STUDY_CSV_NAME}, {self.out / EPISODES_CSV_NAME} and "
            f"{self.out / SUMMARY_JSON_NAME}"
        )
        return lines


def _chunk_fn(point: GridPoint, families: FamilySupport | None) -> tuple[Any, Any]:
    if point.family is None:
        return run_chunk, point.spec.plan()
    assert families is not None  # parse_study refused family entries without it
    return families.chunk, families.plan(point.family, point.spec)


def _open_store(spec: StudySpec, out: Path, resume: bool) -> StudyStore:
    if resume:
        return reopen_store(StudyStore, out, spec.canonical(), "study")
    require_new_directory(out, "study")
    return StudyStore.create(
        out,
        max(p.spec.scenario.n_obstacles for p in spec.points),
        {
            "spec_path": spec.source,
            "spec_text": spec.text,
            "canonical": json.dumps(spec.canonical(), sort_keys=True),
            "seed": str(spec.seed),
            "methods": list(spec.methods),
            "keys": list(spec.keys),
            "points": [{"scenario": p.scenario, "values": list(p.values)} for p in spec.points],
            "versions": _versions(),
            "started_at": _now(),
        },
    )


def _tasks(
    spec: StudySpec, stored: set[tuple[int, str, int]], size: int, families: FamilySupport | None
) -> Iterator[tuple[Any, ...]]:
    """The chunks of missing runs, point by point, generated lazily (the executor keeps only
    a few in flight)."""
    for p in spec.points:
        fn, plan = _chunk_fn(p, families)
        need = []
        for e in range(spec.episodes):
            ms = tuple(m for m in spec.methods if (p.index, m, e) not in stored)
            if ms:
                need.append((e, ms))
        for i in range(0, len(need), size):
            part = need[i : i + size]
            methods = tuple(m for m in spec.methods if any(m in ms for _, ms in part))
            yield (fn, plan, p.index, tuple(e for e, _ in part), methods)


def summarize_point(store: StudyStore, spec: StudySpec, point: GridPoint) -> dict[str, Any]:
    """The campaign summary of one grid point (:func:`avo_verify.campaign.summarize` of its
    stored rows), with the campaign description of the point."""
    data = store.load_point(point.index, spec.methods)
    info = _campaign_info(point.spec) | {"scenario": point.scenario}
    if point.family:
        info["family"] = point.family
    return summarize(data, spec.methods, spec.confidence, info)


def _write_episodes_csv(store: StudyStore, spec: StudySpec, path: Path) -> None:
    with atomic_writer(path) as fh:  # streamed: memory does not grow with the rows
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["method", *spec.keys, "scenario", "episode", "seed", *store.columns])
        for p in spec.points:
            grid = [*(repr(float(v)) for v in p.values), p.scenario]
            for row in store.csv_rows(p.index, spec.methods):
                w.writerow([row[0], *grid, *row[1:]])


def _finish(store: StudyStore, spec: StudySpec, out: Path) -> dict[str, Any]:
    axes = [a for a, _ in grid_axes(spec)]
    points: list[dict[str, Any]] = []
    rows: list[dict[str, Any]] = []
    for p in spec.points:
        summary = summarize_point(store, spec, p)
        grid = point_label(spec, p)
        prow = {m: study_row(m, grid, summary["methods"][m]) for m in spec.methods}
        rows.extend(prow.values())
        points.append(
            {
                "point": p.index,
                "scenario": p.scenario,
                "values": dict(zip(spec.keys, p.values, strict=True)),
                "safety_distance": p.spec.scenario.safety.min_separation,
                "grid": grid,
                "rows": prow,
                "pairs": summary["pairs"],
                "summary": summary,
            }
        )
    statements = compute_statements(
        points, spec.keys, axes, spec.methods, spec.confidence, spec.threshold
    )
    write_study_csv(rows, spec.keys, out / STUDY_CSV_NAME)
    _write_episodes_csv(store, spec, out / EPISODES_CSV_NAME)
    doc = {
        "study": {
            "spec": spec.source,
            "seed": spec.seed,
            "episodes": spec.episodes,
            "methods": list(spec.methods),
            "reference": spec.methods[0],
            "confidence": spec.confidence,
            "threshold": spec.threshold,
            "scenarios": list(spec.scenarios),
            "sweeps": [{"key": s.key, "values": list(s.values)} for s in spec.sweeps],
            "axes": axes,
        },
        "confidence": spec.confidence,
        "points": [
            {k: v for k, v in p.items() if k not in ("rows", "pairs", "grid")} for p in points
        ],
        "statements": statements,
        "notes": {
            "common_random_numbers": "episode i of every grid point and method draws from "
            "SeedSequence([seed, i]) as a campaign does",
            "intervals": "two-sided Clopper-Pearson at the study's confidence",
            "paired_tests": "per grid point, every method against the reference (the first): "
            "exact McNemar on violations and Wilcoxon signed-rank on the minimum separation, "
            "Holm-adjusted over the methods of the point",
        },
    }
    write_summary_json(doc, out / SUMMARY_JSON_NAME)
    return doc


def run_study(
    spec: str | Path | StudySpec,
    out: str | Path,
    *,
    executor: str = "local",
    workers: int | None = None,
    chunk_size: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    stream: TextIO | None = None,
    families: FamilySupport | None = None,
) -> StudyOutcome:
    """Run (or resume) a study into ``out`` (see the module docstring).

    Parameters
    ----------
    spec : path or StudySpec
        The study spec file (or a loaded spec).
    out, executor, workers, resume, progress, stream
        As for :func:`~avo_verify.campaign.run_campaign` (``resume`` continues the study
        stored in ``out``; one progress bar for the whole grid).
    chunk_size : int, optional
        Episodes per chunk (of one grid point); default about four chunks per worker over
        the whole study, 16 to 512.
    families : FamilySupport, optional
        Needed for ``family`` entries.

    Raises
    ------
    StudyError
        Bad spec.
    CampaignError
        ``out`` exists without ``resume``, the resume does not match, or workers keep dying.
    """
    t0 = time.perf_counter()
    if not isinstance(spec, StudySpec):
        spec = load_study(spec, families)
    Executor(executor, workers)  # validates --executor and --workers before anything runs
    _check_chunk_size(chunk_size)
    n_workers = workers or default_workers()
    out = Path(out)
    lock = lock_output(out, "study", resume)
    try:
        store = _open_store(spec, out, resume)
    except BaseException:
        lock.release()
        raise
    runs = n_chunks = 0
    try:
        stored = store.done()
        missing = spec.total_runs - len(stored)
        size = chunk_size or min(
            spec.episodes,
            default_chunk_size(math.ceil(missing / max(len(spec.methods), 1)), n_workers),
        )
        tasks = _tasks(spec, stored, size, families)
        bar = ProgressBar(
            spec.total_runs, len(stored), progress, stream or sys.stderr, label="study"
        )

        def done(chunk: PointChunk) -> None:
            nonlocal runs, n_chunks
            res, point = chunk.result, chunk.point
            rows = res.new_rows(lambda m, e: (point, m, e) in stored)
            n = store.write_point_chunk(point, spec.seed, rows, res.log_row(_now()))
            for m, (eps, _) in rows.items():
                stored.update((chunk.point, m, int(e)) for e in eps)
            runs += n
            n_chunks += 1
            bar.advance(n)

        try:
            with Executor(executor, n_workers) as ex:  # one pool for the whole grid
                ex.run(run_point_chunk, tasks, done)
        except ExecutorError as exc:
            raise CampaignError(_executor_message(exc)) from None
        finally:
            bar.close()
        if store.count() != spec.total_runs:  # pragma: no cover - a bug
            raise CampaignError(f"{out}: {store.count()} rows stored, expected {spec.total_runs}")
        summary = _finish(store, spec, out)
        store.set_meta("finished_at", _now())
    finally:
        store.close()
        lock.release()
    return StudyOutcome(out, spec, summary, runs, time.perf_counter() - t0, n_chunks)
