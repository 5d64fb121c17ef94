"""What the browser tests need: a headless Chromium on ``PATH``. Nothing is installed here.

The ``chromium`` fixture in ``tests/conftest.py`` calls :func:`browser_or_reason`. With a
browser it returns its path; without one the browser tests skip and say the command that
installs one (:data:`INSTALL_HINT`), unless ``AVO_VERIFY_REQUIRE_BROWSER=1`` is set, as
``.ci/run`` sets it after installing Chromium itself: then a missing browser fails the run.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence

__all__ = [
    "BROWSER_NAMES",
    "INSTALL_HINT",
    "REQUIRE_ENV",
    "browser_or_reason",
    "find_command",
]

BROWSER_NAMES: tuple[str, ...] = ("chromium", "chromium-browser", "google-chrome")
"""Commands that run a headless Chromium, in the order they are looked for."""

INSTALL_HINT = "install Chromium (the Debian package `chromium`) and put it on PATH"
"""What a user runs to get the browser tests to run."""

REQUIRE_ENV = "AVO_VERIFY_REQUIRE_BROWSER"
"""Set to ``1`` (``.ci/run`` does): a missing browser is a failure, not a skip."""


def find_command(names: Sequence[str], path: str | None = None) -> str | None:
    """The full path of the first of ``names`` found on ``path`` (default ``$PATH``)."""
    for name in names:
        found = shutil.which(name, path=path)
        if found:
            return found
    return None


def browser_or_reason(
    names: Sequence[str] = BROWSER_NAMES,
    *,
    path: str | None = None,
    environ: Mapping[str, str] | None = None,
) -> tuple[str | None, bool, str]:
    """``(path, required, reason)``: the browser's path (None when missing), whether a missing
    one must fail the run (``AVO_VERIFY_REQUIRE_BROWSER=1``), and the message to show."""
    env = os.environ if environ is None else environ
    found = find_command(names, path)
    required = env.get(REQUIRE_ENV, "") == "1"
    reason = (
        ""
        if found
        else f"no {' or '.join(names)} on PATH; to run the browser tests: {INSTALL_HINT}"
    )
    return found, required, reason
