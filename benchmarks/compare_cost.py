"""What ``avo-verify compare paper`` costs: per method and episode, and the whole command cold.

Per method (``--episodes N``, default 4): the first ``N`` episodes of the default comparison
(paper scenario, seed 0, the compare defaults of sensing and perturbation) simulated by that
method alone, in this process, after one warm-up episode (numba compiled, solvers built):
CPU (``time.process_time``) and wall time per episode.

``--full``: the README's first command, ``python -m avo_verify.cli compare paper --out DIR``,
in a child process from a cold numba cache (every ``*.nbi`` / ``*.nbc`` under this checkout
deleted first): its wall time, its CPU time (user + system of the children, from
``resource.getrusage``), the episodes per method it ran, and the workers it used.

The wall time on a loaded machine says little; the record adds the critical path in CPU
time from the campaign's own chunk records: the busiest worker's chunk CPU plus all the CPU
spent outside the chunks, counted as serial (an upper estimate of the wall time on free
cores). ``--episodes 0`` skips the per-method part.

``--mpc-check N``: ``mpc-cc`` on the first ``N`` episodes with the SQP's IPOPT rescue under
IPOPT's default barrier update (``rescue_mu_strategy="monotone"``) and under the default
``"adaptive"``: CPU per episode of each, and the largest per-episode differences of the
minimum separation and the time to goal, and the violations of each.

Writes ``benchmarks/results/compare-cost.json`` (the command line that made it included).

    python benchmarks/compare_cost.py --episodes 4 --full --mpc-check 6
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

from avo_verify.campaign import parse_spec
from avo_verify.campaign.episodes import episode_scenario
from avo_verify.registry import load_controller
from avo_verify.sensing import NoisySensor
from avo_verify.simulator import Batch, simulate
from avo_verify.tomlspec import SpecDocument
from comparators.mpc import chance_constrained
from reports.compare import NOISY_METHODS, build_compare_spec

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "compare-cost.json"


def per_method(episodes: int, methods: list[str]) -> dict:
    doc, base = build_compare_spec("paper", methods=methods)
    plan = parse_spec(SpecDocument(doc, "compare_cost", base, tomli_w.dumps(doc))).plan()
    scenarios = [episode_scenario(plan, e) for e in range(episodes + 1)]
    out = {}
    for m in methods:
        warm = Batch.from_scenarios(scenarios[-1:])
        simulate(warm, load_controller(m), sensor=NoisySensor(plan.noise, plan.seed),
                 seeds=np.array([episodes]))  # fmt: skip
        cpu, wall = 0.0, 0.0
        for e in range(episodes):  # one episode per call, as a chunk of one
            c0, w0 = time.process_time(), time.perf_counter()
            simulate(Batch.from_scenarios([scenarios[e]]), load_controller(m),
                     sensor=NoisySensor(plan.noise, plan.seed), seeds=np.array([e]))  # fmt: skip
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
        out[m] = {"cpu_s_per_episode": cpu / episodes, "wall_s_per_episode": wall / episodes}
        print(f"{m}: {cpu / episodes:.3g} s CPU, {wall / episodes:.3g} s wall per episode")
    return out


def mpc_check(episodes: int) -> dict:
    doc, base = build_compare_spec("paper", methods=["mpc-cc"])
    plan = parse_spec(SpecDocument(doc, "compare_cost", base, tomli_w.dumps(doc))).plan()
    batch = Batch.from_scenarios([episode_scenario(plan, e) for e in range(episodes)])
    out, metrics = {}, {}
    for mu in ("monotone", "adaptive"):
        ctl = chance_constrained()
        ctl.settings["rescue_mu_strategy"] = mu
        c0 = time.process_time()
        m = simulate(batch, ctl, sensor=NoisySensor(plan.noise, plan.seed),
                     seeds=np.arange(episodes)).metrics  # fmt: skip
        out[mu] = {
            "cpu_s_per_episode": (time.process_time() - c0) / episodes,
            "violations": int(m["violated"].sum()),
            "reached": int(m["reached_goal"].sum()),
        }
        metrics[mu] = m
    a, b = metrics["monotone"], metrics["adaptive"]
    out["max_abs_min_separation_difference_m"] = float(
        np.max(np.abs(a["min_separation"] - b["min_separation"]))
    )
    out["max_abs_time_to_goal_difference_s"] = float(
        np.nanmax(np.abs(a["time_to_goal"] - b["time_to_goal"]))
    )
    out["episodes"] = episodes
    print(f"mpc-cc rescue: {out}")
    return out


def full_command() -> dict:
    removed = 0
    for pattern in ("*.nbi", "*.nbc"):
        for f in ROOT.rglob(pattern):
            f.unlink()
            removed += 1
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "paper-compare"
        cmd = [sys.executable, "-m", "avo_verify.cli", "compare", "paper", "--out", str(out)]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        w0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - w0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if r.returncode != 0:
            raise SystemExit(r.stderr[-3000:])
        summary = json.loads((out / "summary.json").read_text())
        import sqlite3  # only here: the campaign's chunk records

        with sqlite3.connect(out / "campaign.sqlite") as db:
            chunks = db.execute("SELECT worker, cpu_s, wall_s FROM chunks").fetchall()
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    eps = {m: s["episodes"] for m, s in summary["methods"].items()}
    per_worker: dict[str, float] = {}
    for worker, chunk_cpu, _ in chunks:
        per_worker[worker] = per_worker.get(worker, 0.0) + chunk_cpu
    chunk_cpu_total = sum(per_worker.values())
    # the wall time on free cores is at least the busiest worker's chunks and at most that
    # plus everything outside the chunks (start-up, imports, the report) run one after another
    critical = max(per_worker.values(), default=0.0) + (cpu - chunk_cpu_total)
    print(f"full command: {wall:.1f} s wall, {cpu:.1f} s CPU, critical path {critical:.1f} s CPU, "
          f"episodes {eps}")  # fmt: skip
    return {
        "command": "python -m avo_verify.cli compare paper --out DIR (cold numba cache)",
        "numba_cache_files_removed": removed,
        "wall_s": wall,
        "cpu_s": cpu,
        "cores": os.cpu_count(),
        "chunks": len(chunks),
        "chunk_cpu_s_per_worker": per_worker,
        "cpu_s_outside_chunks": cpu - chunk_cpu_total,
        "critical_path_cpu_s": critical,
        "critical_path_rule": "the busiest worker's chunk CPU plus all CPU outside the "
        "chunks (start-up, imports, report) as if serial: the wall time of this run on as "
        "many free cores as workers, an upper estimate (CPU time does not count waiting)",
        "episodes_per_method": eps,
        "methods": list(eps),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--methods", default=",".join(NOISY_METHODS))
    ap.add_argument("--full", action="store_true", help="also time the whole command, cold")
    ap.add_argument("--mpc-check", type=int, default=0, metavar="N")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    command = "python benchmarks/compare_cost.py " + " ".join(argv or sys.argv[1:])
    doc: dict = {"command": command, "episodes_timed_per_method": args.episodes}
    if not args.episodes and args.out.is_file():  # keep the per-method figures of the file
        doc = {**json.loads(args.out.read_text(encoding="utf-8")), "full_command_by": command}
    if args.full:  # first: the cold cache is the point
        doc["full_command"] = full_command()
    if args.episodes:
        doc["per_method"] = per_method(args.episodes, args.methods.split(","))
    if args.mpc_check:
        doc["mpc_cc_rescue_barrier"] = mpc_check(args.mpc_check)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
