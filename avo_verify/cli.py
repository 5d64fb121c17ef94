"""The ``avo-verify`` command line.

This module is the top of the dependency graph: it imports ``comparators`` and ``reports``
(and through them the solvers) lazily, inside the subcommand that needs them, so
``avo-verify --help`` stays fast.

Exit codes (a contract): 0 ok, 1 a property or gate failed, 2 bad input or usage;
``certify`` also 3, cells left undecided and none failed.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ._version import __version__
from .errors import InputError

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenario import BUILTIN_SCENARIOS, resolve_scenario  # lazy: keeps --help fast

    for name in BUILTIN_SCENARIOS:
        s = resolve_scenario(name)
        print(f"{name:12s} {s.n_obstacles:2d} obstacles  {s.description}")
    return EXIT_OK


def _cmd_methods(args: argparse.Namespace) -> int:
    from .registry import available  # lazy: keeps --help fast

    for name in available():
        print(name)
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from .api import run  # lazy: keeps --help fast

    result = run(
        args.scenario,
        args.method,
        out=Path(args.out),
        noise_sigma=args.noise_sigma,
        seed=args.seed,
        figures=not args.no_figures,
    )
    for line in result.raw.summary_lines():
        _say(line)
    return EXIT_OK if result.holds else EXIT_FAILED


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import print_figures, run_bench, write_json  # lazy: keeps --help fast

    if args.target == "rare":
        from .bench.rare import run_rare_bench  # lazy: keeps --help fast

        out = run_rare_bench(quick=args.quick)
        print_figures("Rare-event estimation (analytic cases, paper scenario with noise)", out)
    elif args.target == "mpc":
        from .bench.comparators import run_mpc_bench  # lazy: keeps --help fast

        out = run_mpc_bench(quick=args.quick)
        print_figures(
            "MPC: the SQP (mpc, default) beside IPOPT (mpc-ipopt), per step, same run", out
        )
    elif args.target == "falsification":
        from .bench.falsification import (  # lazy: keeps --help fast
            print_mutant_table,
            run_falsification_bench,
        )

        for flag, v in (("--runs", args.runs), ("--budget", args.budget)):
            if v is not None and v < 1:
                raise InputError(flag, "", f"must be an integer >= 1, got {v}")
        out = run_falsification_bench(
            quick=args.quick, runs=args.runs, budget=args.budget, peers=args.peers
        )
        print_figures("Falsification: simulations to the first counterexample", out)
        print_mutant_table(out)
    else:
        # one JSON for the core, the campaign path and the comparators (the CLI is the only
        # module that may import both avo_verify and comparators)
        from .bench.comparators import run_comparator_bench  # lazy: keeps --help fast

        out = run_bench(quick=args.quick)
        comp = run_comparator_bench(args.quick)
        print_figures("Comparators: per-step cost, measured in closed loop", comp)
        out.update(comp)
    if args.json:
        write_json(out, args.json)
    return EXIT_OK


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .api import run_campaign  # lazy: keeps --help fast

    result = run_campaign(args.spec, out=Path(args.out), progress=None, **_store_options(args))
    for line in result.keep.summary_lines():
        _say(line)
    return EXIT_OK  # a completed campaign succeeds whatever its results


def _cmd_study(args: argparse.Namespace) -> int:
    from .api import run_study  # lazy: keeps --help fast

    result = run_study(
        args.spec, out=Path(args.out), estimate=args.estimate, progress=None, **_store_options(args)
    )
    if "estimates" in result.report:
        _say(f"wrote {result.report['estimates']}")
    for line in result.keep.summary_lines():
        _say(line)
    _say(f"wrote {result.report['html']} and {result.report['markdown']}")
    return EXIT_OK  # a completed study succeeds whatever its results


def _cmd_compare(args: argparse.Namespace) -> int:
    from .api import compare  # lazy: keeps --help fast

    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
    result = compare(
        args.target,
        out=Path(args.out),
        methods=methods,
        episodes=args.episodes,
        noise_sigma=args.noise_sigma,
        seed=args.seed,
        executor=args.executor,
        workers=args.workers,
        counterexamples=args.counterexamples,
        estimate=args.estimate,
        budget=args.budget,
        progress=None,
    )
    for line in result.keep.summary_lines()[:-1]:  # one line per method
        _say(line)
    # the report last: the one path a first-time user needs
    for kind in ("summary", "markdown", "html"):
        _say(f"wrote {result.report[kind]}")
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from .api import report  # lazy: keeps --help fast

    paths = report(args.campaign_dir, out=args.out, counterexamples=args.counterexamples)
    for kind in ("html", "markdown"):
        _say(f"wrote {paths[kind]}")
    return EXIT_OK


def _cmd_import(args: argparse.Namespace) -> int:
    from .api import import_tracks  # lazy: keeps --help fast

    opts = ("frame_dt", "rover_from", "start", "goal", "speed", "heading_deg", "radius")
    more = ("rover_radius", "c", "safety", "goal_radius", "dt", "t_max")
    sc = import_tracks(
        args.file, format=args.format, out=args.out, **{k: getattr(args, k) for k in opts + more}
    )
    _say(f"wrote {args.out}: {len(sc.tracks)} recorded obstacles, t_max {sc.sim.t_max:g} s")
    return EXIT_OK


def _cmd_gate(args: argparse.Namespace) -> int:
    from .api import gate, gate_characteristic  # lazy: keeps --help fast

    if args.characteristic:
        for opt in ("junit", "counterexamples", "work"):
            if getattr(args, opt) is not None:
                reason = "is not used with --characteristic (no episode runs)"
                raise InputError(f"--{opt}", "", reason)
        gate_characteristic(
            args.spec, controller=args.controller, json=args.json, baseline=args.baseline
        )
        return EXIT_OK
    result = gate(
        args.spec,
        controller=args.controller,
        baseline=args.baseline,
        junit=args.junit,
        json=args.json,
        counterexamples=args.counterexamples,
        work=args.work,
    )
    return result.exit_code


def _cmd_certify(args: argparse.Namespace) -> int:
    from .api import certify  # lazy: keeps --help fast

    result = certify(
        args.spec, out=Path(args.out), max_cells=args.max_cells, time_limit_s=args.time_limit
    )
    for line in result.raw.summary_lines():
        print(line)
    print(f"wrote {result.figure}")
    return result.exit_code  # 0 certified, 1 counterexample, 3 undecided


def _cmd_estimate(args: argparse.Namespace) -> int:
    from .api import run_estimate  # lazy: keeps --help fast

    result = run_estimate(
        args.spec, out=Path(args.out), executor=args.executor, workers=args.workers
    )
    for line in result.keep.summary_lines():
        _say(line)
    return EXIT_OK


def _command(
    sub: argparse._SubParsersAction, name: str, func: Callable[[argparse.Namespace], int], help: str
) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` (one line of ``help``) that runs ``func``."""
    p = sub.add_parser(name, help=help)
    p.set_defaults(func=func)
    return p


def _add_executor_arguments(
    p: argparse.ArgumentParser,
    executor_help: str,
    default: str,
    metavar: str | None = None,
    workers_help: str = "worker processes",
    workers_metavar: str | None = "N",
) -> None:
    """``--executor`` (``default``, shown as ``metavar``) and ``--workers``, the options of
    every subcommand that runs episodes on :class:`~avo_verify.campaign.Executor`."""
    p.add_argument("--executor", default=default, metavar=metavar, help=executor_help)
    p.add_argument("--workers", type=int, metavar=workers_metavar, help=workers_help)


def _add_estimate_argument(p: argparse.ArgumentParser, help: str) -> None:
    """``--estimate N``: rare-event estimates of at most N simulations (compare, study)."""
    p.add_argument("--estimate", type=_positive_int, metavar="N", help=help)


def _positive_int(text: str) -> int:
    """An integer >= 1 (argparse exits 2 with the message otherwise)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text[:40]!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _add_store_arguments(
    p: argparse.ArgumentParser,
    kind: str,
    executor_help: str,
    default: str = "local",
    metavar: str = "local|dask|dask://HOST:PORT",
) -> None:
    """The arguments ``campaign`` and ``study`` share: the spec, ``--out``, ``--executor``
    (``default``, shown as ``metavar``), ``--workers``, ``--chunk-size`` and ``--resume``."""
    p.add_argument("spec", help=f"{kind} spec TOML (see examples/{kind}.toml)")
    p.add_argument("--out", required=True, help="output directory (must not exist unless --resume)")
    _add_executor_arguments(p, executor_help, default, metavar, "worker processes (default: CPUs)")
    p.add_argument(
        "--chunk-size", type=int, metavar="K", help="episodes per chunk (default: automatic)"
    )
    p.add_argument("--resume", action="store_true", help=f"continue the {kind} stored in --out")


def _store_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``run_campaign`` and ``run_study`` from their shared options."""
    return {
        "executor": args.executor,
        "workers": args.workers,
        "chunk_size": args.chunk_size,
        "resume": args.resume,
    }


def build_parser() -> argparse.ArgumentParser:
    """The ``avo-verify`` argument parser (every verb; the docs generate the CLI reference
    from it)."""
    p = argparse.ArgumentParser(
        prog="avo-verify",
        description="Put reactive collision-avoidance controllers under test and compare them.",
    )
    p.add_argument("--version", action="version", version=f"avo-verify {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = _command(
        sub,
        "run",
        _cmd_run,
        "simulate one scenario with one method; write metrics, trajectory, figures",
    )
    r.add_argument(
        "scenario", help="scenario TOML file or built-in name (see `avo-verify scenarios`)"
    )
    r.add_argument(
        "--method",
        default="avo",
        help="registered name (see `avo-verify methods`) or package.module:attribute",
    )
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument(
        "--noise-sigma",
        type=float,
        default=0.0,
        metavar="M",
        help="position noise sigma (m), seen through the Kalman tracker (default 0: perfect)",
    )
    r.add_argument(
        "--seed", type=int, default=0, help="noise seed: episode 0 of a campaign of this seed"
    )
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")

    _command(sub, "scenarios", _cmd_scenarios, "list the built-in scenarios")
    _command(sub, "methods", _cmd_methods, "list the registered controllers")

    b = _command(sub, "bench", _cmd_bench, "measure per-step costs (prints figures and ratios)")
    b.add_argument(
        "target",
        nargs="?",
        default="all",
        choices=("all", "falsification", "rare", "mpc"),
        help="all (default): core, campaign and comparators; falsification: search vs random; "
        "rare: rare-event estimation against closed forms and crude Monte Carlo; mpc: the "
        "SQP MPC beside IPOPT",
    )
    b.add_argument("--quick", action="store_true", help="fewer repetitions and sizes")
    b.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    b.add_argument(
        "--peers",
        action="store_true",
        help="falsification: also run the peer tools (PSY-TaLiRo) on the same rows, each in its "
        "own virtual environment (sh benchmarks/peers/make_venvs.sh creates them)",
    )
    b.add_argument(
        "--runs", type=int, default=None, help="falsification: seeded runs per row (10; quick 3)"
    )
    b.add_argument(
        "--budget", type=int, default=1500, help="falsification: simulations per run (1500)"
    )

    c = _command(
        sub,
        "campaign",
        _cmd_campaign,
        "Monte Carlo campaign from a TOML spec: noisy episodes per method, stored in "
        "SQLite, episodes.csv and summary.json",
    )
    _add_store_arguments(
        c,
        "campaign",
        "auto (default): in this process for a small campaign of compiled methods "
        "(<= 1000 method-episode pairs of avo, avo-paper, vo, vo-single, straight), else the "
        "local pool; an explicit choice is always honoured: local (process pool), dask (a "
        "LocalCluster), dask://HOST:PORT (a running scheduler) or serial (this process)",
        default="auto",
        metavar="auto|local|dask|dask://HOST:PORT|serial",
    )

    st = _command(
        sub,
        "study",
        _cmd_study,
        "sweep conditions x scenarios x methods on common random numbers: one store, "
        "study.csv, episodes.csv, summary.json, report.html/.md",
    )
    _add_store_arguments(st, "study", "as for campaign (default local; serial for debugging)")
    _add_estimate_argument(
        st,
        "per grid point, for methods with < 10 violations, a rare-event estimate of the "
        "violation probability from at most N simulations (estimates.json, in the report)",
    )

    cmp_ = _command(
        sub,
        "compare",
        _cmd_compare,
        "run every method on the same seeded episodes and write report.html/.md and summary.json",
    )
    cmp_.add_argument("target", help="campaign spec TOML, scenario TOML or built-in name")
    cmp_.add_argument(
        "--methods",
        help="comma-separated methods (default: each family's form for the sensing, see "
        "the report)",
    )
    cmp_.add_argument(
        "--episodes",
        type=int,
        help="episodes per method (default: the spec's, or 30 for a scenario)",
    )
    cmp_.add_argument(
        "--noise-sigma",
        type=float,
        help="position noise sigma (m; default: the spec's, or 0.5 for a scenario)",
    )
    cmp_.add_argument("--seed", type=int, help="campaign seed (default 0)")
    cmp_.add_argument(
        "--budget",
        type=float,
        metavar="SECONDS",
        help="fit the episode count to about this wall time (a pilot measures the cost per "
        "episode; the count is recorded in compare.json and the report)",
    )
    _add_executor_arguments(cmp_, "local, dask or dask://HOST:PORT", "local", workers_metavar=None)
    cmp_.add_argument("--counterexamples", help="an `avo-verify fuzz --out` directory to list")
    _add_estimate_argument(
        cmp_,
        "for methods with < 10 violations, a rare-event estimate of the violation "
        "probability (at most N simulations each), shown beside the Clopper-Pearson bound",
    )
    cmp_.add_argument("--out", required=True, help="output directory (must not exist)")

    rep = _command(sub, "report", _cmd_report, "render the report of a stored campaign (no re-run)")
    rep.add_argument("campaign_dir", help="a finished campaign directory")
    rep.add_argument("--out", help="where to write (default: the campaign directory)")
    rep.add_argument("--counterexamples", help="an `avo-verify fuzz --out` directory to list")

    gt = _command(
        sub,
        "gate",
        _cmd_gate,
        "CI gate: pass (exit 0) or fail (exit 1) a controller on the requirements of a "
        "TOML spec; JUnit, JSON, step summary, replayable counterexamples",
    )
    gt.add_argument("spec", help="gate spec TOML (see examples/gate/avo.toml)")
    gt.add_argument("--controller", help="override [gate].controller (name or module:attr)")
    gt.add_argument(
        "--baseline",
        help="override [gate].baseline (name or module:attr), compared on the same episodes",
    )
    gt.add_argument("--junit", metavar="FILE", help="write JUnit XML (one testcase per check)")
    gt.add_argument(
        "--json", metavar="FILE", help="write the verdict (or the characteristics) as JSON"
    )
    gt.add_argument(
        "--characteristic",
        action="store_true",
        help="run no episode: print the exact P(PASS | true rate) of every rate requirement",
    )
    gt.add_argument(
        "--counterexamples", metavar="DIR", help="write replayable counterexample files here"
    )
    gt.add_argument(
        "--work", metavar="DIR", help="keep the campaign stores and fuzz output here (new dir)"
    )

    im = _command(
        sub, "import", _cmd_import, "write a scenario around a recorded track file (CSV or ETH/UCY)"
    )
    im.add_argument("file", help="track file")
    im.add_argument("--format", required=True, choices=("csv", "eth-ucy"))
    im.add_argument("--frame-dt", type=float, metavar="S", help="seconds per frame (eth-ucy)")
    im.add_argument("--rover-from", type=int, metavar="ID", help="the rover replaces this id")
    im.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"), help="rover start (m)")
    im.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), help="goal (m)")
    im.add_argument("--speed", type=float, help="rover speed (m/s)")
    im.add_argument("--heading-deg", type=float, help="initial heading (deg)")
    for opt, default, unit in (
        ("--radius", 0.3, "obstacle radius (m)"),
        ("--rover-radius", 0.3, "rover radius (m)"),
        ("--c", 1.0, "heading rate constant (1/s)"),
        ("--safety", 1.0, "safety distance C_s (m)"),
        ("--goal-radius", 0.5, "goal radius (m)"),
    ):
        im.add_argument(opt, type=float, default=default, help=f"{unit}, default {default}")
    im.add_argument("--dt", type=float, help="step (s; default: the median sample interval)")
    im.add_argument("--t-max", type=float, help="horizon (s; default: 2x straight-line time)")
    im.add_argument("--out", required=True, metavar="SCENARIO.toml", help="scenario to write")

    est = _command(
        sub,
        "estimate",
        _cmd_estimate,
        "rare-event estimate of a failure probability (CE-IS, subset simulation, crude): "
        "estimate.json, report.html/.md, replayable counterexamples",
    )
    est.add_argument("spec", help="estimate spec TOML (see examples/estimate/)")
    est.add_argument("--out", required=True, help="output directory")
    _add_executor_arguments(
        est,
        "where each batch of simulations runs (default serial: this process); the "
        "numbers are the same on every executor",
        "serial",
        "serial|local|dask|dask://HOST:PORT",
    )

    cf = _command(
        sub,
        "certify",
        _cmd_certify,
        "prove a minimum separation for every point of a parameter box (interval arithmetic), "
        "or find a counterexample: exit 0 certified, 1 counterexample, 3 undecided",
    )
    cf.add_argument("spec", help="certify spec TOML (see examples/certify/)")
    cf.add_argument("--out", required=True, help="output directory")
    cf.add_argument("--max-cells", type=int, metavar="N", help="override [certify].max_cells")
    cf.add_argument(
        "--time-limit", type=float, metavar="S", help="override [certify].time_limit_s (s)"
    )

    _add_search_commands(sub)
    _add_force_options(sub)
    return p


def _cmd_fuzz(args: argparse.Namespace) -> int:
    from .api import fuzz  # lazy: keeps --help fast

    result = fuzz(
        args.method,
        args.family,
        property=args.property,
        budget=args.budget,
        seed=args.seed,
        out=args.out,
        strategy=args.strategy,
        corpus=args.corpus,
        batch=args.batch,
        noise=args.noise,
        stop_on_first=args.stop_on_first,
        shrink_budget=args.shrink_budget,
        group_radius=args.group_radius,
        envelope_budget=args.envelope_budget,
    )
    for line in result.report.summary_lines():
        _say(line)
    return EXIT_FAILED if result.found else EXIT_OK


def _cmd_replay(args: argparse.Namespace) -> int:
    from .api import replay  # lazy: keeps --help fast

    result = replay(args.file, out=args.out, method=args.method, allow_plugins=args.allow_plugins)
    for line in result.raw.summary_lines():
        _say(line)
    return EXIT_OK if result.holds else EXIT_FAILED


def _cmd_families(args: argparse.Namespace) -> int:
    import json  # lazy: only here

    from .api import families  # lazy: keeps --help fast

    docs = families()
    if args.json:
        print(json.dumps(docs, indent=2))
        return EXIT_OK
    for fam in docs:
        flag = "  [negative control]" if fam.get("negative_control") else ""
        print(f"{fam['name']}: {fam['description']} ({fam['n_obstacles']} obstacles){flag}")
        for p in fam["params"]:
            print(f"    {p['name']:14s} [{p['low']:g}, {p['high']:g}] {p['unit']:4s} {p['doc']}")
    return EXIT_OK


def _add_search_commands(sub: argparse._SubParsersAction) -> None:
    """``fuzz``, ``replay`` and ``families``: falsification and its counterexamples.

    Exit codes: ``fuzz`` 1 when a counterexample was found (new or from the corpus), 0 when
    none; ``replay`` 1 when the property is violated on the replay (the counterexample still
    fails), 0 when it holds; ``families`` 0.
    """
    from properties.search import DEFAULT_STRATEGY, STRATEGIES  # light: two constants

    f = _command(
        sub,
        "fuzz",
        _cmd_fuzz,
        "search a scenario family for counterexamples to a property; shrink and write them",
    )
    f.add_argument("--method", required=True, help="controller name, mutant, or module:attribute")
    f.add_argument("--family", required=True, help="scenario family (see `avo-verify families`)")
    f.add_argument(
        "--property",
        default="min_separation",
        help="property name (min_separation, no_collision, reach_goal, bounded_turn_rate[:W], "
        "no_chattering[:N], safe_and_reach) or module:attribute (default min_separation)",
    )
    f.add_argument("--budget", type=int, default=200, help="simulations for the search (200)")
    f.add_argument("--seed", type=int, default=0, help="seed of the search (0)")
    f.add_argument(
        "--strategy",
        choices=STRATEGIES,
        default=DEFAULT_STRATEGY,
        help="Hypothesis (targeted, shrinking), uniform random blocks, the cross-entropy "
        f"method or CMA-ES (default {DEFAULT_STRATEGY}, the falsification benchmark's headline)",
    )
    f.add_argument("--corpus", metavar="DIR", help="replay these counterexamples first; add new")
    f.add_argument("--out", required=True, metavar="DIR", help="output directory")
    f.add_argument("--batch", type=int, default=32, help="random/CEM block size (32)")
    f.add_argument(
        "--noise",
        default=None,
        metavar="K=V,...",
        help="sensor noise, e.g. position_sigma=0.3,detection_probability=0.8 (default none)",
    )
    f.add_argument(
        "--stop-on-first",
        action="store_true",
        help="stop at the first failure (Hypothesis: without its own shrinking)",
    )
    f.add_argument("--shrink-budget", type=int, default=300, help="simulations for shrinking (300)")
    f.add_argument(
        "--group-radius",
        type=float,
        default=0.1,
        help="distance cut of the single-linkage grouping of failures, in the normalised box (0.1)",
    )
    f.add_argument(
        "--envelope-budget",
        type=int,
        default=300,
        help="simulations for the groups' representatives and safe envelopes (300; 0: none)",
    )

    r = _command(
        sub,
        "replay",
        _cmd_replay,
        "rerun a counterexample file to the same numbers; write metrics.json",
    )
    r.add_argument("file", help="counterexample TOML (a scenario file with a [replay] table)")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory")
    r.add_argument("--method", default=None, help="replay with another method")
    r.add_argument(
        "--allow-plugins",
        action="store_true",
        help="import a package.module:attribute method or property the file names (runs its code)",
    )

    m = _command(sub, "families", _cmd_families, "list the scenario families and their ranges")
    m.add_argument("--json", action="store_true", help="print them as JSON")


# The output rule of every writing verb (avo_verify.outpaths): command -> (option, "dir" or
# "file", marker file of a result of that kind, the options that name the command's inputs).
_OUTPUTS: dict[str, tuple[tuple[str, str, str, tuple[str, ...]], ...]] = {
    "run": (("out", "dir", "metrics.json", ("scenario",)),),
    "bench": (("json", "file", "", ()),),
    "campaign": (("out", "dir", "campaign.sqlite", ("spec",)),),
    "study": (("out", "dir", "study.sqlite", ("spec",)),),
    "compare": (("out", "dir", "summary.json", ("target", "counterexamples")),),
    "report": (("out", "dir", "report.html", ("counterexamples",)),),
    "gate": (
        ("junit", "file", "", ("spec",)),
        ("json", "file", "", ("spec",)),
        ("counterexamples", "dir", "", ("spec",)),  # "": a new or empty folder only
        ("work", "dir", "", ("spec",)),
    ),
    "import": (("out", "file", "", ("file",)),),
    "estimate": (("out", "dir", "estimate.json", ("spec",)),),
    "certify": (("out", "dir", "certificate.json", ("spec",)),),
    "fuzz": (("out", "dir", "fuzz.json", ("corpus",)),),
    "replay": (("out", "dir", "metrics.json", ("file",)),),
}


def _add_force_options(sub: argparse._SubParsersAction) -> None:
    """``--force`` on every writing verb: replace an output of the same kind."""
    for name in _OUTPUTS:
        sub.choices[name].add_argument(
            "--force",
            action="store_true",
            help="replace an existing output of the same kind (a folder is cleared first)",
        )


def _check_outputs(args: argparse.Namespace) -> None:
    """Apply the output rule to the command's outputs before any work (exit 2 on refusal)."""
    from .outpaths import check_new_file, check_out_dir  # lazy: keeps --help fast

    force, resume = getattr(args, "force", False), getattr(args, "resume", False)
    if force and resume:
        raise InputError("--force", "", "cannot be combined with --resume")
    corpus = getattr(args, "corpus", None)  # fuzz --corpus: read, then added to, in place
    if args.command == "fuzz" and corpus is not None:
        if not str(corpus).strip():
            raise InputError("--corpus", "", "an empty path is refused (name a folder)")
        if Path(corpus).exists() and not Path(corpus).is_dir():
            raise InputError("--corpus", str(corpus), "is a file; a folder is expected here")
    for attr, kind, marker, input_attrs in _OUTPUTS.get(args.command, ()):
        value = getattr(args, attr, None)
        if value is None:
            continue
        option = "--" + attr.replace("_", "-")
        inputs = [v for a in input_attrs if isinstance(v := getattr(args, a, None), str)]
        if kind == "file":
            check_new_file(value, option, inputs=inputs, force=force)
            continue
        if args.command == "report" and str(value).strip():
            _check_report_out(Path(value), Path(args.campaign_dir))
            if Path(value).resolve() == Path(args.campaign_dir).resolve():
                continue  # the campaign's own folder: its report is rewritten, as by default
        check_out_dir(
            value,
            option,
            marker=marker,
            kind=args.command,
            inputs=inputs,
            resume=resume,
            force=force,
        )


def _check_report_out(out: Path, campaign_dir: Path) -> None:
    """``report A --out B``: B must not hold another campaign (its report would sit beside
    a store it does not describe)."""
    if out.resolve() != campaign_dir.resolve() and (out / "campaign.sqlite").exists():
        raise InputError(
            "--out", str(out), "holds another campaign's store: its report would not describe it"
        )


def _handled() -> tuple[type[BaseException], ...]:
    """Exceptions that are the user's input, not our bug: exit 2 with their message."""
    from .registry import UnknownController  # lazy: keeps --help fast
    from .simulator import ControllerError

    return (InputError, UnknownController, ControllerError)


def _error(command: str, message: str, kind: str = "error") -> None:
    """Print ``avo-verify COMMAND: KIND: MESSAGE`` on stderr, control characters escaped."""
    from .sanitize import for_terminal  # lazy: keeps --help fast

    print(f"avo-verify {for_terminal(command)}: {kind}: {for_terminal(message)}", file=sys.stderr)


def _say(line: str) -> None:
    """Print one line of a verb's output on stdout, control characters escaped (names in
    it come from files)."""
    from .sanitize import for_terminal  # lazy: keeps --help fast

    print(for_terminal(line))


def _os_message(exc: OSError) -> str:
    """``PATH: REASON`` of an ``OSError`` (``REASON`` alone when it names no file)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        return f"{exc.filename}: {reason}"
    return reason


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``avo-verify`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_USAGE
    from .scenario import CoarseStepWarning  # lazy: keeps --help fast

    shown: set[str] = set()

    def show(message, category, *_: object, **__: object) -> None:
        if str(message) not in shown:  # once per run, however often the file is read
            shown.add(str(message))
            _error(args.command, str(message), "warning")

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", CoarseStepWarning)
            warnings.showwarning = show
            _check_outputs(args)
            return func(args)
    except _handled() as exc:
        _error(args.command, str(exc))
        return EXIT_USAGE
    except OSError as exc:  # a disk, a permission, a scheduler: the machine's state, exit 2
        _error(args.command, _os_message(exc))
        return EXIT_USAGE
    except sqlite3.Error as exc:
        _error(args.command, f"a store cannot be used: {exc} (damaged, or its disk is full)")
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
