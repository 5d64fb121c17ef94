"""Ablation of AVO's gap resolutions over the built-in scenarios.

Starts from the defended defaults (`avo`) and switches one resolution at a time to the
paper's literal reading, then all of them (`avo-paper`); one more row runs the exact tangent to
the circle as constructed (`tangent`: ``asin(R / |x_mc|)``, the circle being centred at
``(x_mc, 0)``) instead of the default ``asin(R / d_s)`` with ``d_s = |CPA_d|``. Prints a
Markdown table; every number is simulated in this run.

    python benchmarks/ablation.py
"""

from __future__ import annotations

from dataclasses import fields, replace

from avo_verify.adaptive_vo import AdaptiveVO, AdaptiveVOParams
from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario
from avo_verify.simulator import simulate


def summarise(params: AdaptiveVOParams, scenarios: list) -> str:
    ms = [simulate(s, AdaptiveVO(params)).episode_metrics(0) for s in scenarios]
    reached = [m["time_to_goal"] for m in ms if m["reached_goal"]]
    return " | ".join(
        [
            f"{min(m['min_separation'] for m in ms):.2f}",
            str(sum(m["violated"] for m in ms)),
            str(sum(m["collided"] for m in ms)),
            str(sum(m["mode_switches"] for m in ms)),
            f"{sum(reached) / max(len(reached), 1):.0f}",
        ]
    )


def main() -> None:
    defaults, paper = AdaptiveVOParams(), AdaptiveVOParams.paper()
    scenarios = [resolve_scenario(n) for n in BUILTIN_SCENARIOS]
    n = len(scenarios)
    print(
        f"| reading | worst min separation (m) | violations / {n} | collisions / {n} "
        "| mode switches (sum) | mean time to goal (s) |"
    )
    print("|---|---|---|---|---|---|")
    print(f"| defended defaults (`avo`) | {summarise(defaults, scenarios)} |")
    for f in fields(defaults):
        value = getattr(paper, f.name)
        if value != getattr(defaults, f.name):
            row = summarise(replace(defaults, **{f.name: value}), scenarios)
            print(f"| only `{f.name}` = `{value!r}` | {row} |")
    row = summarise(replace(defaults, cone_angle="tangent"), scenarios)
    print(f"| only `cone_angle` = `'tangent'` (exact tangent to the circle) | {row} |")
    print(f"| paper's literal reading (`avo-paper`) | {summarise(paper, scenarios)} |")


if __name__ == "__main__":
    main()
