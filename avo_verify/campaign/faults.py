"""Fault injection for the test-suite: a worker that dies, a worker that waits.

Read from the environment in the worker, at the start of every chunk
(:func:`avo_verify.campaign.episodes.run_chunk`); unset, they cost one dictionary look-up.

``AVO_VERIFY_TEST_CRASH_EPISODE=E`` and ``AVO_VERIFY_TEST_CRASH_MARKER=FILE``
    The worker running the chunk that contains episode ``E`` calls ``os._exit(17)`` the
    first time (it creates ``FILE`` first, so the rerun of that chunk runs normally): the
    executor's restart path is tested with a real dead process.
``AVO_VERIFY_TEST_HOLD_EPISODE=E`` and ``AVO_VERIFY_TEST_HOLD_FILE=FILE``
    The worker running the chunk that contains episode ``E`` waits until ``FILE`` exists
    (at most 120 s), so a test can kill the campaign in the middle of a run.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["CRASH_EPISODE", "CRASH_MARKER", "HOLD_EPISODE", "HOLD_FILE", "inject"]

CRASH_EPISODE = "AVO_VERIFY_TEST_CRASH_EPISODE"
CRASH_MARKER = "AVO_VERIFY_TEST_CRASH_MARKER"
HOLD_EPISODE = "AVO_VERIFY_TEST_HOLD_EPISODE"
HOLD_FILE = "AVO_VERIFY_TEST_HOLD_FILE"


def inject(episodes: Sequence[int]) -> None:
    """Crash or hold this worker if the environment asks for it for one of ``episodes``."""
    crash = os.environ.get(CRASH_EPISODE)
    if crash is not None and int(crash) in episodes:
        marker = os.environ[CRASH_MARKER]
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass  # crashed once already: run normally
        else:
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            os._exit(17)
    hold = os.environ.get(HOLD_EPISODE)
    if hold is not None and int(hold) in episodes:
        path = Path(os.environ[HOLD_FILE])
        deadline = time.monotonic() + 120.0
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
