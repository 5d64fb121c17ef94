"""Checks: the verdict of one requirement on one scenario (one JUnit testcase).

A rate requirement (``max_violation_rate``, ``min_success_rate``, ``max_solver_failure_rate``)
with a fixed episode count passes when the one-sided exact (Clopper-Pearson) bound at
``confidence`` is within its limit: zero failures in ``n`` episodes give an upper bound of
about ``3/n`` at 95 %, never "safe". With ``sequential = true`` it is decided by the truncated
SPRT of :mod:`properties.gate.sequential`, and the check shows the log-likelihood ratio against
the two thresholds (or, at the cap, the failures against the terminal boundary), never a
Clopper-Pearson bound computed after optional stopping. Either way the check carries the
rule's exact operating characteristic (:mod:`properties.gate.characteristic`): the
probability of PASS at the limit and the rate at which a controller passes with 90 %
probability. ``min_separation_at_least`` and ``max_step_us_p99`` are worst cases over the
episodes; ``[fuzz]`` passes when no counterexample is found. The comparisons with a baseline
and the quantile requirements are :mod:`properties.gate.comparisons`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from avo_verify.campaign import SpecError

from .characteristic import fixed_rate_passes, fixed_rate_statistic, summary_figures
from .comparisons import comparison_check
from .montecarlo import ScenarioRun, failure_indicators
from .sequential import sequential_rule
from .spec import BASELINE_KINDS, QUANTILE_KINDS, RATE_KINDS, GateSpec, Requirement

__all__ = [
    "Check",
    "Status",
    "corpus_check",
    "evaluate",
    "replay_command",
    "run_fuzz_check",
]

Status = Literal["PASS", "FAIL", "UNDECIDED"]
"""A check's verdict. ``UNDECIDED``: a sequential rate check whose scenario stopped because
another requirement failed (no verdict; the gate fails anyway; a skipped JUnit testcase)."""


def _status(passed: bool) -> Status:
    return "PASS" if passed else "FAIL"


def replay_command(path: Path, allow_plugins: bool = False) -> str:
    """The command that reruns a counterexample file (with ``--allow-plugins`` when the file
    names a ``module:attr`` controller, which ``replay`` imports only when asked)."""
    flag = " --allow-plugins" if allow_plugins else ""
    return f"avo-verify replay {path} --out out/replay/{path.stem}{flag}"


@dataclass
class Check:
    """The verdict of one requirement on one scenario (one JUnit testcase).

    Attributes
    ----------
    requirement : str
        The requirement's label (``"fuzz ..."`` for the fuzz requirement).
    kind : str
        A :data:`~properties.gate.spec.KINDS` value or ``"fuzz"``.
    scenario : str
        Scenario label (``"corpus"`` for the fuzz corpus, ``"fuzz:FAMILY"`` for fuzzing).
    status : {"PASS", "FAIL", "UNDECIDED"}
    measured : float or None
        The compared value: a bound for a fixed-sample rate, the log-likelihood ratio (nats)
        after an SPRT decision, the failure count at a sequential cap, m, us, or a count
        for fuzz.
    bound : float
        The requirement's limit.
    relation : str
        ``"<="`` or ``">="``: how the requirement compares (``measured relation bound``
        except for sequential rate checks, whose comparison is :attr:`compared_to`).
    unit : str
    margin : float or None
        Signed distance to the deciding threshold in the units of ``measured``: positive
        passes with that margin.
    statistic : str
        What ``measured`` is.
    detail : str
        Counts and the decision rule, one line.
    episodes : int or None
        Episodes the check used.
    failures : int or None
        Episodes that counted against the requirement.
    decided_by : str
        ``"clopper-pearson"``, ``"sprt"``, ``"sprt terminal"``, ``"undecided"``,
        ``"worst case"``, ``"fuzz"``, ``"paired exact"``, ``"paired sequential"``,
        ``"order statistics"``, ``"sign test"``.
    sprt : dict or None
        The sequential rule's parameters, thresholds, terminal boundary, decision, the
        episode it decided at and the log-likelihood ratio there.
    counterexamples : list of dict
        Counterexample files written for this check (``file``, ``replay``, ...).
    failing_episodes : list of int
        The worst episodes that counted against it (at most 20).
    property_name : str or None
    time_s : float
        Wall time attributed to the check (s).
    compared_to : str
        The BOUND column when it is not ``relation bound`` (sequential rate checks).
    characteristic : dict or None
        Rate checks: the exact operating characteristic's figures
        (:func:`~properties.gate.characteristic.summary_figures`); comparison and quantile
        checks: :func:`~properties.gate.comparisons.comparison_figures`.
    paired : dict or None
        Checks against the baseline: both controllers' names, the pairs, the discordant
        counts (candidate-only and baseline-only failures), the margin and the bounds.
    """

    requirement: str
    kind: str
    scenario: str
    status: Status
    measured: float | None
    bound: float
    relation: str
    unit: str
    margin: float | None
    statistic: str
    detail: str
    episodes: int | None = None
    failures: int | None = None
    decided_by: str = ""
    sprt: dict[str, Any] | None = None
    counterexamples: list[dict[str, Any]] = field(default_factory=list)
    failing_episodes: list[int] = field(default_factory=list)
    property_name: str | None = None
    time_s: float = 0.0
    compared_to: str = ""
    characteristic: dict[str, Any] | None = None
    paired: dict[str, Any] | None = None

    @property
    def passed(self) -> bool:
        """``status == "PASS"``."""
        return self.status == "PASS"

    @property
    def undecided(self) -> bool:
        """``status == "UNDECIDED"``."""
        return self.status == "UNDECIDED"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``property`` for :attr:`property_name`; ``passed`` and ``undecided``
        derived from ``status``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            out["property" if f.name == "property_name" else f.name] = getattr(self, f.name)
        out["passed"] = self.passed
        out["undecided"] = self.undecided
        return out


def _worst(values: np.ndarray, bad: np.ndarray, k: int = 20) -> list[int]:
    idx = np.flatnonzero(bad)
    return [int(i) for i in idx[np.argsort(values[idx], kind="stable")][:k]]


def _rate_check(
    r: Requirement, run: ScenarioRun, spec: GateSpec, fail: np.ndarray, order: np.ndarray
) -> Check:
    n = run.episodes_used
    cap = run.entry.episodes
    k = int(np.count_nonzero(fail))
    conf = spec.confidence
    pct = f"{100 * conf:g} %"
    success = r.kind == "min_success_rate"
    if success:
        what = "success"
        counts = f"{n - k}/{n} episodes satisfy {r.property_name}"
    else:
        solver = r.kind == "max_solver_failure_rate"
        what = "solver failure" if solver else f"{r.property_name} violation"
        counts = f"{k}/{n} episodes with a {what}"
    base: dict[str, Any] = dict(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        bound=r.bound,
        relation=">=" if success else "<=",
        unit="",
        episodes=n,
        failures=k,
        failing_episodes=_worst(order, fail),
        property_name=r.property_name,
        characteristic=summary_figures(spec, r, cap),
    )
    rule = (
        sequential_rule(r.failure_limit, conf, spec.indifference, cap) if spec.sequential else None
    )
    if rule is None:
        measured = float(fixed_rate_statistic(r.kind, k, n, conf))
        passed = bool(fixed_rate_passes(r.kind, measured, r.bound))
        side = "lower" if success else "upper"
        return Check(
            **base,
            status=_status(passed),
            measured=measured,
            margin=measured - r.bound if success else r.bound - measured,
            statistic=f"one-sided {pct} Clopper-Pearson {side} bound of the {what} rate",
            detail=f"{counts}; clopper-pearson, {n} episodes",
            decided_by="clopper-pearson",
        )
    test = rule.start()
    test.update(fail)
    info = {
        **rule.describe(),
        "decision": test.decision,
        "decided_at": test.n if test.decision != "continue" else None,
        "llr": test.llr,
    }
    lo, hi = rule.lower, rule.upper
    thresholds = f"PASS <= {lo:.4g} < LLR < {hi:.4g} <= FAIL"
    hyp = f"H0 p <= {rule.p0:.3g} vs H1 p >= {rule.p1:.3g}"
    llr_stat = f"log-likelihood ratio of the SPRT's {hyp} (nats)"
    if test.decision != "continue":
        passed = test.decision == "accept"
        return Check(
            **base,
            status=_status(passed),
            measured=test.llr,
            margin=lo - test.llr,
            statistic=llr_stat,
            detail=f"{counts}; SPRT {test.decision}ed {hyp} after {test.n} episodes",
            decided_by="sprt",
            sprt=info,
            compared_to=thresholds,
        )
    if n < cap:
        return Check(
            **base,
            status="UNDECIDED",
            measured=test.llr,
            margin=None,
            statistic=llr_stat,
            detail=f"{counts}; the SPRT had not decided when the scenario stopped after {n} "
            "episodes because another requirement failed",
            decided_by="undecided",
            sprt=info,
            compared_to=thresholds,
        )
    t = rule.terminal
    return Check(
        **base,
        status=_status(test.passed),
        measured=float(k),
        margin=float(t - k),
        statistic=f"failures at the cap: the SPRT ({hyp}) was undecided after all {n} "
        f"episodes (LLR {test.llr:.4g}), so the terminal boundary decides",
        detail=f"{counts}; SPRT undecided at the cap, terminal rule: PASS with at most {t} "
        "failures",
        decided_by="sprt terminal",
        sprt=info,
        compared_to=f"<= {t} failures",
    )


def evaluate(spec: GateSpec, r: Requirement, run: ScenarioRun) -> Check:
    """The check of requirement ``r`` on one scenario's Monte Carlo episodes."""
    cols = run.columns
    n = run.episodes_used
    if r.kind in (*BASELINE_KINDS, *QUANTILE_KINDS):
        return Check(**comparison_check(spec, r, run))
    if r.kind in RATE_KINDS:
        fail = failure_indicators(r, cols, run.robustness)
        if r.kind == "max_solver_failure_rate":
            order = -cols["solver_failures"].astype(float)
        else:
            assert r.property_name is not None  # the spec gives each property kind its property
            rob = run.robustness[r.property_name]
            order = np.where(np.isnan(rob), -np.inf, rob)
        return _rate_check(r, run, spec, fail, order)
    if r.kind == "min_separation_at_least":
        sep = cols["min_separation"]
        worst = float(np.min(sep)) if sep.size else math.inf
        bad = sep < r.bound
        k = int(np.count_nonzero(bad))
        at = int(np.argmin(sep)) if sep.size else -1
        return Check(
            requirement=r.name,
            kind=r.kind,
            scenario=run.entry.label,
            status=_status(worst >= r.bound),
            measured=worst,
            bound=r.bound,
            relation=">=",
            unit="m",
            margin=worst - r.bound,
            statistic="smallest continuous centre-to-centre separation over the episodes",
            detail=f"worst episode {at}; {k}/{n} episodes below {r.bound:g} m",
            episodes=n,
            failures=k,
            decided_by="worst case",
            failing_episodes=_worst(sep, bad),
            property_name="min_separation",
        )
    # max_step_us_p99
    p99 = cols.get("step_compute_us_p99_wall", np.zeros(0))
    finite = p99[np.isfinite(p99)]
    worst = float(finite.max()) if finite.size else 0.0
    med = float(np.median(finite)) if finite.size else 0.0
    return Check(
        requirement=r.name,
        kind=r.kind,
        scenario=run.entry.label,
        status=_status(worst <= r.bound),
        measured=worst,
        bound=r.bound,
        relation="<=",
        unit="us",
        margin=r.bound - worst,
        statistic="largest per-episode 99th percentile of the per-step compute time (wall clock)",
        detail=f"median over episodes {med:.4g} us; {n} episodes",
        episodes=n,
        failures=int(np.count_nonzero(finite > r.bound)),
        decided_by="worst case",
    )


def run_fuzz_check(spec: GateSpec, work: Path) -> tuple[Check, dict[str, Any], Path]:
    """Run ``[fuzz]``: its check, a JSON-ready summary and the fuzz output directory."""
    from properties.fuzz import FuzzUsageError  # slow import: hypothesis
    from properties.fuzz import fuzz as run_fuzz  # slow import: hypothesis

    f = spec.fuzz
    assert f is not None
    t0 = time.perf_counter()
    out = work / "fuzz"
    try:
        report = run_fuzz(
            method=spec.controller,
            family=f.family,
            prop=f.property,
            budget=f.budget,
            seed=f.seed,
            out=out,
            strategy=f.strategy,
            corpus=f.corpus,
            noise=spec.noise if f.noise else None,
        )
    except FuzzUsageError as exc:
        raise SpecError(spec.source, "fuzz", str(exc)) from None
    d = report.detail
    found = len(report.counterexamples)
    still = sum(1 for c in d["corpus"] if c["still_fails"])
    corpus_txt = f"; corpus: {len(d['corpus'])} replayed, {still} still fail" if d["corpus"] else ""
    worst = min((c["robustness"] for c in report.counterexamples), default=None)
    check = Check(
        requirement=f"fuzz {d['property']}: no counterexample",
        kind="fuzz",
        scenario=f"fuzz:{f.family}",
        status=_status(found == 0),
        measured=float(found),
        bound=0.0,
        relation="<=",
        unit="",
        margin=-float(found) if found else 0.0,
        statistic="counterexamples found (new and from the corpus)",
        detail=f"{report.simulations} simulations ({f.strategy}, seed {f.seed}, budget "
        f"{f.budget}){corpus_txt}" + ("" if worst is None else f"; worst robustness {worst:+.4g}"),
        episodes=report.simulations,
        failures=found,
        decided_by="fuzz",
        property_name=d["property"],
        time_s=time.perf_counter() - t0,
    )
    summary = {
        "simulations": report.simulations,
        "found": found,
        "family": f.family,
        "property": d["property"],
        "strategy": f.strategy,
        "seed": f.seed,
        "budget": f.budget,
        "corpus": None if f.corpus is None else str(f.corpus),
        "corpus_replayed": len(d["corpus"]),
        "corpus_still_failing": still,
        "counterexamples": report.counterexamples,
    }
    return check, summary, out


def corpus_check(spec: GateSpec, r: Requirement) -> Check | None:
    """``min_separation_at_least`` over every file of the fuzz corpus (None: no corpus)."""
    f = spec.fuzz
    if f is None or f.corpus is None or not f.corpus.is_dir():
        return None
    files = sorted(f.corpus.glob("*.toml"))
    if not files:
        return None
    from properties.falsify import Evaluator  # slow import: hypothesis
    from properties.fuzz import load_counterexample  # slow import: hypothesis

    t0 = time.perf_counter()
    ev = Evaluator(spec.controller, "min_separation")
    seps = []
    for p in files:
        _, result = ev.single(load_counterexample(p).case)
        seps.append(float(result.metrics["min_separation"][0]))
    sep = np.asarray(seps)
    at = int(np.argmin(sep))
    bad = sep < r.bound
    return Check(
        requirement=r.name,
        kind=r.kind,
        scenario="corpus",
        status=_status(bool(sep[at] >= r.bound)),
        measured=float(sep[at]),
        bound=r.bound,
        relation=">=",
        unit="m",
        margin=float(sep[at] - r.bound),
        statistic="smallest separation over the fuzz corpus, each file replayed with the "
        "controller",
        detail=f"worst {files[at].name}; {int(bad.sum())}/{len(files)} files below {r.bound:g} m",
        episodes=len(files),
        failures=int(bad.sum()),
        decided_by="worst case",
        failing_episodes=[],
        property_name="min_separation",
        counterexamples=[
            {"file": str(files[i]), "replay": replay_command(files[i]), "source": "corpus"}
            for i in np.flatnonzero(bad)
        ],
        time_s=time.perf_counter() - t0,
    )
