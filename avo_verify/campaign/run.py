"""Running a campaign: :func:`run_campaign` (``avo-verify campaign``).

The missing (method, episode) pairs are cut into chunks of ``chunk_size`` episodes
(:func:`~avo_verify.campaign.episodes.run_chunk`), run on one
:class:`~avo_verify.campaign.executors.Executor`; the parent writes each finished chunk to
SQLite in one transaction (:mod:`avo_verify.campaign.storage`), so a resume runs only what is
not stored. A worker that dies has its chunk run again: Dask reschedules it; the local
executor restarts its pool and resubmits every unfinished chunk (at most
:data:`~avo_verify.campaign.executors.MAX_POOL_RESTARTS` times). The results are then written
as ``episodes.csv`` and ``summary.json`` (:mod:`avo_verify.campaign.summary`).
"""

from __future__ import annotations

import json
import math
import os
import platform
import sqlite3
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .._version import __version__
from ..outpaths import LOCK_NAME, WriterLock
from ..scenario import dumps_scenario
from .episodes import ChunkResult, run_chunk
from .errors import CampaignError, ExecutorError, SpecError
from .executors import MAX_WORKERS, Executor, default_workers, parse_executor
from .progress import ProgressBar
from .spec import CampaignSpec, load_spec
from .storage import (
    CSV_NAME,
    SUMMARY_NAME,
    CampaignStore,
    write_episodes_csv,
    write_summary_json,
)
from .summary import summarize

__all__ = [
    "COMPILED_METHODS",
    "SERIAL_MAX_RUNS",
    "CampaignOutcome",
    "choose_executor",
    "default_chunk_size",
    "run_campaign",
]

Task = tuple[int, tuple[int, ...], tuple[str, ...]]  # (chunk id, episodes, methods)


SERIAL_MAX_RUNS = 1000
"""The automatic executor (``"auto"``, the default) runs a campaign in this process when at
most this many (method, episode) pairs are missing and every method is compiled
(:data:`COMPILED_METHODS`). Each spawned worker pays for its start, its imports and loading
the numba kernels (about a second), while a compiled episode costs milliseconds, so a pool
pays only from several hundred pairs; ``benchmarks/campaign_scaling.py`` measures serial
against the pool (its JSON under ``benchmarks/results/``)."""

SUMMARY_BYTES_PER_RUN = 300
"""About what the final summary holds in memory per (method, episode) pair: its exact order
statistics read every stored row's metrics at once (``docs/limits-and-safety.md``)."""


def check_summary_fits(episodes: int, methods: int, source: str) -> None:
    """Refuse, before anything runs, a campaign whose final summary could not fit: more than
    half of this machine's physical memory at :data:`SUMMARY_BYTES_PER_RUN` a pair (a run
    that would spend days simulating and then fail at its last step).

    Raises
    ------
    SpecError
        Naming ``campaign.episodes``.
    """
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # no sysconf here: nothing to compare with
        return
    need = episodes * methods * SUMMARY_BYTES_PER_RUN
    if need > physical / 2:
        raise SpecError(
            source,
            "campaign.episodes",
            f"{episodes} episodes x {methods} methods: the final summary would hold about "
            f"{need / 1e9:.3g} GB of metrics in memory, more than half of this machine's "
            f"{physical / 1e9:.3g} GB; run fewer episodes, or several campaigns with other seeds",
        )


COMPILED_METHODS = frozenset({"avo", "avo-paper", "straight", "vo", "vo-single"})
"""Built-in methods whose step is a compiled batched kernel (milliseconds per episode). Any
other method (a solver per step and episode, or a user plugin) keeps the process pool: one
episode of ``mpc`` costs seconds, so the pool pays from two episodes."""


def choose_executor(executor: str, runs: int, methods: tuple[str, ...], workers: int) -> str:
    """The executor a campaign runs on: ``executor`` itself unless it is ``"auto"``.

    ``"auto"`` is ``"serial"`` for a small campaign of compiled methods (at most
    :data:`SERIAL_MAX_RUNS` missing pairs, or one worker) and ``"local"`` otherwise. An
    explicit ``"local"``, ``"dask"``, ``"dask://..."`` or ``"serial"`` is always honoured.
    The results are the same on every executor (the seeding rule of
    :mod:`avo_verify.campaign.episodes`).
    """
    if executor != "auto":
        return executor
    compiled = all(m in COMPILED_METHODS for m in methods)
    return "serial" if compiled and (runs <= SERIAL_MAX_RUNS or workers == 1) else "local"


def default_chunk_size(n_episodes: int, workers: int) -> int:
    """About four chunks per worker, between 16 and 512 episodes (512 keeps the tracker's
    arrays in cache; smaller chunks lose less to a kill and balance better)."""
    return int(min(512, max(16, math.ceil(n_episodes / (4 * max(workers, 1))))))


@dataclass
class CampaignOutcome:
    """What :func:`run_campaign` did."""

    out: Path
    spec: CampaignSpec
    summary: dict[str, Any]
    runs: int
    """(method, episode) pairs simulated by this call."""
    wall_s: float
    chunks: int
    executor: str = "local"
    """The executor the chunks ran on (``"auto"`` resolved by :func:`choose_executor`)."""

    def summary_lines(self) -> list[str]:
        """One line per method for the terminal."""
        lines = []
        conf = f"{100 * self.summary['confidence']:g} %"

        def g(v: float | None, unit: str = "") -> str:
            return "n/a" if v is None else f"{v:.3g}{unit}"

        for m, s in self.summary["methods"].items():
            sep = s["min_separation"]
            lines.append(
                f"{m}: {s['episodes']} episodes; violations {s['violations']} "
                f"(rate <= {g(s['violation_upper_bound'])}); collisions {s['collisions']} "
                f"(rate <= {g(s['collision_upper_bound'])}); reached {s['reached']}; "
                f"min separation min {g(sep['min'], ' m')}, p05 {g(sep['p05'], ' m')} "
                f"[{conf} one-sided bounds]"
            )
        lines.append(f"wrote {self.out / CSV_NAME} and {self.out / SUMMARY_NAME}")
        return lines


def package_versions() -> dict[str, str]:
    import scipy  # slow import: only its version is read

    try:
        import numba  # optional: the version of the JIT

        numba_v = numba.__version__
    except ImportError:  # pragma: no cover
        numba_v = "absent"
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba_v,
        "avo-verify": __version__,
    }


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def reopen_store(
    store_cls: type[CampaignStore], out: Path, canonical: dict[str, Any], what: str
) -> Any:
    """Open the store in ``out`` to resume it, if it was started with the same ``canonical``
    settings (a run of ``what``: "campaign", "study"); records the resume time.

    Raises
    ------
    CampaignError
        No store, a store cut short while being created, or other settings (named).
    """
    name = store_cls.FILE
    if not (out / name).is_file():
        raise CampaignError(f"{out}: --resume, but there is no {name} to resume")
    try:
        store = store_cls.open(out)
    except sqlite3.DatabaseError as exc:
        raise CampaignError(
            f"{out}: cannot resume: {exc} (a run killed while creating it? remove {out})"
        ) from None
    stored = store.meta().get("canonical")
    if stored != json.dumps(canonical, sort_keys=True):
        old = json.loads(stored) if stored else {}
        diff = sorted(k for k in canonical.keys() | old.keys() if old.get(k) != canonical.get(k))
        store.close()
        raise CampaignError(
            f"{out}: the spec differs from the one this {what} was started with "
            f"(in {', '.join(diff) or 'format'}); start a new directory instead"
        )
    resumed = json.loads(store.meta().get("resumed_at", "[]"))
    store.set_meta("resumed_at", [*resumed, utc_now()])
    return store


def require_new_directory(out: Path, what: str) -> None:
    """Refuse an ``out`` that exists and is not empty (a run of ``what`` without --resume)."""
    if out.exists() and (not out.is_dir() or any(c.name != LOCK_NAME for c in out.iterdir())):
        raise CampaignError(
            f"{out} already exists and is not empty: use --resume to continue the {what} "
            "stored there, or choose another directory"
        )


def lock_output(out: Path, what: str, resume: bool) -> WriterLock:
    """The writer lock of ``out`` (created for a new run): a second writer of the same
    folder, a concurrent ``--resume`` for instance, is refused naming the holder."""
    if not resume:
        require_new_directory(out, what)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CampaignError(f"{out}: cannot create the folder ({exc.strerror})") from None
    elif not out.is_dir():
        raise CampaignError(f"{out}: --resume, but there is no {what} to resume")
    return WriterLock(out, what)


def _open_store(spec: CampaignSpec, out: Path, resume: bool) -> CampaignStore:
    canonical = json.dumps(spec.canonical(), sort_keys=True)
    if resume:
        return reopen_store(CampaignStore, out, spec.canonical(), "campaign")
    require_new_directory(out, "campaign")
    return CampaignStore.create(
        out,
        spec.scenario.n_obstacles,
        {
            "spec_path": spec.source,
            "spec_text": spec.text,
            "canonical": canonical,
            "seed": str(spec.seed),
            "methods": list(spec.methods),
            "scenario_ref": spec.scenario_ref,
            "scenario_toml": dumps_scenario(spec.scenario),
            "versions": package_versions(),
            "started_at": utc_now(),
        },
    )


def _tasks(spec: CampaignSpec, store: CampaignStore, chunk_size: int) -> Iterator[Task]:
    """The chunks of missing (episode, methods) pairs, generated lazily: the store is asked
    for one window of ``chunk_size`` episodes at a time, so memory does not grow with
    ``spec.episodes`` (a campaign of 10^9 episodes starts at once)."""
    need: list[tuple[int, tuple[str, ...]]] = []
    n = 0
    for lo in range(0, spec.episodes, chunk_size):
        hi = min(lo + chunk_size, spec.episodes)
        stored = store.done_between(spec.methods, lo, hi)
        for e in range(lo, hi):
            ms = tuple(m for m in spec.methods if (m, e) not in stored)
            if ms:
                need.append((e, ms))
            if len(need) == chunk_size:
                yield _task(n, need, spec.methods)
                n += 1
                need = []
    if need:
        yield _task(n, need, spec.methods)


def _task(n: int, part: list[tuple[int, tuple[str, ...]]], methods: tuple[str, ...]) -> Task:
    used = tuple(m for m in methods if any(m in ms for _, ms in part))
    return (n, tuple(e for e, _ in part), used)


def campaign_info(spec: CampaignSpec) -> dict[str, Any]:
    return {
        "spec": spec.source,
        "seed": spec.seed,
        "episodes": spec.episodes,
        "methods": list(spec.methods),
        "reference": spec.methods[0],
        "scenario": spec.scenario.name or spec.scenario_ref,
        "noise": spec.noise.to_dict(),
        "perturb": asdict(spec.perturb),
    }


def run_campaign(
    spec: str | Path | CampaignSpec,
    out: str | Path,
    *,
    executor: str = "auto",
    workers: int | None = None,
    chunk_size: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    stream: TextIO | None = None,
) -> CampaignOutcome:
    """Run (or resume) a campaign and write ``DIR/campaign.sqlite``, ``episodes.csv``,
    ``summary.json``.

    Parameters
    ----------
    spec : path or CampaignSpec
        The spec file (or an already loaded spec).
    out : path
        Output directory; must not exist (or be empty) unless ``resume``.
    executor : str
        ``"auto"`` (default: :func:`choose_executor`, serial for small campaigns of compiled
        methods, else ``"local"``), ``"local"``, ``"dask"``, ``"dask://HOST:PORT"`` or
        ``"serial"``.
    workers : int, optional
        Worker processes (local pool or LocalCluster); default: the CPUs available.
    chunk_size : int, optional
        Episodes per chunk; default about four chunks per worker, 16 to 512.
    resume : bool
        Continue the campaign stored in ``out`` (the spec must be the same).
    progress : bool, optional
        Force the progress bar on or off; default: on when ``stream`` is a TTY and the
        ``CI`` environment variable is unset.
    stream : text stream, optional
        Where the progress bar goes (default ``sys.stderr``).

    Returns
    -------
    CampaignOutcome

    Raises
    ------
    SpecError
        Bad spec.
    CampaignError
        ``out`` exists without ``resume``, or ``resume`` does not match, or workers keep dying.
    """
    t0 = time.perf_counter()
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    if executor != "auto":
        parse_executor(executor)  # a bad --executor is refused before anything is written
    if workers is not None and (isinstance(workers, bool) or not 1 <= workers <= MAX_WORKERS):
        raise CampaignError(f"--workers must be in [1, {MAX_WORKERS}], got {workers!r}")
    check_chunk_size(chunk_size)
    check_summary_fits(spec.episodes, len(spec.methods), spec.source)
    n_workers = workers or default_workers()
    out = Path(out)
    lock = lock_output(out, "campaign", resume)
    try:
        store = _open_store(spec, out, resume)
    except BaseException:
        lock.release()
        raise
    runs = 0
    n_chunks = 0
    try:
        n_stored = store.count()
        missing = spec.episodes * len(spec.methods) - n_stored
        kind = choose_executor(executor, missing, spec.methods, n_workers)
        per_method = math.ceil(missing / max(len(spec.methods), 1))
        # serially a chunk is only a transaction: one chunk of up to 512 episodes costs the
        # per-step Python overhead once (about 15 % less CPU than 63-episode chunks)
        auto_size = min(512, max(1, per_method)) if kind == "serial" else None
        size = chunk_size or auto_size or default_chunk_size(per_method, n_workers)
        tasks = _tasks(spec, store, size)
        bar = ProgressBar(
            spec.episodes * len(spec.methods), n_stored, progress, stream or sys.stderr
        )
        plan = spec.plan()

        def done(res: ChunkResult) -> None:
            nonlocal runs, n_chunks
            lo, hi = int(res.episodes.min()), int(res.episodes.max()) + 1
            stored = store.done_between(spec.methods, lo, hi)
            rows = res.new_rows(lambda m, e: (m, e) in stored)
            n = store.write_chunk(spec.seed, rows, log=res.log_row(utc_now()))
            runs += n
            n_chunks += 1
            bar.advance(n)

        try:
            with Executor(kind, n_workers) as ex:
                ex.run(run_chunk, ((plan, eps, ms) for _, eps, ms in tasks), done)
        except ExecutorError as exc:
            raise CampaignError(executor_message(exc)) from None
        finally:
            bar.close()
        if store.count() != spec.episodes * len(spec.methods):  # pragma: no cover - a bug
            raise CampaignError(
                f"{out}: {store.count()} rows stored, expected {spec.episodes * len(spec.methods)}"
            )
        write_episodes_csv(store, out / CSV_NAME, spec.methods)
        summary = summarize(
            store.load(spec.methods), spec.methods, spec.confidence, campaign_info(spec)
        )
        write_summary_json(summary, out / SUMMARY_NAME)
        store.set_meta("finished_at", utc_now())
    finally:
        store.close()
        lock.release()
    return CampaignOutcome(
        out=out,
        spec=spec,
        summary=summary,
        runs=runs,
        wall_s=time.perf_counter() - t0,
        chunks=n_chunks,
        executor=kind,
    )


def check_chunk_size(chunk_size: int | None) -> None:
    """Refuse a ``--chunk-size`` below 1 (or a bool) with :class:`CampaignError`."""
    if chunk_size is not None and (isinstance(chunk_size, bool) or chunk_size < 1):
        raise CampaignError(f"--chunk-size must be >= 1, got {chunk_size!r}")


def executor_message(exc: ExecutorError) -> str:
    keep = "(the stored results are kept: fix the cause and --resume)"
    if exc.killed is not None:
        return f"a chunk killed {exc.killed} workers repeatedly {keep}"
    if exc.restarts is not None:
        return (
            f"worker processes died {exc.restarts} times; {exc.unfinished} chunks unfinished "
            + keep
        )
    return str(exc)
