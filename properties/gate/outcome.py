"""What a gate found, and every output format of it: the terminal verdict, ``--json``, the
Markdown step summary and the JUnit suites.

The verdict is plain aligned text, one line per check (requirement, scenario, measured value,
bound, margin, PASS/FAIL/UNDECIDED), then the exact operating characteristic of the rate
checks (P(PASS) at the limit, the rate at which a controller passes with 90 % probability),
the failures and the replay commands. After an SPRT decision MEASURED is the log-likelihood
ratio and BOUND its two thresholds; at a sequential cap, the failures against the terminal
boundary. A check against the baseline names both controllers, the discordant pairs
(candidate-only and baseline-only failures), the margin and the bound; its characteristic
line gives P(PASS) at the margin (the worst case over the nuisance parameter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from avo_verify.jsonio import json_ready

from .checks import Check
from .junit import JUnitCase, JUnitSuite
from .montecarlo import ScenarioRun, safe_name
from .spec import EXIT_FAILED, EXIT_OK, RATE_KINDS, GateSpec

__all__ = ["GateOutcome"]


def _number(v: float, significant: int) -> str:
    """``v`` to ``significant`` digits in positional notation (no exponent in [1e-4, 1e7))."""
    if v == 0.0:
        return "0"
    a = abs(v)
    if a >= 1e7 or a < 1e-4:
        return f"{v:.{significant - 1}e}"
    digits = max(0, significant - 1 - math.floor(math.log10(a)))
    text = f"{v:.{digits}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _g(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a" if v is None else f"{v}"
    s = _number(v, 4)
    return f"{s} {unit}" if unit else s


def _signed(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a" if v is None else f"{v:+}"
    s = _number(v, 3)
    s = s if v <= 0.0 else "+" + s
    return f"{s} {unit}" if unit else s


def _row(c: Check) -> tuple[str, str, str, str, str, str]:
    """REQUIREMENT, SCENARIO, MEASURED, BOUND, MARGIN, RESULT of a check."""
    measured = _g(c.measured, c.unit)
    if c.decided_by in ("sprt", "undecided"):
        measured = f"LLR {_signed(c.measured)}"
    elif c.decided_by == "sprt terminal":
        measured = f"{c.failures} failures"
    if c.kind in RATE_KINDS and c.failures is not None and c.episodes:
        bad = c.failures if c.kind != "min_success_rate" else c.episodes - c.failures
        measured += f" ({bad}/{c.episodes})"
    if c.decided_by == "sprt" and c.sprt:
        measured += f" SPRT {c.sprt['decision']} @ {c.sprt['decided_at']}"
    if c.kind == "no_worse_than_baseline" and c.paired:
        p = c.paired
        if c.decided_by != "paired exact":
            measured = f"{p['look_b']} cand-only"
        measured += (
            f" ({p['candidate_only_failures']} cand-only / {p['baseline_only_failures']} "
            f"base-only of {p['pairs']})"
        )
        if c.decided_by == "paired sequential" and c.sprt:
            measured += f" {c.sprt['decision']} @ {c.sprt['decided_at']}"
    bound = c.compared_to or f"{c.relation} {_g(c.bound, c.unit)}"
    return (c.requirement, c.scenario, measured, bound, _signed(c.margin, c.unit), c.status)


def _case_properties(c: Check) -> dict[str, str]:
    if c.characteristic is None:
        return {}
    ch = c.characteristic
    out = {"pass_probability_at_limit": f"{ch['pass_probability_at_limit']:.6g}"}
    if "rate_at_90_percent_pass" in ch:
        out["rate_at_90_percent_pass"] = f"{ch['rate_at_90_percent_pass']:.6g}"
    if "pass_probability_equal_least" in ch:
        out["pass_probability_equal_least"] = f"{ch['pass_probability_equal_least']:.6g}"
    out["characteristic_episodes"] = str(ch["episodes"])
    out["limit"] = f"{c.bound:g}"
    if not ch.get("exact", True):
        out["characteristic_is_upper_bound"] = "true"
    for k, v in (c.paired or {}).items():
        if isinstance(v, (str, int, float)) and not isinstance(v, bool):
            out[f"paired_{k}"] = f"{v:.6g}" if isinstance(v, float) else str(v)
    return out


@dataclass
class GateOutcome:
    """What :func:`run_gate` found.

    Attributes
    ----------
    spec : GateSpec
    checks : list of Check
        In spec order: every requirement on every scenario (and the corpus), then fuzz.
    runs : list of ScenarioRun
    fuzz : dict or None
        Simulations, counterexamples and corpus figures of the ``[fuzz]`` search.
    counterexamples : list of dict
        Every counterexample file written (``file``, ``replay`` command, ``source``, ...).
    counterexample_dir : Path or None
    wall_s : float
        Wall time of the whole gate (s).
    started_at : str
        ISO 8601 UTC.
    """

    spec: GateSpec
    checks: list[Check]
    runs: list[ScenarioRun]
    fuzz: dict[str, Any] | None
    counterexamples: list[dict[str, Any]]
    counterexample_dir: Path | None
    wall_s: float
    started_at: str

    @property
    def passed(self) -> bool:
        """Every check passed."""
        return all(c.passed for c in self.checks)

    @property
    def exit_code(self) -> int:
        """0 when every check passed, 1 otherwise."""
        return EXIT_OK if self.passed else EXIT_FAILED

    @property
    def n_failed(self) -> int:
        """Checks that failed (undecided ones not counted)."""
        return sum(1 for c in self.checks if c.status == "FAIL")

    @property
    def n_undecided(self) -> int:
        """Sequential checks left without a verdict because another one failed."""
        return sum(1 for c in self.checks if c.undecided)

    # ---- terminal ----------------------------------------------------------------

    def _rows(self) -> list[tuple[str, ...]]:
        return [_row(c) for c in self.checks]

    def _characteristic_rows(self) -> list[tuple[str, str, int, dict[str, Any], str]]:
        """(requirement, scenarios, episodes, figures, relation) per rate requirement and
        episode count, the scenarios with the same figures merged."""
        groups: dict[tuple[str, int], list[Check]] = {}
        for c in self.checks:
            if c.characteristic is not None and "rate_at_90_percent_pass" in c.characteristic:
                groups.setdefault((c.requirement, c.characteristic["episodes"]), []).append(c)
        out = []
        for (name, n), cs in groups.items():
            ch = cs[0].characteristic
            assert ch is not None
            rel = ">=" if cs[0].kind == "min_success_rate" else "<="
            out.append((name, ", ".join(c.scenario for c in cs), n, ch, rel))
        return out

    def _comparison_lines(self) -> list[str]:
        """One line per comparison or quantile check: P(PASS) at its limit."""
        out = []
        for c in self.checks:
            ch = c.characteristic
            if ch is None or "rate_at_90_percent_pass" in ch:
                continue
            what = "exact P(PASS)" if ch.get("exact", True) else "bound on P(PASS)"
            line = (
                f"    {c.requirement} [{c.scenario}] N={ch['episodes']}: {what} "
                f"{ch['pass_probability_at_limit']:.4f} at the limit"
            )
            if "pass_probability_equal_least" in ch:
                line += (
                    f" (worst case over the concordant and discordant rates); a candidate "
                    f"equal to the baseline passes with {ch['pass_probability_equal_least']:.3f}"
                    f" to {ch['pass_probability_equal_worst']:.3f}"
                )
            out.append(line)
        return out

    def characteristic_lines(self) -> list[str]:
        """The exact operating characteristic of each rate check, one line per requirement
        and episode count: P(PASS) at the limit and at the SPRT's ``p0``, and the rate at
        which a controller passes with 90 % probability."""
        rows = self._characteristic_rows()
        lines = self._comparison_lines()
        if not rows:
            return lines
        rule = "truncated SPRT" if self.spec.sequential else "Clopper-Pearson, fixed count"
        lines = [f"  exact P(PASS | true rate) of the rate checks ({rule}):", *lines]
        for name, scen, n, ch, rel in rows:
            lines.append(
                f"    {name} [{scen}] N={n}: P(PASS) {ch['pass_probability_at_limit']:.4f} at "
                f"the limit, {ch['pass_probability_at_indifference']:.3f} at "
                f"{ch['indifference_rate']:.4g}; 90 % pass at rate {rel} "
                f"{ch['rate_at_90_percent_pass']:.4g}"
            )
        return lines

    def verdict_lines(self) -> list[str]:
        """The terminal verdict: one screen of plain, aligned text."""
        s = self.spec
        mode = "sequential (SPRT)" if s.sequential else "fixed episode count"
        base = f" vs baseline {s.baseline} (same episodes)" if s.baseline else ""
        lines = [
            f"avo-verify gate {s.source}",
            f"  controller {s.controller}{base} | seed {s.seed} | confidence "
            f"{100 * s.confidence:g} % | {mode} | executor {s.executor}",
        ]
        for r in self.runs:
            used = f"{r.episodes_used} episodes"
            if s.sequential:
                used += f" of at most {r.entry.episodes}"
                if r.episodes_simulated != r.episodes_used:
                    used += f" ({r.episodes_simulated} simulated)"
            lines.append(f"  scenario {r.entry.label}: {used}, {r.wall_s:.1f} s; {r.stop}")
        if self.fuzz is not None:
            f = self.fuzz
            lines.append(
                f"  fuzz {f['family']}/{f['property']} ({f['strategy']}): {f['simulations']} "
                f"simulations, {f['found']} counterexamples"
            )
        header = ("REQUIREMENT", "SCENARIO", "MEASURED", "BOUND", "MARGIN", "RESULT")
        rows = [header, *self._rows()]
        widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
        lines.append("")
        for r in rows:
            lines.append(
                "  " + "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()
            )
        characteristic = self.characteristic_lines()
        if characteristic:
            lines.append("")
            lines.extend(characteristic)
        failed = [c for c in self.checks if c.status == "FAIL"]
        if failed:
            lines.append("")
            lines.append("  failed:")
            for c in failed:
                lines.append(f"    {c.requirement} [{c.scenario}]: {c.detail}")
        if self.counterexamples:
            lines.append("")
            lines.append(f"  counterexamples in {self.counterexample_dir} (replay each with):")
            shown = self.counterexamples[:8]
            for cx in shown:
                lines.append(f"    {cx['replay']}")
                if "replay_baseline" in cx:  # a candidate-only failure, replayed with the baseline
                    fate = "survives" if cx["baseline_survives"] else "also fails"
                    lines.append(f"      baseline {fate} it: {cx['replay_baseline']}")
            if len(self.counterexamples) > len(shown):
                lines.append(f"    ... and {len(self.counterexamples) - len(shown)} more")
        elif failed and self.counterexample_dir is None:
            lines.append("  (pass --counterexamples DIR to write replayable counterexample files)")
        lines.append("")
        n = len(self.checks)
        if self.passed:
            lines.append(f"GATE PASSED: {n} of {n} checks passed ({self.wall_s:.1f} s)")
        else:
            undecided = f", {self.n_undecided} undecided" if self.n_undecided else ""
            lines.append(
                f"GATE FAILED: {self.n_failed} of {n} checks failed{undecided} "
                f"({self.wall_s:.1f} s)"
            )
        return lines

    # ---- JSON --------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document (strict JSON: non-finite numbers become null)."""
        return json_ready(
            {
                "passed": self.passed,
                "exit_code": self.exit_code,
                "checks_total": len(self.checks),
                "checks_failed": self.n_failed,
                "checks_undecided": self.n_undecided,
                "gate": self.spec.describe(),
                "started_at": self.started_at,
                "wall_s": self.wall_s,
                "scenarios": [
                    {
                        "name": r.entry.label,
                        "kind": r.entry.kind,
                        "ref": r.entry.ref,
                        "episodes_requested": r.entry.episodes,
                        "episodes_used": r.episodes_used,
                        "episodes_simulated": r.episodes_simulated,
                        "stopped_early": r.stopped_early,
                        "stop": r.stop,
                        "wall_s": r.wall_s,
                    }
                    for r in self.runs
                ],
                "checks": [c.to_dict() for c in self.checks],
                "fuzz": self.fuzz,
                "counterexamples": self.counterexamples,
                "counterexample_dir": self.counterexample_dir,
            }
        )

    # ---- Markdown ----------------------------------------------------------------

    def markdown(self, figure: str | None = None) -> str:
        """The GitHub step summary: a heading, the checks as a table, the exact operating
        characteristics (and ``figure``, the file name of their PNG), the counterexamples."""
        s = self.spec
        verdict = "PASSED" if self.passed else "FAILED"
        mode = "sequential (SPRT)" if s.sequential else "fixed episode count"
        out = [
            f"## avo-verify gate {verdict}: `{s.source}`",
            "",
            f"Controller `{s.controller}`"
            + (f" against baseline `{s.baseline}` on the same episodes" if s.baseline else "")
            + f", seed {s.seed}, confidence {100 * s.confidence:g} %, "
            f"{mode}; {sum(c.passed for c in self.checks)} of {len(self.checks)} checks passed "
            f"in {self.wall_s:.1f} s.",
            "",
            "| requirement | scenario | measured | bound | margin | result |",
            "|---|---|---|---|---|---|",
        ]
        for row in self._rows():
            cells = [v.replace("|", "\\|") for v in row]
            cells[-1] = f"**{cells[-1]}**" if cells[-1] == "FAIL" else cells[-1]
            out.append("| " + " | ".join(cells) + " |")
        if self.runs:
            out.append("")
            for r in self.runs:
                out.append(f"- `{r.entry.label}`: {r.episodes_used} episodes, {r.stop}")
        rows = self._characteristic_rows()
        if rows:
            out += [
                "",
                "Exact operating characteristic of the rate checks:",
                "",
                "| requirement | scenarios | episodes | P(PASS) at the limit | "
                "P(PASS) at p0 | 90 % pass at rate |",
                "|---|---|---|---|---|---|",
            ]
            for name, scen, n, ch, rel in rows:
                cells = [
                    name,
                    scen,
                    str(n),
                    f"{ch['pass_probability_at_limit']:.4f}",
                    f"{ch['pass_probability_at_indifference']:.3f} at "
                    f"{ch['indifference_rate']:.4g}",
                    f"{rel} {ch['rate_at_90_percent_pass']:.4g}",
                ]
                out.append("| " + " | ".join(v.replace("|", "\\|") for v in cells) + " |")
        comparison = self._comparison_lines()
        if comparison:
            out += ["", "Operating characteristic of the comparison and quantile checks:", ""]
            out += [f"- {line.strip()}" for line in comparison]
        if (rows or comparison) and figure:
            out += ["", f"![P(PASS) against the true rate]({figure})"]
        if self.counterexamples:
            out.append("")
            out.append(f"Counterexamples (artifact `{self.counterexample_dir}`):")
            out.append("")
            out.append("```")
            out.extend(cx["replay"] for cx in self.counterexamples[:20])
            out.append("```")
        return "\n".join(out) + "\n"

    # ---- JUnit -------------------------------------------------------------------

    def junit_suites(self) -> list[JUnitSuite]:
        """One testsuite per scenario (and for the corpus and fuzzing), one testcase per
        requirement."""
        s = self.spec
        props = {
            "spec": s.source,
            "controller": s.controller,
            **({"baseline": s.baseline} if s.baseline else {}),
            "seed": str(s.seed),
            "confidence": f"{s.confidence:g}",
            "sequential": str(s.sequential).lower(),
        }
        walls = {r.entry.label: r.wall_s for r in self.runs}
        suites: dict[str, JUnitSuite] = {}
        stem = safe_name(Path(s.source).stem)
        for c in self.checks:
            suite = suites.get(c.scenario)
            if suite is None:
                suite = JUnitSuite(
                    name=f"gate {s.source} [{c.scenario}]",
                    timestamp=self.started_at.removesuffix("+00:00"),
                    properties=props,
                    time_s=walls.get(c.scenario, c.time_s),
                )
                suites[c.scenario] = suite
            _, _, measured, compared, margin, _ = _row(c)
            numbers = (
                f"measured {measured}, required {compared}, margin {margin} ({c.status}): "
                f"{c.statistic}\n{c.detail}"
            )
            case = JUnitCase(
                name=c.requirement,
                classname=f"properties.gate.{stem}.{safe_name(c.scenario)}",
                system_out=numbers,
                properties=_case_properties(c),
            )
            if c.undecided:
                case.skipped = f"undecided: {c.detail}"
            elif not c.passed:
                case.failure = (
                    f"{c.requirement} [{c.scenario}]: measured {measured}, required {compared}"
                )
                text = [numbers]
                if c.counterexamples:
                    text.append("counterexamples (replay with):")
                    text.extend(f"  {cx['replay']}" for cx in c.counterexamples)
                elif c.failing_episodes:
                    text.append(
                        "failing episodes: "
                        + ", ".join(str(e) for e in c.failing_episodes)
                        + " (pass --counterexamples DIR to write replayable files)"
                    )
                case.failure_text = "\n".join(text)
            suite.cases.append(case)
        for suite in suites.values():
            n = max(len(suite.cases), 1)
            for case in suite.cases:
                case.time_s = suite.time_s / n
        return list(suites.values())
