"""The public Python API: one function per verb of the ``avo-verify`` command line.

Every CLI verb parses its arguments and calls one function here, so a script, a notebook and
the command line run the same code and write the same files. Options are keyword-only;
results are objects with pandas tables (:mod:`avo_verify.results`). A function that takes
``out=None`` writes into a temporary folder that lives as long as its result.

This module sits at the top of the layers, beside the CLI: it may import ``comparators``,
``properties`` and ``reports``, and does so inside the functions that need them, so
``import avo_verify`` stays cheap.

Examples
--------
>>> import avo_verify as av
>>> run = av.simulate("head-on", "avo")
>>> run.metrics["violated"]
False
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from .results import (
    Campaign,
    Certificate,
    Comparison,
    Estimate,
    Fuzz,
    Gate,
    Replay,
    Run,
    Study,
    temporary_output,
)
from .scenario import Scenario
from .sensing import NoiseConfig

__all__ = [
    "certify",
    "compare",
    "families",
    "fuzz",
    "gate",
    "gate_characteristic",
    "import_tracks",
    "load_scenario",
    "methods",
    "replay",
    "report",
    "run",
    "run_campaign",
    "run_estimate",
    "run_study",
    "scenarios",
    "simulate",
]


def _output(
    holder: object,
    out: str | Path | None,
    kind: str,
    marker: str = "",
    inputs: Sequence[Any] = (),
    *,
    force: bool = False,
) -> Path:
    """Where a verb writes: ``out`` under the output rule of every writing verb
    (:mod:`avo_verify.outpaths`: a new or empty folder, or one that holds a ``kind`` result,
    ``marker``, that ``force`` replaces; never one of the inputs), or, without ``out``, a
    temporary folder that lives as long as ``holder``. Without ``marker`` the verb applies the
    rule itself (campaigns and studies, which may resume)."""
    if out is None:
        return temporary_output(holder, kind) / kind
    if marker:
        from .outpaths import check_out_dir  # lazy: keeps import avo_verify cheap

        named = [str(i) for i in inputs if isinstance(i, str | Path)]
        check_out_dir(out, "out", marker=marker, kind=kind, inputs=named, force=force)
    return Path(out)


def scenarios() -> list[str]:
    """The names of the built-in scenarios (``avo-verify scenarios``)."""
    from .scenario import BUILTIN_SCENARIOS  # lazy: keeps import avo_verify cheap

    return list(BUILTIN_SCENARIOS)


def methods() -> list[str]:
    """The registered controller names (``avo-verify methods``), sorted."""
    from .registry import available  # lazy: reads the entry points

    return available()


def families() -> list[dict[str, Any]]:
    """The scenario families of ``fuzz`` and studies, each with its parameters and ranges
    (``avo-verify families --json``)."""
    from properties.families import FAMILIES  # lazy: Hypothesis

    return [f.describe() for f in FAMILIES.values()]


def load_scenario(source: str | Path) -> Scenario:
    """A built-in scenario by name, or a scenario TOML file.

    Raises
    ------
    avo_verify.errors.InputError
        An unknown name or a malformed file (``FILE: KEY: REASON``).
    """
    from .scenario import resolve_scenario  # lazy: keeps import avo_verify cheap

    return resolve_scenario(source)


def _noise(noise_sigma: float, noise: NoiseConfig | None) -> NoiseConfig | None:
    if noise is not None:
        return noise
    return NoiseConfig(position_sigma=float(noise_sigma)) if noise_sigma else None


def simulate(
    scenario: str | Path | Scenario,
    method: Any = "avo",
    *,
    noise_sigma: float = 0.0,
    noise: NoiseConfig | None = None,
    seed: int = 0,
    episode: int = 0,
) -> Run:
    """Simulate one episode in memory.

    Parameters
    ----------
    scenario : str, path or Scenario
        A built-in name, a scenario TOML or a loaded scenario.
    method : str or Controller
        A registered name (:func:`methods`), ``package.module:attribute``, or a controller
        object.
    noise_sigma : float
        Cartesian position noise per axis (m), seen through the Kalman tracker; 0 senses
        perfectly.
    noise : NoiseConfig, optional
        The whole sensor model instead of ``noise_sigma``.
    seed, episode : int
        The noise is that of episode ``episode`` of a campaign seeded ``seed``.

    Returns
    -------
    Run
        ``.metrics`` (the keys and values of ``metrics.json``), ``.trajectory`` (the columns
        of ``trajectory.csv``); ``.write(out)`` writes both.
    """
    from .runner import execute  # lazy: the simulator compiles on first use

    return Run(
        execute(scenario, method, noise=_noise(noise_sigma, noise), seed=seed, episode=episode)
    )


def run(
    scenario: str | Path | Scenario,
    method: Any = "avo",
    *,
    out: str | Path,
    noise_sigma: float = 0.0,
    noise: NoiseConfig | None = None,
    seed: int = 0,
    figures: bool = True,
    force: bool = False,
) -> Run:
    """:func:`simulate`, then write ``metrics.json``, ``trajectory.csv`` and the paper's
    Figs. 4-6 into ``out`` (``avo-verify run``): a new folder, or an earlier run's with
    ``force`` (cleared first)."""
    _output(None, out, "run", "metrics.json", [scenario], force=force)
    result = simulate(scenario, method, noise_sigma=noise_sigma, noise=noise, seed=seed)
    result.write(out, figures=figures)
    return result


def compare(
    target: str | Path = "paper",
    *,
    methods: Sequence[str] | None = None,
    episodes: int | None = None,
    noise_sigma: float | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    executor: str = "local",
    workers: int | None = None,
    counterexamples: str | Path | None = None,
    estimate: int | None = None,
    budget: float | None = None,
    progress: bool | None = False,
    force: bool = False,
) -> Comparison:
    """Run methods on the same seeded episodes and write the comparative report
    (``avo-verify compare``).

    Parameters
    ----------
    target : str or path
        A built-in scenario name, a scenario TOML, or a campaign spec TOML.
    methods : sequence of str, optional
        In report order; the first is the reference of the paired tests. Default: the
        default set of ``compare`` for the sensing in use.
    episodes, noise_sigma, seed : optional
        Override the spec's (or the scenario defaults).
    out : path, optional
        A new folder; default a temporary one (use :meth:`Comparison.write_report`).
    executor, workers
        Where the episodes run; the numbers are the same on every executor.
    counterexamples : path, optional
        An ``avo-verify fuzz --out`` folder whose counterexamples the report lists.
    estimate : int, optional
        A rare-event estimate of at most this many simulations for each method with few
        violations.
    budget : float, optional
        Fit the episode count to about this wall time (s): a pilot measures the cost per
        episode; the count is recorded. An explicit ``episodes`` wins.
    progress : bool, optional
        Show a progress bar (default off in the API; the CLI shows one on a terminal).
    force : bool
        Replace an earlier comparison in ``out`` (the folder is cleared first).

    Returns
    -------
    Comparison
        ``.table`` (one row a method, in the given order), ``.paired``, ``.episodes``,
        ``.write_report(dir)``.
    """
    from reports.compare import compute_compare, render_compare  # lazy: matplotlib, jinja2

    holder = Comparison(Path("."), {}, [])
    dest = _output(holder, out, "compare", "summary.json", [target, counterexamples], force=force)
    outcome = compute_compare(
        str(target),
        dest,
        methods=list(methods) if methods is not None else None,
        episodes=episodes,
        noise_sigma=noise_sigma,
        seed=seed,
        executor=executor,
        workers=workers,
        estimate_budget=estimate,
        progress=progress,
        budget=budget,
    )
    paths: dict[str, Path] = dict(render_compare(outcome, counterexamples=counterexamples))
    if "estimates" in outcome.extra:
        paths["estimates"] = outcome.extra["estimates"]
    paths["spec"] = outcome.directory / "compare-spec.toml"
    holder.out, holder.summary, holder.methods = outcome.directory, outcome.summary, outcome.methods
    holder.report, holder.keep, holder.outcome = paths, outcome.campaign, outcome
    return holder


def run_campaign(
    spec: str | Path,
    *,
    out: str | Path | None = None,
    executor: str = "auto",
    workers: int | None = None,
    chunk_size: int | None = None,
    resume: bool = False,
    progress: bool | None = False,
    stream: TextIO | None = None,
) -> Campaign:
    """Run (or resume) a Monte Carlo campaign from a spec file (``avo-verify campaign``):
    ``campaign.sqlite``, ``episodes.csv`` and ``summary.json`` in ``out``."""
    from .campaign import run_campaign as _run_campaign  # lazy: the executors

    holder = Campaign(Path("."), {}, [])
    dest = _output(holder, out, "campaign")
    outcome = _run_campaign(
        spec,
        dest,
        executor=executor,
        workers=workers,
        chunk_size=chunk_size,
        resume=resume,
        progress=progress,
        stream=stream,
    )
    holder.out, holder.summary, holder.methods = (
        outcome.out,
        outcome.summary,
        list(outcome.spec.methods),
    )
    holder.keep = outcome
    return holder


def run_study(
    spec: str | Path,
    *,
    out: str | Path | None = None,
    executor: str = "local",
    workers: int | None = None,
    chunk_size: int | None = None,
    resume: bool = False,
    estimate: int | None = None,
    progress: bool | None = False,
    stream: TextIO | None = None,
) -> Study:
    """Run (or resume) a study: a grid of conditions x scenarios x methods on common random
    numbers, with ``study.csv`` and its report (``avo-verify study``)."""
    from properties.study_families import study_families  # lazy: families live in properties
    from reports.study import render_study_report  # lazy: matplotlib

    from .study import run_study as _run_study  # lazy: the executors

    holder = Study(Path("."))
    dest = _output(holder, out, "study")
    outcome = _run_study(
        spec,
        dest,
        executor=executor,
        workers=workers,
        chunk_size=chunk_size,
        resume=resume,
        progress=progress,
        stream=stream,
        families=study_families(),
    )
    report: dict[str, Path] = {}
    if estimate is not None:
        from .campaign import Executor  # lazy: the executors
        from .study.estimates import estimate_study_points

        with Executor(executor, workers) as ex:
            report["estimates"] = estimate_study_points(
                outcome.spec, outcome.summary, estimate, outcome.out, executor=ex
            )
    report.update(render_study_report(outcome.out))
    holder.out, holder.report, holder.keep = outcome.out, report, outcome
    return holder


def property_resolver(name: str) -> tuple[Callable[..., Any], bool]:
    """``(robustness, needs_trajectory)`` of any registered property (module level: the
    estimate's executor workers unpickle it)."""
    from properties.properties import get_property  # lazy: Hypothesis

    p = get_property(name)
    return p.robustness, p.needs_trajectory


def family_centre(name: str) -> Scenario:
    """The scenario at the centre of the family ``name`` (an estimate spec's ``family =``)."""
    from properties.families import get_family  # lazy: Hypothesis

    fam = get_family(name)
    return fam.scenario(fam.center())


def run_estimate(
    spec: str | Path,
    *,
    out: str | Path | None = None,
    executor: str = "serial",
    workers: int | None = None,
    force: bool = False,
) -> Estimate:
    """A rare-event estimate of a failure probability from a spec file
    (``avo-verify estimate``): ``estimate.json``, the report and replayable
    counterexamples in ``out``. An estimate with an interval, never a bound."""
    import json  # lazy: only here

    from reports.estimate import write_estimate_report  # lazy: matplotlib

    from .campaign import Executor  # lazy: the executors
    from .estimate import run_estimate as _run_estimate

    holder = Estimate(Path("."), {})
    dest = _output(holder, out, "estimate", "estimate.json", [spec], force=force)
    with Executor(executor, workers) as ex:
        outcome = _run_estimate(spec, dest, property_resolver, family_centre, ex)
    write_estimate_report(dest)
    holder.out, holder.keep = dest, outcome
    holder.result = json.loads((dest / "estimate.json").read_text(encoding="utf-8"))
    return holder


def gate(
    spec: str | Path,
    *,
    controller: str | None = None,
    junit: str | Path | None = None,
    json: str | Path | None = None,
    counterexamples: str | Path | None = None,
    work: str | Path | None = None,
    stream: TextIO | None = None,
    baseline: str | None = None,
) -> Gate:
    """Run the CI gate of a spec file (``avo-verify gate``): the verdict, and on request
    JUnit XML, JSON and replayable counterexamples. ``baseline`` (a registered name or
    ``module:attr``) overrides ``[gate].baseline``, the controller the comparison
    requirements hold ``controller`` against on the same episodes."""
    from properties.gate import run_gate  # lazy: Hypothesis

    outcome = run_gate(
        spec,
        controller=controller,
        baseline=baseline,
        junit=junit,
        json_path=json,
        counterexamples=counterexamples,
        work=work,
        stream=stream,
    )
    return Gate(outcome)


def gate_characteristic(
    spec: str | Path,
    *,
    controller: str | None = None,
    json: str | Path | None = None,
    baseline: str | None = None,
) -> Any:
    """The exact P(PASS) of every rate, comparison and quantile requirement of a gate spec,
    without running an episode (``avo-verify gate --characteristic``)."""
    from properties.gate import run_characteristic  # lazy: Hypothesis

    return run_characteristic(spec, controller=controller, json_path=json, baseline=baseline)


def fuzz(
    method: str,
    family: str,
    *,
    property: str = "min_separation",
    budget: int = 200,
    seed: int = 0,
    out: str | Path | None = None,
    strategy: str | None = None,
    corpus: str | Path | None = None,
    batch: int = 32,
    noise: NoiseConfig | str | None = None,
    stop_on_first: bool = False,
    shrink_budget: int = 300,
    group_radius: float = 0.1,
    envelope_budget: int = 300,
    force: bool = False,
) -> Fuzz:
    """Search a scenario family for counterexamples to a property, shrink and write them
    (``avo-verify fuzz``; ``strategy`` None: ``properties.search.DEFAULT_STRATEGY``). Each
    counterexample file replays with :func:`replay`."""
    from properties import fuzz as fz  # lazy: Hypothesis

    holder = Fuzz(Path("."), None)
    dest = _output(holder, out, "fuzz", "fuzz.json", [corpus], force=force)
    holder.report = fz.fuzz(
        method=method,
        family=family,
        prop=property,
        budget=budget,
        seed=seed,
        out=dest,
        strategy=strategy or fz.DEFAULT_STRATEGY,
        corpus=corpus,
        batch_size=batch,
        noise=noise,
        stop_on_first=stop_on_first,
        shrink_budget=shrink_budget,
        group_radius=group_radius,
        envelope_budget=envelope_budget,
    )
    holder.out = dest
    return holder


def replay(
    path: str | Path,
    *,
    out: str | Path | None = None,
    method: str | None = None,
    allow_plugins: bool = False,
    force: bool = False,
) -> Replay:
    """Run a counterexample file again to the same numbers (``avo-verify replay``).

    A ``module:attr`` method or property named inside the file is imported only with
    ``allow_plugins`` (``--allow-plugins``): the file is data, importing runs code."""
    from properties.fuzz import replay as _replay  # lazy: Hypothesis

    holder = Replay(None)
    dest = _output(holder, out, "replay", "metrics.json", [path], force=force)
    holder.raw = _replay(path, dest, method=method, allow_plugins=allow_plugins)
    return holder


def certify(
    spec: str | Path,
    *,
    out: str | Path | None = None,
    max_cells: int | None = None,
    time_limit_s: float | None = None,
    force: bool = False,
) -> Certificate:
    """Prove a minimum separation for every point of a parameter box, or find a
    counterexample (``avo-verify certify``): ``certificate.json``, ``cells.csv``, the
    partition figure and replayable counterexamples in ``out``.

    Parameters
    ----------
    spec : path
        A certify spec (``[certify]`` and ``[[box]]`` tables, ``docs/certify.md``).
    out : path, optional
        A new folder; default a temporary one.
    max_cells, time_limit_s : optional
        Override the spec's budget (cells; s).
    force : bool
        Replace an earlier certificate in ``out``.

    Returns
    -------
    Certificate
        ``.verdict`` (``certified``, ``counterexample`` or ``undecided``), ``.exit_code``
        (0, 1, 3), ``.document`` (``certificate.json``), ``.cells`` (``cells.csv``).
    """
    from properties.certify import certify as _certify  # lazy: the interval kernels
    from reports.certify_figure import write_partition_figure  # lazy: matplotlib

    holder = Certificate(Path("."), None)
    dest = _output(holder, out, "certify", "certificate.json", [spec], force=force)
    holder.raw = _certify(spec, dest, max_cells=max_cells, time_limit_s=time_limit_s)
    holder.out, holder.figure = dest, write_partition_figure(dest)
    return holder


def report(
    campaign_dir: str | Path,
    *,
    out: str | Path | None = None,
    counterexamples: str | Path | None = None,
) -> dict[str, Path]:
    """Render the report of a stored campaign without running anything (``avo-verify
    report``); returns the ``html`` and ``markdown`` paths."""
    from reports.report import render_report  # lazy: matplotlib and jinja2

    paths: dict[str, Path] = render_report(campaign_dir, out, counterexamples)
    return paths


def import_tracks(file: str | Path, *, format: str, out: str | Path, **options: Any) -> Scenario:
    """Write a scenario around a recorded track file (``avo-verify import``); ``options`` are
    the CLI's (``rover_from``, ``start``, ``goal``, ``speed``, ``frame_dt``, ...)."""
    from .track_import import import_tracks as _import  # lazy: only here

    return _import(file, format, out, **options)
