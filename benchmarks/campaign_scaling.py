"""Campaign throughput: 1 vs 2 local workers, and the Dask overhead.

Runs the benchmark campaign of :data:`avo_verify.bench.campaign.BENCH_SPEC` (noisy, tracked AVO
episodes of the paper scenario, with perturbations) end to end, through the whole campaign
path (spec, executor, simulation, SQLite, ``episodes.csv``, ``summary.json``), and prints:

- episodes per second with the local process pool at 1 and 2 workers, the speed-up and the
  parallel efficiency;
- the same campaign on a Dask ``LocalCluster`` with 2 workers, and its overhead over the local
  pool (seconds and ratio);
- the workers' CPU time per episode (ms), which the machine's other load does not inflate;
  ``wall / CPU`` well above ``1 / workers`` means the workers waited for a core.

Usage::

    python benchmarks/campaign_scaling.py                 # 2000 episodes per run
    python benchmarks/campaign_scaling.py --episodes 10000 --json scaling.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from avo_verify.bench.campaign import measure_campaign_throughput


def main(argv: list[str] | None = None) -> dict:
    """Run the three measurements, print them, return them as a dict."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=2000, help="episodes per run (default 2000)")
    p.add_argument("--chunk-size", type=int, default=None, help="episodes per chunk")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = p.parse_args(argv)

    runs = {
        "local_1": dict(executor="local", workers=1),
        "local_2": dict(executor="local", workers=2),
        "dask_2": dict(executor="dask", workers=2),
    }
    res = {}
    for name, kw in runs.items():
        res[name] = measure_campaign_throughput(args.episodes, chunk_size=args.chunk_size, **kw)
        r = res[name]
        print(
            f"{name:8s} {r['episodes']:6d} episodes  {r['wall_s']:7.2f} s  "
            f"{r['episodes_per_s']:7.1f} episodes/s  chunk {r['chunk_size']:4d}  "
            f"workers' CPU {r['worker_cpu_ms_per_episode']:.2f} ms/episode  "
            f"numba compiles in workers: {r['worker_numba_cache_misses']}",
            flush=True,
        )
    l1, l2, dk = res["local_1"], res["local_2"], res["dask_2"]
    speedup = l2["episodes_per_s"] / l1["episodes_per_s"]
    summary = {
        "cpus_available": len(os.sched_getaffinity(0)),
        "speedup_2_vs_1": speedup,
        "parallel_efficiency_2": speedup / 2.0,
        "dask_overhead_s": dk["wall_s"] - l2["wall_s"],
        "dask_wall_ratio": dk["wall_s"] / l2["wall_s"],
        "cpu_bound_episodes_per_s_2": 2e3 / l2["worker_cpu_ms_per_episode"],
    }
    print(
        f"speed-up 2 vs 1 workers: {speedup:.2f}x (parallel efficiency "
        f"{100 * summary['parallel_efficiency_2']:.0f} %)"
    )
    print(
        f"Dask LocalCluster vs local pool (2 workers): {summary['dask_overhead_s']:+.2f} s, "
        f"wall ratio {summary['dask_wall_ratio']:.2f}"
    )
    print(
        f"CPU-bound capacity with 2 free cores: {summary['cpu_bound_episodes_per_s_2']:.0f} "
        "episodes/s (2 / workers' CPU per episode; target >= 170/s)"
    )
    out = {"runs": res, **summary}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":  # the guard is required: the process pool spawns workers
    main()
