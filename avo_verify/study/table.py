"""``study.csv``: one row per grid point and method, computed from the points' campaign summaries.

Columns (a contract, in this order): ``method``; one column per swept key, named
by the key (``noise.position_sigma``); ``scenario``; ``episodes``; ``violations``,
``violation_rate``, ``violation_ci_low``, ``violation_ci_high``; ``collisions``,
``collision_rate``, ``collision_ci_low``, ``collision_ci_high``; ``success_rate``;
``min_separation_min``, ``min_separation_p05``, ``min_separation_median`` (m);
``time_to_goal_median`` (s, episodes that reached the goal); ``path_efficiency_median``; the
severity ``violation_depth_mean``, ``violation_depth_max`` (m), ``time_inside_cs_mean`` (s),
``cpa_relative_speed_median`` (m/s) and ``ttc_min_min`` (s, the smallest over the episodes on
a collision course; empty when none was); and the wall-clock columns
``step_compute_us_median_wall`` and ``step_compute_us_p99_wall`` (us per step: the median
over the point's episodes of each episode's median and 99th percentile).

The intervals are the two-sided Clopper-Pearson intervals at the study's confidence of the
point's campaign summary (:func:`avo_verify.campaign.summarize`, through
:func:`avo_verify.stats.clopper_pearson`). Floats are written with ``repr`` (they read back
to the same double); a missing value (no episode reached the goal) is an empty field.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..campaign import read_episodes_csv
from ..jsonio import atomic_write_text

__all__ = [
    "STUDY_CSV_NAME",
    "WALL_COLUMNS",
    "read_study_csv",
    "read_study_episodes_csv",
    "study_columns",
    "study_row",
    "write_study_csv",
]

STUDY_CSV_NAME = "study.csv"
_RATE_COLUMNS = (
    "episodes",
    "violations",
    "violation_rate",
    "violation_ci_low",
    "violation_ci_high",
    "collisions",
    "collision_rate",
    "collision_ci_low",
    "collision_ci_high",
    "success_rate",
    "min_separation_min",
    "min_separation_p05",
    "min_separation_median",
    "time_to_goal_median",
    "path_efficiency_median",
    "violation_depth_mean",
    "violation_depth_max",
    "time_inside_cs_mean",
    "cpa_relative_speed_median",
    "ttc_min_min",
)
WALL_COLUMNS = ("step_compute_us_median_wall", "step_compute_us_p99_wall")
_INT_COLUMNS = frozenset({"episodes", "violations", "collisions"})


def study_columns(keys: Sequence[str]) -> list[str]:
    """The header of ``study.csv`` for the swept ``keys``."""
    return ["method", *keys, "scenario", *_RATE_COLUMNS, *WALL_COLUMNS]


def _get(d: Mapping[str, Any] | None, key: str) -> Any:
    return None if not d else d.get(key)


def study_row(method: str, grid: Mapping[str, Any], s: Mapping[str, Any]) -> dict[str, Any]:
    """One row from a method's campaign summary ``s`` (``summary["methods"][method]``) and the
    point's grid columns ``grid`` (``{key: value, ..., "scenario": label}``)."""
    return {
        "method": method,
        **grid,
        "episodes": s["episodes"],
        "violations": s["violations"],
        "violation_rate": s["violation_rate"],
        "violation_ci_low": s["violation_ci"][0],
        "violation_ci_high": s["violation_ci"][1],
        "collisions": s["collisions"],
        "collision_rate": s["collision_rate"],
        "collision_ci_low": s["collision_ci"][0],
        "collision_ci_high": s["collision_ci"][1],
        "success_rate": s["success_rate"],
        "min_separation_min": _get(s.get("min_separation"), "min"),
        "min_separation_p05": _get(s.get("min_separation"), "p05"),
        "min_separation_median": _get(s.get("min_separation"), "median"),
        "time_to_goal_median": _get(s.get("time_to_goal"), "median"),
        "path_efficiency_median": _get(s.get("path_efficiency"), "median"),
        "violation_depth_mean": _get(s.get("violation_depth"), "mean"),
        "violation_depth_max": _get(s.get("violation_depth"), "max"),
        "time_inside_cs_mean": _get(s.get("time_inside_cs"), "mean"),
        "cpa_relative_speed_median": _get(s.get("cpa_relative_speed"), "median"),
        "ttc_min_min": _get(s.get("ttc_min"), "min"),
        **{c: _get(s.get(c), "median") for c in WALL_COLUMNS},
    }


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def write_study_csv(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], path: Path) -> None:
    """Write ``study.csv`` atomically (the rows in the given order)."""
    cols = study_columns(keys)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r[c]) for c in cols])
    atomic_write_text(path, buf.getvalue())


def read_study_csv(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """``(header, rows)`` of a ``study.csv``: counts as int, the other numbers as float (empty
    fields as NaN), ``method`` and ``scenario`` as str."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = list(reader.fieldnames or [])
        rows = []
        for raw in reader:
            row: dict[str, Any] = {}
            for c, v in raw.items():
                if c in ("method", "scenario"):
                    row[c] = v
                elif c in _INT_COLUMNS:
                    row[c] = int(v)
                else:
                    row[c] = float(v) if v else math.nan
            rows.append(row)
    return header, rows


def read_study_episodes_csv(path: str | Path) -> dict[str, dict[str, Any]]:
    """A study's ``episodes.csv`` as ``method -> column -> array`` in file order, typed as
    :func:`avo_verify.campaign.read_episodes_csv` types a campaign's (``scenario`` as str)."""
    return read_episodes_csv(path, text_columns=("scenario",))
