"""Monte Carlo campaigns: a TOML spec, many noisy episodes per method, stored and summarised.

``avo-verify campaign SPEC --out DIR [--executor local|dask|dask://HOST:PORT] [--workers N]
[--chunk-size K] [--resume]`` runs :func:`run_campaign`.

The spec (TOML)
---------------
::

    [campaign]                  # required
    seed = 20240601             # int >= 0
    episodes = 10000            # int >= 1
    methods = ["avo", "vo"]     # registered names or package.module:attribute; the first
                                # is the reference of the paired comparisons
    scenario = "paper"          # built-in name, or a file relative to the spec
    confidence = 0.95           # optional, in (0, 1)

    [noise]                     # required (every key optional; defaults: no noise)
    position_sigma = 0.0        # m, Cartesian, per axis
    range_sigma = 0.0           # m
    bearing_sigma_deg = 0.0     # deg
    detection_range = inf       # m, centre to centre
    detection_probability = 1.0 # per step and obstacle
    accel_sigma = 0.0           # m/s^2, tracker process noise
    init_velocity_sigma = 0.1   # m/s, tracker velocity prior at track initiation

    [perturb]                   # optional: per-episode variations of the scenario
    obstacle_position_sigma = 0.0     # m, per axis, each obstacle
    obstacle_heading_sigma_deg = 0.0  # deg
    obstacle_speed_sigma = 0.0        # m/s
    rover_position_sigma = 0.0        # m, per axis
    rover_heading_sigma_deg = 0.0     # deg
    goal_position_sigma = 0.0         # m, per axis

Every error names the file, the key and the reason (:class:`SpecError`, a
:class:`~avo_verify.scenario.ScenarioError`, so the CLI exits 2 without a traceback).

Random numbers
--------------
Episode ``i`` draws everything from ``SeedSequence([seed, i])``: its scenario perturbation
from the child :data:`~avo_verify.sensing.PERTURB_STREAM` and its sensor noise from the child
:data:`~avo_verify.sensing.SENSOR_STREAM`. Every method runs episode ``i`` on the same
perturbed scenario with the same noise draws (common random numbers), and nothing depends on
the batch, the chunk, the worker or the executor. A perturbation is drawn as
``5 + 4 M`` standard normals (rover x, y, heading; goal x, y; per obstacle x, y, heading,
speed); a draw that makes an obstacle overlap the rover at ``t = 0``, gives an obstacle a
negative speed or puts the rover inside the goal circle (unless the base scenario starts
there) is rejected and drawn again from the same stream (a truncated normal), at most
:data:`MAX_PERTURB_ATTEMPTS` times.

Execution
---------
The missing (method, episode) pairs are cut into chunks of ``chunk_size`` episodes; a chunk is
one batched :func:`~avo_verify.simulator.simulate` call per method over its episodes
(:func:`run_chunk`). Chunks run on an executor: ``local`` (default; a
``ProcessPoolExecutor`` with the ``spawn`` context, single-threaded BLAS in the workers),
``dask`` (a ``distributed.LocalCluster`` of ``workers`` processes), ``dask://HOST:PORT`` (a
running scheduler; the workers need this package installed) or ``serial`` (in this process,
for debugging). The parent writes each finished chunk to SQLite in one transaction
(:mod:`avo_verify.storage`); a resume runs only what is not stored. A worker that dies has its
chunk run again: Dask reschedules it; the local executor restarts its pool and resubmits
every unfinished chunk (at most :data:`MAX_POOL_RESTARTS` times).

The numba kernels are compiled once and cached on disk (``avo_verify._jit``); workers load
them from the cache, and each chunk reports how many kernels it had to compile
(``chunks.numba_cache_misses`` in the store; 0 once the cache is warm).
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import platform
import sqlite3
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from . import __version__
from .scenario import Scenario, ScenarioError, dumps_scenario, read_toml, resolve_scenario
from .sensing import NoiseConfig, NoisySensor, perturb_seed_sequence
from .simulator import METRIC_NAMES, WALL_METRIC_NAMES, Batch, simulate
from .storage import (
    CSV_NAME,
    DB_NAME,
    SUMMARY_NAME,
    CampaignStore,
    summarize,
    write_episodes_csv,
    write_summary_json,
)

__all__ = [
    "MAX_PERTURB_ATTEMPTS",
    "MAX_POOL_RESTARTS",
    "CampaignError",
    "CampaignOutcome",
    "CampaignPlan",
    "CampaignSpec",
    "ChunkResult",
    "PerturbConfig",
    "SpecError",
    "episode_scenario",
    "load_spec",
    "measure_campaign_throughput",
    "numba_cache_stats",
    "parse_spec",
    "perturb_scenario",
    "run_campaign",
    "run_chunk",
]

MAX_PERTURB_ATTEMPTS = 1000
"""Draws of one episode's perturbation before the spec is declared unusable."""
MAX_POOL_RESTARTS = 3
"""Times the local process pool may break (a worker died) before the campaign gives up."""

# Test-only hooks (environment variables read in the worker; documented for the test-suite):
# - crash: the worker running the chunk that contains episode CRASH_EPISODE calls os._exit
#   the first time (the marker file records that it did);
# - hold: the worker running the chunk that contains episode HOLD_EPISODE waits until the
#   file HOLD_FILE exists (at most 120 s), so a test can kill the campaign mid-run.
_CRASH_EPISODE = "AVO_VERIFY_TEST_CRASH_EPISODE"
_CRASH_MARKER = "AVO_VERIFY_TEST_CRASH_MARKER"
_HOLD_EPISODE = "AVO_VERIFY_TEST_HOLD_EPISODE"
_HOLD_FILE = "AVO_VERIFY_TEST_HOLD_FILE"


class SpecError(ScenarioError):
    """A campaign spec that cannot be used: names the file, the key and the reason."""


class CampaignError(Exception):
    """The campaign cannot run as asked (output directory exists, resume does not match,
    workers keep dying). The CLI reports it and exits 2."""


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class PerturbConfig:
    """Per-episode random variations of the scenario (the ``[perturb]`` table).

    Every value is the standard deviation of a zero-mean normal offset: positions in m (per
    axis), headings in deg, speeds in m/s. All >= 0; all zero means no perturbation.
    """

    obstacle_position_sigma: float = 0.0
    obstacle_heading_sigma_deg: float = 0.0
    obstacle_speed_sigma: float = 0.0
    rover_position_sigma: float = 0.0
    rover_heading_sigma_deg: float = 0.0
    goal_position_sigma: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{f.name}: expected a number, got {v!r}")
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f.name}: must be finite and >= 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    @property
    def is_zero(self) -> bool:
        """No perturbation at all."""
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


@dataclass(frozen=True)
class CampaignPlan:
    """What a worker needs to run any episode of a campaign (small and picklable)."""

    source: str
    seed: int
    scenario: Scenario
    noise: NoiseConfig
    perturb: PerturbConfig


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec.

    Attributes
    ----------
    source : str
        The spec file (for messages).
    text : str
        The spec file's text, stored with the results.
    seed, episodes : int
        Campaign seed and number of episodes (per method).
    methods : tuple of str
        Controller names; ``methods[0]`` is the reference.
    scenario_ref : str
        The ``scenario`` value as written.
    scenario : Scenario
        The resolved base scenario.
    confidence : float
        Confidence level of the summary's intervals.
    noise : NoiseConfig
    perturb : PerturbConfig
    """

    source: str
    text: str
    seed: int
    episodes: int
    methods: tuple[str, ...]
    scenario_ref: str
    scenario: Scenario
    confidence: float = 0.95
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)

    def plan(self) -> CampaignPlan:
        """The worker-side part of the spec."""
        return CampaignPlan(self.source, self.seed, self.scenario, self.noise, self.perturb)

    def canonical(self) -> dict[str, Any]:
        """Everything that determines the results, as JSON-ready data (the resume check)."""
        return {
            "seed": self.seed,
            "episodes": self.episodes,
            "methods": list(self.methods),
            "confidence": self.confidence,
            "scenario": dumps_scenario(self.scenario),
            "noise": self.noise.to_dict(),
            "perturb": asdict(self.perturb),
        }


_TABLES = ("campaign", "noise", "perturb")
_REQUIRED_TABLES = ("campaign", "noise")
_CAMPAIGN_KEYS = ("seed", "episodes", "methods", "scenario", "confidence")
_CAMPAIGN_REQUIRED = ("seed", "episodes", "methods", "scenario")
_NOISE_KEYS = tuple(f.name for f in fields(NoiseConfig))
_PERTURB_KEYS = tuple(f.name for f in fields(PerturbConfig))


def _int(v: Any, source: str, key: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SpecError(source, key, f"expected an integer, got {type(v).__name__} {v!r}")
    if not lo <= v <= hi:
        raise SpecError(source, key, f"must be in [{lo}, {hi}], got {v!r}")
    return int(v)


def _num(v: Any, source: str, key: str, *, allow_inf: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SpecError(source, key, f"expected a number, got {type(v).__name__} {v!r}")
    f = float(v)
    if math.isnan(f) or (math.isinf(f) and not allow_inf):
        raise SpecError(source, key, f"must be finite, got {v!r}")
    return f


def _check_keys(raw: Any, table: str, allowed: Sequence[str], source: str) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise SpecError(source, f"[{table}]", f"expected a table, got {type(raw).__name__}")
    for k in raw:
        if k not in allowed:
            raise SpecError(source, f"{table}.{k}", f"unknown key (allowed: {', '.join(allowed)})")
    return raw


def _parse_methods(v: Any, source: str) -> tuple[str, ...]:
    key = "campaign.methods"
    if not isinstance(v, list) or not v:
        raise SpecError(source, key, f"expected a non-empty array of method names, got {v!r}")
    from .registry import UnknownController, load_controller

    out: list[str] = []
    for i, name in enumerate(v):
        k = f"{key}[{i}]"
        if not isinstance(name, str) or not name:
            raise SpecError(source, k, f"expected a method name, got {name!r}")
        if name in out:
            raise SpecError(source, k, f"method {name!r} listed twice")
        try:
            load_controller(name)
        except UnknownController as exc:
            raise SpecError(source, k, str(exc)) from None
        out.append(name)
    return tuple(out)


def _resolve(ref: str, base_dir: Path, source: str) -> Scenario:
    p = Path(ref)
    candidate = p if p.is_absolute() else base_dir / p
    if candidate.is_file():
        return resolve_scenario(candidate)
    from .scenario import BUILTIN_SCENARIOS

    if ref in BUILTIN_SCENARIOS:
        return resolve_scenario(ref)
    raise SpecError(
        source,
        "campaign.scenario",
        f"{ref!r} is neither a file (looked for {candidate}) nor a built-in scenario "
        f"({', '.join(BUILTIN_SCENARIOS)})",
    )


def parse_spec(
    data: Mapping[str, Any], source: str = "<memory>", base_dir: str | Path = ".", text: str = ""
) -> CampaignSpec:
    """Validate a decoded campaign TOML document.

    Parameters
    ----------
    data : mapping
        The decoded TOML.
    source : str
        Name of the file, for messages.
    base_dir : path
        Directory a relative ``campaign.scenario`` path is resolved against.
    text : str
        The file's text (kept in :attr:`CampaignSpec.text`).

    Raises
    ------
    SpecError
        Naming ``source``, the key and the reason. A scenario file's own errors are raised
        as the :class:`ScenarioError` of that file.
    """
    for k in data:
        if k not in _TABLES:
            raise SpecError(source, k, f"unknown key (allowed tables: {', '.join(_TABLES)})")
    for t in _REQUIRED_TABLES:
        if t not in data:
            raise SpecError(source, f"[{t}]", "missing required table")
    c = _check_keys(data["campaign"], "campaign", _CAMPAIGN_KEYS, source)
    for k in _CAMPAIGN_REQUIRED:
        if k not in c:
            raise SpecError(source, f"campaign.{k}", "missing required key")
    seed = _int(c["seed"], source, "campaign.seed", 0, 2**63 - 1)
    episodes = _int(c["episodes"], source, "campaign.episodes", 1, 10**9)
    confidence = 0.95
    if "confidence" in c:
        confidence = _num(c["confidence"], source, "campaign.confidence")
        if not 0.0 < confidence < 1.0:
            raise SpecError(source, "campaign.confidence", f"must be in (0, 1), got {confidence!r}")
    ref = c["scenario"]
    if not isinstance(ref, str) or not ref:
        raise SpecError(
            source, "campaign.scenario", f"expected a file or built-in name, got {ref!r}"
        )

    n = _check_keys(data["noise"], "noise", _NOISE_KEYS, source)
    noise_kw: dict[str, float] = {}
    for k, v in n.items():
        key = f"noise.{k}"
        f = _num(v, source, key, allow_inf=(k == "detection_range"))
        if k == "detection_probability":
            if not 0.0 <= f <= 1.0:
                raise SpecError(source, key, f"a probability must be in [0, 1], got {v!r}")
        elif k == "detection_range":
            if not f > 0.0:
                raise SpecError(source, key, f"must be > 0 m (or inf), got {v!r}")
        elif k == "init_velocity_sigma":
            if not f > 0.0:
                raise SpecError(source, key, f"must be > 0 m/s, got {v!r}")
        elif f < 0.0:
            raise SpecError(source, key, f"a standard deviation must be >= 0, got {v!r}")
        noise_kw[k] = f
    perturb_kw: dict[str, float] = {}
    if "perturb" in data:
        pt = _check_keys(data["perturb"], "perturb", _PERTURB_KEYS, source)
        for k, v in pt.items():
            f = _num(v, source, f"perturb.{k}")
            if f < 0.0:
                raise SpecError(
                    source, f"perturb.{k}", f"a standard deviation must be >= 0, got {v!r}"
                )
            perturb_kw[k] = f
    methods = _parse_methods(c["methods"], source)
    scenario = _resolve(ref, Path(base_dir), source)
    return CampaignSpec(
        source=source,
        text=text,
        seed=seed,
        episodes=episodes,
        methods=methods,
        scenario_ref=ref,
        scenario=scenario,
        confidence=confidence,
        noise=NoiseConfig(**noise_kw),
        perturb=PerturbConfig(**perturb_kw),
    )


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file (see the module docstring).

    Raises
    ------
    SpecError
        If the file is missing, is not TOML or breaks the schema.
    """
    path = Path(path)
    data, text = read_toml(path, SpecError)
    return parse_spec(data, str(path), path.parent, text)


# --------------------------------------------------------------------------- episodes


def perturb_scenario(
    base: Scenario, perturb: PerturbConfig, rng: np.random.Generator, source: str = "<memory>"
) -> Scenario:
    """One random variation of ``base`` (rejection sampling; see the module docstring).

    Raises
    ------
    SpecError
        If :data:`MAX_PERTURB_ATTEMPTS` draws in a row are rejected.
    """
    if perturb.is_zero:
        return base
    m = base.n_obstacles
    p = perturb
    r, g = base.rover, base.goal
    starts_in_goal = math.dist(r.position, g.position) <= g.radius
    for _ in range(MAX_PERTURB_ATTEMPTS):
        n = rng.standard_normal(5 + 4 * m)
        rover = replace(
            r,
            position=(
                r.position[0] + p.rover_position_sigma * n[0],
                r.position[1] + p.rover_position_sigma * n[1],
            ),
            heading_deg=r.heading_deg + p.rover_heading_sigma_deg * n[2],
        )
        goal = replace(
            g,
            position=(
                g.position[0] + p.goal_position_sigma * n[3],
                g.position[1] + p.goal_position_sigma * n[4],
            ),
        )
        obstacles = []
        # a start inside the goal is rejected unless the base scenario starts there too
        ok = starts_in_goal or math.dist(rover.position, goal.position) > goal.radius
        for j, o in enumerate(base.obstacles):
            q = n[5 + 4 * j : 9 + 4 * j]
            o2 = replace(
                o,
                position=(
                    o.position[0] + p.obstacle_position_sigma * q[0],
                    o.position[1] + p.obstacle_position_sigma * q[1],
                ),
                heading_deg=o.heading_deg + p.obstacle_heading_sigma_deg * q[2],
                speed=o.speed + p.obstacle_speed_sigma * q[3],
            )
            ok = ok and o2.speed >= 0.0
            ok = ok and math.dist(o2.position, rover.position) >= o2.radius + rover.radius
            obstacles.append(o2)
        if ok:
            return replace(base, rover=rover, goal=goal).with_obstacles(tuple(obstacles))
    raise SpecError(
        source,
        "[perturb]",
        f"{MAX_PERTURB_ATTEMPTS} perturbations in a row overlap the rover, give a negative "
        "speed or start inside the goal: reduce the sigmas",
    )


def episode_scenario(plan: CampaignPlan | CampaignSpec, episode: int) -> Scenario:
    """The scenario episode ``episode`` runs (the base scenario, perturbed from its stream)."""
    if isinstance(plan, CampaignSpec):
        plan = plan.plan()
    if plan.perturb.is_zero:
        return plan.scenario
    rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(plan.seed, episode)))
    return perturb_scenario(plan.scenario, plan.perturb, rng, plan.source)


@dataclass
class ChunkResult:
    """The metrics of one chunk: ``results[method][column]`` is aligned with ``episodes``."""

    episodes: np.ndarray
    results: dict[str, dict[str, np.ndarray]]
    worker: str
    wall_s: float
    cpu_s: float
    numba_cache_hits: int
    numba_cache_misses: int


def numba_cache_stats() -> tuple[int, int]:
    """``(hits, misses)``: compiled kernels of this package (and ``comparators``) this
    process loaded from numba's on-disk cache, and those it had to compile."""
    hits = misses = 0
    for name, mod in list(sys.modules.items()):
        if mod is None or not name.startswith(("avo_verify", "comparators")):
            continue
        for obj in list(vars(mod).values()):
            stats = getattr(obj, "stats", None)
            if hasattr(obj, "py_func") and hasattr(stats, "cache_misses"):
                hits += int(sum(stats.cache_hits.values()))
                misses += int(sum(stats.cache_misses.values()))
    return hits, misses


def _test_hooks(episodes: Sequence[int]) -> None:
    crash = os.environ.get(_CRASH_EPISODE)
    if crash is not None and int(crash) in episodes:
        marker = os.environ[_CRASH_MARKER]
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass  # crashed once already: run normally
        else:
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            os._exit(17)
    hold = os.environ.get(_HOLD_EPISODE)
    if hold is not None and int(hold) in episodes:
        path = Path(os.environ[_HOLD_FILE])
        deadline = time.monotonic() + 120.0
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.01)


def run_chunk(plan: CampaignPlan, episodes: Sequence[int], methods: Sequence[str]) -> ChunkResult:
    """Run episodes ``episodes`` of a campaign with each method (one batched call each).

    Parameters
    ----------
    plan : CampaignPlan
    episodes : sequence of int
        Episode indices.
    methods : sequence of str
        Controller names.

    Returns
    -------
    ChunkResult
        Every metric column (:func:`avo_verify.storage.metric_columns`) per method.
    """
    _test_hooks(episodes)
    t0, c0 = time.perf_counter(), time.process_time()
    eps = np.asarray(episodes, dtype=np.int64)
    scenarios = [episode_scenario(plan, int(e)) for e in eps]
    return simulate_chunk(scenarios, eps, methods, plan.noise, plan.seed, t0, c0)


def simulate_chunk(
    scenarios: Sequence[Scenario],
    episodes: np.ndarray,
    methods: Sequence[str],
    noise: NoiseConfig,
    seed: int,
    t0: float | None = None,
    c0: float | None = None,
) -> ChunkResult:
    """Simulate a chunk's episodes with each method (one batched call each) and collect the
    metric columns; shared by :func:`run_chunk` and the gate's family chunks.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Episode ``episodes[k]`` runs ``scenarios[k]``.
    episodes : ndarray of int
        Episode indices (the sensor's per-episode streams).
    methods : sequence of str
        Controller names.
    noise : NoiseConfig
        The sensor model.
    seed : int
        Campaign seed of the sensor streams.
    t0, c0 : float, optional
        Wall and process clocks at the start of the chunk (default: now).
    """
    from .registry import load_controller

    t0 = time.perf_counter() if t0 is None else t0
    c0 = time.process_time() if c0 is None else c0
    eps = np.asarray(episodes, dtype=np.int64)
    batch = Batch.from_scenarios(list(scenarios))
    results: dict[str, dict[str, np.ndarray]] = {}
    for method in methods:
        res = simulate(batch, load_controller(method), sensor=NoisySensor(noise, seed), seeds=eps)
        cols = {k: np.asarray(res.metrics[k]) for k in (*METRIC_NAMES, *WALL_METRIC_NAMES)}
        per = np.asarray(res.metrics["per_obstacle_min_separation"])
        for i in range(per.shape[1]):
            cols[f"obs{i}_min_separation"] = per[:, i]
        results[method] = cols
    hits, misses = numba_cache_stats()
    return ChunkResult(
        episodes=eps,
        results=results,
        worker=f"{platform.node()}:{os.getpid()}",
        wall_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        numba_cache_hits=hits,
        numba_cache_misses=misses,
    )


# --------------------------------------------------------------------------- executors

Task = tuple[int, tuple[int, ...], tuple[str, ...]]  # (task id, episodes, methods)


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Spawned workers get single-threaded BLAS/OpenMP unless the user chose otherwise."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    for k in keys:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_serial(plan: CampaignPlan, tasks: Sequence[Task], done: Callable[[ChunkResult], None]):
    for _, eps, methods in tasks:
        done(run_chunk(plan, eps, methods))


def _run_local(
    plan: CampaignPlan,
    tasks: Sequence[Task],
    done: Callable[[ChunkResult], None],
    workers: int,
) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pending = {t[0]: t for t in tasks}
    breaks = 0
    ctx = multiprocessing.get_context("spawn")
    while pending:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx)
        broken = False
        try:
            with single_threaded_children():
                futures = {
                    pool.submit(run_chunk, plan, eps, methods): tid
                    for tid, eps, methods in pending.values()
                }
            for fut in as_completed(futures):
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                done(res)
                del pending[futures[fut]]
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        if broken and pending:
            breaks += 1
            if breaks > MAX_POOL_RESTARTS:
                raise CampaignError(
                    f"worker processes died {breaks} times; {len(pending)} chunks unfinished "
                    "(the stored results are kept: fix the cause and --resume)"
                )


def _run_dask(
    plan: CampaignPlan,
    tasks: Sequence[Task],
    done: Callable[[ChunkResult], None],
    workers: int,
    address: str | None,
) -> None:
    import logging

    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    with contextlib.ExitStack() as stack:
        if address is None:
            # the workers' statistical profiler samples every stack every 10 ms and competes
            # for the GIL with the simulation (~10 % of the CPU here): off in our own cluster
            stack.enter_context(dask.config.set({"distributed.worker.profile.enabled": False}))
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(address, timeout="30s"))
        token = uuid.uuid4().hex[:12]  # keys unique per campaign run: a scheduler may be shared
        futures = [
            client.submit(run_chunk, plan, eps, methods, pure=False, key=f"avo-chunk-{token}-{tid}")
            for tid, eps, methods in tasks
        ]
        try:
            for _, res in as_completed(futures, with_results=True):
                done(res)
        except KilledWorker as exc:
            raise CampaignError(
                f"a chunk killed {exc.args[0] if exc.args else 'its'} workers repeatedly "
                "(the stored results are kept: fix the cause and --resume)"
            ) from None
        finally:
            for f in futures:
                f.cancel()


def parse_executor(executor: str) -> tuple[str, str | None]:
    """``("serial" | "local" | "dask", scheduler address or None)`` of an --executor value."""
    if executor in ("serial", "local", "dask"):
        return executor, None
    if executor.startswith("dask://") and len(executor) > len("dask://"):
        return "dask", "tcp://" + executor[len("dask://") :]
    raise CampaignError(
        f"--executor: unknown executor {executor!r} (local, dask, dask://HOST:PORT or serial)"
    )


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _default_chunk_size(n_episodes: int, workers: int) -> int:
    """About four chunks per worker, between 16 and 512 episodes (512 keeps the tracker's
    arrays in cache; smaller chunks lose less to a kill and balance better)."""
    return int(min(512, max(16, math.ceil(n_episodes / (4 * max(workers, 1))))))


# --------------------------------------------------------------------------- progress


class _Progress:
    """A rich progress bar on a TTY stderr outside CI; nothing otherwise."""

    def __init__(self, total: int, done: int, enabled: bool | None, stream: TextIO) -> None:
        if enabled is None:
            isatty = getattr(stream, "isatty", None)
            enabled = bool(isatty and isatty()) and not os.environ.get("CI")
        self._bar = None
        if not enabled or total <= done:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("campaign"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]} episodes/s"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(file=stream),
            transient=False,
        )
        self._task = self._bar.add_task("campaign", total=total, completed=done, rate="-")
        self._t0 = time.perf_counter()
        self._n = 0
        self._bar.start()

    def advance(self, n: int) -> None:
        if self._bar is None:
            return
        self._n += n
        rate = self._n / max(time.perf_counter() - self._t0, 1e-9)
        self._bar.update(self._task, advance=n, rate=f"{rate:.3g}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


# --------------------------------------------------------------------------- campaign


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


def _versions() -> dict[str, str]:
    import scipy

    try:
        import numba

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


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _open_store(spec: CampaignSpec, out: Path, resume: bool) -> CampaignStore:
    canonical = json.dumps(spec.canonical(), sort_keys=True)
    if resume:
        if not (out / DB_NAME).is_file():
            raise CampaignError(f"{out}: --resume, but there is no {DB_NAME} to resume")
        try:
            store = CampaignStore.open(out)
        except sqlite3.DatabaseError as exc:
            raise CampaignError(
                f"{out}: cannot resume: {exc} (a run killed while creating it? remove {out})"
            ) from None
        stored = store.meta().get("canonical")
        if stored != canonical:
            old = json.loads(stored) if stored else {}
            new = spec.canonical()
            diff = sorted(k for k in new.keys() | old.keys() if old.get(k) != new.get(k))
            store.close()
            raise CampaignError(
                f"{out}: the spec differs from the one this campaign was started with "
                f"(in {', '.join(diff) or 'format'}); start a new directory instead"
            )
        resumed = json.loads(store.meta().get("resumed_at", "[]"))
        store.set_meta("resumed_at", [*resumed, _now()])
        return store
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CampaignError(
            f"{out} already exists and is not empty: use --resume to continue the campaign "
            "stored there, or choose another directory"
        )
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
            "versions": _versions(),
            "started_at": _now(),
        },
    )


def _tasks(spec: CampaignSpec, stored: set[tuple[str, int]], chunk_size: int) -> list[Task]:
    need = []
    for e in range(spec.episodes):
        ms = tuple(m for m in spec.methods if (m, e) not in stored)
        if ms:
            need.append((e, ms))
    tasks: list[Task] = []
    for i in range(0, len(need), chunk_size):
        part = need[i : i + chunk_size]
        methods = tuple(m for m in spec.methods if any(m in ms for _, ms in part))
        tasks.append((len(tasks), tuple(e for e, _ in part), methods))
    return tasks


def _campaign_info(spec: CampaignSpec) -> dict[str, Any]:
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
    executor: str = "local",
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
        ``"local"``, ``"dask"``, ``"dask://HOST:PORT"`` or ``"serial"``.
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
    kind, address = parse_executor(executor)
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise CampaignError(f"--workers must be >= 1, got {workers!r}")
    if chunk_size is not None and (isinstance(chunk_size, bool) or chunk_size < 1):
        raise CampaignError(f"--chunk-size must be >= 1, got {chunk_size!r}")
    n_workers = workers or _default_workers()
    out = Path(out)
    store = _open_store(spec, out, resume)
    runs = 0
    n_chunks = 0
    try:
        stored = store.done()
        missing = spec.episodes * len(spec.methods) - len(stored)
        size = chunk_size or _default_chunk_size(
            math.ceil(missing / max(len(spec.methods), 1)), n_workers
        )
        tasks = _tasks(spec, stored, size)
        bar = _Progress(
            spec.episodes * len(spec.methods), len(stored), progress, stream or sys.stderr
        )
        plan = spec.plan()

        def done(res: ChunkResult) -> None:
            nonlocal runs, n_chunks
            rows = {}
            for m, cols in res.results.items():
                keep = np.array([(m, int(e)) not in stored for e in res.episodes], dtype=bool)
                if keep.any():
                    rows[m] = (
                        res.episodes[keep],
                        {c: np.asarray(a)[keep] for c, a in cols.items()},
                    )
            n = store.write_chunk(
                spec.seed,
                rows,
                log={
                    "first_episode": int(res.episodes[0]),
                    "n_episodes": int(res.episodes.size),
                    "methods": ",".join(res.results),
                    "worker": res.worker,
                    "wall_s": float(res.wall_s),
                    "cpu_s": float(res.cpu_s),
                    "numba_cache_hits": int(res.numba_cache_hits),
                    "numba_cache_misses": int(res.numba_cache_misses),
                    "finished_at": _now(),
                },
            )
            for m, (eps, _) in rows.items():
                stored.update((m, int(e)) for e in eps)
            runs += n
            n_chunks += 1
            bar.advance(n)

        try:
            if not tasks:
                pass
            elif kind == "serial":
                _run_serial(plan, tasks, done)
            elif kind == "local":
                _run_local(plan, tasks, done, n_workers)
            else:
                _run_dask(plan, tasks, done, n_workers, address)
        finally:
            bar.close()
        if store.count() != spec.episodes * len(spec.methods):  # pragma: no cover - a bug
            raise CampaignError(
                f"{out}: {store.count()} rows stored, expected {spec.episodes * len(spec.methods)}"
            )
        write_episodes_csv(store, out / CSV_NAME, spec.methods)
        summary = summarize(
            store.load(spec.methods), spec.methods, spec.confidence, _campaign_info(spec)
        )
        write_summary_json(summary, out / SUMMARY_NAME)
        store.set_meta("finished_at", _now())
    finally:
        store.close()
    return CampaignOutcome(
        out=out,
        spec=spec,
        summary=summary,
        runs=runs,
        wall_s=time.perf_counter() - t0,
        chunks=n_chunks,
    )


# --------------------------------------------------------------------------- throughput

BENCH_SPEC = """\
# The campaign `avo-verify bench` times: noisy, tracked AVO episodes of the paper scenario.
[campaign]
seed = {seed}
episodes = {episodes}
methods = ["avo"]
scenario = "paper"

[noise]
position_sigma = 0.5
detection_range = 40.0
detection_probability = 0.9
accel_sigma = 0.001

[perturb]
obstacle_position_sigma = 1.0
obstacle_heading_sigma_deg = 5.0
rover_heading_sigma_deg = 2.0
"""


def measure_campaign_throughput(
    episodes: int = 2000,
    *,
    workers: int | None = None,
    executor: str = "local",
    chunk_size: int | None = None,
    seed: int = 1,
    directory: str | Path | None = None,
) -> dict[str, Any]:
    """Noisy, tracked AVO episodes of the paper scenario per second, end to end.

    Writes :data:`BENCH_SPEC` to a temporary directory and times :func:`run_campaign` from
    the call to the written ``summary.json`` (spec parsing, worker start-up, simulation,
    SQLite, CSV and summary included).

    Parameters
    ----------
    episodes : int
        Campaign size.
    workers, executor, chunk_size
        As for :func:`run_campaign`.
    seed : int
        Campaign seed.
    directory : path, optional
        Where to put the spec and the output (default: a temporary directory, removed).

    Returns
    -------
    dict
        ``episodes``, ``workers``, ``executor``, ``chunk_size``, ``chunks``, ``wall_s`` (s,
        end to end), ``episodes_per_s`` (the figure), ``worker_cpu_ms_per_episode`` (CPU time
        of the workers inside the chunks per episode, ms: what the machine's load does not
        inflate), ``worker_cpu_s``, and ``worker_numba_cache_misses`` (kernels the workers
        compiled instead of loading; 0 with a warm cache).
    """
    import tempfile

    n_workers = workers or _default_workers()
    size = chunk_size or _default_chunk_size(episodes, n_workers)
    with contextlib.ExitStack() as stack:
        if directory:
            root = Path(directory)
        else:
            root = Path(stack.enter_context(tempfile.TemporaryDirectory()))
        spec_path = root / "bench_campaign.toml"
        spec_path.write_text(BENCH_SPEC.format(seed=seed, episodes=episodes), encoding="utf-8")
        tag = executor.replace("/", "_").replace(":", "_")
        out = root / f"bench-{tag}-{n_workers}-{time.time_ns()}"
        t0 = time.perf_counter()
        outcome = run_campaign(
            spec_path, out, executor=executor, workers=n_workers, chunk_size=size, progress=False
        )
        wall = time.perf_counter() - t0
        with CampaignStore.open(out) as store:
            log = store.chunk_log()
    misses: dict[str, int] = {}
    for r in log:  # the counts are cumulative per worker process
        w = str(r["worker"])
        misses[w] = max(misses.get(w, 0), int(r["numba_cache_misses"] or 0))
    cpu = float(sum(float(r["cpu_s"] or 0.0) for r in log))
    return {
        "episodes": episodes,
        "workers": n_workers,
        "executor": executor,
        "chunk_size": size,
        "chunks": outcome.chunks,
        "wall_s": wall,
        "episodes_per_s": episodes / wall,
        "worker_cpu_s": cpu,
        "worker_cpu_ms_per_episode": cpu / episodes * 1e3,
        "worker_numba_cache_misses": int(sum(misses.values())),
    }
