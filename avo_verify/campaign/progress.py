"""The campaign's progress: a rich bar on a TTY stderr outside CI; elsewhere (a log file, a
pipe, CI) one plain line every :data:`PLAIN_INTERVAL_S` seconds, so a long run is never
silent and a short one prints nothing."""

from __future__ import annotations

import os
import time
from typing import TextIO

__all__ = ["PLAIN_INTERVAL_S", "ProgressBar"]

PLAIN_INTERVAL_S = 60.0
"""Seconds between two plain progress lines (and before the first) off a terminal."""


class ProgressBar:
    """A rich progress bar on a TTY stderr outside CI; nothing otherwise."""

    def __init__(
        self,
        total: int,
        done: int,
        enabled: bool | None,
        stream: TextIO,
        label: str = "campaign",
        plain_interval_s: float = PLAIN_INTERVAL_S,
    ) -> None:
        plain = enabled is None  # not asked either way: plain lines unless the bar is shown
        if enabled is None:
            isatty = getattr(stream, "isatty", None)
            enabled = bool(isatty and isatty()) and not os.environ.get("CI")
        self._bar = None
        self._plain: TextIO | None = stream if plain and not enabled and total > done else None
        self._label, self._total, self._done = label, total, done
        self._interval, self._t0, self._n = plain_interval_s, time.perf_counter(), 0
        self._next = self._t0 + plain_interval_s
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
        if self._plain is not None:
            self._n += n
            now = time.perf_counter()
            if now >= self._next:
                self._next = now + self._interval
                rate = self._n / max(now - self._t0, 1e-9)
                left = self._total - self._done - self._n
                print(
                    f"{self._label}: {self._done + self._n}/{self._total} episodes, "
                    f"{rate:.3g} episodes/s, about {_duration(left / max(rate, 1e-9))} left",
                    file=self._plain,
                    flush=True,
                )
        if self._bar is None:
            return
        self._n += n
        rate = self._n / max(time.perf_counter() - self._t0, 1e-9)
        self._bar.update(self._task, advance=n, rate=f"{rate:.3g}")

    def close(self) -> None:
        """Stop the bar (leaves its last line on the stream)."""
        if self._bar is not None:
            self._bar.stop()


def _duration(seconds: float) -> str:
    """``seconds`` as ``1h02m`` / ``3m05s`` / ``7s`` (``> 1000 days`` beyond that)."""
    if seconds > 1000 * 86400:
        return "> 1000 days"
    s = int(seconds)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"
