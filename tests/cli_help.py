"""Test helpers for the command line: a stream that says it is a terminal, and the help of a
subcommand run in a fresh interpreter with the heavy modules it imported."""

from __future__ import annotations

import ast
import io
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class FakeTTY(io.StringIO):
    """A text stream whose ``isatty()`` is True (the progress bar draws only on a terminal)."""

    def isatty(self) -> bool:
        return True


def help_and_imports(subcommand: str, heavy: Sequence[str]) -> tuple[str, list[str]]:
    """Run ``avo-verify SUBCOMMAND --help`` in a new interpreter.

    Returns
    -------
    text : str
        The help text it printed.
    loaded : list of str
        The modules of ``heavy`` that were imported by then, in the order of ``heavy``.
    """
    code = (
        "import sys\nfrom avo_verify.cli import main\n"
        f"try:\n    main([{subcommand!r}, '--help'])\nexcept SystemExit:\n    pass\n"
        f"heavy = {tuple(heavy)!r}\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    *text, last = r.stdout.strip().splitlines()
    return "\n".join(text), ast.literal_eval(last)
