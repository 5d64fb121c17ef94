"""Campaign episodes: the per-episode perturbation of the scenario, and chunks of episodes.

Random numbers (the seeding rule)
---------------------------------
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

Chunks
------
A chunk is one batched :func:`~avo_verify.simulator.simulate` call per method over its
episodes (:func:`run_chunk` for a campaign, :func:`simulate_chunk` for any list of
scenarios, e.g. the gate's family plans). The numba kernels are compiled once and cached on
disk (``avo_verify._jit``); workers load them from the cache, and each chunk reports how many
kernels it had to compile (``chunks.numba_cache_misses`` in the store; 0 once the cache is
warm).
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from ..registry import load_controller
from ..scenario import Scenario
from ..sensing import NoiseConfig, NoisySensor, float_fields, perturb_seed_sequence
from ..simulator import METRIC_NAMES, WALL_METRIC_NAMES, Batch, simulate
from ..tomlspec import Table
from ..tracks import perturb_tracks
from . import faults
from .errors import SpecError

__all__ = [
    "MAX_PERTURB_ATTEMPTS",
    "CampaignPlan",
    "ChunkResult",
    "PerturbConfig",
    "episode_scenario",
    "numba_cache_stats",
    "perturb_scenario",
    "perturbed_by",
    "run_chunk",
    "simulate_chunk",
]

MAX_PERTURB_ATTEMPTS = 1000
"""Draws of one episode's perturbation before the spec is declared unusable."""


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
        float_fields(self, [f.name for f in fields(self)])

    @classmethod
    def from_table(cls, table: Table) -> PerturbConfig:
        """The one parser of a ``[perturb]`` table (campaign and gate specs).

        Raises
        ------
        InputError
            (the table's error class) naming the file, ``perturb.KEY`` and the reason.
        """
        keys = tuple(f.name for f in fields(cls))
        t = Table(table.data, table.source, table.path, allowed=keys, error=table.error)
        return cls(**{k: t.number(k, lo=0.0, what="a standard deviation") for k in t})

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
    for _ in range(MAX_PERTURB_ATTEMPTS):
        scenario = perturbed_by(base, perturb, rng.standard_normal(5 + 4 * base.n_obstacles))
        if scenario is not None:
            return scenario
    raise SpecError(
        source,
        "[perturb]",
        f"{MAX_PERTURB_ATTEMPTS} perturbations in a row overlap the rover, give a negative "
        "speed or start inside the goal: reduce the sigmas",
    )


def perturbed_by(base: Scenario, perturb: PerturbConfig, n: np.ndarray) -> Scenario | None:
    """``base`` perturbed by the ``5 + 4 M`` standard normals ``n`` (rover x, y, heading;
    goal x, y; per obstacle x, y, heading, speed), or None where the module docstring's
    rejection rule rejects the draw (one attempt of :func:`perturb_scenario`)."""
    p = perturb
    r, g = base.rover, base.goal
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
    starts_in_goal = math.dist(r.position, g.position) <= g.radius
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
    # recorded tracks: rigid shift, rotation about the first sample, time scale
    sig = (p.obstacle_position_sigma, p.obstacle_heading_sigma_deg, p.obstacle_speed_sigma)
    q = n[5 + 4 * len(base.obstacles) :]
    tracks = perturb_tracks(base.tracks, q, *sig, rover.position, rover.radius)
    if not ok or tracks is None:
        return None
    return replace(base, rover=rover, goal=goal, tracks=tracks).with_obstacles(tuple(obstacles))


def episode_scenario(plan: CampaignPlan | Any, episode: int) -> Scenario:
    """The scenario episode ``episode`` runs (the base scenario, perturbed from its stream).

    ``plan`` is a :class:`CampaignPlan` or anything with a ``plan()`` method returning one
    (a :class:`~avo_verify.campaign.spec.CampaignSpec`).
    """
    if not isinstance(plan, CampaignPlan):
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

    def new_rows(
        self, stored: Callable[[str, int], bool]
    ) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
        """``method -> (episodes, column -> array)`` of the rows ``stored(method, episode)``
        says are not stored yet (what a store's ``write_chunk`` takes)."""
        rows = {}
        for m, cols in self.results.items():
            keep = np.array([not stored(m, int(e)) for e in self.episodes], dtype=bool)
            if keep.any():
                rows[m] = (self.episodes[keep], {c: np.asarray(a)[keep] for c, a in cols.items()})
        return rows

    def log_row(self, finished_at: str) -> dict[str, Any]:
        """The chunk's row of a store's ``chunks`` table."""
        return {
            "first_episode": int(self.episodes[0]),
            "n_episodes": int(self.episodes.size),
            "methods": ",".join(self.results),
            "worker": self.worker,
            "wall_s": float(self.wall_s),
            "cpu_s": float(self.cpu_s),
            "numba_cache_hits": int(self.numba_cache_hits),
            "numba_cache_misses": int(self.numba_cache_misses),
            "finished_at": finished_at,
        }


def numba_cache_stats() -> tuple[int, int]:
    """``(hits, misses)``: compiled kernels of this package (and ``comparators``) this
    process loaded from numba's on-disk cache, and those it had to compile."""
    hits = misses = 0
    for name, mod in list(sys.modules.items()):
        if mod is None or not name.startswith(("avo_verify", "comparators")):
            continue
        for obj in list(vars(mod).values()):
            stats: Any = getattr(obj, "stats", None)
            if hasattr(obj, "py_func") and hasattr(stats, "cache_misses"):
                hits += int(sum(stats.cache_hits.values()))
                misses += int(sum(stats.cache_misses.values()))
    return hits, misses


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
        Every metric column (:func:`avo_verify.campaign.storage.metric_columns`) per method.
    """
    faults.inject(episodes)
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
