"""``avo-verify bench``: per-step costs measured in one run, printed with their references.

Every figure is measured in the run that reports it, next to the reference it is compared
with, and reported as a ratio: no target is asserted in a unit test.

Measured:

- ``avo_batched_us_per_episode_step``: wall time of a whole simulated step (sensing, the
  batched AVO controller, the exact rover step, the continuous separation and the metrics)
  divided by the episodes in the batch, at ``B = 4096``, ``M = 3`` on the paper scenario;
- ``orca_pyrvo_us_per_step``: RVO2 through ``pyrvo`` for the same four bodies, per step, doing
  what a controller adapter must each step (place the three obstacles and their velocities,
  set the rover's preferred velocity, ``do_step``, read the rover's new velocity);
  ``orca_pyrvo_do_step_us`` is ``do_step`` alone;
- the ratio of the two (``avo_vs_rvo2_do_step_speedup`` against ``do_step`` alone), and how
  the AVO cost per episode-step grows with ``B`` and with ``M``;
- ``avo_decision_us_per_episode``: AVO's compiled decision alone (``decide_batch``: risk
  index, circle, switch, side) per episode at ``B = 4096`` on the paper scenario's own
  closed-loop states, beside the same ``do_step`` (``avo_decision_vs_rvo2_do_step_speedup``);
- ``campaign_avo_episodes_per_s``: noisy, tracked AVO episodes of the paper scenario through
  :func:`~avo_verify.campaign.run_campaign` (10,000 episodes; 2,000 with ``--quick``), and
  the same for 500 episodes (start-up included);
- ``campaign_fused_vs_stepwise_speedup``: CPU per episode of one campaign chunk through the
  fused episode loop (:mod:`avo_verify.fused`) against the step-by-step simulator, same run;
- ``campaign_startup_s``: wall time of a one-episode ``avo-verify campaign`` in a fresh
  process (automatic executor), beside the same on the local pool and a bare ``python``;
- ``tracks_vs_constant_velocity_ratio``: the paper's obstacles as recorded tracks against
  the same constant-velocity motion, both stepped from Python (recorded tracks are not
  fused), ``avo_stepwise_us_per_episode_step`` being the reference;
- ``avo_ua_us_per_episode_step``: the same for ``avo-ua`` (target within 1.2x of ``avo``),
  beside ``avo`` in the same run, and their ratio ``avo_ua_vs_avo_ratio``;
- ``vo_us_per_episode_step``: classic VO (``vo``, found through the registry) in the fused
  loop at ``B = 1024``, beside the same stepped from Python
  (``vo_stepwise_us_per_episode_step``).

Timings are the best of several repetitions (the least-disturbed run), in microseconds.
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..adaptive_vo import AdaptiveVO, uncertainty_aware
from ..registry import load_controller
from ..scenario import Obstacle, Scenario, resolve_scenario
from ..simulator import Batch, simulate
from ..tracks import Track

__all__ = [
    "ring_scenario",
    "run_bench",
    "time_avo_batched",
    "time_avo_decision",
    "time_orca_pyrvo",
    "tracks_scenario",
]


def _best(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def ring_scenario(m: int, base: Scenario | None = None, seed: int = 0) -> Scenario:
    """The paper rover with ``m`` obstacles on a 22 m ring around (30, 0) heading inwards.

    Headings get a seeded random offset of up to 20 deg so that the encounters differ.
    """
    base = base or resolve_scenario("paper")
    rng = np.random.default_rng(seed)
    angles = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False) + 0.1
    obs = []
    for a in angles:
        x, y = 30.0 + 22.0 * math.cos(a), 22.0 * math.sin(a)  # >= 8 m from the rover's start
        heading = math.degrees(a + math.pi) + rng.uniform(-20.0, 20.0)
        obs.append(Obstacle(position=(x, y), heading_deg=heading, speed=0.0278, radius=1.0))
    return base.with_obstacles(tuple(obs))


def tracks_scenario(base: Scenario, sample_dt: float = 0.4) -> Scenario:
    """``base`` with its constant-velocity obstacles written as recorded tracks sampled every
    ``sample_dt`` s over the whole horizon (same motion, so the cost ratio is the tracks')."""
    ts = np.arange(0.0, base.sim.t_max + base.sim.dt + sample_dt, sample_dt)
    tracks = tuple(
        Track(
            id=i,
            t=tuple(float(t) for t in ts),
            xy=tuple(
                (o.position[0] + o.velocity[0] * t, o.position[1] + o.velocity[1] * t) for t in ts
            ),
            radius=o.radius,
        )
        for i, o in enumerate(base.obstacles)
    )
    return replace(base, obstacles=(), tracks=tracks)


def time_avo_batched(
    scenario: Scenario,
    n_episodes: int,
    n_steps: int,
    repeats: int = 3,
    factory: Callable[[], Any] = AdaptiveVO,
    fused: bool = True,
) -> float:
    """Microseconds per simulated episode-step of the batched AVO (best of ``repeats``);
    ``factory`` builds the controller (``avo-ua``: :func:`uncertainty_aware`); ``fused``
    as for :func:`~avo_verify.simulator.simulate` (recorded tracks always step from
    Python)."""
    batch = Batch.repeat(scenario, n_episodes)
    batch = replace(batch, n_steps=np.full(n_episodes, n_steps, dtype=np.int64))

    def once() -> float:
        t0 = time.perf_counter()
        res = simulate(batch, factory(), fused=fused)
        elapsed = time.perf_counter() - t0
        return elapsed / float(res.metrics["steps"].sum()) * 1e6

    return _best(once, repeats)


class _RecordingAVO:
    """An :class:`AdaptiveVO` that keeps every step's inputs of its compiled decision."""

    def __init__(self) -> None:
        self.inner = AdaptiveVO()
        self.name = self.inner.name
        self.steps: list[tuple[np.ndarray, ...]] = []

    def reset(self, n_episodes: int, seed: Any = None) -> None:
        self.inner.reset(n_episodes, seed)

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()

    def act(self, obs: Any) -> Any:
        self.steps.append(
            tuple(
                np.array(a)
                for a in (
                    obs.rover,
                    obs.speed,
                    obs.goal,
                    obs.obstacles,
                    obs.visible,
                    obs.safety_distance,
                    self.inner._side,
                    self.inner._mode,
                )
            )
        )
        return self.inner.act(obs)


def time_avo_decision(scenario: Scenario, n_episodes: int, repeats: int = 5) -> float:
    """Microseconds per episode of AVO's compiled decision alone (``decide_batch``: the
    circle, the risk index, the switch and the side) at batch size ``n_episodes``.

    The batch is the scenario's own closed-loop states: one episode is simulated with the
    perfect sensor, every step's observation (and the controller's previous mode and side) is
    kept, and row ``b`` of the batch is step ``b mod T`` of that episode. Best of ``repeats``.
    """
    from ..adaptive_vo import decide_batch  # the compiled kernel itself

    rec = _RecordingAVO()
    simulate(scenario, rec)
    rows = np.arange(n_episodes) % len(rec.steps)
    rover, speed, goal, obstacles, visible, d_safe, prev_side, prev_mode = (
        np.ascontiguousarray(np.concatenate(col)[rows]) for col in zip(*rec.steps, strict=True)
    )
    ctrl = rec.inner
    b, m = visible.shape
    outs = (
        np.empty(b),
        np.empty(b, dtype=np.int8),
        np.empty(b),
        np.empty((b, 2), dtype=np.int64),
        np.empty((b, 5)),
        np.zeros((b, m), dtype=np.bool_),
        np.full((b, m), np.nan),
        np.full((b, m), np.nan),
        np.full((b, m), np.nan),
    )
    ins = (rover, speed, goal, obstacles, visible, d_safe, np.zeros((b, m)), ctrl._risk)
    ins += (float(ctrl.params.risk.threshold), ctrl._codes, ctrl.params.hold_side)
    ins += (prev_side, prev_mode)
    decide_batch(ins, outs)  # compile or load before timing

    def once() -> float:
        t0 = time.perf_counter()
        decide_batch(ins, outs)
        return (time.perf_counter() - t0) / b * 1e6

    return _best(once, repeats)


def time_orca_pyrvo(scenario: Scenario, n_steps: int, repeats: int = 3) -> tuple[float, float]:
    """``(us per adapter step, us per do_step)`` of RVO2 through pyrvo for the scenario's bodies."""
    import pyrvo  # slow import: the ORCA library

    r = scenario.rover
    states = scenario.obstacle_states()

    def build() -> Any:
        sim = pyrvo.RVOSimulator(
            scenario.sim.dt, 60.0, 10, 240.0, 10.0, r.radius, r.speed, pyrvo.Vector2(0.0, 0.0)
        )
        sim.add_agent(tuple(r.position))
        for o, s in zip(scenario.obstacles, states, strict=True):
            i = sim.add_agent(tuple(s[:2]))
            sim.set_agent_radius(i, o.radius + scenario.safety.min_separation - r.radius)
            sim.set_agent_max_speed(i, max(o.speed, 1e-9))
        return sim

    def adapter_steps() -> float:
        sim = build()
        pos = states[:, :2].copy()
        vel = states[:, 2:4]
        gx, gy = scenario.goal.position
        t0 = time.perf_counter()
        for _ in range(n_steps):
            pos += vel * scenario.sim.dt
            for i in range(len(states)):
                sim.set_agent_position(i + 1, (pos[i, 0], pos[i, 1]))
                sim.set_agent_velocity(i + 1, (vel[i, 0], vel[i, 1]))
                sim.set_agent_pref_velocity(i + 1, (vel[i, 0], vel[i, 1]))
            px, py = sim.get_agent_position(0).to_tuple()
            d = math.hypot(gx - px, gy - py) or 1.0
            sim.set_agent_pref_velocity(0, (r.speed * (gx - px) / d, r.speed * (gy - py) / d))
            sim.do_step()
            vx, vy = sim.get_agent_velocity(0).to_tuple()
            math.atan2(vy, vx)
        return (time.perf_counter() - t0) / n_steps * 1e6

    def do_steps() -> float:
        sim = build()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            sim.do_step()
        return (time.perf_counter() - t0) / n_steps * 1e6

    return _best(adapter_steps, repeats), _best(do_steps, repeats)


def _fit_linear(xs: list[float], ys: list[float]) -> dict[str, float]:
    slope, intercept = np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)
    pred = slope * np.asarray(xs) + intercept
    ss_res = float(((np.asarray(ys) - pred) ** 2).sum())
    ss_tot = float(((np.asarray(ys) - np.mean(ys)) ** 2).sum()) or 1.0
    return {"slope": float(slope), "intercept": float(intercept), "r2": 1.0 - ss_res / ss_tot}


def run_bench(quick: bool = False, json_path: str | Path | None = None) -> dict[str, Any]:
    """Run the benchmarks, print the figures and ratios, optionally write them as JSON."""
    from rich.console import Console  # slow import: rich
    from rich.table import Table

    console = Console()
    paper = resolve_scenario("paper")
    steps = 150 if quick else 400
    repeats = 2 if quick else 3
    out: dict[str, Any] = {
        "avo_verify_version": __version__,
        "quick": quick,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "processor": platform.machine(),
        },
        "steps_per_measurement": steps,
    }
    console.print(f"[bold]avo-verify bench[/bold] ({'quick' if quick else 'full'}), paper scenario")
    time_avo_batched(paper, 64, 10, 1)  # warm-up: load the compiled kernels
    sizes = [64, 256, 1024, 4096] if quick else [64, 256, 1024, 4096, 16384]
    by_b = {b: time_avo_batched(paper, b, steps, repeats) for b in sizes}
    avo = by_b[4096]
    # recorded tracks: the paper's 3 obstacles as tracks sampled every 0.4 s
    # recorded tracks step from Python: their reference is the same motion stepped so too
    trk = time_avo_batched(tracks_scenario(paper), 4096, steps, repeats)
    avo_stepwise = time_avo_batched(paper, 4096, steps, repeats, fused=False)
    out["tracks_us_per_episode_step"] = trk
    out["avo_stepwise_us_per_episode_step"] = avo_stepwise
    out["tracks_vs_constant_velocity_ratio"] = trk / avo_stepwise
    # avo-ua beside avo, same batch and steps (its margins are computed even when zero)
    avo_ua = time_avo_batched(paper, 4096, steps, repeats, uncertainty_aware)
    out["avo_ua_us_per_episode_step"] = avo_ua
    out["avo_ua_vs_avo_ratio"] = avo_ua / avo
    # VO (registered by comparators.vo, found through the registry) fused and stepped from
    # Python, same batch size as the AVO row's neighbour B = 1024 (VO scans its grid: slower)
    vo = time_avo_batched(paper, 1024, steps, repeats, lambda: load_controller("vo"))
    vo_stepwise = time_avo_batched(
        paper, 1024, steps, repeats, lambda: load_controller("vo"), fused=False
    )
    out["vo_us_per_episode_step"] = vo
    out["vo_stepwise_us_per_episode_step"] = vo_stepwise
    orca, orca_step = time_orca_pyrvo(paper, 20 * steps, repeats)
    out["avo_batched_us_per_episode_step"] = avo
    out["orca_pyrvo_us_per_step"] = orca
    out["orca_pyrvo_do_step_us"] = orca_step
    out["avo_vs_orca_speedup"] = orca / avo
    out["avo_vs_orca_do_step_speedup"] = orca_step / avo
    out["avo_vs_rvo2_do_step_speedup"] = orca_step / avo  # against do_step alone
    # the compiled decision alone, on the paper scenario's closed-loop states, same run
    decision = time_avo_decision(paper, 4096, 200)  # 0.3 ms each: many repeats are cheap
    out["avo_decision_us_per_episode"] = decision
    out["avo_decision_vs_rvo2_do_step_speedup"] = orca_step / decision

    out["avo_us_per_episode_step_by_B"] = {str(b): v for b, v in by_b.items()}
    ms = [1, 3, 8, 16, 32, 64] if not quick else [1, 3, 16, 64]
    b_m = 1024
    by_m = {m: time_avo_batched(ring_scenario(m, paper), b_m, steps, repeats) for m in ms}
    out["avo_us_per_episode_step_by_M"] = {str(m): v for m, v in by_m.items()}
    out["avo_by_M_batch"] = b_m
    out["avo_by_M_linear_fit"] = _fit_linear(list(by_m), list(by_m.values()))

    t = Table(title=f"Per-step cost (us), best of {repeats}")
    t.add_column("measurement")
    t.add_column("us", justify="right")
    t.add_row("AVO batched, per episode-step (B=4096, M=3; fused loop)", f"{avo:.3f}")
    t.add_row("AVO batched, the same stepped from Python", f"{avo_stepwise:.3f}")
    t.add_row("AVO batched, 3 recorded tracks sampled every 0.4 s (B=4096)", f"{trk:.3f}")
    t.add_row(f"AVO-UA batched, same (target <= 1.2x avo: {avo_ua / avo:.2f}x)", f"{avo_ua:.3f}")
    t.add_row("VO batched, per episode-step (B=1024, M=3; fused loop)", f"{vo:.3f}")
    t.add_row("VO batched, the same stepped from Python", f"{vo_stepwise:.3f}")
    t.add_row("ORCA pyrvo, per step incl. adapter (4 bodies)", f"{orca:.3f}")
    t.add_row("ORCA pyrvo, do_step alone", f"{orca_step:.3f}")
    t.add_row("AVO decision alone (decide_batch), per episode (B=4096, M=3)", f"{decision:.3f}")
    console.print(t)
    console.print(
        f"recorded tracks cost [bold]{trk / avo_stepwise:.2f}x[/bold] the constant-velocity "
        "step, both stepped from Python (same motion, same run; target <= 1.5x)"
    )
    console.print(
        f"AVO per rover-step is [bold]{orca / avo:.1f}x[/bold] cheaper than ORCA with its adapter "
        f"and [bold]{orca_step / avo:.1f}x[/bold] cheaper than do_step alone "
        "(avo_vs_rvo2_do_step_speedup; target >= 10x)."
    )
    console.print(
        f"AVO's compiled decision alone costs [bold]{decision:.3f} us[/bold] per episode, "
        f"[bold]{orca_step / decision:.1f}x[/bold] below RVO2's do_step "
        "(avo_decision_vs_rvo2_do_step_speedup)."
    )
    per_b = {b: (v, v * b / 1000) for b, v in by_b.items()}
    console.print(_cost_table("AVO cost vs batch size B (M = 3)", "B", "ms / batched step", per_b))
    per_m = {m: (v, v / m) for m, v in by_m.items()}
    title_m = f"AVO cost vs obstacles M (B = {b_m})"
    console.print(_cost_table(title_m, "M", "us / episode-step / obstacle", per_m))
    fit = out["avo_by_M_linear_fit"]
    console.print(
        f"linear fit in M: {fit['slope']:.4f} us per obstacle + {fit['intercept']:.3f} us, "
        f"R^2 = {fit['r2']:.4f}"
    )
    # Campaign throughput: noisy, tracked AVO episodes of the paper scenario per second through
    # the whole campaign path (spec, process pool, simulation, SQLite, CSV, summary).
    from .campaign import (  # heavy: the campaign package
        measure_campaign_startup,
        measure_campaign_throughput,
        measure_fused_loop,
    )

    loop = measure_fused_loop(250, 2 if quick else 3)
    out["campaign_fused_loop"] = loop
    out["campaign_fused_vs_stepwise_speedup"] = loop["speedup"]
    console.print(
        f"one campaign chunk ({loop['episodes']} noisy AVO episodes), CPU per episode: fused "
        f"loop [bold]{loop['fused_ms_per_episode']:.2f} ms[/bold] vs step by step "
        f"{loop['stepwise_ms_per_episode']:.2f} ms ({loop['speedup']:.1f}x, same run)"
    )

    camp = measure_campaign_throughput(2000 if quick else 10_000)
    out["campaign_avo_episodes_per_s"] = camp["episodes_per_s"]
    out["campaign_avo"] = camp
    small = measure_campaign_throughput(500)
    out["campaign_avo_500_episodes_per_s"] = small["episodes_per_s"]
    out["campaign_avo_500"] = small
    console.print(
        f"campaign, 500 episodes (start-up included): [bold]{small['episodes_per_s']:.0f} "
        f"episodes/s[/bold] ({small['wall_s']:.2f} s on {small['executor']}; target >= 400/s)"
        f"\ncampaign: [bold]{camp['episodes_per_s']:.0f} episodes/s[/bold] end to end "
        f"({camp['episodes']} noisy tracked AVO episodes of the paper scenario, "
        f"{camp['workers']} workers, {camp['wall_s']:.1f} s; workers' CPU "
        f"{camp['worker_cpu_ms_per_episode']:.2f} ms per episode; target >= 1000/s)"
    )
    # Start-up: a one-episode campaign in a fresh process (the automatic executor: this
    # process), beside the same on the local pool and a bare interpreter, same run.
    start = measure_campaign_startup()
    start_pool = measure_campaign_startup("local")
    out["campaign_startup_s"] = start["wall_s"]
    out["campaign_startup_local_pool_s"] = start_pool["wall_s"]
    out["python_startup_s"] = start["python_s"]
    console.print(
        f"one-episode campaign, fresh process: [bold]{start['wall_s']:.2f} s[/bold] "
        f"(automatic executor) vs {start_pool['wall_s']:.2f} s on the local pool; a bare "
        f"python starts in {start['python_s']:.2f} s"
    )
    # Study overhead: a small grid as one study vs as its plain campaigns.
    from .study import measure_study_overhead  # heavy: the study package

    so = measure_study_overhead(100 if quick else 500)
    out["study_overhead_ratio"] = so["ratio"]
    out["study_overhead"] = so
    console.print(
        f"study: [bold]{so['ratio']:.3f}[/bold] x the equivalent campaigns' wall time "
        f"({so['points']} grid points x {so['episodes']} AVO episodes: study "
        f"{so['study_wall_s']:.1f} s, campaigns {so['campaigns_wall_s']:.1f} s; target <= 1.05)"
    )
    if json_path:
        write_json(out, json_path)
    return out


def write_json(figures: dict[str, Any], path: str | Path) -> None:
    """Write the figures as JSON and say so."""
    Path(path).write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")


def _cost_table(title: str, key: str, third: str, rows: dict[int, tuple[float, float]]) -> Any:
    """A rich table of AVO's cost (us / episode-step) by ``key``, with the derived column
    ``third``."""
    from rich.table import Table  # slow import: rich

    table = Table(title=title)
    for column in (key, "us / episode-step", third):
        table.add_column(column, justify="right")
    for n, (v, derived) in rows.items():
        table.add_row(str(n), f"{v:.3f}", f"{derived:.3f}")
    return table


def print_figures(title: str, figures: dict[str, Any]) -> None:
    """A table of the scalar figures of a benchmark section (nested entries are skipped)."""
    from rich.console import Console  # slow import: rich
    from rich.table import Table

    t = Table(title=title)
    t.add_column("key")
    t.add_column("value", justify="right")
    for k, v in figures.items():
        if isinstance(v, bool) or not isinstance(v, int | float):
            continue
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(t)
