"""The benchmark command runs and reports its keys (figures are not asserted: no timing tests)."""

from __future__ import annotations

import json
import re

import pytest

from avo_verify.bench import ring_scenario
from avo_verify.cli import main


@pytest.mark.slow
def test_bench_quick_prints_each_figure_beside_its_reference(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    avo, orca = data["avo_batched_us_per_episode_step"], data["orca_pyrvo_us_per_step"]
    for key in (
        "avo_batched_us_per_episode_step",
        "orca_pyrvo_us_per_step",
        "orca_pyrvo_do_step_us",
    ):
        assert data[key] > 0
    # the figure and its reference are printed from this run's measurements, and the ratio
    # the sentence states is the one of the printed numbers (not of a stored reference)
    row = {
        ln.split("│")[1].strip(): float(ln.split("│")[2])
        for ln in printed.splitlines()
        if ln.count("│") == 3 and re.search(r"│\s*[0-9.]+\s*│$", ln)
    }
    fused_row = "AVO batched, per episode-step (B=4096, M=3; fused loop)"
    assert row[fused_row] == pytest.approx(avo, abs=5e-4)
    stepwise = data["avo_stepwise_us_per_episode_step"]
    assert row["AVO batched, the same stepped from Python"] == pytest.approx(stepwise, abs=5e-4)
    assert data["tracks_vs_constant_velocity_ratio"] > 0
    vo_row = "VO batched, per episode-step (B=1024, M=3; fused loop)"
    assert row[vo_row] == pytest.approx(data["vo_us_per_episode_step"], abs=5e-4)
    assert data["vo_stepwise_us_per_episode_step"] > 0
    assert row["ORCA pyrvo, per step incl. adapter (4 bodies)"] == pytest.approx(orca, abs=5e-4)
    # the decision alone is part of the simulated step: it cannot cost more than the step
    decision = data["avo_decision_us_per_episode"]
    label = "AVO decision alone (decide_batch), per episode (B=4096, M=3)"
    assert row[label] == pytest.approx(decision, abs=5e-4)
    assert 0 < decision < avo
    stated = float(re.search(r"AVO per rover-step is ([0-9.]+)x cheaper", printed).group(1))
    low, high = (orca - 5e-4) / (avo + 5e-4), (orca + 5e-4) / max(avo - 5e-4, 1e-12)
    assert round(low, 1) - 0.05 <= stated <= round(high, 1) + 0.05
    # the headline figure is the B = 4096 entry of the batch-size sweep of the same run
    assert set(data["avo_us_per_episode_step_by_B"]) == {"64", "256", "1024", "4096"}
    assert data["avo_batched_us_per_episode_step"] == data["avo_us_per_episode_step_by_B"]["4096"]
    assert set(data["avo_us_per_episode_step_by_M"]) == {"1", "3", "16", "64"}
    # the campaign path and the comparators report into the same JSON
    assert data["campaign_avo_episodes_per_s"] > 0
    loop = data["campaign_fused_loop"]
    assert loop["episodes"] == 250 and loop["fused_ms_per_episode"] > 0 < loop["speedup"]
    so = data["study_overhead"]
    assert so["points"] == 3 and len(so["campaign_wall_s"]) == 3
    assert data["study_overhead_ratio"] > 0 and so["study_wall_s"] > 0
    # above SERIAL_MAX_RUNS the pool (with more than one CPU), below it this process
    big, small = data["campaign_avo"], data["campaign_avo_500"]
    assert big["episodes"] == 2000 and small["episodes"] == 500
    assert big["executor"] == ("local" if big["workers"] > 1 else "serial")
    assert small["executor"] == "serial"
    # a fresh process cannot start a campaign faster than a bare interpreter starts
    assert data["campaign_startup_s"] > data["python_startup_s"] > 0
    assert data["campaign_startup_local_pool_s"] > data["python_startup_s"]
    assert data["avo_vs_rvo2_do_step_speedup"] > 0
    for key in (
        "cbf_qp_median_us",
        "cbf_qp_naive_cvxpy_median_us",
        "mpc_median_ms",
        "mpc_ipopt_median_ms",
        "mpc_ipopt_over_mpc_paper_median",
        "mpc_naive_opti_median_ms",
        "orca_median_us",
    ):
        assert data[key] > 0, key


def test_ring_scenario_is_valid_for_every_size():
    for m in (1, 3, 16, 64):
        s = ring_scenario(m)
        assert s.n_obstacles == m
