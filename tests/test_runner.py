"""``run_single`` takes a registered name or a controller object, and both give one run."""

from __future__ import annotations

import json

from avo_verify.guidance import StraightLine
from avo_verify.runner import run_single
from avo_verify.scenario import resolve_scenario


def test_a_controller_object_runs_exactly_like_its_registered_name(tmp_path):
    sc = resolve_scenario("crossing")
    by_name = run_single(sc, "straight", tmp_path / "name")
    by_object = run_single(sc, StraightLine(), tmp_path / "object")
    a = json.loads((tmp_path / "name" / "metrics.json").read_text())
    b = json.loads((tmp_path / "object" / "metrics.json").read_text())
    wall = {k for k in a if k.endswith("_wall")}  # wall-clock timings differ run to run
    assert wall and {k: v for k, v in a.items() if k not in wall} == {
        k: v for k, v in b.items() if k not in wall
    }
    assert a["method"] == "straight"
    assert by_object.method == "straight" and by_object.properties == by_name.properties
    assert (tmp_path / "name" / "trajectory.csv").read_text() == (
        tmp_path / "object" / "trajectory.csv"
    ).read_text()


def test_a_differently_configured_object_is_a_different_run(tmp_path):
    sc = resolve_scenario("goal-behind")  # the LOS angle turns: the feedforward term acts
    run_single(sc, StraightLine(), tmp_path / "a")
    run_single(sc, StraightLine(feedforward=False), tmp_path / "b")
    # the object itself is used (not a fresh default instance looked up by its name)
    traj = [(tmp_path / d / "trajectory.csv").read_text() for d in ("a", "b")]
    assert traj[0] != traj[1]
