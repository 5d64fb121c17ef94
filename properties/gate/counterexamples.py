"""Counterexample files written by the gate, which ``avo-verify replay FILE`` reruns.

With ``--counterexamples DIR`` the gate writes, for every property-based requirement and
scenario, the worst (lowest robustness first, at most ``max_counterexamples``) Monte Carlo
episodes that violated the property (whether or not the rate stayed within its limit), the
worst episodes below ``min_separation_at_least`` (as ``min_separation`` counterexamples), and
every fuzz counterexample, all as counterexample files of :mod:`properties.fuzz`: the
episode's perturbed scenario as a scenario TOML followed by a ``[replay]`` table (method,
property, robustness, worst_robustness, seed = the episode index, noise, strategy
``gate-monte-carlo``, a note; family and params for a family). The recorded ``robustness`` is
computed by the replay path itself, so ``replay`` reproduces it exactly; ``worst_robustness``
is the smaller of that and the Monte Carlo value. The file records the gate's seed as
``campaign_seed``, so ``replay`` draws the sensor noise from ``SeedSequence([gate seed,
episode])`` like the Monte Carlo run.

For ``no_worse_than_baseline`` the files are the candidate-only failures (worst candidate
robustness first): episodes the candidate violates and the baseline does not. Each file is
replayed with the baseline too (``baseline_replay_robustness``, ``baseline_survives``), and its
entry carries the command that replays it with the baseline (``replay_baseline``).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .checks import Check, replay_command
from .montecarlo import Runner, ScenarioRun, safe_name
from .spec import MC_STRATEGY, PROPERTY_KINDS, GateSpec

__all__ = ["copy_fuzz_counterexamples", "write_counterexamples"]


def write_counterexamples(
    spec: GateSpec,
    runner: Runner,
    runs: Mapping[str, ScenarioRun],
    checks: Sequence[Check],
    directory: Path,
) -> list[dict[str, Any]]:
    """Write the Monte Carlo counterexamples of ``checks`` into ``directory``."""
    from properties.falsify import Evaluator  # slow import: hypothesis
    from properties.fuzz import Counterexample, dumps_counterexample  # slow import: hypothesis
    from properties.strategies import Case, corner_tags  # slow import: hypothesis

    directory.mkdir(parents=True, exist_ok=True)
    written: dict[tuple[str, int, str], dict[str, Any]] = {}
    evaluators: dict[str, Any] = {}
    for c in checks:
        if c.property_name is None or c.scenario not in runs or not c.failing_episodes:
            continue
        if c.kind not in (*PROPERTY_KINDS, "min_separation_at_least", "no_worse_than_baseline"):
            continue
        run = runs[c.scenario]
        entry = run.entry
        prop = c.property_name
        if prop not in run.robustness:
            sep = run.columns["min_separation"]
            safety = np.asarray(
                [runner.episode(entry, int(e))[0].safety.min_separation for e in c.failing_episodes]
            )
            mc = dict(zip(c.failing_episodes, sep[c.failing_episodes] - safety, strict=True))
        else:
            mc = {i: float(run.robustness[prop][i]) for i in c.failing_episodes}
        for i in c.failing_episodes[: spec.max_counterexamples]:
            e = int(run.columns["episode"][i])
            key = (entry.label, e, prop)
            if key not in written:
                sc, params = runner.episode(entry, e)
                fam = entry.ref if entry.kind == "family" else ""
                case = Case(sc, spec.noise, e, corner_tags(sc, spec.noise), fam, params, spec.seed)
                ev = evaluators.setdefault(prop, Evaluator(spec.controller, prop))
                rob, _ = ev.single(case)
                rob_mc = float(mc[i])
                note = (
                    f"avo-verify gate {spec.source}: scenario {entry.label!r} episode {e} of "
                    f"seed {spec.seed} (SeedSequence([{spec.seed}, {e}])); Monte Carlo "
                    f"robustness {rob_mc!r}"
                )
                extra: dict[str, Any] = {"strategy": MC_STRATEGY, "note": note}
                if entry.kind == "family":
                    extra["family"] = entry.ref
                    extra["params"] = list(params)
                cx = Counterexample(case, spec.controller, prop, rob, min(rob, rob_mc), extra)
                name = safe_name(f"{spec.controller}-{entry.label}-{prop}-ep{e}") + ".toml"
                path = directory / name
                path.write_text(dumps_counterexample(cx), encoding="utf-8")
                written[key] = {
                    "file": str(path),
                    "replay": replay_command(path, ":" in spec.controller),
                    "source": "monte-carlo",
                    "scenario": entry.label,
                    "episode": e,
                    "property": prop,
                    "monte_carlo_robustness": rob_mc,
                    "replay_robustness": rob,
                    "replay_fails": rob < 0.0,
                    "exact": rob == rob_mc,
                }
            entry_cx = written[key]
            if c.kind == "no_worse_than_baseline" and "baseline" not in entry_cx:
                assert spec.baseline is not None
                sc, params = runner.episode(entry, e)
                fam = entry.ref if entry.kind == "family" else ""
                case = Case(sc, spec.noise, e, corner_tags(sc, spec.noise), fam, params, spec.seed)
                bev = evaluators.setdefault(f"baseline:{prop}", Evaluator(spec.baseline, prop))
                rob_b, _ = bev.single(case)
                path = Path(entry_cx["file"])
                entry_cx.update(
                    baseline=spec.baseline,
                    baseline_replay_robustness=rob_b,
                    baseline_survives=bool(rob_b >= 0.0),
                    replay_baseline=f"avo-verify replay {path} --out out/replay/{path.stem}"
                    f"-baseline --method {spec.baseline}",
                )
            c.counterexamples.append(entry_cx)
    return list(written.values())


def copy_fuzz_counterexamples(
    summary: dict[str, Any], fuzz_out: Path, directory: Path, check: Check
) -> list[dict[str, Any]]:
    """Copy the fuzz search's counterexample files (and ``fuzz.json``) into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for c in summary["counterexamples"]:
        src = fuzz_out / c["file"]
        dst = directory / Path(c["file"]).name
        shutil.copyfile(src, dst)
        entry = {
            "file": str(dst),
            "replay": replay_command(dst),
            "source": "fuzz",
            "robustness": c["robustness"],
            "worst_robustness": c["worst_robustness"],
        }
        out.append(entry)
        check.counterexamples.append(entry)
    fj = fuzz_out / "fuzz.json"
    if fj.is_file():
        shutil.copyfile(fj, directory / "fuzz.json")
    return out
