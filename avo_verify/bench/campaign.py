"""The campaign throughput benchmark: noisy, tracked AVO episodes per second, end to end.

Part of ``avo-verify bench`` (:mod:`avo_verify.bench`).
"""

from __future__ import annotations

import contextlib
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..campaign.episodes import CampaignPlan, episode_scenario
from ..campaign.executors import default_workers
from ..campaign.run import run_campaign
from ..campaign.spec import parse_spec
from ..campaign.storage import CampaignStore
from ..registry import load_controller
from ..sensing import NoisySensor
from ..simulator import Batch, simulate
from ..tomlspec import SpecDocument

__all__ = [
    "BENCH_SPEC",
    "measure_campaign_startup",
    "measure_campaign_throughput",
    "measure_fused_loop",
]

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
    executor: str = "auto",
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
    size = chunk_size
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
        "executor": outcome.executor,
        "chunk_size": size or "automatic",
        "chunks": outcome.chunks,
        "wall_s": wall,
        "episodes_per_s": episodes / wall,
        "worker_cpu_s": cpu,
        "worker_cpu_ms_per_episode": cpu / episodes * 1e3,
        "worker_numba_cache_misses": int(sum(misses.values())),
    }


def measure_campaign_startup(
    executor: str | None = None, episodes: int = 1, seed: int = 1
) -> dict[str, float]:
    """Wall time of ``avo-verify campaign`` in a fresh process for a tiny campaign (s).

    Runs ``python -m avo_verify.cli campaign`` on :data:`BENCH_SPEC` with ``episodes``
    episodes, as a user does: interpreter start, imports, spec, executor, kernel loads,
    SQLite, CSV and summary. ``python_s`` is a bare ``python -c pass`` in the same run (the
    floor no campaign goes below).

    Parameters
    ----------
    executor : str, optional
        ``--executor`` (default: none given, the automatic choice).
    episodes : int
        Campaign size.
    seed : int
        Campaign seed.

    Returns
    -------
    dict
        ``wall_s`` (s, the figure) and ``python_s`` (s, the reference).
    """
    import subprocess  # lazy: only the benchmark spawns
    import sys

    with tempfile.TemporaryDirectory() as tmp:
        spec_path = Path(tmp) / "startup.toml"
        spec_path.write_text(BENCH_SPEC.format(seed=seed, episodes=episodes), encoding="utf-8")
        cmd = [sys.executable, "-m", "avo_verify.cli", "campaign", str(spec_path)]
        cmd += ["--out", str(Path(tmp) / "out")]
        if executor:
            cmd += ["--executor", executor]
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        python_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "python_s": python_s}


def measure_fused_loop(episodes: int = 250, repeats: int = 3, seed: int = 1) -> dict[str, float]:
    """CPU time per episode of one campaign chunk, fused loop against step by step.

    The chunk a worker runs for :data:`BENCH_SPEC` (``episodes`` perturbed, noisy, tracked
    AVO episodes of the paper scenario, one batch), simulated through
    :func:`avo_verify.simulator.simulate` with ``fused=True`` and with ``fused=False`` in the
    same process, best of ``repeats`` each (process CPU time, which the machine's load
    inflates less than wall time). The two runs' metrics are equal (``tests/test_fused.py``).

    Returns
    -------
    dict
        ``fused_ms_per_episode``, ``stepwise_ms_per_episode`` (ms of CPU) and ``speedup``.
    """
    text = BENCH_SPEC.format(seed=seed, episodes=episodes)
    spec = parse_spec(SpecDocument(tomllib.loads(text), "<bench>", text=text))
    plan = CampaignPlan("<bench>", spec.seed, spec.scenario, spec.noise, spec.perturb)
    eps = np.arange(episodes, dtype=np.int64)
    batch = Batch.from_scenarios([episode_scenario(plan, int(e)) for e in eps])

    def cpu_ms(fused: bool) -> float:
        best = np.inf
        for _ in range(repeats):
            c0 = time.process_time()
            sensor = NoisySensor(plan.noise, plan.seed)
            simulate(batch, load_controller("avo"), sensor=sensor, seeds=eps, fused=fused)
            best = min(best, time.process_time() - c0)
        return best / episodes * 1e3

    fused_ms = cpu_ms(True)
    step_ms = cpu_ms(False)
    return {
        "episodes": episodes,
        "fused_ms_per_episode": fused_ms,
        "stepwise_ms_per_episode": step_ms,
        "speedup": step_ms / fused_ms,
    }
