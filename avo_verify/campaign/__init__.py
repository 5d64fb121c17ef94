"""Monte Carlo campaigns: a TOML spec, many noisy episodes per method, stored and summarised.

``avo-verify campaign SPEC --out DIR [--executor auto|local|dask|dask://HOST:PORT|serial]
[--workers N] [--chunk-size K] [--resume]`` runs :func:`run_campaign` (``auto``, the default:
:func:`choose_executor`). The spec's keys are documented in
``docs/campaign-spec.md`` (``examples/campaign.toml`` is a commented example).

Modules, one concept each:

- :mod:`~avo_verify.campaign.spec`: the spec file, validated (:class:`CampaignSpec`);
- :mod:`~avo_verify.campaign.episodes`: the seeding rule, the per-episode perturbation
  (:class:`PerturbConfig`) and chunks of episodes (:func:`run_chunk`,
  :func:`simulate_chunk`);
- :mod:`~avo_verify.campaign.executors`: the one executor (:class:`Executor`: local process
  pool, Dask, serial);
- :mod:`~avo_verify.campaign.run`: :func:`run_campaign`, resume and the output files;
- :mod:`~avo_verify.campaign.storage`: the SQLite store and ``episodes.csv``;
- :mod:`~avo_verify.campaign.summary`: the statistics of ``summary.json``;
- :mod:`~avo_verify.campaign.progress`, :mod:`~avo_verify.campaign.faults` (test-only fault
  injection), :mod:`~avo_verify.campaign.errors`; the throughput benchmark is
  :mod:`avo_verify.bench.campaign`.

The public names are in ``__all__``; the package's other modules import the rest from here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names, for type checkers and IDEs
    from .episodes import (
        MAX_PERTURB_ATTEMPTS,
        CampaignPlan,
        ChunkResult,
        PerturbConfig,
        episode_scenario,
        numba_cache_stats,
        perturb_scenario,
        perturbed_by,
        run_chunk,
        simulate_chunk,
    )
    from .errors import CampaignError, ExecutorError, SpecError
    from .executors import (
        MAX_POOL_RESTARTS,
        Executor,
        default_workers,
        parse_executor,
        single_threaded_children,
    )
    from .run import (
        COMPILED_METHODS,
        SERIAL_MAX_RUNS,
        CampaignOutcome,
        choose_executor,
        default_chunk_size,
        run_campaign,
    )
    from .spec import CampaignSpec, load_spec, parse_spec, resolve_scenario_ref
    from .storage import (
        BOOL_METRICS,
        CSV_NAME,
        DB_NAME,
        INT_METRICS,
        KEY_COLUMNS,
        SCHEMA_VERSION,
        SUMMARY_NAME,
        CampaignStore,
        deterministic_columns,
        metric_columns,
        read_episodes_csv,
        write_episodes_csv,
        write_summary_json,
    )
    from .summary import summarize, summarize_method

_SUBMODULE = {
    "MAX_PERTURB_ATTEMPTS": "episodes",
    "CampaignPlan": "episodes",
    "ChunkResult": "episodes",
    "PerturbConfig": "episodes",
    "episode_scenario": "episodes",
    "numba_cache_stats": "episodes",
    "perturb_scenario": "episodes",
    "perturbed_by": "episodes",
    "run_chunk": "episodes",
    "simulate_chunk": "episodes",
    "CampaignError": "errors",
    "ExecutorError": "errors",
    "SpecError": "errors",
    "MAX_POOL_RESTARTS": "executors",
    "Executor": "executors",
    "default_workers": "executors",
    "parse_executor": "executors",
    "single_threaded_children": "executors",
    "COMPILED_METHODS": "run",
    "SERIAL_MAX_RUNS": "run",
    "CampaignOutcome": "run",
    "choose_executor": "run",
    "default_chunk_size": "run",
    "run_campaign": "run",
    "CampaignSpec": "spec",
    "load_spec": "spec",
    "parse_spec": "spec",
    "resolve_scenario_ref": "spec",
    "BOOL_METRICS": "storage",
    "CSV_NAME": "storage",
    "DB_NAME": "storage",
    "INT_METRICS": "storage",
    "KEY_COLUMNS": "storage",
    "SCHEMA_VERSION": "storage",
    "SUMMARY_NAME": "storage",
    "CampaignStore": "storage",
    "deterministic_columns": "storage",
    "metric_columns": "storage",
    "read_episodes_csv": "storage",
    "write_episodes_csv": "storage",
    "write_summary_json": "storage",
    "summarize": "summary",
    "summarize_method": "summary",
}
"""Where each public name lives: imported on first use (PEP 562), so that a worker that
unpickles :func:`run_chunk` imports the episodes and the simulator, not the summary's
``scipy.stats`` (a large share of a worker's start-up), SQLite or the benchmark."""


__all__ = [
    "CampaignError",
    "CampaignOutcome",
    "CampaignSpec",
    "CampaignStore",
    "Executor",
    "ExecutorError",
    "PerturbConfig",
    "SpecError",
    "load_spec",
    "parse_spec",
    "read_episodes_csv",
    "run_campaign",
    "summarize",
]
"""What a user calls. The other names of :data:`_SUBMODULE` are the package's own plumbing
(seeding, chunks, storage internals, benchmark helpers): importable, but not the public surface."""


def __getattr__(name: str) -> object:
    """``avo_verify.campaign.NAME``, imported from its submodule on first use."""
    try:
        module = _SUBMODULE[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    import importlib  # lazy: the submodules (see _SUBMODULE)

    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_SUBMODULE])
