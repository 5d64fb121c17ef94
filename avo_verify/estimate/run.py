"""Run an estimate from a spec; write ``estimate.json`` and the counterexample files.

``DIR/estimate.json``: ``probability``, ``ci_low``, ``ci_high`` (at ``confidence``; how the
interval is built is in ``interval``), ``relative_error``, ``simulations``, ``algorithm``,
``levels`` (subset) or ``iterations`` (ce-is, crude) or (ams: one entry per independent
run, its estimate ``run_estimate``, the running mean ``probability`` and the cumulative
episode-equivalents ``samples``, its levels and costs; ``simulated_steps``, ``runs``,
``replicas``, ``kill``, ``score`` beside them; AMS writes no counterexample files),
``crude_equivalent_simulations``, ``variance_reduction``, and the context (spec, dimension
of ``u``, acceptance probability of the perturbation, counterexample files).

With a perturbation that can be rejected (:mod:`avo_verify.estimate.inputs`), the estimator's
``P(failure and A)`` is divided by ``P(A)`` and the relative errors add in quadrature; the
Clopper-Pearson bounds of ``crude`` are divided by ``P(A)`` too.

``DIR/counterexamples/NNN-....toml``: the failing inputs found, the most likely failure (the
highest-density failing ``u``) first (``000``). Each is a counterexample file of
:mod:`properties.fuzz` (a scenario file plus a ``[replay]`` table) that ``avo-verify replay``
runs to the recorded robustness: the perturbation is in the scenario; with sensor noise, the
episode's sensor normals are in ``NNN-....npy`` beside it (``replay.inputs``), shape
``(steps, obstacles, 5)``. Its robustness is recomputed by a one-episode simulation before
it is written.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ..jsonio import json_ready
from ..scenario import dumps_scenario
from .ce_is import ce_is
from .crude import crude
from .inputs import InputModel, acceptance_probability
from .result import EstimateResult, Problem, lognormal_interval
from .spec import EstimateSpec, FamilyResolver, PropertyResolver, load_estimate_spec
from .subset import subset

__all__ = [
    "COUNTEREXAMPLES",
    "ESTIMATE_JSON",
    "EstimateOutcome",
    "estimate",
    "run_estimate",
    "write_outputs",
]

ESTIMATE_JSON = "estimate.json"
COUNTEREXAMPLES = 5
"""Counterexample files written (most likely failures first)."""
_STREAM = 0xE57


@dataclass
class EstimateOutcome:
    """An estimate and where it was written."""

    spec: EstimateSpec
    result: EstimateResult
    dim: int
    acceptance: tuple[float, float]
    simulations: int
    wall_s: float
    counterexamples: list[str]
    out: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        """The content of ``estimate.json``."""
        s = self.spec
        doc = self.result.to_dict()
        doc.update(
            {
                "method": s.method,
                "scenario": s.scenario_ref,
                "property": s.property,
                "seed": s.seed,
                "budget": s.budget,
                "target_relative_error": s.target_relative_error,
                "label": "estimate (not a bound)",
                "input_dimension": self.dim,
                "perturbation_dimension": 0
                if s.perturb.is_zero
                else 5 + 4 * s.scenario.n_obstacles,
                "acceptance_probability": self.acceptance[0],
                "acceptance_relative_error": self.acceptance[1],
                "noise": s.noise.to_dict(),
                "perturb": {k: getattr(s.perturb, k) for k in s.perturb.__dataclass_fields__},
                "counterexamples": self.counterexamples,
                "wall_s": self.wall_s,
            }
        )
        return doc

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal."""
        r = self.result
        return [
            f"estimate {self.spec.property} < 0 for {self.spec.method} ({r.algorithm}, "
            f"{self.dim} inputs): p = {r.probability:.3g}, {r.confidence:.0%} interval "
            f"[{r.ci_low:.3g}, {r.ci_high:.3g}], relative error {r.relative_error:.3g}",
            f"  {self.simulations} simulations; crude Monte Carlo would need "
            f"{r.crude_equivalent_simulations:.3g} (variance reduction {r.variance_reduction:.3g})",
            *([f"  wrote {self.out}"] if self.out else []),
        ]


def _model(spec: EstimateSpec, executor: Any) -> InputModel:
    return InputModel(
        spec.scenario,
        spec.method,
        spec.noise,
        spec.perturb,
        spec.robustness,
        spec.needs_trajectory,
        executor=executor,
        property_ref=spec.property_ref,
    )


def estimate(
    spec: EstimateSpec, out: str | Path | None = None, executor: Any = None
) -> EstimateOutcome:
    """Run the estimate a spec describes (Python API of ``avo-verify estimate``).

    Parameters
    ----------
    spec : EstimateSpec
        From :func:`~avo_verify.estimate.spec.load_estimate_spec` or
        :func:`~avo_verify.estimate.spec.parse_estimate_spec`.
    out : path, optional
        Write ``estimate.json`` and the counterexamples there (created).
    executor : avo_verify.campaign.Executor, optional
        Where the batched simulations run (default: this process); the numbers are the same
        on every executor and worker count (``property_ref`` must then be picklable).
    """
    t0 = time.perf_counter()
    model = _model(spec, executor)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, _STREAM]))
    algo = spec.resolved_algorithm
    problem = Problem(
        model,
        model.dim,
        rng,
        spec.budget,
        confidence=spec.confidence,
        target_relative_error=spec.target_relative_error,
        keep=4 * COUNTEREXAMPLES,
    )
    if algo == "ams":  # draws the campaign's accepted perturbations itself: no P(A) ratio
        from .ams_spec import ams_estimate  # lazy: the fused loop's modules, for ams only

        result = ams_estimate(spec, executor)
        outcome = EstimateOutcome(
            spec, result, model.dim, (1.0, 0.0), result.simulations, time.perf_counter() - t0, []
        )
        if out is not None:
            write_outputs(outcome, model, Path(out))
        return outcome
    algorithms: dict[str, Callable[[Problem], EstimateResult]]
    algorithms = {"ce-is": ce_is, "subset": subset, "crude": crude}
    result = algorithms[algo](problem)
    acc = acceptance_probability(model, spec.seed)
    if acc[0] < 1.0 and math.isfinite(result.probability):
        p = result.probability / acc[0]
        cov = math.hypot(result.relative_error, acc[1])
        if algo == "crude":
            lo, hi = result.ci_low / acc[0], min(1.0, result.ci_high / acc[0])
        else:
            lo, hi = lognormal_interval(p, cov, spec.confidence)
        result = replace(result, probability=p, relative_error=cov, ci_low=lo, ci_high=hi)
    result = replace(result, simulations=model.simulations)  # rejected inputs never ran
    outcome = EstimateOutcome(
        spec, result, model.dim, acc, model.simulations, time.perf_counter() - t0, []
    )
    if out is not None:
        write_outputs(outcome, model, Path(out))
    return outcome


def _counterexample_text(
    spec: EstimateSpec, scenario: Any, robustness: float, worst: float, note: str, inputs: str
) -> str:
    table: dict[str, Any] = {
        "method": spec.method,
        "property": spec.property,
        "robustness": float(robustness),
        "worst_robustness": float(worst),
        "seed": 0,
        "note": note,
        "noise": spec.noise.to_dict(),
    }
    if inputs:
        table["inputs"] = inputs
    return dumps_scenario(scenario) + "\n" + tomli_w.dumps({"replay": table})


def write_outputs(outcome: EstimateOutcome, model: InputModel, out: Path) -> None:
    """Write ``estimate.json`` and the counterexample files (module docstring) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    spec, fails = outcome.spec, outcome.result.failures
    files: list[str] = []
    cx_dir = out / "counterexamples"
    for u, worst in zip(fails.u, fails.robustness, strict=True):
        if len(files) >= COUNTEREXAMPLES:
            break
        rob, _ = model.simulate(u[None, :])  # one episode: what replay computes
        scenario = model.scenario_of(u)
        if not rob[0] < 0.0 or scenario is None:
            continue
        cx_dir.mkdir(exist_ok=True)
        stem = f"{len(files):03d}-{spec.method}-{spec.property}".replace(":", "_")
        inputs = model.sensor_inputs(u)
        npy = ""
        if inputs is not None:
            npy = f"{stem}.npy"
            np.save(cx_dir / npy, inputs)
        note = (
            f"avo-verify estimate ({outcome.result.algorithm}, seed {spec.seed}); "
            f"|u|^2 = {float(u @ u):.6g} (rank {len(files)} by density)"
        )
        text = _counterexample_text(spec, scenario, rob[0], min(worst, rob[0]), note, npy)
        (cx_dir / f"{stem}.toml").write_text(text, encoding="utf-8")
        files.append(f"counterexamples/{stem}.toml")
    outcome.counterexamples = files
    outcome.out = out
    (out / ESTIMATE_JSON).write_text(
        json.dumps(json_ready(outcome.to_dict()), indent=2, allow_nan=False) + "\n",
        encoding="utf-8",
    )


def run_estimate(
    spec_path: str | Path,
    out: str | Path,
    property_resolver: PropertyResolver | None = None,
    family_resolver: FamilyResolver | None = None,
    executor: Any = None,
) -> EstimateOutcome:
    """``avo-verify estimate SPEC --out DIR`` without the report: load, estimate, write."""
    spec = load_estimate_spec(spec_path, property_resolver, family_resolver)
    return estimate(spec, out, executor)
