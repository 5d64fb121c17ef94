"""The campaign's progress bar (rich), on a TTY stderr outside CI only."""

from __future__ import annotations

import os
import time
from typing import TextIO

__all__ = ["ProgressBar"]


class ProgressBar:
    """A rich progress bar on a TTY stderr outside CI; nothing otherwise."""

    def __init__(
        self, total: int, done: int, enabled: bool | None, stream: TextIO, label: str = "campaign"
    ) -> None:
        if enabled is None:
            isatty = getattr(stream, "isatty", None)
            enabled = bool(isatty and isatty()) and not os.environ.get("CI")
        self._bar = None
        if not enabled or total <= done:
            return
        from rich.console import Console  # slow import: rich
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn(label),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]} episodes/s"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(file=stream),
            transient=False,
        )
        self._task = self._bar.add_task(label, total=total, completed=done, rate="-")
        self._t0 = time.perf_counter()
        self._n = 0
        self._bar.start()

    def advance(self, n: int) -> None:
        """Count ``n`` more finished episodes."""
        if self._bar is None:
            return
        self._n += n
        rate = self._n / max(time.perf_counter() - self._t0, 1e-9)
        self._bar.update(self._task, advance=n, rate=f"{rate:.3g}")

    def close(self) -> None:
        """Stop the bar (leaves its last line on the stream)."""
        if self._bar is not None:
            self._bar.stop()
