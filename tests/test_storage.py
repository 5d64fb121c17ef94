"""Campaign storage: SQLite rows, episodes.csv round trip, summary.json numbers."""

from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from avo_verify.campaign import (
    BOOL_METRICS,
    DB_NAME,
    INT_METRICS,
    CampaignStore,
    deterministic_columns,
    metric_columns,
    read_episodes_csv,
    summarize,
    write_episodes_csv,
    write_summary_json,
)
from avo_verify.simulator import METRIC_NAMES, WALL_METRIC_NAMES
from avo_verify.stats import (
    clopper_pearson,
    clopper_pearson_upper,
    holm,
    mcnemar_exact,
    wilcoxon_paired,
    zero_failure_upper_bound,
)


def fake_columns(rng: np.random.Generator, n: int, m: int = 2) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {}
    for c in metric_columns(m):
        if c in BOOL_METRICS:
            cols[c] = rng.random(n) < 0.3
        elif c in INT_METRICS:
            cols[c] = rng.integers(0, 50, n)
        else:
            cols[c] = rng.normal(5.0, 2.0, n)
    cols["time_to_goal"] = np.where(cols["reached_goal"], rng.uniform(50, 90, n), np.nan)
    return cols


def test_columns_cover_every_metric_and_mark_wall_clock():
    cols = metric_columns(3)
    assert set(METRIC_NAMES) <= set(cols) and set(WALL_METRIC_NAMES) <= set(cols)
    assert {"obs0_min_separation", "obs2_min_separation"} <= set(cols)
    det = deterministic_columns(cols)
    assert set(cols) - set(det) == set(WALL_METRIC_NAMES)


def test_store_round_trip_wal_and_no_duplicates(tmp_path):
    rng = np.random.default_rng(0)
    store = CampaignStore.create(tmp_path, 2, {"spec_text": "x = 1", "versions": {"numpy": "2"}})
    assert store.meta()["spec_text"] == "x = 1"
    assert json.loads(store.meta()["versions"]) == {"numpy": "2"}
    mode = sqlite3.connect(tmp_path / DB_NAME).execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"
    a = fake_columns(rng, 5)
    b = fake_columns(rng, 5)
    eps = np.arange(5)
    assert store.write_chunk(9, {"avo": (eps, a), "vo": (eps, b)}) == 10
    # a chunk that repeats one stored row is refused as a whole
    c = fake_columns(rng, 2)
    with pytest.raises(sqlite3.IntegrityError):
        store.write_chunk(9, {"avo": (np.array([5, 4]), c)})
    assert store.count() == 10
    assert store.done() == {(m, e) for m in ("avo", "vo") for e in range(5)}
    store.close()
    with CampaignStore.open(tmp_path) as again:
        got = again.load(["avo", "vo"])
    for name, src in (("avo", a), ("vo", b)):
        assert np.array_equal(got[name]["episode"], eps)
        assert (got[name]["seed"] == 9).all()
        for k, v in src.items():
            assert np.array_equal(got[name][k], v, equal_nan=v.dtype.kind == "f"), k


def test_open_refuses_a_directory_without_a_store(tmp_path):
    with pytest.raises(FileNotFoundError):
        CampaignStore.open(tmp_path)


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-1e300, 1e300),
)


@given(values=st.lists(finite_or_not, min_size=1, max_size=20))
def test_csv_round_trips_every_double_exactly(tmp_path_factory, values):
    d = tmp_path_factory.mktemp("csv")
    rng = np.random.default_rng(1)
    n = len(values)
    cols = fake_columns(rng, n)
    cols["min_separation"] = np.array(values, dtype=float)
    with CampaignStore.create(d, 2, {}) as store:
        store.write_chunk(3, {"avo": (np.arange(n)[::-1], cols)})
        assert write_episodes_csv(store, d / "episodes.csv", ["avo"]) == n
    back = read_episodes_csv(d / "episodes.csv")["avo"]
    assert np.array_equal(back["episode"], np.arange(n))  # ordered by episode
    order = np.arange(n)[::-1]
    for k, v in cols.items():
        got, want = back[k], v[order]
        assert got.dtype.kind == want.dtype.kind or (
            want.dtype.kind in "iu" and got.dtype == np.int64
        )
        assert np.array_equal(got, want, equal_nan=want.dtype.kind == "f"), k


def test_csv_orders_methods_as_given_and_writes_nan_as_empty(tmp_path):
    rng = np.random.default_rng(2)
    cols = fake_columns(rng, 3)
    cols["reached_goal"][:] = [True, False, True]
    cols["time_to_goal"] = np.array([60.0, np.nan, 70.5])
    with CampaignStore.create(tmp_path, 2, {}) as store:
        store.write_chunk(1, {"b": (np.arange(3), cols), "a": (np.arange(3), cols)})
        write_episodes_csv(store, tmp_path / "e.csv", ["b", "a"])
    lines = (tmp_path / "e.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["method", "episode", "seed"]
    assert [ln.split(",")[0] for ln in lines[1:]] == ["b"] * 3 + ["a"] * 3
    ttg = header.index("time_to_goal")
    assert lines[2].split(",")[ttg] == ""
    assert lines[1].split(",")[header.index("reached_goal")] == "1"


def _data(rng, n, p_viol):
    d = fake_columns(rng, n)
    d["violated"] = rng.random(n) < p_viol
    d["collided"] = d["violated"] & (rng.random(n) < 0.5)
    d["episode"] = np.arange(n)
    d["seed"] = np.zeros(n, dtype=np.int64)
    return d


def test_summary_numbers_are_the_stats_of_the_rows():
    rng = np.random.default_rng(4)
    n = 60
    data = {"ref": _data(rng, n, 0.0), "x": _data(rng, n, 0.3), "y": _data(rng, n, 0.1)}
    data["ref"]["collided"][:] = False
    s = summarize(data, ["ref", "x", "y"], 0.9, {"seed": 1})
    assert s["confidence"] == 0.9 and s["campaign"] == {"seed": 1}
    for m, d in data.items():
        got = s["methods"][m]
        k = int(d["violated"].sum())
        assert got["episodes"] == n and got["violations"] == k
        assert got["violation_rate"] == k / n
        assert got["violation_ci"] == list(map(float, clopper_pearson(k, n, 0.9)))
        if k == 0:
            assert got["violation_upper_bound"] == zero_failure_upper_bound(n, 0.9)
            assert "upper bound" in got["violation_statement"]
            assert "not a proof" in got["violation_statement"]
        else:
            assert got["violation_upper_bound"] == clopper_pearson_upper(k, n, 0.9)
        r = int(d["reached_goal"].sum())
        assert got["reached"] == r and got["success_ci"] == list(
            map(float, clopper_pearson(r, n, 0.9))
        )
        sep = d["min_separation"]
        assert got["min_separation"]["min"] == sep.min()
        assert got["min_separation"]["p05"] == np.percentile(sep, 5)
        assert got["min_separation"]["median"] == np.median(sep)
        ttg = d["time_to_goal"][d["reached_goal"]]
        assert got["time_to_goal"]["n"] == ttg.size
        assert got["time_to_goal"]["median"] == np.median(ttg)
        assert got["solver_failures"] == d["solver_failures"].sum()
    assert s["methods"]["ref"]["collisions"] == 0
    # pairs: every method against the first, McNemar + Wilcoxon, Holm within each test
    assert [(p["reference"], p["method"]) for p in s["pairs"]] == [("ref", "x"), ("ref", "y")]
    mc = [mcnemar_exact(data["ref"]["violated"], data[m]["violated"]) for m in ("x", "y")]
    wx = [wilcoxon_paired(data["ref"]["min_separation"], data[m]["min_separation"]) for m in "xy"]
    for p, a, b, ha, hb in zip(
        s["pairs"], mc, wx, holm([m["pvalue"] for m in mc]), holm([w["pvalue"] for w in wx])
    , strict=True):  # fmt: skip
        assert {k: p["mcnemar_violations"][k] for k in a} == a
        assert p["mcnemar_violations"]["b01"] == int(
            np.count_nonzero(~data["ref"]["violated"] & data[p["method"]]["violated"])
        )
        assert p["mcnemar_violations"]["pvalue_holm"] == ha
        assert {k: p["wilcoxon_min_separation"][k] for k in b} == b
        assert p["wilcoxon_min_separation"]["pvalue_holm"] == hb


def test_summary_json_is_strict_json(tmp_path):
    rng = np.random.default_rng(5)
    d = _data(rng, 4, 0.5)
    d["reached_goal"][:] = False  # no time to goal at all
    d["time_to_goal"][:] = np.nan
    d["min_separation"][0] = math.inf  # no obstacles would give inf; no Wilcoxon then
    s = summarize({"a": d, "b": d}, ["a", "b"], 0.95)
    assert s["methods"]["a"]["time_to_goal"]["median"] is None
    assert s["pairs"][0]["wilcoxon_min_separation"] is None
    write_summary_json(s, tmp_path / "s.json")
    text = (tmp_path / "s.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["methods"]["a"]["episodes"] == 4
