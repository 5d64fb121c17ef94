"""Does ``avo-ua`` reach the goal as often as ``avo``? A paired campaign on the paper scenario.

The episodes of ``avo-verify compare paper`` (seed 0, 0.5 m position noise, the compare
defaults of sensing and perturbation), run by ``avo``, ``avo-ua`` (margins capped at
``C_s``, the default) and ``avo-ua`` uncapped (``max_margin_ratio=None``, the literal chance
constraint that circled the goal). Per method: goals reached with the two-sided 95 %
Clopper-Pearson interval, violations; per pair: exact McNemar on not reaching the goal
(b01 = the first reached it and the second did not) and the one-sided 95 % upper bound of
the rate of such episodes (exact; the zero-failure bound when there is none). Writes
``benchmarks/results/avo-ua-goal.json``.

    python benchmarks/avo_ua_goal.py --episodes 200
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import tomli_w

from avo_verify import stats
from avo_verify.adaptive_vo import uncertainty_aware
from avo_verify.campaign import parse_spec
from avo_verify.campaign.episodes import episode_scenario
from avo_verify.registry import load_controller
from avo_verify.sensing import NoisySensor
from avo_verify.simulator import Batch, simulate
from avo_verify.tomlspec import SpecDocument
from reports.compare import build_compare_spec

OUT = Path(__file__).resolve().parent / "results" / "avo-ua-goal.json"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    doc, base = build_compare_spec("paper", methods=["avo"], noise_sigma=0.5, seed=args.seed)
    spec = parse_spec(SpecDocument(doc, "avo_ua_goal", base, tomli_w.dumps(doc)))
    plan = spec.plan()
    eps = np.arange(args.episodes)
    batch = Batch.from_scenarios([episode_scenario(plan, int(e)) for e in eps])
    controllers = {
        "avo": load_controller("avo"),
        "avo-ua": load_controller("avo-ua"),
        "avo-ua-uncapped": uncertainty_aware(max_margin_ratio=None),
    }
    runs = {}
    for name, ctl in controllers.items():
        m = simulate(batch, ctl, sensor=NoisySensor(plan.noise, plan.seed), seeds=eps).metrics
        runs[name] = m
    out: dict = {
        "command": "python benchmarks/avo_ua_goal.py " + " ".join(argv or sys.argv[1:]),
        "scenario": "paper",
        "episodes": int(args.episodes),
        "seed": args.seed,
        "noise": plan.noise.to_dict() if hasattr(plan.noise, "to_dict") else str(plan.noise),
        "confidence": 0.95,
        "methods": {},
        "pairs": [],
    }
    for name, m in runs.items():
        k = int(m["reached_goal"].sum())
        lo, hi = stats.clopper_pearson(k, args.episodes, 0.95)
        out["methods"][name] = {
            "reached": k,
            "success_rate": k / args.episodes,
            "success_ci": [float(lo), float(hi)],
            "violations": int(m["violated"].sum()),
            "failed_episodes": [int(e) for e in eps[~m["reached_goal"]]],
            "time_to_goal_median_s": float(np.nanmedian(m["time_to_goal"])),
        }
    for a, b in (("avo", "avo-ua"), ("avo", "avo-ua-uncapped"), ("avo-ua-uncapped", "avo-ua")):
        mc = stats.mcnemar_exact(~runs[a]["reached_goal"], ~runs[b]["reached_goal"])
        ub = (
            stats.zero_failure_upper_bound(args.episodes, 0.95)
            if mc["b01"] == 0
            else stats.clopper_pearson_upper(mc["b01"], args.episodes, 0.95)
        )
        out["pairs"].append({"first": a, "second": b, "test": "exact McNemar on not reaching "
                             "the goal; b01: first reached, second did not", **mc,
                             "b01_rate_upper_bound_95": float(ub)})  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2, default=float) + "\n", encoding="utf-8")
    for name, s in out["methods"].items():
        print(f"{name}: reached {s['reached']}/{args.episodes} {s['success_ci']}")
    for p in out["pairs"]:
        print(f"{p['first']} vs {p['second']}: b01 {p['b01']} b10 {p['b10']} p {p['pvalue']:.3g}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
