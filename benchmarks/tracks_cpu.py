"""Recorded tracks vs constant-velocity obstacles: CPU time per episode-step, one process.

The paper scenario's 3 obstacles, once as constant-velocity obstacles and once written as
recorded tracks sampled every 0.4 s (:func:`avo_verify.bench.tracks_scenario`: the same
motion), batched AVO at ``B = 4096`` for 400 steps, alternating the two for ``--rounds``
rounds; prints the least CPU time and the least wall time per episode-step (us) of each and
their ratio. CPU time (``time.process_time``) is what the machine's other load inflates least:
on a shared machine the wall time includes the waits for a core.

Usage::

    python benchmarks/tracks_cpu.py              # 4 rounds
    python benchmarks/tracks_cpu.py --rounds 8 --json tracks_cpu.json
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from avo_verify.adaptive_vo import AdaptiveVO
from avo_verify.bench import tracks_scenario
from avo_verify.scenario import Scenario, resolve_scenario
from avo_verify.simulator import Batch, simulate


def per_episode_step_us(scenario: Scenario, n_episodes: int, n_steps: int) -> tuple[float, float]:
    """``(CPU us, wall us)`` per simulated episode-step of the batched AVO."""
    batch = Batch.repeat(scenario, n_episodes)
    batch = replace(batch, n_steps=np.full(n_episodes, n_steps, dtype=np.int64))
    c0, w0 = time.process_time(), time.perf_counter()
    res = simulate(batch, AdaptiveVO())
    n = float(res.metrics["steps"].sum())
    return (time.process_time() - c0) / n * 1e6, (time.perf_counter() - w0) / n * 1e6


def main(argv: list[str] | None = None) -> dict:
    """Run the measurement, print it, optionally write it as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    paper = resolve_scenario("paper")
    cases = {"constant_velocity": paper, "tracks": tracks_scenario(paper)}
    for sc in cases.values():
        per_episode_step_us(sc, 64, 10)  # load the compiled kernels
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for k, sc in cases.items():
            runs[k].append(per_episode_step_us(sc, 4096, 400))
    out = {
        k: {"cpu_us": min(c for c, _ in v), "wall_us": min(w for _, w in v)}
        for k, v in runs.items()
    }
    out["cpu_ratio"] = out["tracks"]["cpu_us"] / out["constant_velocity"]["cpu_us"]
    for k in cases:
        print(f"{k:18s} CPU {out[k]['cpu_us']:.3f} us  wall {out[k]['wall_us']:.3f} us")
    print(f"tracks / constant velocity (CPU): {out['cpu_ratio']:.2f} (target <= 1.5)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    main()
