"""INTERIM: the executor the study runs on until ``avo_verify.campaign.Executor`` (helper
"core") lands; then this file is deleted and the study imports that one.

``Executor(kind, workers)`` is a context manager; ``.run(fn, tasks, done)`` calls
``fn(*task)`` for every task on a serial loop, a local ``spawn`` process pool or Dask, and
``done(result)`` in completion order in this process.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from ..campaign import MAX_POOL_RESTARTS, CampaignError, parse_executor, single_threaded_children


class Executor:
    def __init__(self, kind: str = "local", workers: int | None = None) -> None:
        self.kind, self.address = parse_executor(kind)
        self.workers = max(1, int(workers or 1))
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple], done: Callable[[Any], None]):
        if self.kind == "serial":
            for t in tasks:
                done(fn(*t))
        elif self.kind == "local":
            self._local(fn, tasks, done)
        else:
            self._dask(fn, tasks, done)

    def _local(self, fn, tasks, done) -> None:
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        pending = dict(enumerate(tasks))
        breaks = 0
        ctx = multiprocessing.get_context("spawn")
        while pending:
            pool = ProcessPoolExecutor(max_workers=min(self.workers, len(pending)), mp_context=ctx)
            broken = False
            try:
                with single_threaded_children():
                    futures = {pool.submit(fn, *t): i for i, t in pending.items()}
                for fut in as_completed(futures):
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    done(res)
                    del pending[futures[fut]]
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
            if broken and pending:
                breaks += 1
                if breaks > MAX_POOL_RESTARTS:
                    raise CampaignError(f"worker processes died {breaks} times")

    def _dask(self, fn, tasks, done) -> None:
        import dask
        from distributed import Client, LocalCluster, as_completed

        with contextlib.ExitStack() as stack:
            if self.address is None:
                stack.enter_context(dask.config.set({"distributed.worker.profile.enabled": False}))
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=self.workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                )
                client = stack.enter_context(Client(cluster))
            else:
                client = stack.enter_context(Client(self.address, timeout="30s"))
            token = uuid.uuid4().hex[:12]
            futures = [
                client.submit(fn, *t, pure=False, key=f"avo-study-{token}-{i}")
                for i, t in enumerate(tasks)
            ]
            for _, res in as_completed(futures, with_results=True):
                done(res)
