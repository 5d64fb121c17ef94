"""Test helper: start a run in its own process group and ``kill -9`` it mid-run.

The run is held on a chunk by the test-only hook (``AVO_VERIFY_TEST_HOLD_EPISODE``), so the
kill comes after ``want`` rows are stored and before the run can finish; nothing sleeps to
pass: the loop polls the store until the rows are there.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path


def stored_rows(db: Path) -> int:
    """Rows in ``episodes`` of the store ``db`` (0 while it is being created)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])
    except sqlite3.OperationalError:
        return 0  # tables not created yet


def run_and_kill(
    cmd: Sequence[str], cwd: Path, env: Mapping[str, str], db: Path, want: int, timeout: float
) -> None:
    """Run ``cmd``; once ``db`` holds ``want`` rows, SIGKILL its whole process group."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=dict(env), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if stored_rows(db) >= want:
                break
            time.sleep(0.02)  # polling interval, not a wait that makes the test pass
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its workers, by group id
        proc.wait()
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, err


def held_env(episode: int, never: Path) -> dict[str, str]:
    """This process's environment without ``CI``, with the hook that holds the run on the
    chunk holding ``episode`` until the file ``never`` appears (it never does)."""
    env = dict(os.environ)
    env.pop("CI", None)
    env["AVO_VERIFY_TEST_HOLD_EPISODE"] = str(episode)
    env["AVO_VERIFY_TEST_HOLD_FILE"] = str(never)
    return env
