"""The ``fuzz``, ``replay`` and ``families`` subcommands of ``avo-verify``.

:func:`register` adds them to the CLI's subparsers; every handler imports its heavy modules
inside itself, so ``avo-verify --help`` pays for none of them. Bad input raises
:class:`avo_verify.errors.InputError` (scenario and counterexample files,
:class:`properties.fuzz.FuzzUsageError`),
:class:`avo_verify.registry.UnknownController` or
:class:`avo_verify.simulator.ControllerError`, which the CLI maps to exit code 2.

Exit codes: ``fuzz`` 1 when a counterexample was found (new or from the corpus), 0 when none;
``replay`` 1 when the property is violated on the replay (the counterexample still fails), 0
when it holds; ``families`` 0.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from avo_verify.sanitize import for_terminal

__all__ = ["register", "run_falsification_bench"]

EXIT_OK, EXIT_FAILED = 0, 1


def _fuzz(args: argparse.Namespace) -> int:
    from properties import fuzz as fz  # lazy: keeps --help fast

    report = fz.fuzz(
        method=args.method,
        family=args.family,
        prop=args.property,
        budget=args.budget,
        seed=args.seed,
        out=args.out,
        strategy=args.strategy,
        corpus=args.corpus,
        batch_size=args.batch,
        noise=args.noise,
        stop_on_first=args.stop_on_first,
        shrink_budget=args.shrink_budget,
    )
    for line in report.summary_lines():
        print(for_terminal(line))
    return EXIT_FAILED if report.found else EXIT_OK


def _replay(args: argparse.Namespace) -> int:
    from properties.fuzz import replay  # lazy: keeps --help fast

    result = replay(args.file, args.out, method=args.method, allow_plugins=args.allow_plugins)
    for line in result.summary_lines():
        print(for_terminal(line))
    return EXIT_OK if result.holds else EXIT_FAILED


def _families(args: argparse.Namespace) -> int:
    from properties.families import FAMILIES  # lazy: keeps --help fast

    if args.json:
        print(json.dumps([f.describe() for f in FAMILIES.values()], indent=2))
        return EXIT_OK
    for fam in FAMILIES.values():
        flag = "  [negative control]" if fam.negative_control else ""
        print(f"{fam.name}: {fam.description} ({fam.n_obstacles} obstacles){flag}")
        for p in fam.params:
            print(f"    {p.name:14s} [{p.low:g}, {p.high:g}] {p.unit:4s} {p.doc}")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add ``fuzz``, ``replay`` and ``families`` to an argparse subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.
    """
    f = subparsers.add_parser(
        "fuzz",
        help="search a scenario family for counterexamples to a property; shrink and write them",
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
        choices=("hypothesis", "random", "cem"),
        default="hypothesis",
        help="Hypothesis (targeted, shrinking), uniform random blocks, or the cross-entropy "
        "method (default hypothesis)",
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
        "--stop-on-first", action="store_true", help="random/CEM: stop at the first failure"
    )
    f.add_argument("--shrink-budget", type=int, default=300, help="simulations for shrinking (300)")
    f.set_defaults(func=_fuzz)

    r = subparsers.add_parser(
        "replay", help="rerun a counterexample file to the same numbers; write metrics.json"
    )
    r.add_argument("file", help="counterexample TOML (a scenario file with a [replay] table)")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory")
    r.add_argument("--method", default=None, help="replay with another method")
    r.add_argument(
        "--allow-plugins",
        action="store_true",
        help="import a package.module:attribute method or property the file names (runs its code)",
    )
    r.set_defaults(func=_replay)

    m = subparsers.add_parser("families", help="list the scenario families and their ranges")
    m.add_argument("--json", action="store_true", help="print them as JSON")
    m.set_defaults(func=_families)


def run_falsification_bench(quick: bool = False) -> dict[str, Any]:
    """The falsification benchmark (:func:`properties.bench.run_falsification_bench`)."""
    from properties.bench import run_falsification_bench as run  # lazy: keeps --help fast

    return run(quick=quick)
