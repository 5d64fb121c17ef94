"""Adversaries that change course (properties.turning, the ``crossing-turning`` family):
the signal's bounds, exact stepping, the constant-velocity members, a turning counterexample
that no constant-velocity member of the same box has, and bit-for-bit replay."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import avo_verify.cli as core_cli
from avo_verify.scenario import parse_scenario, scenario_to_dict
from properties.falsify import Evaluator, run_search
from properties.families import FamilyError, get_family, turning_family
from properties.turning import TurningSpec, constant_velocity_ranges

FAM = get_family("crossing-turning")
CV = get_family("crossing-clear")


def _unit_points(dim: int) -> st.SearchStrategy[list[float]]:
    return st.lists(st.floats(0.0, 1.0), min_size=dim, max_size=dim)


@settings(max_examples=60, deadline=None)
@given(_unit_points(FAM.dim))
def test_signal_respects_its_bounds_and_changes_only_at_step_boundaries(u) -> None:
    x = FAM.from_unit(u)
    v = FAM.values(x)
    tr = FAM.scenario(x).tracks[0]
    e = FAM.setup
    t = np.asarray(tr.t)
    assert t[0] == 0.0 and t[-1] >= e.t_max  # present for the whole run
    np.testing.assert_array_equal(np.round(t / e.dt) * e.dt, t)  # boundaries on step ends
    d = np.diff(np.asarray(tr.xy), axis=0)
    speed = np.hypot(d[:, 0], d[:, 1]) / np.diff(t)
    vr = e.rover_speed
    assert np.all(speed >= 0.1 * vr * (1 - 1e-12)) and np.all(speed <= 0.5 * vr * (1 + 1e-12))
    heading = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    turns = (np.diff(heading) + 180.0) % 360.0 - 180.0
    want = [v["turn1"], v["turn2"]]
    np.testing.assert_allclose(turns, want, atol=1e-7)
    max_turn = 1.0 * 100.0  # turn_rate 1 deg/s times the 100 s segment
    assert np.all(np.abs(turns) <= max_turn + 1e-9)
    assert FAM.params[4].high == max_turn


@settings(max_examples=40, deadline=None)
@given(_unit_points(CV.dim))
def test_constant_velocity_members_are_the_crossing_scenarios(u) -> None:
    """Turns 0 and scales 1 make the track the crossing-clear obstacle's straight line."""
    x = CV.from_unit(u)
    pinned = FAM.variant(ranges=constant_velocity_ranges(TurningSpec(k=3)))
    sc = pinned.scenario([*x, 0.0, 1.0, 0.0, 1.0])
    ob = CV.scenario(x).obstacles[0]
    h = math.radians(ob.heading_deg)
    tr = sc.tracks[0]
    for t, (px, py) in zip(tr.t, tr.xy, strict=True):
        assert px == pytest.approx(ob.position[0] + ob.speed * t * math.cos(h), abs=1e-9)
        assert py == pytest.approx(ob.position[1] + ob.speed * t * math.sin(h), abs=1e-9)


def test_a_turning_family_needs_a_crossing_base_and_a_valid_signal() -> None:
    with pytest.raises(FamilyError, match="crossing"):
        turning_family("x", TurningSpec(), "head-on")
    with pytest.raises(ValueError, match="k must"):
        TurningSpec(k=0)
    with pytest.raises(ValueError, match="scale"):
        TurningSpec(scale_low=1.5)
    one = turning_family("x1", TurningSpec(k=1), "crossing-clear")
    assert one.dim == 4  # no control point: constant velocity, a track of one segment


@pytest.mark.slow
def test_a_turning_obstacle_defeats_avo_where_no_constant_velocity_one_does() -> None:
    """Dense constant-velocity searches of the same box (4,096 uniform points and CMA-ES,
    1,500 simulations) leave ``avo`` safe; CEM on the turning family breaks it, and the same
    point with its signal pinned to constant velocity is safe."""
    cv = Evaluator("avo", "min_separation")
    dense = run_search("random", CV, cv, 4096, 7, 512)
    assert not dense.found and dense.simulations == 4096
    cma = run_search("cmaes", CV, cv, 1500, 3)
    assert not cma.found
    turning = run_search(
        "cem", FAM, Evaluator("avo", "min_separation"), 200, 1, 32, stop_on_first=True
    )
    assert turning.found and turning.best_robustness < -1.0  # metres inside C_s
    x = np.array(turning.best.params)
    straight = Evaluator("avo", "min_separation").robustness(
        [turning.best.with_scenario(CV.scenario(x[:4]))]
    )
    assert straight[0] > 0.0


@pytest.mark.slow
def test_fuzz_on_the_turning_family_writes_a_counterexample_that_replays_bit_for_bit(
    tmp_path,
) -> None:
    out = tmp_path / "fz"
    code = core_cli.main(
        ["fuzz", "--method", "avo", "--family", "crossing-turning", "--budget", "200",
         "--seed", "1", "--strategy", "cem", "--stop-on-first", "--shrink-budget", "40",
         "--out", str(out)]
    )  # fmt: skip
    assert code == 1
    doc = json.loads((out / "fuzz.json").read_text())
    cx = doc["counterexamples"][0]
    assert cx["robustness"] < 0.0
    file = out / cx["file"]
    text = file.read_text()
    assert "[[tracks]]" in text  # the turning obstacle is a track of the scenario file
    assert core_cli.main(["replay", str(file), "--out", str(tmp_path / "rp")]) == 1
    metrics = json.loads((tmp_path / "rp" / "metrics.json").read_text())
    assert metrics["replay"]["reproduced"] is True
    assert metrics["replay"]["robustness"] == cx["robustness"]
    # the file's scenario round-trips through the loader unchanged
    import tomllib

    data = tomllib.loads(text)
    data.pop("replay")
    sc = parse_scenario(data, str(file))
    assert parse_scenario(scenario_to_dict(sc), "again") == sc


GATE = """\
[gate]
controller = "avo"
seed = 0
executor = "serial"

[[gate.scenario]]
scenario = "head-on"
episodes = 2

[[requirement]]
property = "min_separation"
max_violation_rate = 1.0

[fuzz]
family = "crossing-turning"
budget = 200
seed = 1
strategy = "cem"
"""


@pytest.mark.slow
def test_the_gate_fuzzes_the_turning_family_and_its_default_is_the_headline(
    tmp_path, capsys
) -> None:
    """The gate's ``[fuzz]`` runs on a turning family; without ``strategy`` it takes fuzz's
    default (the benchmark's headline)."""
    from properties.gate import load_gate_spec
    from properties.search import DEFAULT_STRATEGY

    spec = tmp_path / "gate.toml"
    spec.write_text(GATE, encoding="utf-8")
    code = core_cli.main(["gate", str(spec), "--json", str(tmp_path / "g.json")])
    capsys.readouterr()
    doc = json.loads((tmp_path / "g.json").read_text())
    fz = [c for c in doc["checks"] if c["kind"] == "fuzz"]
    assert code == 1 and fz[0]["status"] == "FAIL" and fz[0]["failures"] >= 1
    assert fz[0]["scenario"] == "fuzz:crossing-turning"
    spec.write_text(GATE.replace('strategy = "cem"\n', ""), encoding="utf-8")
    assert load_gate_spec(spec).fuzz.strategy == DEFAULT_STRATEGY
