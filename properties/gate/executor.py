"""The gate's executor seam: runs chunk functions in order, in this process, on a local
spawn pool or on Dask.

The one place the gate touches process pools and Dask; :class:`_Executor` is what the Monte
Carlo runner calls (``map``, ``parallelism``, ``close``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

from avo_verify.campaign import ChunkResult, parse_executor, single_threaded_children

from .spec import GateError

__all__ = ["default_workers", "make_executor"]


class _Executor:
    """Runs chunk functions in order: in this process, a local spawn pool, or Dask."""

    def __init__(self, executor: str, workers: int) -> None:
        self.kind, self.address = parse_executor(executor)
        self.workers = max(1, int(workers))
        if self.kind == "local" and self.workers == 1:
            self.kind = "serial"  # one worker process buys nothing but its start-up
        self._stack = ExitStack()
        self._pool: Any = None
        self._client: Any = None

    @property
    def parallelism(self) -> int:
        return 1 if self.kind == "serial" else self.workers

    def map(self, fn: Callable[..., ChunkResult], tasks: Sequence[tuple]) -> list[ChunkResult]:
        if self.kind == "serial":
            return [fn(*t) for t in tasks]
        if self.kind == "local":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            if self._pool is None:
                with single_threaded_children():
                    self._pool = self._stack.enter_context(
                        ProcessPoolExecutor(
                            max_workers=self.workers,
                            mp_context=multiprocessing.get_context("spawn"),
                        )
                    )
            with single_threaded_children():
                futures = [self._pool.submit(fn, *t) for t in tasks]
            try:
                return [f.result() for f in futures]
            except BrokenProcessPool:
                raise GateError(
                    "a worker process died; rerun, or use executor = 'serial'"
                ) from None
        if self._client is None:
            import logging

            import dask
            from distributed import Client, LocalCluster

            if self.address is None:
                self._stack.enter_context(
                    dask.config.set({"distributed.worker.profile.enabled": False})
                )
                cluster = self._stack.enter_context(
                    LocalCluster(
                        n_workers=self.workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                )
                self._client = self._stack.enter_context(Client(cluster))
            else:
                self._client = self._stack.enter_context(Client(self.address, timeout="30s"))
        futures = [self._client.submit(fn, *t, pure=False) for t in tasks]
        return list(self._client.gather(futures))

    def close(self) -> None:
        self._stack.close()


def default_workers() -> int:
    """The CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def make_executor(executor: str, workers: int) -> _Executor:
    """The executor named by ``[gate].executor`` with ``workers`` workers."""
    return _Executor(executor, workers)
