"""What the browser tests need on a fresh machine: Debian's headless Chromium, installed once.

The README's test command (``pip install -e '.[test]' && python -m pytest -n 2``) is all a
new user runs, on a machine that may have no browser. The ``chromium`` session fixture in
``tests/conftest.py`` calls :func:`ensure_command`: when no browser is on ``PATH`` and the
tests run as root (as on the project's machines and in ``.ci/run``), it runs
``apt-get update`` and ``apt-get install -y chromium`` once. Under pytest-xdist every worker
process may ask at the same moment: the first takes an exclusive ``flock`` on a lock file
and installs, the others block on that lock (no polling, no sleep) and, once it is released,
find the browser and return. ``apt-get`` waits up to 10 minutes for dpkg's own lock
(``DPkg::Lock::Timeout``) when another package manager is running.

Without root and without a browser the fixture fails with the command to run; it never
skips the browser tests.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

__all__ = [
    "APT_INSTALL_CHROMIUM",
    "BROWSER_NAMES",
    "LOCK_PATH",
    "BrowserUnavailable",
    "ensure_command",
    "find_command",
]

BROWSER_NAMES: tuple[str, ...] = ("chromium", "chromium-browser", "google-chrome")
"""Commands that run a headless Chromium, in the order they are looked for."""

APT_INSTALL_CHROMIUM: tuple[tuple[str, ...], ...] = (
    ("apt-get", "update", "-qq"),
    ("apt-get", "install", "-y", "-qq", "-o", "DPkg::Lock::Timeout=600", "chromium"),
)
"""The commands that install Debian's ``chromium`` package (run as root)."""

LOCK_PATH = Path(tempfile.gettempdir()) / "avo-verify-browser-install.lock"
"""One lock for every test process on the machine (xdist workers and parallel sessions)."""


class BrowserUnavailable(RuntimeError):
    """No browser, and it could not be installed: the message says why and what to run."""


def find_command(names: Sequence[str], path: str | None = None) -> str | None:
    """The full path of the first of ``names`` found on ``path`` (default ``$PATH``)."""
    for name in names:
        found = shutil.which(name, path=path)
        if found:
            return found
    return None


def _install(commands: Sequence[Sequence[str]]) -> None:
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in commands:
        r = subprocess.run(list(cmd), env=env, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise BrowserUnavailable(
                f"`{' '.join(cmd)}` exited with {r.returncode}: {(r.stderr or r.stdout)[-1500:]}"
            )


def ensure_command(
    names: Sequence[str] = BROWSER_NAMES,
    install: Sequence[Sequence[str]] = APT_INSTALL_CHROMIUM,
    *,
    lock_path: str | Path = LOCK_PATH,
    path: str | None = None,
    is_root: bool | None = None,
) -> str:
    """The path of one of ``names``, running ``install`` first (once per machine) if needed.

    Parameters
    ----------
    names : sequence of str
        Commands to look for (the first found wins).
    install : sequence of argv
        Commands run in order, under the lock, when none of ``names`` is found.
    lock_path : path
        The lock file every process that may install shares.
    path : str, optional
        The search path (default ``$PATH``).
    is_root : bool, optional
        Whether installing is allowed (default: the effective user id is 0).

    Raises
    ------
    BrowserUnavailable
        Not root, an install command failed, or the command is still missing after it.
    """
    found = find_command(names, path)
    if found:
        return found
    if is_root is None:
        is_root = os.geteuid() == 0
    wanted = " or ".join(names)
    todo = " && ".join(" ".join(c) for c in install)
    if not is_root:
        raise BrowserUnavailable(f"no {wanted} on PATH and not root: run `{todo}` as root")
    with open(lock_path, "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # blocks while another process installs
        try:
            found = find_command(names, path)  # it may just have done so
            if found:
                return found
            _install(install)
            found = find_command(names, path)
            if not found:
                raise BrowserUnavailable(f"`{todo}` succeeded but there is still no {wanted}")
            return found
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
