"""The one executor of the toolkit: a local process pool, a Dask cluster, or this process.

:class:`Executor` runs ``fn(*task)`` for many tasks and hands each result to a callback in the
parent as it finishes. One executor serves a whole run (a campaign, a study, a gate, an
estimate): its pool persists across :meth:`Executor.run` calls, so the workers start (and load
the numba cache) once.

``local``
    A ``ProcessPoolExecutor`` with the ``spawn`` context (fork would copy the parent's
    threads and locks); its children get single-threaded BLAS/OpenMP
    (:func:`single_threaded_children`), because each runs one batched simulation and the
    machine's cores are the parallelism. A child that dies (``BrokenProcessPool``) restarts
    the pool and every unfinished task of the call is submitted again, at most
    :data:`MAX_POOL_RESTARTS` times; then :class:`ExecutorError`.
``dask``
    A ``distributed.LocalCluster`` of ``workers`` single-threaded processes, with the
    workers' statistical profiler off.
``dask://HOST:PORT``
    A running scheduler (its workers need this package installed).
``serial``
    In this process, in task order (for debugging and for tiny runs).

Worker processes are spawned, and a spawned worker imports the main script again. A script
that starts parallel work at its top level without an ``if __name__ == "__main__":`` guard
would start it again in every worker, so such a script runs in this process instead, with a
warning that says so (:func:`unguarded_main_script`); notebooks, ``python -c`` and guarded
scripts get the pool.

Dask keys are unique per :meth:`Executor.run` call (a random token), so two runs on one shared
scheduler never collide; a task that kills its workers repeatedly (``KilledWorker``) is an
:class:`ExecutorError`. Results never depend on the executor: every random draw is seeded
from the task's own arguments.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import logging
import multiprocessing
import os
import re
import signal
import sys
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from .errors import ExecutorError

__all__ = [
    "KINDS",
    "MAX_POOL_RESTARTS",
    "MAX_WORKERS",
    "Executor",
    "ExecutorError",
    "default_workers",
    "die_with_parent",
    "parse_executor",
    "single_threaded_children",
]

MAX_POOL_RESTARTS = 3
"""Times the local process pool may break (a worker died) in one call before giving up."""

KINDS: tuple[str, ...] = ("local", "dask", "serial")
"""The executor names; ``dask://HOST:PORT`` names a running scheduler."""

MAX_WORKERS = 256
"""The most worker processes an executor starts: each costs about 0.2 GB (the simulator and
its compiled kernels); 256 is past any single machine this runs on, and a typo of
``--workers 100000`` is refused instead of forking the machine to a halt."""

INFLIGHT_PER_WORKER = 2
"""Tasks submitted per worker at most (:meth:`Executor.window`)."""

_PR_SET_PDEATHSIG = 1  # linux/prctl.h

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    """The CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def parse_executor(executor: str) -> tuple[str, str | None]:
    """``("serial" | "local" | "dask", scheduler address or None)`` of an --executor value.

    Raises
    ------
    ExecutorError
        An unknown executor.
    """
    if executor in KINDS:
        return executor, None
    if executor.startswith("dask://") and len(executor) > len("dask://"):
        return "dask", "tcp://" + executor[len("dask://") :]
    raise ExecutorError(
        f"--executor: unknown executor {executor!r} (local, dask, dask://HOST:PORT or serial)"
    )


_MAIN_GUARD = re.compile(r"""__name__\s*==\s*["']__main__["']|["']__main__["']\s*==\s*__name__""")


def unguarded_main_script() -> str | None:
    """The path of the running script when it has no ``if __name__ == "__main__":`` guard.

    A spawned worker imports the main module again (as ``__mp_main__``), which reruns an
    unguarded script's top level, parallel work included. None when the main module is not a
    readable file (a notebook, ``python -c``, the REPL) or its source has the guard.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path or not str(path).endswith(".py"):
        return None
    try:
        source = open(path, encoding="utf-8", errors="replace").read()
    except OSError:
        return None
    return None if _MAIN_GUARD.search(source) else str(path)


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Processes spawned inside get single-threaded BLAS/OpenMP unless the user chose
    otherwise (``OMP_NUM_THREADS`` and friends already set are kept)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux ``prctl``
    ``PR_SET_PDEATHSIG``), so a ``kill -9`` of a run leaves no worker behind; exits at once
    if the parent (pid ``parent``) is already gone. A no-op where ``prctl`` is missing.

    Hand-written with :mod:`ctypes`: the one call is not worth a dependency.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def _next(tasks: Iterator[tuple]) -> tuple | None:
    """The next task of ``tasks``, or None when there is none (tasks are tuples)."""
    return next(tasks, None)


def _indexed(fn: Callable[..., Any], index: int, *args: Any) -> tuple[int, Any]:
    return index, fn(*args)


class Executor:
    """Runs tasks on a local pool, a Dask cluster or in this process (module docstring).

    Parameters
    ----------
    kind : str
        ``"local"``, ``"serial"``, ``"dask"`` or ``"dask://HOST:PORT"``.
    workers : int, optional
        Worker processes of the local pool or the LocalCluster; default
        :func:`default_workers`.

    Raises
    ------
    ExecutorError
        Unknown ``kind`` or ``workers < 1``.

    Examples
    --------
    >>> with Executor("serial") as ex:
    ...     ex.map(pow, [(2, 3), (3, 2)])
    [8, 9]
    """

    def __init__(self, kind: str = "local", workers: int | None = None) -> None:
        self.kind, self.address = parse_executor(kind)
        script = unguarded_main_script() if self.kind != "serial" and not self.address else None
        if script is not None:
            warnings.warn(
                f'{script} has no `if __name__ == "__main__":` guard, which worker processes '
                "need (each imports the script again): running in this process; add the guard "
                "to run in parallel",
                stacklevel=2,
            )
            self.kind = "serial"
        if workers is not None and (isinstance(workers, bool) or not 1 <= workers <= MAX_WORKERS):
            raise ExecutorError(f"--workers must be in [1, {MAX_WORKERS}], got {workers!r}")
        self.workers = workers or default_workers()
        self._pool: Any = None
        self._stack: contextlib.ExitStack | None = None
        self._client: Any = None

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def parallelism(self) -> int:
        """Tasks that run at once: 1 serially, the pool's workers locally, the cluster's
        threads on Dask (a remote scheduler is asked)."""
        if self.kind == "serial":
            return 1
        if self.kind == "local" or self.address is None:
            return self.workers
        info = self._dask().scheduler_info()
        return max(1, sum(int(w.get("nthreads", 1)) for w in info["workers"].values()))

    # ------------------------------------------------------------------ running

    def run(
        self, fn: Callable[..., Any], tasks: Iterable[tuple], done: Callable[[Any], None]
    ) -> None:
        """``fn(*task)`` for every task; ``done(result)`` in the parent, in completion order.

        ``tasks`` may be a lazy iterable: at most :meth:`window` tasks are submitted at once,
        so the parent's memory does not grow with the number of tasks. ``fn`` and the tasks
        must be picklable (module-level functions, plain data) except on the serial executor.

        Raises
        ------
        ExecutorError
            The local pool broke more than :data:`MAX_POOL_RESTARTS` times, or a task
            killed its Dask workers. An exception raised by ``fn`` (or ``done``) propagates
            and cancels the call's unfinished tasks.
        """
        if self.kind == "serial":
            for task in tasks:
                done(fn(*task))
        elif self.kind == "local":
            self._run_local(fn, iter(tasks), done)
        else:
            self._run_dask(fn, iter(tasks), done)

    def window(self) -> int:
        """Tasks in flight at most: :data:`INFLIGHT_PER_WORKER` per worker (enough to keep
        every worker busy while the parent stores a result, few enough that memory is
        bounded whatever the number of tasks)."""
        return INFLIGHT_PER_WORKER * max(self.workers, 1)

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple]) -> list[Any]:
        """``[fn(*task) for task in tasks]``, computed on the executor (results in task
        order)."""
        out: list[Any] = [None] * len(tasks)

        def put(res: tuple[int, Any]) -> None:
            out[res[0]] = res[1]

        self.run(_indexed, [(fn, i, *t) for i, t in enumerate(tasks)], put)
        return out

    def close(self) -> None:
        """Stop the pool or the cluster (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._stack is not None:
            self._stack.close()
            self._stack = None
            self._client = None

    # ------------------------------------------------------------------ local pool

    def _local_pool(self) -> Any:
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor  # lazy: serial runs need none

            ctx = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=ctx,
                initializer=die_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool

    def _run_local(
        self, fn: Callable[..., Any], tasks: Iterator[tuple], done: Callable[[Any], None]
    ) -> None:
        from concurrent.futures import FIRST_COMPLETED, wait  # lazy: serial runs need none
        from concurrent.futures.process import BrokenProcessPool

        pending: dict[int, tuple] = {}  # submitted, not yet done (resubmitted after a break)
        futures: dict[Any, int] = {}
        counter = itertools.count()
        breaks = 0
        exhausted = False
        try:
            while True:
                pool = self._local_pool()
                with single_threaded_children():  # children spawn on submit
                    for i, task in pending.items():  # after a break: every unfinished one
                        if i not in futures.values():
                            futures[pool.submit(fn, *task)] = i
                    while not exhausted and len(futures) < self.window():
                        new = _next(tasks)
                        if new is None:
                            exhausted = True
                            break
                        i = next(counter)
                        pending[i] = new
                        futures[pool.submit(fn, *new)] = i
                if not futures:
                    return
                finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                broken = False
                for fut in finished:
                    i = futures.pop(fut)
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    done(res)
                    del pending[i]
                if broken:
                    for fut in futures:
                        fut.cancel()
                    futures.clear()
                    self._pool.shutdown(wait=True, cancel_futures=True)
                    self._pool = None
                    if pending:
                        breaks += 1
                        if breaks > MAX_POOL_RESTARTS:
                            raise ExecutorError(
                                f"worker processes died {breaks} times; {len(pending)} tasks "
                                "unfinished",
                                restarts=breaks,
                                unfinished=len(pending),
                            )
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise

    # ------------------------------------------------------------------ Dask

    def _dask(self) -> Any:
        if self._client is not None:
            return self._client
        import dask  # slow import: distributed
        from distributed import Client, LocalCluster

        stack = contextlib.ExitStack()
        try:
            if self.address is None:
                # the workers' statistical profiler samples every stack every 10 ms and
                # competes for the GIL with the simulation (~10 % of the CPU here): off in
                # our own cluster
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
                self._client = stack.enter_context(Client(cluster))
            else:
                self._client = stack.enter_context(Client(self.address, timeout="30s"))
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self._client

    def _run_dask(
        self, fn: Callable[..., Any], tasks: Iterator[tuple], done: Callable[[Any], None]
    ) -> None:
        from distributed import as_completed  # slow import: distributed
        from distributed.scheduler import KilledWorker

        client = self._dask()
        token = uuid.uuid4().hex[:12]  # keys unique per call: a scheduler may be shared
        window = INFLIGHT_PER_WORKER * max(self.parallelism, 1)
        counter = itertools.count()

        def submit(task: tuple) -> Any:
            return client.submit(fn, *task, pure=False, key=f"avo-task-{token}-{next(counter)}")

        first = [submit(t) for t in itertools.islice(tasks, window)]
        if not first:
            return
        queue = as_completed(first, with_results=True)
        live = set(first)
        try:
            for fut, res in queue:
                live.discard(fut)
                done(res)
                nxt = _next(tasks)
                if nxt is not None:
                    new = submit(nxt)
                    live.add(new)
                    queue.add(new)
        except KilledWorker as exc:
            killed = str(exc.args[0]) if exc.args else "its"
            raise ExecutorError(
                f"a task killed {killed} workers repeatedly", killed=killed
            ) from None
        finally:
            for f in live:
                f.cancel()
