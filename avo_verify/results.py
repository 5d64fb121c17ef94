"""Result objects of the public Python API (:mod:`avo_verify.api`).

Each holds what its verb wrote (the output folder) and offers the files' content as pandas
tables, so that a notebook shows a result as a table (``_repr_html_``) and a script reads
numbers without parsing CSV. The tables are read from the same files the CLI writes, so the
API and the CLI cannot disagree.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .errors import InputError
from .runner import RunResult, trajectory_table, write_run

__all__ = [
    "Campaign",
    "Certificate",
    "Comparison",
    "Estimate",
    "Fuzz",
    "Gate",
    "Replay",
    "Run",
    "Study",
    "flatten",
    "summary_table",
    "temporary_output",
]


def temporary_output(owner: object, prefix: str) -> Path:
    """A new temporary folder removed when ``owner`` is garbage collected (the API's results
    without an ``out`` live there)."""
    path = Path(tempfile.mkdtemp(prefix=f"avo-verify-{prefix}-"))
    weakref.finalize(owner, shutil.rmtree, path, ignore_errors=True)
    return path


def flatten(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """One level of keys: ``{"a": {"b": 1}}`` becomes ``{"a_b": 1}``; lists stay values."""
    out: dict[str, Any] = {}
    for k, v in doc.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{key}_"))
        else:
            out[key] = v
    return out


def summary_table(summary: dict[str, Any], methods: list[str] | None = None) -> pd.DataFrame:
    """One row a method (in ``methods`` order, default the summary's): column ``method``, then
    the metric columns of ``study.csv`` (:func:`avo_verify.study.table.study_row`; no grid
    columns), as ``compare``'s table has them."""
    from .study.table import study_columns, study_row  # lazy: the study package is large

    order = list(methods or summary["methods"])
    rows = [study_row(m, {}, summary["methods"][m]) for m in order]
    columns = [c for c in study_columns([]) if c != "scenario"]
    return pd.DataFrame(rows, columns=columns)


def _read_json(path: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return doc


class _Tabular:
    """Shows :attr:`table` in a notebook."""

    table: pd.DataFrame

    def _repr_html_(self) -> str:
        html: str = self.table._repr_html_()
        return html


@dataclass(repr=False)
class Run(_Tabular):
    """One simulated episode (:func:`avo_verify.simulate`, :func:`avo_verify.run`).

    Attributes
    ----------
    metrics : dict
        The content of ``metrics.json``: the same keys and values.
    trajectory : pandas.DataFrame
        The columns of ``trajectory.csv`` (NaN where the CSV has an empty cell).
    out : Path or None
        Where the files were written, if they were.
    """

    raw: RunResult

    @property
    def metrics(self) -> dict[str, Any]:
        """The content of ``metrics.json``."""
        doc: dict[str, Any] = json.loads(json.dumps(self.raw.document()))
        return doc

    @property
    def trajectory(self) -> pd.DataFrame:
        """The samples of ``trajectory.csv`` as a table."""
        assert self.raw.result.trajectory is not None
        header, rows = trajectory_table(self.raw.result.trajectory)
        return pd.DataFrame(rows, columns=header)

    @property
    def holds(self) -> bool:
        """Every basic property (min_separation, no_collision, reach_goal) holds."""
        return self.raw.all_hold

    @property
    def out(self) -> Path | None:
        """Where the files were written (None for an in-memory run)."""
        return self.raw.out

    @property
    def table(self) -> pd.DataFrame:
        """The properties with their robustness (m), one row each."""
        props = self.raw.properties
        return pd.DataFrame(
            [
                {"property": k, "holds": v["holds"], "robustness": v["robustness"]}
                for k, v in props.items()
            ]
        )

    def write(self, out: str | Path, *, figures: bool = True) -> Path:
        """Write ``metrics.json``, ``trajectory.csv`` (and the figures) into ``out``; return it."""
        write_run(self.raw, Path(out))
        if figures:
            from reports.figures import write_run_figures  # lazy: matplotlib

            sc = self.raw.scenario
            write_run_figures(
                self.raw.result, sc, Path(out), title=f"{sc.name or sc.source} - {self.raw.method}"
            )
        return Path(out)

    def __repr__(self) -> str:
        m = self.raw.metrics
        return (
            f"Run({self.raw.method!r} on {self.raw.scenario.name or self.raw.scenario.source!r}: "
            f"min_separation={m['min_separation']}, reached_goal={m['reached_goal']})"
        )


@dataclass(repr=False)
class Campaign(_Tabular):
    """A finished campaign (:func:`avo_verify.run_campaign`): its folder and its tables.

    Attributes
    ----------
    out : Path
        The campaign folder (``campaign.sqlite``, ``episodes.csv``, ``summary.json``).
    summary : dict
        The content of ``summary.json``.
    """

    out: Path
    summary: dict[str, Any]
    methods: list[str]
    keep: Any = field(default=None, compare=False)

    @property
    def table(self) -> pd.DataFrame:
        """One row a method: ``method`` and the metric columns of ``study.csv``."""
        return summary_table(self.summary, self.methods)

    @property
    def paired(self) -> pd.DataFrame:
        """The paired tests of every method against the first, as the comparison report has
        them: one row a (method, test), with ``pvalue``, ``pvalue_holm`` and ``significant``
        (after Holm)."""
        from reports.compare import paired_rows  # lazy: the report's one flattening

        return pd.DataFrame(paired_rows(self.summary))

    @property
    def episodes(self) -> pd.DataFrame:
        """The rows of ``episodes.csv``."""
        return pd.read_csv(self.out / "episodes.csv")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self.methods)}; {self.out})"


@dataclass(repr=False)
class Comparison(Campaign):
    """A comparison of methods on the same episodes (:func:`avo_verify.compare`).

    Attributes
    ----------
    report : dict
        Paths of what was written (``html``, ``markdown``, ``summary``, ``spec``, ...).
    outcome : reports.compare.CompareOutcome
        Everything the report shows, in memory (the forms that ran and why, the verdict's
        rows, the paired tests, the highlighted episodes).
    """

    report: dict[str, Path] = field(default_factory=dict)
    outcome: Any = field(default=None, compare=False)

    @property
    def table(self) -> pd.DataFrame:
        """One row a method, in the given order: ``method`` and the metric columns of
        ``study.csv``."""
        return pd.DataFrame(self.outcome.table)

    def write_report(self, out: str | Path) -> Path:
        """Write ``report.html``, ``report.md`` and ``summary.json`` into ``out``; return the
        HTML path. ``out`` must be a new (or empty) folder, or the comparison's own."""
        out = Path(out)
        if out.resolve() == self.out.resolve():
            return Path(self.report.get("html", out / "report.html"))
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise InputError(str(out), "", "must be a new or empty folder")
        out.mkdir(parents=True, exist_ok=True)
        from reports.compare import render_compare  # lazy: matplotlib and jinja2

        return Path(render_compare(self.outcome, out)["html"])


@dataclass(repr=False)
class Study(_Tabular):
    """A finished study (:func:`avo_verify.run_study`).

    Attributes
    ----------
    out : Path
        The study folder (``study.csv``, ``episodes.csv``, the report).
    """

    out: Path
    report: dict[str, Path] = field(default_factory=dict)
    keep: Any = field(default=None, compare=False)

    @property
    def table(self) -> pd.DataFrame:
        """The rows of ``study.csv``: one per grid point and method."""
        return pd.read_csv(self.out / "study.csv")

    @property
    def episodes(self) -> pd.DataFrame:
        """The rows of the study's ``episodes.csv``."""
        return pd.read_csv(self.out / "episodes.csv")

    def __repr__(self) -> str:
        return f"Study({self.out})"


@dataclass(repr=False)
class Estimate(_Tabular):
    """A rare-event estimate (:func:`avo_verify.run_estimate`); an estimate, never a bound.

    Attributes
    ----------
    out : Path
    result : dict
        The content of ``estimate.json``.
    """

    out: Path
    result: dict[str, Any]
    keep: Any = field(default=None, compare=False)

    @property
    def probability(self) -> float:
        """The estimated failure probability."""
        return float(self.result["probability"])

    @property
    def interval(self) -> tuple[float, float]:
        """The confidence interval of the estimate."""
        return float(self.result["ci_low"]), float(self.result["ci_high"])

    @property
    def table(self) -> pd.DataFrame:
        """One row: the scalar fields of ``estimate.json``."""
        scalars = {k: v for k, v in flatten(self.result).items() if not isinstance(v, list)}
        return pd.DataFrame([scalars])

    def __repr__(self) -> str:
        lo, hi = self.interval
        return f"Estimate(p={self.probability:.3g}, interval=[{lo:.3g}, {hi:.3g}])"


@dataclass(repr=False)
class Gate(_Tabular):
    """A gate's verdict (:func:`avo_verify.gate`).

    Attributes
    ----------
    passed : bool
    exit_code : int
        What ``avo-verify gate`` exits with (0 pass, 1 fail).
    outcome : properties.gate.GateOutcome
        Everything the gate found.
    """

    outcome: Any

    @property
    def passed(self) -> bool:
        """Every check passed."""
        return bool(self.outcome.passed)

    @property
    def exit_code(self) -> int:
        """0 on PASS, 1 on FAIL."""
        return int(self.outcome.exit_code)

    @property
    def table(self) -> pd.DataFrame:
        """One row a check (requirement on a scenario, or the fuzz search)."""
        rows = []
        for c in self.outcome.checks:
            doc = c.to_dict() if hasattr(c, "to_dict") else dict(vars(c))
            rows.append({k: v for k, v in flatten(doc).items() if not isinstance(v, list)})
        return pd.DataFrame(rows)

    def __repr__(self) -> str:
        return f"Gate({'PASS' if self.passed else 'FAIL'}, {len(self.outcome.checks)} checks)"


@dataclass(repr=False)
class Fuzz(_Tabular):
    """A falsification search (:func:`avo_verify.fuzz`). Counterexamples found by an adaptive
    search are not a rate: nothing here estimates how often a failure happens."""

    out: Path
    report: Any
    keep: Any = field(default=None, compare=False)

    @property
    def found(self) -> bool:
        """A counterexample (new or from the corpus) was found."""
        return bool(self.report.found)

    @property
    def simulations(self) -> int:
        """Simulations the search spent."""
        return int(self.report.simulations)

    @property
    def table(self) -> pd.DataFrame:
        """One row a counterexample (its file relative to :attr:`out`, robustness, ...)."""
        rows = [
            {k: v for k, v in flatten(c).items() if not isinstance(v, list)}
            for c in self.report.counterexamples
        ]
        return pd.DataFrame(rows)

    @property
    def counterexamples(self) -> list[Path]:
        """The counterexample files (each replays with :func:`avo_verify.replay`)."""
        return [self.out / c["file"] for c in self.report.counterexamples]

    def __repr__(self) -> str:
        n = len(self.report.counterexamples)
        return f"Fuzz({n} counterexample{'s' * (n != 1)} in {self.simulations} simulations)"


@dataclass(repr=False)
class Replay(_Tabular):
    """A counterexample run again (:func:`avo_verify.replay`)."""

    raw: Any

    @property
    def robustness(self) -> float:
        """The property's robustness on the replay (m; negative: still fails)."""
        return float(self.raw.robustness)

    @property
    def reproduced(self) -> bool:
        """The robustness equals the recorded one exactly."""
        return bool(self.raw.reproduced)

    @property
    def holds(self) -> bool:
        """The property holds on the replay."""
        return bool(self.raw.holds)

    @property
    def out(self) -> Path:
        """The folder with ``metrics.json`` and ``trajectory.csv``."""
        return Path(self.raw.out)

    @property
    def table(self) -> pd.DataFrame:
        """One row: method, robustness, recorded robustness, reproduced."""
        rec = self.raw.counterexample.robustness
        return pd.DataFrame(
            [
                {
                    "method": self.raw.method,
                    "robustness": self.robustness,
                    "recorded_robustness": rec,
                    "reproduced": self.reproduced,
                    "holds": self.holds,
                }
            ]
        )

    def __repr__(self) -> str:
        state = "holds" if self.holds else "still fails"
        return f"Replay({self.raw.method}: robustness {self.robustness:+.6g}, {state})"


@dataclass(repr=False)
class Certificate(_Tabular):
    """A certificate over a parameter box (:func:`avo_verify.certify`): a proof where a cell
    is ``certified`` (its bound holds for every point of the cell), a replayable point where
    it is ``counterexample``, and nothing at all where it is ``undecided``."""

    out: Path
    raw: Any
    figure: Path | None = None

    @property
    def verdict(self) -> str:
        """``certified`` (the whole box), ``counterexample`` or ``undecided``."""
        return str(self.raw.verdict)

    @property
    def exit_code(self) -> int:
        """What ``avo-verify certify`` exits with: 0, 1 or 3."""
        return int(self.raw.exit_code)

    @property
    def document(self) -> dict[str, Any]:
        """The content of ``certificate.json``."""
        return dict(self.raw.document)

    @property
    def cells(self) -> pd.DataFrame:
        """The rows of ``cells.csv``: each cell's range per key, status and bound (m)."""
        return pd.read_csv(self.out / "cells.csv")

    @property
    def table(self) -> pd.DataFrame:
        """One row: the verdict and the fractions of the box's volume."""
        d = self.raw.document
        keys = ("verdict", "method", "scenario", "threshold", "certified_fraction")
        more = ("counterexample_fraction", "undecided_fraction", "bound_min", "cells")
        return pd.DataFrame([{k: d.get(k) for k in (*keys, *more)}])

    def __repr__(self) -> str:
        d = self.raw.document
        return (
            f"Certificate({self.verdict}: certified {d['certified_fraction']:.1%}, "
            f"undecided {d['undecided_fraction']:.1%})"
        )
