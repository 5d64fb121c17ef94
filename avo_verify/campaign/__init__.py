"""Monte Carlo campaigns: a TOML spec, many noisy episodes per method, stored and summarised.

``avo-verify campaign SPEC --out DIR [--executor local|dask|dask://HOST:PORT] [--workers N]
[--chunk-size K] [--resume]`` runs :func:`run_campaign`. The spec's keys are documented in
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
  injection), :mod:`~avo_verify.campaign.throughput` (the benchmark),
  :mod:`~avo_verify.campaign.errors`.

Every public name of these modules is importable from ``avo_verify.campaign``.
"""

from .episodes import (
    MAX_PERTURB_ATTEMPTS,
    CampaignPlan,
    ChunkResult,
    PerturbConfig,
    episode_scenario,
    numba_cache_stats,
    perturb_scenario,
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
from .run import CampaignOutcome, default_chunk_size, run_campaign
from .spec import CampaignSpec, load_spec, parse_spec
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
from .throughput import BENCH_SPEC, measure_campaign_throughput

__all__ = [
    "BENCH_SPEC",
    "BOOL_METRICS",
    "CSV_NAME",
    "DB_NAME",
    "INT_METRICS",
    "KEY_COLUMNS",
    "MAX_PERTURB_ATTEMPTS",
    "MAX_POOL_RESTARTS",
    "SCHEMA_VERSION",
    "SUMMARY_NAME",
    "CampaignError",
    "CampaignOutcome",
    "CampaignPlan",
    "CampaignSpec",
    "CampaignStore",
    "ChunkResult",
    "Executor",
    "ExecutorError",
    "PerturbConfig",
    "SpecError",
    "default_chunk_size",
    "default_workers",
    "deterministic_columns",
    "episode_scenario",
    "load_spec",
    "measure_campaign_throughput",
    "metric_columns",
    "numba_cache_stats",
    "parse_executor",
    "parse_spec",
    "perturb_scenario",
    "read_episodes_csv",
    "run_campaign",
    "run_chunk",
    "simulate_chunk",
    "single_threaded_children",
    "summarize",
    "summarize_method",
    "write_episodes_csv",
    "write_summary_json",
]
