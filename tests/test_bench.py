"""The benchmark command runs and reports its keys (figures are not asserted: no timing tests)."""

from __future__ import annotations

import json

import pytest

from avo_verify.bench import ring_scenario
from avo_verify.cli import main


def test_bench_quick_writes_the_documented_keys(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    for key in ("avo_batched_us_per_episode_step", "orca_pyrvo_us_per_step", "avo_vs_orca_speedup"):
        assert data[key] > 0
    assert (
        data["avo_vs_orca_speedup"]
        == data["orca_pyrvo_us_per_step"] / data["avo_batched_us_per_episode_step"]
    )
    assert set(data["avo_us_per_episode_step_by_M"]) >= {"1", "64"}
    assert data["avo_batched_us_per_episode_step"] == data["avo_us_per_episode_step_by_B"]["4096"]
    # the campaign path and the comparators report into the same JSON
    assert data["campaign_avo_episodes_per_s"] > 0
    # above SERIAL_MAX_RUNS the pool (with more than one CPU), below it this process
    big, small = data["campaign_avo"], data["campaign_avo_500"]
    assert big["episodes"] == 2000 and small["episodes"] == 500
    assert big["executor"] == ("local" if big["workers"] > 1 else "serial")
    assert small["executor"] == "serial"
    # a fresh process cannot start a campaign faster than a bare interpreter starts
    assert data["campaign_startup_s"] > data["python_startup_s"] > 0
    assert data["campaign_startup_local_pool_s"] > data["python_startup_s"]
    assert data["avo_vs_rvo2_do_step_speedup"] == (
        data["orca_pyrvo_do_step_us"] / data["avo_batched_us_per_episode_step"]
    )
    for key in (
        "cbf_qp_median_us",
        "cbf_qp_naive_cvxpy_median_us",
        "mpc_median_ms",
        "mpc_naive_opti_median_ms",
        "orca_median_us",
    ):
        assert data[key] > 0, key
    assert data["cbf_speedup_vs_naive"] == pytest.approx(
        data["cbf_qp_naive_cvxpy_median_us"] / data["cbf_qp_median_us"]
    )


def test_ring_scenario_is_valid_for_every_size():
    for m in (1, 3, 16, 64):
        s = ring_scenario(m)
        assert s.n_obstacles == m
