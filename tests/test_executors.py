"""The one executor: same results on every kind, a persistent pool, restarts after a real
worker death, and a clear error when workers keep dying."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from executor_tasks import always_die, die_once, fail, pid, square_plus

from avo_verify.campaign import (
    MAX_POOL_RESTARTS,
    CampaignError,
    Executor,
    ExecutorError,
    default_workers,
    parse_executor,
)

TASKS = [(i, 3 * i) for i in range(12)]
EXPECTED = [i * i + 3 * i for i in range(12)]


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "workers"), [("serial", None), ("local", 2), ("dask", 2)])
def test_map_gives_the_same_results_in_task_order_on_every_kind(kind, workers):
    with Executor(kind, workers) as ex:
        assert ex.map(square_plus, TASKS) == EXPECTED
        got: list[int] = []
        ex.run(square_plus, TASKS, got.append)  # completion order: a permutation
        assert sorted(got) == sorted(EXPECTED)
        # a second call on the same pool or cluster gets its own results (Dask keys are
        # unique per call, so nothing of the first call is reused)
        assert ex.map(square_plus, [(t[0], 1) for t in TASKS]) == [i * i + 1 for i in range(12)]


def test_the_local_pool_persists_across_calls():
    with Executor("local", 1) as ex:
        first = set(ex.map(pid, [(i,) for i in range(3)]))
        second = set(ex.map(pid, [(i,) for i in range(3)]))
    assert len(first) == 1 and first == second and os.getpid() not in first


def test_a_dead_worker_restarts_the_pool_and_every_unfinished_task_runs(tmp_path: Path):
    marker = tmp_path / "died"
    with Executor("local", 2) as ex:
        out = ex.map(die_once, [(str(marker), i) for i in range(6)])
    assert marker.exists()  # a worker really called os._exit
    assert out == list(range(6))


def test_workers_that_keep_dying_are_an_executor_error():
    with Executor("local", 1) as ex, pytest.raises(ExecutorError, match="died") as err:
        ex.map(always_die, [(0,), (1,)])
    assert err.value.restarts == MAX_POOL_RESTARTS + 1 and err.value.unfinished == 2
    assert isinstance(err.value, CampaignError)  # the CLI's exit-2 path


@pytest.mark.parametrize("kind", ["serial", "local"])
def test_an_exception_in_a_task_propagates(kind):
    with Executor(kind, 1) as ex, pytest.raises(ZeroDivisionError, match="task"):
        ex.map(fail, [(1,), (2,)])


def test_executor_names_and_worker_counts():
    assert parse_executor("local") == ("local", None)
    assert parse_executor("dask://10.0.0.1:8786") == ("dask", "tcp://10.0.0.1:8786")
    for bad in ("dask://", "threads", ""):
        with pytest.raises(ExecutorError, match="--executor"):
            parse_executor(bad)
    with pytest.raises(ExecutorError, match="--workers"):
        Executor("local", 0)
    assert Executor("serial").parallelism == 1
    assert Executor("local").parallelism == default_workers() >= 1
