"""The campaign throughput benchmark: noisy, tracked AVO episodes per second, end to end.

Part of ``avo-verify bench`` (:mod:`avo_verify.bench`).
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from pathlib import Path
from typing import Any

from .executors import default_workers
from .run import default_chunk_size, run_campaign
from .storage import CampaignStore

__all__ = ["BENCH_SPEC", "measure_campaign_throughput"]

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
    n_workers = workers or default_workers()
    size = chunk_size or default_chunk_size(episodes, n_workers)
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
