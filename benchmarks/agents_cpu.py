"""Reactive agents vs constant-velocity obstacles: CPU time per episode-step, one process.

The built-in ``crowd-orca`` (six agents), batched AVO, ``--episodes`` episodes for
``--steps`` steps, five ways: the agents replaced by constant-velocity obstacles with the same
start and velocity, in the fused compiled loop and in the step-by-step loop (the loop every
batch with agents runs: the fused loop has no agents), then the agents with each policy
(``constant-velocity``, ``social-force``, ``orca`` through pyrvo). Alternates the cases for
``--rounds`` rounds and keeps the least CPU time (``time.process_time``, what a shared
machine's other load inflates least) and the least wall time per episode-step (us).

Usage::

    python benchmarks/agents_cpu.py --json benchmarks/results/agents-cpu.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from avo_verify.adaptive_vo import AdaptiveVO
from avo_verify.agents import POLICY_PARAMS
from avo_verify.scenario import Obstacle, Scenario, resolve_scenario
from avo_verify.simulator import Batch, simulate


def as_obstacles(s: Scenario) -> Scenario:
    """The scenario with every agent replaced by a constant-velocity obstacle (same start,
    same velocity at ``t = 0``)."""
    obs = tuple(
        Obstacle(
            a.position,
            math.degrees(math.atan2(a.velocity[1], a.velocity[0])),
            math.hypot(*a.velocity),
            a.radius,
        )
        for a in s.agents
    )
    return replace(s, agents=(), obstacles=s.obstacles + obs)


def with_policy(s: Scenario, policy: str) -> Scenario:
    """The scenario with every agent given ``policy`` (its default parameters)."""
    params = tuple(POLICY_PARAMS[policy].items())
    return replace(s, agents=tuple(replace(a, policy=policy, params=params) for a in s.agents))


def per_episode_step_us(
    scenario: Scenario, n_episodes: int, n_steps: int, fused: bool
) -> tuple[float, float]:
    """``(CPU us, wall us)`` per simulated episode-step of the batched AVO."""
    batch = Batch.repeat(scenario, n_episodes)
    batch = replace(batch, n_steps=np.full(n_episodes, n_steps, dtype=np.int64))
    c0, w0 = time.process_time(), time.perf_counter()
    res = simulate(batch, AdaptiveVO(), fused=fused)
    n = float(res.metrics["steps"].sum())
    return (time.process_time() - c0) / n * 1e6, (time.perf_counter() - w0) / n * 1e6


def main(argv: list[str] | None = None) -> dict:
    """Run the measurement, print it, optionally write it as JSON."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    crowd = resolve_scenario("crowd-orca")
    cases = {
        "obstacles_fused": (as_obstacles(crowd), True),
        "obstacles_stepwise": (as_obstacles(crowd), False),
        "agents_constant_velocity": (with_policy(crowd, "constant-velocity"), True),
        "agents_social_force": (with_policy(crowd, "social-force"), True),
        "agents_orca": (crowd, True),
    }
    for sc, fused in cases.values():
        per_episode_step_us(sc, 4, 5, fused)  # load the compiled kernels
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for k, (sc, fused) in cases.items():
            runs[k].append(per_episode_step_us(sc, args.episodes, args.steps, fused))
    out: dict = {
        "command": "python benchmarks/agents_cpu.py " + " ".join(argv or sys.argv[1:]),
        "scenario": "crowd-orca",
        "method": "avo",
        "episodes": args.episodes,
        "steps": args.steps,
        "rounds": args.rounds,
        "unit": "us per episode-step (least over the rounds)",
    }
    for k, v in runs.items():
        out[k] = {"cpu_us": min(c for c, _ in v), "wall_us": min(w for _, w in v)}
    base = out["obstacles_fused"]["cpu_us"]
    out["cpu_ratio_to_obstacles_fused"] = {k: out[k]["cpu_us"] / base for k in cases}
    for k in cases:
        print(f"{k:26s} {out[k]['cpu_us']:9.2f} us CPU  {out[k]['wall_us']:9.2f} us wall")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    main()
