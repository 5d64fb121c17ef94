"""The ``avo-verify`` command line.

This module is the top of the dependency graph: it imports ``comparators`` and ``reports``
(and through them the solvers) lazily, inside the subcommand that needs them, so
``avo-verify --help`` stays fast.

Exit codes (DESIGN section 11): 0 ok, 1 a property or gate failed, 2 bad input or usage.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .errors import InputError

__all__ = ["main"]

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
    from .runner import run_single  # lazy: keeps --help fast

    result = run_single(args.scenario, args.method, Path(args.out))
    if not args.no_figures:
        from reports.figures import write_run_figures  # lazy: keeps --help fast

        write_run_figures(
            result.result,
            result.scenario,
            result.out,
            title=f"{result.scenario.name or result.scenario.source} - {args.method}",
        )
    for line in result.summary_lines():
        print(line)
    return EXIT_OK if result.all_hold else EXIT_FAILED


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import print_figures, run_bench, write_json  # lazy: keeps --help fast

    if args.target == "rare":
        from .estimate.bench import run_rare_bench  # lazy: keeps --help fast

        out = run_rare_bench(quick=args.quick)
        print_figures("Rare-event estimation (analytic cases, paper scenario with noise)", out)
    elif args.target == "mpc":
        from comparators.bench import run_mpc_bench  # lazy: keeps --help fast

        out = run_mpc_bench(quick=args.quick)
        print_figures(
            "MPC: the SQP (mpc, default) beside IPOPT (mpc-ipopt), per step, same run", out
        )
    elif args.target == "falsification":
        from properties.bench import (  # lazy: keeps --help fast
            print_mutant_table,
            run_falsification_bench,
        )

        out = run_falsification_bench(quick=args.quick)
        print_figures("Falsification: simulations to the first counterexample", out)
        print_mutant_table(out)
    else:
        # one JSON for the core, the campaign path and the comparators (the CLI is the only
        # module that may import both avo_verify and comparators)
        from comparators.bench import run_comparator_bench  # lazy: keeps --help fast

        out = run_bench(quick=args.quick)
        comp = run_comparator_bench(args.quick)
        print_figures("Comparators: per-step cost, measured in closed loop", comp)
        out.update(comp)
    if args.json:
        write_json(out, args.json)
    return EXIT_OK


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import run_campaign  # lazy: keeps --help fast

    outcome = run_campaign(args.spec, Path(args.out), **_store_options(args))
    for line in outcome.summary_lines():
        print(line)
    return EXIT_OK  # a completed campaign succeeds whatever its results


def _cmd_study(args: argparse.Namespace) -> int:
    from properties.study_families import study_families  # families live in properties
    from reports.study import render_study_report  # slow import: matplotlib

    from .study import run_study

    outcome = run_study(
        args.spec, Path(args.out), families=study_families(), **_store_options(args)
    )
    if args.estimate is not None:
        from .campaign import Executor  # lazy: keeps --help fast
        from .study.estimates import estimate_study_points

        with Executor(args.executor, args.workers) as ex:
            path = estimate_study_points(
                outcome.spec, outcome.summary, args.estimate, outcome.out, executor=ex
            )
        print(f"wrote {path}")
    paths = render_study_report(outcome.out)
    for line in outcome.summary_lines():
        print(line)
    print(f"wrote {paths['html']} and {paths['markdown']}")
    return EXIT_OK  # a completed study succeeds whatever its results


def _cmd_compare(args: argparse.Namespace) -> int:
    from reports.compare import run_compare  # lazy: keeps --help fast

    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
    paths, outcome = run_compare(
        args.target,
        Path(args.out),
        methods=methods,
        episodes=args.episodes,
        noise_sigma=args.noise_sigma,
        seed=args.seed,
        executor=args.executor,
        workers=args.workers,
        counterexamples=args.counterexamples,
        estimate_budget=args.estimate,
        budget=args.budget,
    )
    for line in outcome.summary_lines()[:-1]:  # one line per method
        print(line)
    # the report last: the one path a first-time user needs
    for kind in ("summary", "markdown", "html"):
        print(f"wrote {paths[kind]}")
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from reports.report import render_report  # lazy: keeps --help fast

    paths = render_report(args.campaign_dir, args.out, args.counterexamples)
    for kind in ("html", "markdown"):
        print(f"wrote {paths[kind]}")
    return EXIT_OK


def _cmd_import(args: argparse.Namespace) -> int:
    from .track_import import import_tracks  # lazy: keeps --help fast

    opts = ("frame_dt", "rover_from", "start", "goal", "speed", "heading_deg", "radius")
    more = ("rover_radius", "c", "safety", "goal_radius", "dt", "t_max")
    sc = import_tracks(
        args.file, args.format, args.out, **{k: getattr(args, k) for k in opts + more}
    )
    print(f"wrote {args.out}: {len(sc.tracks)} recorded obstacles, t_max {sc.sim.t_max:g} s")
    return EXIT_OK


def _cmd_gate(args: argparse.Namespace) -> int:
    from properties.gate import run_characteristic, run_gate  # lazy: keeps --help fast

    if args.characteristic:
        for opt in ("junit", "counterexamples", "work"):
            if getattr(args, opt) is not None:
                reason = "is not used with --characteristic (no episode runs)"
                raise InputError(f"--{opt}", "", reason)
        run_characteristic(args.spec, controller=args.controller, json_path=args.json)
        return EXIT_OK
    outcome = run_gate(
        args.spec,
        controller=args.controller,
        junit=args.junit,
        json_path=args.json,
        counterexamples=args.counterexamples,
        work=args.work,
    )
    return outcome.exit_code


def estimate_property(name: str) -> tuple[Callable[..., object], bool]:
    """``(robustness, needs_trajectory)`` of any registered property (module level: the
    estimate's executor workers unpickle it)."""
    from properties.properties import get_property  # lazy: keeps --help fast

    p = get_property(name)
    return p.robustness, p.needs_trajectory


def _family_centre(name: str) -> object:
    from properties.families import get_family  # lazy: keeps --help fast

    fam = get_family(name)
    return fam.scenario(fam.center())


def _cmd_estimate(args: argparse.Namespace) -> int:
    from reports.estimate import write_estimate_report  # lazy: keeps --help fast

    from .campaign import Executor  # lazy: keeps --help fast
    from .estimate import run_estimate

    with Executor(args.executor, args.workers) as ex:
        outcome = run_estimate(args.spec, Path(args.out), estimate_property, _family_centre, ex)
    write_estimate_report(args.out)
    for line in outcome.summary_lines():
        print(line)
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
    p.add_argument("--estimate", type=int, metavar="N", help=help)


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


def _store_options(args: argparse.Namespace) -> dict[str, object]:
    """The keyword arguments of ``run_campaign`` and ``run_study`` from their shared options."""
    return {
        "executor": args.executor,
        "workers": args.workers,
        "chunk_size": args.chunk_size,
        "resume": args.resume,
    }


def _parser() -> argparse.ArgumentParser:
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

    from properties.cli import register as register_properties  # fuzz, replay, families

    register_properties(sub)
    return p


def _handled() -> tuple[type[BaseException], ...]:
    """Exceptions that are the user's input, not our bug: exit 2 with their message."""
    from .registry import UnknownController  # lazy: keeps --help fast
    from .simulator import ControllerError

    return (InputError, UnknownController, ControllerError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``avo-verify`` console script; returns the exit code."""
    parser = _parser()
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
            print(f"avo-verify {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", CoarseStepWarning)
            warnings.showwarning = show
            return func(args)
    except _handled() as exc:
        print(f"avo-verify {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
