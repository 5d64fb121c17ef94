"""Strict JSON output: the one cleaner of documents before ``json.dumps``, and atomic writes.

``metrics.json`` (:mod:`avo_verify.runner`) and ``summary.json``
(:mod:`avo_verify.campaign.storage`) go through :func:`json_ready`, so a NaN or an infinity
becomes ``null`` (strict JSON has neither) and NumPy scalars and paths become plain values;
``summary.json`` is written by :func:`atomic_write_text` (:mod:`avo_verify.outpaths`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .outpaths import atomic_write_text  # the one atomic writer, re-exported here

__all__ = ["atomic_write_text", "json_ready"]


def json_ready(obj: Any) -> Any:
    """``obj`` with non-finite floats as ``None``, NumPy scalars as Python scalars, paths as
    strings, mapping keys as strings and tuples as lists (recursively)."""
    if isinstance(obj, Mapping):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj
