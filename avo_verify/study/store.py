"""The one SQLite store of a study: ``DIR/study.sqlite``.

Tables (journal mode WAL, ``synchronous = FULL``, as the campaign store):

- ``meta(key, value)``: the spec text, its canonical form (the resume check), the seed, the
  package versions and the start time, written once when the study is created;
- ``points(point, scenario, grid_values)``: the grid (``grid_values`` is JSON ``{key: value}``);
- ``episodes``: one row per finished (point, method, episode), primary key
  ``(point, method, episode)`` (a duplicate is impossible), with ``seed`` and every metric
  column of the campaign store (:func:`avo_verify.campaign.metric_columns` for the largest
  obstacle count of the grid; a point with fewer obstacles stores NULL in the columns it
  lacks);
- ``chunks``: one row per finished chunk, for diagnosis.

The parent writes each finished chunk in one transaction, so a ``kill -9`` at any moment loses
at most the chunks in flight and a resume never sees half a chunk.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..campaign.storage import KEY_COLUMNS, _column_array, _csv_cell, _py, _sql_type, metric_columns

__all__ = ["STUDY_DB_NAME", "StudyStore"]

STUDY_DB_NAME = "study.sqlite"
SCHEMA_VERSION = "1"


class StudyStore:
    """The SQLite store of one study directory (:meth:`create` or :meth:`open`)."""

    def __init__(self, path: Path, conn: sqlite3.Connection, columns: tuple[str, ...]) -> None:
        self.path = path
        self._conn = conn
        self.columns = columns

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), timeout=60.0, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        return conn

    @classmethod
    def create(
        cls,
        directory: str | Path,
        n_obstacles: int,
        points: Sequence[tuple[str, Mapping[str, float]]],
        meta: Mapping[str, Any],
    ) -> StudyStore:
        """Create ``DIR/study.sqlite`` with its grid and metadata, in one transaction.

        Parameters
        ----------
        directory : path
            The study directory (created if missing).
        n_obstacles : int
            The largest obstacle count of the grid (fixes the per-obstacle columns).
        points : sequence
            ``(scenario label, {sweep key: value})`` per grid point, in grid order.
        meta : mapping
            Metadata; values that are not strings are stored as JSON.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / STUDY_DB_NAME
        if path.exists():
            raise FileExistsError(path)
        columns = metric_columns(n_obstacles)
        conn = cls._connect(path)
        cols_sql = ",\n  ".join(f'"{c}" {_sql_type(c)}' for c in columns)
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        conn.execute(
            "CREATE TABLE points (point INTEGER PRIMARY KEY, scenario TEXT NOT NULL,"
            " grid_values TEXT NOT NULL)"
        )
        conn.execute(
            "CREATE TABLE episodes (\n  point INTEGER NOT NULL,\n  method TEXT NOT NULL,\n"
            f"  episode INTEGER NOT NULL,\n  seed INTEGER NOT NULL,\n  {cols_sql},\n"
            "  PRIMARY KEY (point, method, episode)\n) WITHOUT ROWID"
        )
        conn.execute(
            "CREATE TABLE chunks (id INTEGER PRIMARY KEY AUTOINCREMENT, point INTEGER,"
            " first_episode INTEGER, n_episodes INTEGER, methods TEXT, worker TEXT, wall_s REAL,"
            " cpu_s REAL, numba_cache_hits INTEGER, numba_cache_misses INTEGER,"
            " finished_at TEXT)"
        )
        conn.executemany(
            "INSERT INTO points (point, scenario, grid_values) VALUES (?, ?, ?)",
            [(i, s, json.dumps(dict(v))) for i, (s, v) in enumerate(points)],
        )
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

    @classmethod
    def open(cls, directory: str | Path) -> StudyStore:
        """Open an existing study store (FileNotFoundError if there is none;
        ``sqlite3.DatabaseError`` if the file is not a complete study store)."""
        path = Path(directory) / STUDY_DB_NAME
        if not path.is_file():
            raise FileNotFoundError(path)
        conn = cls._connect(path)
        try:
            (cols,) = conn.execute("SELECT value FROM meta WHERE key = 'columns'").fetchone()
        except (sqlite3.DatabaseError, TypeError) as exc:
            conn.close()
            raise sqlite3.DatabaseError(f"{path}: not a study store ({exc})") from None
        return cls(path, conn, tuple(json.loads(cols)))

    def close(self) -> None:
        """Close the connection (checkpoints the WAL)."""
        self._conn.close()

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def meta(self) -> dict[str, str]:
        """All metadata as stored."""
        return dict(self._conn.execute("SELECT key, value FROM meta").fetchall())

    def set_meta(self, key: str, value: Any) -> None:
        """Insert or replace one metadata entry (committed)."""
        v = value if isinstance(value, str) else json.dumps(value)
        self._conn.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, v))

    def done(self) -> set[tuple[int, str, int]]:
        """The stored ``(point, method, episode)`` triples."""
        cur = self._conn.execute("SELECT point, method, episode FROM episodes")
        return {(int(p), m, int(e)) for p, m, e in cur}

    def count(self) -> int:
        """Number of stored episode rows."""
        return int(self._conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])

    def write_chunk(
        self,
        point: int,
        seed: int,
        results: Mapping[str, tuple[Sequence[int], Mapping[str, np.ndarray]]],
        log: Mapping[str, Any] | None = None,
    ) -> int:
        """Store the rows of one finished chunk of grid point ``point`` in one transaction.

        ``results`` is ``method -> (episodes, column -> array)``; a column a point lacks
        (an obstacle it does not have) is stored as NULL. Returns the rows written; a row
        that exists already raises ``sqlite3.IntegrityError`` and the chunk is rolled back.
        """
        names = ", ".join(f'"{c}"' for c in ("point", *KEY_COLUMNS, *self.columns))
        marks = ", ".join("?" for _ in range(1 + len(KEY_COLUMNS) + len(self.columns)))
        rows = []
        for method, (episodes, cols) in results.items():
            arrays = [cols.get(c) for c in self.columns]
            for j, e in enumerate(episodes):
                vals = (
                    None if a is None else _py(c, a[j])
                    for c, a in zip(self.columns, arrays, strict=True)
                )
                rows.append((int(point), method, int(e), int(seed), *vals))
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany(f"INSERT INTO episodes ({names}) VALUES ({marks})", rows)
            if log is not None:
                keys = ["point", *log]
                conn.execute(
                    f"INSERT INTO chunks ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                    [int(point), *log.values()],
                )
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return len(rows)

    def load_point(
        self, point: int, methods: Sequence[str], columns: Sequence[str] | None = None
    ) -> dict[str, dict[str, np.ndarray]]:
        """One grid point's rows, ``method -> column -> array`` ordered by episode, as
        :meth:`avo_verify.campaign.CampaignStore.load` returns a campaign's (``columns``:
        the metric columns to read, default all)."""
        cols = tuple(columns) if columns is not None else self.columns
        names = ", ".join(f'"{c}"' for c in ("episode", "seed", *cols))
        out: dict[str, dict[str, np.ndarray]] = {}
        for m in methods:
            rows = self._conn.execute(
                f"SELECT {names} FROM episodes WHERE point = ? AND method = ? ORDER BY episode",
                (int(point), m),
            ).fetchall()
            vals = list(zip(*rows, strict=True)) if rows else [()] * (2 + len(cols))
            out[m] = {
                c: _column_array(c, v)
                for c, v in zip(("episode", "seed", *cols), vals, strict=True)
            }
        return out

    def csv_rows(self, point: int, methods: Sequence[str]) -> list[list[str]]:
        """One point's ``episodes.csv`` cells (method order, then episode): ``method``,
        ``episode``, ``seed`` and the metric columns, formatted as campaigns write them."""
        names = ", ".join(f'"{c}"' for c in (*KEY_COLUMNS, *self.columns))
        cols = (*KEY_COLUMNS, *self.columns)
        out = []
        for m in methods:
            cur = self._conn.execute(
                f"SELECT {names} FROM episodes WHERE point = ? AND method = ? ORDER BY episode",
                (int(point), m),
            )
            out.extend([_csv_cell(c, v) for c, v in zip(cols, row, strict=True)] for row in cur)
        return out

    def chunk_log(self) -> list[dict[str, Any]]:
        """The ``chunks`` rows, oldest first."""
        cur = self._conn.execute("SELECT * FROM chunks ORDER BY id")
        keys = [d[0] for d in cur.description]
        return [dict(zip(keys, r, strict=True)) for r in cur.fetchall()]
