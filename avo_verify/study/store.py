"""The one SQLite store of a study: ``DIR/study.sqlite``.

A :class:`~avo_verify.campaign.CampaignStore` (same connection settings -- WAL,
``synchronous = FULL`` -- same metadata table, chunk log and metric columns) whose rows carry
their grid point:

- ``meta(key, value)``: the spec text, its canonical form (the resume check), the grid
  (``points``: ``[{"scenario", "values"}]`` in grid order), the seed, the package versions
  and the start time, written with the tables in one transaction;
- ``episodes``: one row per finished (point, method, episode), primary key
  ``(point, method, episode)`` (a duplicate is impossible), with ``seed`` and every metric
  column of :func:`avo_verify.campaign.metric_columns` for the largest obstacle count of the
  grid (a point with fewer obstacles stores NULL in the columns it lacks);
- ``chunks``: one row per finished chunk (with its ``point``), for diagnosis.

The parent writes each finished chunk in one transaction, so a ``kill -9`` at any moment loses
at most the chunks in flight and a resume never sees half a chunk.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..campaign import KEY_COLUMNS, CampaignStore
from ..campaign.storage import column_array, csv_cell, sql_value

__all__ = ["STUDY_DB_NAME", "StudyStore"]

STUDY_DB_NAME = "study.sqlite"


class StudyStore(CampaignStore):
    """The store of one study directory (:meth:`create` with the study's metadata, or
    :meth:`open`)."""

    FILE = STUDY_DB_NAME

    @staticmethod
    def _tables(cols_sql: str) -> list[str]:
        return [
            "CREATE TABLE episodes (\n  point INTEGER NOT NULL,\n  method TEXT NOT NULL,\n"
            f"  episode INTEGER NOT NULL,\n  seed INTEGER NOT NULL,\n  {cols_sql},\n"
            "  PRIMARY KEY (point, method, episode)\n) WITHOUT ROWID",
            "CREATE TABLE chunks (id INTEGER PRIMARY KEY AUTOINCREMENT, point INTEGER,"
            " first_episode INTEGER, n_episodes INTEGER, methods TEXT, worker TEXT, wall_s REAL,"
            " cpu_s REAL, numba_cache_hits INTEGER, numba_cache_misses INTEGER,"
            " finished_at TEXT)",
        ]

    def done(self) -> set[tuple[int, str, int]]:  # type: ignore[override]  # keyed by point too
        """The stored ``(point, method, episode)`` triples."""
        cur = self._conn.execute("SELECT point, method, episode FROM episodes")
        return {(int(p), m, int(e)) for p, m, e in cur}

    def write_point_chunk(
        self,
        point: int,
        seed: int,
        results: Mapping[str, tuple[Sequence[int] | np.ndarray, Mapping[str, np.ndarray]]],
        log: Mapping[str, Any],
    ) -> int:
        """Store the rows of one finished chunk of grid point ``point`` in one transaction.

        ``results`` is ``method -> (episodes, column -> array)``; a column the point lacks
        (an obstacle it does not have) is stored as NULL; ``log`` is the chunk's row
        (:meth:`avo_verify.campaign.ChunkResult.log_row`). Returns the rows written; a row
        that exists already raises ``sqlite3.IntegrityError`` and the chunk is rolled back.
        """
        names = ", ".join(f'"{c}"' for c in ("point", *KEY_COLUMNS, *self.columns))
        marks = ", ".join("?" for _ in range(1 + len(KEY_COLUMNS) + len(self.columns)))
        rows = []
        for method, (episodes, cols) in results.items():
            arrays = [cols.get(c) for c in self.columns]
            for j, e in enumerate(episodes):
                vals = (
                    None if a is None else sql_value(c, a[j])
                    for c, a in zip(self.columns, arrays, strict=True)
                )
                rows.append((int(point), method, int(e), int(seed), *vals))
        keys = ["point", *log]
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany(f"INSERT INTO episodes ({names}) VALUES ({marks})", rows)
            conn.execute(
                f"INSERT INTO chunks ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})",
                [int(point), *log.values()],
            )
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return len(rows)

    def load_point(self, point: int, methods: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
        """One grid point's rows, ``method -> column -> array`` ordered by episode, typed as
        :meth:`avo_verify.campaign.CampaignStore.load` types a campaign's."""
        names = ", ".join(f'"{c}"' for c in ("episode", "seed", *self.columns))
        out: dict[str, dict[str, np.ndarray]] = {}
        for m in methods:
            rows = self._conn.execute(
                f"SELECT {names} FROM episodes WHERE point = ? AND method = ? ORDER BY episode",
                (int(point), m),
            ).fetchall()
            vals = list(zip(*rows, strict=True)) if rows else [()] * (2 + len(self.columns))
            cols = ("episode", "seed", *self.columns)
            out[m] = {c: column_array(c, v) for c, v in zip(cols, vals, strict=True)}
        return out

    def csv_rows(self, point: int, methods: Sequence[str]) -> list[list[str]]:
        """One point's ``episodes.csv`` cells (method order, then episode): ``method``,
        ``episode``, ``seed`` and the metric columns, formatted as campaigns write them."""
        cols = (*KEY_COLUMNS, *self.columns)
        names = ", ".join(f'"{c}"' for c in cols)
        out: list[list[str]] = []
        for m in methods:
            cur = self._conn.execute(
                f"SELECT {names} FROM episodes WHERE point = ? AND method = ? ORDER BY episode",
                (int(point), m),
            )
            out.extend([csv_cell(c, v) for c, v in zip(cols, row, strict=True)] for row in cur)
        return out
