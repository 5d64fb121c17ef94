"""Campaign storage: the SQLite store, ``episodes.csv`` and ``summary.json``.

``DIR/campaign.sqlite`` (journal mode WAL, ``synchronous = FULL``) holds

- ``meta(key, value)``: the spec text and its canonical form, the resolved scenario, the
  seed, the package versions (python, numpy, scipy, numba, avo-verify) and the start time
  (UTC, ISO 8601), written once when the campaign is created;
- ``episodes``: one row per finished (method, episode), primary key ``(method, episode)``, so
  a duplicate is impossible: columns ``method``, ``episode``, ``seed`` and every metric
  (:func:`metric_columns`);
- ``chunks``: one row per finished chunk (which episodes and methods, the worker, its wall
  time and its numba cache misses), for diagnosis only.

The parent process writes the rows of one chunk in one transaction, so a ``kill -9`` loses at
most the chunks in flight and a resume never sees half a chunk.

``DIR/episodes.csv`` has the same columns, ordered by the spec's method order and then by
episode; floats are written with ``repr`` (they read back to the same double), booleans as
``0``/``1`` and NaN (for example ``time_to_goal`` of an episode that did not reach the goal)
as an empty field. Columns ending in ``_wall`` are wall-clock measurements; every other column
is deterministic (the same spec gives the same values on any executor, worker count and chunk
size).

``DIR/summary.json`` is :func:`avo_verify.campaign.summary.summarize` of the stored rows,
written by :func:`write_summary_json`.
"""

from __future__ import annotations

import csv
import json
import math
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Self

import numpy as np

from ..jsonio import atomic_write_text, json_ready
from ..outpaths import atomic_writer
from ..simulator import METRIC_NAMES, WALL_METRIC_NAMES

__all__ = [
    "BOOL_METRICS",
    "CSV_NAME",
    "DB_NAME",
    "INT_METRICS",
    "KEY_COLUMNS",
    "SUMMARY_NAME",
    "CampaignStore",
    "deterministic_columns",
    "metric_columns",
    "read_episodes_csv",
    "write_episodes_csv",
    "write_summary_json",
]

DB_NAME = "campaign.sqlite"
CSV_NAME = "episodes.csv"
SUMMARY_NAME = "summary.json"
SCHEMA_VERSION = "1"

KEY_COLUMNS: tuple[str, ...] = ("method", "episode", "seed")
"""``method`` (name as in the spec), ``episode`` (index), ``seed`` (the campaign seed: the
episode's random numbers come from ``SeedSequence([seed, episode])``)."""

BOOL_METRICS = frozenset({"collided", "violated", "reached_goal"})
INT_METRICS = frozenset(
    {
        "min_separation_obstacle",
        "mode_switches",
        "steps",
        "solver_failures",
        "fallback_steps",
        "slack_steps",
    }
)


def metric_columns(n_obstacles: int) -> tuple[str, ...]:
    """The metric columns of a campaign with ``n_obstacles`` obstacles, in file order.

    ``METRIC_NAMES``, then ``obs{i}_min_separation`` (m, the continuous minimum distance to
    obstacle ``i``), then the wall-clock ``WALL_METRIC_NAMES``.
    """
    per_obs = tuple(f"obs{i}_min_separation" for i in range(n_obstacles))
    return (*METRIC_NAMES, *per_obs, *WALL_METRIC_NAMES)


def deterministic_columns(columns: Iterable[str]) -> list[str]:
    """The columns that do not end in ``_wall``."""
    return [c for c in columns if not c.endswith("_wall")]


def _sql_type(col: str) -> str:
    return "INTEGER" if col in BOOL_METRICS or col in INT_METRICS else "REAL"


def _py(col: str, v: Any) -> Any:
    """A metric value as the Python value stored (NaN as None)."""
    if col in BOOL_METRICS:
        return int(bool(v))
    if col in INT_METRICS:
        return int(v)
    f = float(v)
    return None if math.isnan(f) else f


class CampaignStore:
    """The SQLite store of one campaign directory.

    Use :meth:`create` for a new campaign and :meth:`open` to resume or read one. Every
    method that writes commits before it returns.
    """

    FILE = DB_NAME
    """The store's file name inside its directory."""

    def __init__(self, path: Path, conn: sqlite3.Connection, columns: tuple[str, ...]) -> None:
        self.path = path
        self._conn = conn
        self.columns = columns

    # ----------------------------------------------------------------- lifecycle
    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), timeout=60.0, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        return conn

    @classmethod
    def create(cls, directory: str | Path, n_obstacles: int, meta: Mapping[str, Any]) -> Self:
        """Create ``DIR/campaign.sqlite`` with its tables and the metadata.

        Parameters
        ----------
        directory : path
            The campaign directory (created if missing).
        n_obstacles : int
            Obstacles per episode (fixes the per-obstacle columns).
        meta : mapping
            Metadata; values that are not strings are stored as JSON.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / cls.FILE
        if path.exists():
            raise FileExistsError(path)
        columns = metric_columns(n_obstacles)
        conn = cls._connect(path)
        cols_sql = ",\n  ".join(f'"{c}" {_sql_type(c)}' for c in columns)
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        for sql in cls._tables(cols_sql):
            conn.execute(sql)
        rows = {
            "schema_version": SCHEMA_VERSION,
            "n_obstacles": str(int(n_obstacles)),
            "columns": json.dumps(list(columns)),
        }
        for k, v in meta.items():
            rows[k] = v if isinstance(v, str) else json.dumps(v)
        conn.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", sorted(rows.items()))
        conn.execute("COMMIT")
        return cls(path, conn, columns)

    @staticmethod
    def _tables(cols_sql: str) -> list[str]:
        """``CREATE TABLE`` statements of the rows and the chunk log (``cols_sql``: the metric
        columns' definitions)."""
        return [
            "CREATE TABLE episodes (\n  method TEXT NOT NULL,\n  episode INTEGER NOT NULL,\n"
            f"  seed INTEGER NOT NULL,\n  {cols_sql},\n  PRIMARY KEY (method, episode)\n"
            ") WITHOUT ROWID",
            "CREATE TABLE chunks (id INTEGER PRIMARY KEY AUTOINCREMENT, first_episode INTEGER,"
            " n_episodes INTEGER, methods TEXT, worker TEXT, wall_s REAL, cpu_s REAL,"
            " numba_cache_hits INTEGER, numba_cache_misses INTEGER, finished_at TEXT)",
        ]

    @classmethod
    def open(cls, directory: str | Path) -> Self:
        """Open an existing store (raises FileNotFoundError if there is none)."""
        path = Path(directory) / cls.FILE
        if not path.is_file():
            raise FileNotFoundError(path)
        conn = cls._connect(path)
        try:
            (cols,) = conn.execute("SELECT value FROM meta WHERE key = 'columns'").fetchone()
        except (sqlite3.DatabaseError, TypeError) as exc:
            conn.close()
            raise sqlite3.DatabaseError(f"{path}: not a {cls.__name__} ({exc})") from None
        return cls(path, conn, tuple(json.loads(cols)))

    def close(self) -> None:
        """Close the connection (checkpoints the WAL)."""
        self._conn.close()

    def __enter__(self) -> CampaignStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- metadata
    def meta(self) -> dict[str, str]:
        """All metadata as stored (strings; JSON where the value was not a string)."""
        return dict(self._conn.execute("SELECT key, value FROM meta").fetchall())

    def set_meta(self, key: str, value: Any) -> None:
        """Insert or replace one metadata entry (committed)."""
        v = value if isinstance(value, str) else json.dumps(value)
        self._conn.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, v))

    # ----------------------------------------------------------------- rows
    def done(self) -> set[tuple[str, int]]:
        """The stored ``(method, episode)`` pairs."""
        return {(m, int(e)) for m, e in self._conn.execute("SELECT method, episode FROM episodes")}

    def check_integrity(self) -> None:
        """Raise ``sqlite3.DatabaseError`` unless SQLite's ``PRAGMA quick_check`` finds the
        file sound (every page, index and row of the store read back) and the run that wrote
        it finished (``finished_at`` in ``meta``)."""
        problems = [r for (r,) in self._conn.execute("PRAGMA quick_check")]
        if problems != ["ok"]:
            raise sqlite3.DatabaseError(f"damaged: {'; '.join(problems[:3])}")
        if "finished_at" not in self.meta():
            raise sqlite3.DatabaseError("the run that wrote it did not finish (--resume it)")

    def done_between(self, methods: Sequence[str], lo: int, hi: int) -> set[tuple[str, int]]:
        """The stored ``(method, episode)`` pairs of ``methods`` with ``lo <= episode < hi``
        (one range of the primary key per method: the cost does not grow with the store)."""
        sql = "SELECT episode FROM episodes WHERE method = ? AND episode >= ? AND episode < ?"
        return {(m, int(e)) for m in methods for (e,) in self._conn.execute(sql, (m, lo, hi))}

    def count(self) -> int:
        """Number of stored rows."""
        return int(self._conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])

    def write_chunk(
        self,
        seed: int,
        results: Mapping[str, tuple[Sequence[int] | np.ndarray, Mapping[str, np.ndarray]]],
        *,
        log: Mapping[str, Any] | None = None,
    ) -> int:
        """Store the rows of one finished chunk in one transaction.

        Parameters
        ----------
        seed : int
            The campaign seed (the ``seed`` column).
        results : mapping
            ``method -> (episodes (n,), column -> array (n,))``.
        log : mapping, optional
            A ``chunks`` row (``first_episode``, ``n_episodes``, ``methods``, ``worker``,
            ``wall_s``, ``cpu_s``, ``numba_cache_hits``, ``numba_cache_misses``, ``finished_at``).

        Returns
        -------
        int
            Rows written. A row that already exists raises ``sqlite3.IntegrityError`` and
            the whole chunk is rolled back.
        """
        placeholders = ", ".join("?" for _ in range(len(KEY_COLUMNS) + len(self.columns)))
        names = ", ".join(f'"{c}"' for c in (*KEY_COLUMNS, *self.columns))
        rows = []
        for method, (episodes, cols) in results.items():
            arrays = [cols[c] for c in self.columns]
            for j, e in enumerate(episodes):
                rows.append(
                    (
                        method,
                        int(e),
                        int(seed),
                        *(_py(c, a[j]) for c, a in zip(self.columns, arrays, strict=True)),
                    )
                )
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany(f"INSERT INTO episodes ({names}) VALUES ({placeholders})", rows)
            if log is not None:
                keys = list(log)
                conn.execute(
                    f"INSERT INTO chunks ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                    [log[k] for k in keys],
                )
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return len(rows)

    def load(self, methods: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
        """All stored rows, ``method -> column -> array`` ordered by episode.

        Columns are ``episode``, ``seed`` and the metric columns; booleans as bool, integers
        as int64, floats as float64 with NaN for missing values.
        """
        out: dict[str, dict[str, np.ndarray]] = {}
        names = ", ".join(f'"{c}"' for c in ("episode", "seed", *self.columns))
        for m in methods:
            rows = self._conn.execute(
                f"SELECT {names} FROM episodes WHERE method = ? ORDER BY episode", (m,)
            ).fetchall()
            cols = list(zip(*rows, strict=True)) if rows else [()] * (2 + len(self.columns))
            d: dict[str, np.ndarray] = {}
            for c, vals in zip(("episode", "seed", *self.columns), cols, strict=True):
                d[c] = _column_array(c, vals)
            out[m] = d
        return out

    def chunk_log(self) -> list[dict[str, Any]]:
        """The ``chunks`` rows, oldest first."""
        cur = self._conn.execute("SELECT * FROM chunks ORDER BY id")
        keys = [d[0] for d in cur.description]
        return [dict(zip(keys, r, strict=True)) for r in cur.fetchall()]


def _column_array(col: str, vals: Sequence[Any]) -> np.ndarray:
    if col in ("episode", "seed") or col in INT_METRICS:
        return np.asarray(vals, dtype=np.int64).reshape(len(vals))
    if col in BOOL_METRICS:
        return np.asarray(vals, dtype=np.int64).reshape(len(vals)).astype(bool)
    return np.asarray([np.nan if v is None else v for v in vals], dtype=float).reshape(len(vals))


# --------------------------------------------------------------------------- CSV


def _csv_cell(col: str, v: Any) -> str:
    if v is None:
        return ""
    if col in BOOL_METRICS or col in INT_METRICS or col in ("episode", "seed"):
        return str(int(v))
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def write_episodes_csv(store: CampaignStore, path: str | Path, methods: Sequence[str]) -> int:
    """Write ``episodes.csv`` from the store (atomically, streamed row by row: memory does
    not grow with the rows); returns the number of rows."""
    names = ", ".join(f'"{c}"' for c in (*KEY_COLUMNS, *store.columns))
    n = 0
    with atomic_writer(path) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow([*KEY_COLUMNS, *store.columns])
        for m in methods:
            cur = store._conn.execute(
                f"SELECT {names} FROM episodes WHERE method = ? ORDER BY episode", (m,)
            )
            cols = (*KEY_COLUMNS, *store.columns)
            for row in cur:
                w.writerow([_csv_cell(c, v) for c, v in zip(cols, row, strict=True)])
                n += 1
    return n


def read_episodes_csv(
    path: str | Path, text_columns: Sequence[str] = ()
) -> dict[str, dict[str, np.ndarray]]:
    """Read ``episodes.csv`` back as ``method -> column -> array`` (in file order).

    Empty fields become NaN; boolean and integer columns come back as bool and int64, the
    ``text_columns`` (a study's ``scenario``) as str.
    """
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        cols = [c for c in (reader.fieldnames or []) if c != "method"]
        raw: dict[str, dict[str, list[str]]] = {}
        for row in reader:
            d = raw.setdefault(row["method"], {c: [] for c in cols})
            for c in cols:
                d[c].append(row[c])
    out: dict[str, dict[str, np.ndarray]] = {}
    for m, d in raw.items():
        out[m] = {}
        for c, vals in d.items():
            if c in text_columns:
                out[m][c] = np.array(vals, dtype=str)
            elif c in ("episode", "seed") or c in INT_METRICS:
                out[m][c] = np.array([int(v) for v in vals], dtype=np.int64)
            elif c in BOOL_METRICS:
                out[m][c] = np.array([v == "1" for v in vals], dtype=bool)
            else:
                out[m][c] = np.array([float(v) if v else np.nan for v in vals], dtype=float)
    return out


def write_summary_json(summary: Mapping[str, Any], path: str | Path) -> None:
    """Write ``summary.json`` atomically (strict JSON: non-finite numbers become null)."""
    text = json.dumps(json_ready(summary), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)
