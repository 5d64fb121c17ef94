"""``avo-verify certify``: the closed form, dense sampling of certified cells, a known failure,
a mutation, the reference path bit for bit, the output contract, bad input, replay.

The closed form is ``straight`` against an obstacle on a parallel line at lateral offset
``y`` (``examples/certify/parallel.toml``): the rover drives along the x axis (its LOS
heading is exactly 0), the obstacle the same way, slower, and is overtaken before the goal,
so the minimum separation is ``|y|`` exactly, whatever the obstacle's start ``x``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_help import help_and_imports
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.fused import fused_law
from avo_verify.registry import load_controller
from properties.certify import CertifyError, certificate_valid, certify, load_certify_spec
from properties.certify import closed_loop as cl
from properties.certify.driver import simulate_points
from properties.certify.spec import parse_certify_spec

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "certify"
PARALLEL = EXAMPLES / "parallel.toml"


def _spec_file(
    tmp_path: Path, method: str, boxes, threshold=5.0, scenario=PARALLEL, **more
) -> Path:
    lines = ["[certify]", f'method = "{method}"', f'scenario = "{scenario}"']
    lines += [f"threshold = {threshold!r}"] + [f"{k} = {v!r}" for k, v in more.items()]
    for key, lo, hi in boxes:
        lines += ["[[box]]", f'key = "{key}"', f"low = {lo!r}", f"high = {hi!r}"]
    p = tmp_path / "spec.toml"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def _cells(out: Path) -> list[dict[str, str]]:
    with (out / "cells.csv").open(encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


Y, X = "obstacles.0.position.1", "obstacles.0.position.0"


@pytest.fixture(scope="module")
def safe_run(tmp_path_factory):
    """The parallel obstacle at y in [5.5, 7.5], x in [10, 14]: every point is safe."""
    tmp = tmp_path_factory.mktemp("safe")
    spec = _spec_file(tmp, "straight", [(Y, 5.5, 7.5), (X, 10.0, 14.0)], max_cells=200)
    return spec, certify(spec, tmp / "out")


@pytest.fixture(scope="module")
def straddle_run(tmp_path_factory):
    """y in [4, 8] straddles the threshold 5 m: the true safe fraction is 3/4."""
    tmp = tmp_path_factory.mktemp("straddle")
    spec = _spec_file(tmp, "straight", [(Y, 4.0, 8.0), (X, 10.0, 14.0)], max_cells=300)
    return spec, certify(spec, tmp / "out")


def test_closed_form_bounds_are_below_the_truth_and_within_one_percent(safe_run):
    _, outcome = safe_run
    assert outcome.verdict == "certified" and outcome.exit_code == 0
    assert outcome.document["certified_fraction"] == pytest.approx(1.0)
    for c in outcome.cells:
        truth = c.lo[0]  # min over the cell of |y|, y > 0
        assert c.status == "certified"
        assert c.bound <= truth
        assert c.bound >= 0.99 * truth
    assert outcome.document["bound_min"] <= 5.5


def test_straddling_box_certifies_no_more_than_the_true_safe_fraction(straddle_run):
    _, outcome = straddle_run
    d = outcome.document
    assert d["verdict"] == "counterexample" and outcome.exit_code == 1
    assert d["certified_fraction"] <= 0.75
    assert d["certified_fraction"] > 0.6  # and it is useful
    assert d["counterexamples"], "a counterexample is found"
    for cx in d["counterexamples"]:
        assert cx["point"][Y] < 5.0 and cx["min_separation"] < 5.0
    # the known failure region (y < 5) is never certified
    for c in outcome.cells:
        if c.status == "certified":
            assert c.lo[0] >= 5.0
    total = d["certified_fraction"] + d["counterexample_fraction"] + d["undecided_fraction"]
    assert total == pytest.approx(1.0)


def _certified_points(outcome, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    cells = [c for c in outcome.cells if c.status == "certified"]
    vol = np.array([np.prod(c.hi - c.lo) for c in cells])
    pick = rng.choice(len(cells), size=n, p=vol / vol.sum())
    lo = np.array([cells[i].lo for i in pick])
    hi = np.array([cells[i].hi for i in pick])
    u = rng.random(lo.shape)
    u[: min(n, 64)] = rng.integers(0, 2, size=(min(n, 64), lo.shape[1]))  # corners too
    return lo + (hi - lo) * u, np.array([cells[i].bound for i in pick])


def test_sampled_points_of_certified_cells_stay_above_their_bounds(straddle_run):
    spec_path, outcome = straddle_run
    spec = load_certify_spec(spec_path)
    pts, bounds = _certified_points(outcome, 4000, np.random.default_rng(1))
    seps = simulate_points(spec, pts)
    assert np.all(seps >= bounds)
    assert np.all(seps >= spec.threshold)


@pytest.mark.slow
def test_dense_sampling_of_100000_points_over_certified_cells(straddle_run):
    spec_path, outcome = straddle_run
    spec = load_certify_spec(spec_path)
    pts, bounds = _certified_points(outcome, 100_000, np.random.default_rng(2))
    seps = np.concatenate(
        [simulate_points(spec, pts[i : i + 20_000]) for i in range(0, len(pts), 20_000)]
    )
    assert seps.size == 100_000
    assert np.all(seps >= bounds)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_hypothesis_points_of_certified_cells(straddle_run, data):
    spec_path, outcome = straddle_run
    spec = load_certify_spec(spec_path)
    cells = [c for c in outcome.cells if c.status == "certified"]
    c = cells[data.draw(st.integers(0, len(cells) - 1))]
    p = [data.draw(st.floats(float(a), float(b))) for a, b in zip(c.lo, c.hi, strict=True)]
    assert simulate_points(spec, np.array([p]))[0] >= c.bound


def test_known_collision_course_is_never_certified(tmp_path):
    # straight on `crossing` drives into the obstacle: every point of the box fails
    spec = _spec_file(
        tmp_path, "straight", [(X, 24.5, 25.5), (Y, -16.0, -15.0)], scenario="crossing",
        max_cells=40,
    )  # fmt: skip
    out = certify(spec, tmp_path / "out")
    assert out.verdict == "counterexample" and out.exit_code == 1
    assert out.document["certified_fraction"] == 0.0
    assert all(c.status != "certified" for c in out.cells)


@pytest.mark.parametrize(
    ("method", "scenario", "point"),
    [
        ("straight", PARALLEL, (6.0, 12.0)),
        ("avo", PARALLEL, (6.0, 12.0)),
        ("vo", PARALLEL, (5.5, 12.0)),
        pytest.param("vo", "crossing", (-15.625, 25.0), marks=pytest.mark.slow),
        ("straight", "crossing", (-15.0, 25.3)),
    ],
)
def test_point_cells_reproduce_the_simulator(tmp_path, method, scenario, point):
    """A cell of one point: the float path of :mod:`properties.certify.float_path` is the
    simulator's (the bound is the simulator's separation less round-off only), and the bound
    is at or below it."""
    boxes = [(Y, point[0], point[0] + 1.0), (X, point[1], point[1] + 1.0)]
    spec = load_certify_spec(_spec_file(tmp_path, method, boxes, scenario=scenario))
    law = fused_law(load_controller(method))
    p = np.array([point])
    with np.errstate(all="ignore"):
        enc = cl.enclose(spec, law, p, p, 0.0)
    sep = simulate_points(spec, p)[0]
    assert enc.complete[0], enc
    assert enc.bound[0] <= sep <= enc.bound[0] + 1e-9


def test_mutation_of_a_rule_by_1e_6_changes_a_bound_or_is_detected(tmp_path, monkeypatch):
    """VO's first grid heading (the LOS, offset 0) moved by 1e-6 rad in the certifier's law:
    the certified bounds move, or sampled separations of the real controller fall below
    them."""
    import properties.certify.driver as drv

    spec = _spec_file(tmp_path, "vo", [(Y, 5.5, 7.5)], max_cells=8)
    base = certify(spec, tmp_path / "base")
    law = drv._law(load_certify_spec(spec))
    offsets = np.array(law.offsets, dtype=float)
    offsets[0] += 1e-6
    mutant = dataclasses.replace(law, offsets=offsets)
    monkeypatch.setattr(drv, "_law", lambda s: mutant)
    mutated = certify(spec, tmp_path / "mutant")
    b0 = np.array([c.bound for c in base.cells])
    b1 = np.array([c.bound for c in mutated.cells])
    s = load_certify_spec(spec)
    lo = np.array([c.lo for c in mutated.cells])
    below = simulate_points(s, lo) < b1
    assert np.any(b0 != b1) or np.any(below)
    assert np.nanmax(np.abs(b0 - b1)) > 1e-6


@pytest.mark.slow
def test_same_result_for_any_batch_size(tmp_path):
    spec = _spec_file(tmp_path, "straight", [(Y, 4.0, 8.0)], max_cells=12, samples=3)
    a = certify(spec, tmp_path / "a", batch=1024)
    b = certify(spec, tmp_path / "b", batch=5)
    assert _cells(tmp_path / "a") == _cells(tmp_path / "b")
    for k in ("certified_fraction", "counterexample_fraction", "undecided_fraction", "bound_min"):
        assert a.document[k] == b.document[k]
    assert a.document["counterexamples"] == b.document["counterexamples"]


def test_output_contract_and_code_version(straddle_run):
    _, outcome = straddle_run
    out = outcome.out
    doc = json.loads((out / "certificate.json").read_text())
    for k in (
        "verdict", "method", "scenario", "box", "threshold", "certified_fraction",
        "counterexample_fraction", "undecided_fraction", "bound_min", "cells",
        "counterexamples", "wall_time_s", "avo_verify_version",
    ):  # fmt: skip
        assert k in doc, k
    assert doc["box"] == [
        {"key": Y, "low": 4.0, "high": 8.0},
        {"key": X, "low": 10.0, "high": 14.0},
    ]
    rows = _cells(out)
    assert list(rows[0]) == [f"{Y}_low", f"{Y}_high", f"{X}_low", f"{X}_high", "status", "bound"]
    assert len(rows) == doc["cells"]
    assert {r["status"] for r in rows} <= {"certified", "counterexample", "undecided"}
    for cx in doc["counterexamples"]:
        assert (out / cx["file"]).is_file() and set(cx["point"]) == {Y, X}
    assert certificate_valid(out / "certificate.json")
    doc["code_hash"] = "0" * 64
    (out / "stale.json").write_text(json.dumps(doc))
    assert not certificate_valid(out / "stale.json")


def test_partition_figure_is_drawn_from_the_files(safe_run):
    from reports.certify_figure import write_partition_figure  # the figure lives in reports

    _, outcome = safe_run
    path = write_partition_figure(outcome.out)
    assert path.name == "partition.png" and path.stat().st_size > 5000


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [sys.executable, "-m", "avo_verify.cli", *args], cwd=cwd, capture_output=True,
        text=True, env=env, check=False,
    )  # fmt: skip


@pytest.mark.slow
def test_cli_end_to_end_and_the_counterexample_replays(tmp_path):
    spec = _spec_file(tmp_path, "straight", [(Y, 4.0, 8.0)], max_cells=8)
    r = _cli("certify", str(spec), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert (tmp_path / "out" / "partition.png").stat().st_size > 1000
    doc = json.loads((tmp_path / "out" / "certificate.json").read_text())
    cx = doc["counterexamples"][0]
    r = _cli(
        "replay", str(tmp_path / "out" / cx["file"]), "--out", str(tmp_path / "rp"), cwd=tmp_path
    )
    assert r.returncode == 1, r.stderr  # the property still fails
    m = json.loads((tmp_path / "rp" / "metrics.json").read_text())
    assert m["min_separation"] == cx["min_separation"]
    r = _cli("run", str(tmp_path / "out" / cx["scenario_file"]), "--method", "straight", "--out",
             str(tmp_path / "run"),
             "--no-figures", cwd=tmp_path)  # fmt: skip
    assert (
        json.loads((tmp_path / "run" / "metrics.json").read_text())["min_separation"]
        == (cx["min_separation"])
    )


def test_cli_exit_3_when_cells_remain_undecided(tmp_path):
    spec = _spec_file(tmp_path, "straight", [(Y, 4.999, 5.001)], max_cells=4, samples=0)
    r = _cli("certify", str(spec), "--out", str(tmp_path / "out"), cwd=tmp_path)
    doc = json.loads((tmp_path / "out" / "certificate.json").read_text())
    if doc["counterexamples"]:
        assert r.returncode == 1
    else:
        assert r.returncode == 3 and doc["verdict"] == "undecided"
        assert doc["undecided_fraction"] > 0.0


@pytest.mark.parametrize(
    ("certify_table", "box", "key", "reason"),
    [
        ({"method": "mpc"}, (Y, 1.0, 2.0), "certify.method", "cannot be certified"),
        ({"method": "pkg.mod:ctrl"}, (Y, 1.0, 2.0), "certify.method", "cannot be certified"),
        ({}, ("obstacles.4.position.1", 1.0, 2.0), "box[0].key", "unknown key"),
        ({}, ("rover.nope", 1.0, 2.0), "box[0].key", "unknown key"),
        ({}, (Y, 2.0, 2.0), "box[0].high", "empty or inverted"),
        ({}, (Y, 3.0, 2.0), "box[0].high", "empty or inverted"),
        ({}, ("rover.c", 0.4, 0.6), "box[0].key", "cannot be boxed"),
        ({"threshold": -1.0}, (Y, 1.0, 2.0), "certify.threshold", "must be"),
        ({"max_cells": 0}, (Y, 1.0, 2.0), "certify.max_cells", "must be in"),
        ({"bogus": 1}, (Y, 1.0, 2.0), "certify.bogus", "unknown key"),
        ({"scenario": "nope.toml"}, (Y, 1.0, 2.0), "certify.scenario", "cannot read file"),
    ],
)
def test_bad_input_names_file_key_reason(certify_table, box, key, reason):
    table = {"method": "straight", "scenario": str(PARALLEL), **certify_table}
    with pytest.raises(CertifyError) as exc:
        parse_certify_spec(
            {"certify": table, "box": [dict(zip(("key", "low", "high"), box, strict=True))]},
            "s.toml",
        )
    assert exc.value.source == "s.toml" and exc.value.key == key
    assert reason in exc.value.reason


def test_certify_help_imports_nothing_heavy():
    heavy = ("numba", "matplotlib", "properties.certify", "reports.certify_figure", "flint")
    text, loaded = help_and_imports("certify", heavy)
    assert "--max-cells N" in text and "--time-limit S" in text
    assert loaded == []


def test_cli_bad_input_exits_2_without_traceback(tmp_path):
    spec = _spec_file(tmp_path, "mpc", [(Y, 4.0, 8.0)])
    r = _cli("certify", str(spec), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2
    assert f"{spec}: certify.method: 'mpc' cannot be certified" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("method", ["avo", "vo"])
def test_avo_and_vo_partial_enclosures_are_sound_where_they_certify(tmp_path, method):
    """AVO and VO on `crossing` over a wide box of obstacle starts: the cells where the
    LOS branch is settled throughout are certified, and 3000 simulated points of them stay
    above their cells' bounds; the cells where AVO may avoid are undecided, never certified."""
    spec = _spec_file(
        tmp_path, method, [(X, 10.0, 40.0), (Y, -40.0, -5.0)], scenario="crossing",
        max_cells=120, samples=0,
    )  # fmt: skip
    out = certify(spec, tmp_path / method)
    assert 0.2 < out.document["certified_fraction"] < 1.0
    s = load_certify_spec(spec)
    pts, bounds = _certified_points(out, 3000, np.random.default_rng(3))
    assert np.all(simulate_points(s, pts) >= bounds)
    causes = " ".join(out.document["undecided_causes"])
    assert ("avoidance mode is not enclosed" if method == "avo" else "grid heading") in causes


def test_full_interval_closed_loop_over_rover_keys_is_below_the_simulator(tmp_path):
    """A box over the rover's start runs the whole interval closed loop (rover step, heading
    law, LOS, goal entry): on a short horizon it completes, and every sampled point's
    separation is at or above its cell's bound."""
    sc = PARALLEL.read_text().replace("t_max = 1500.0", "t_max = 200.0")
    (tmp_path / "short.toml").write_text(sc)
    spec = _spec_file(
        tmp_path, "straight", [("rover.position.1", -0.05, 0.05), ("rover.heading_deg", -1.0, 1.0)],
        threshold=1.0, scenario=tmp_path / "short.toml", max_cells=16,
    )  # fmt: skip
    out = certify(spec, tmp_path / "out")
    assert out.document["certified_fraction"] == pytest.approx(1.0)
    s = load_certify_spec(spec)
    pts, bounds = _certified_points(out, 500, np.random.default_rng(4))
    seps = simulate_points(s, pts)
    assert np.all(seps >= bounds)
    assert np.all(bounds >= seps.min() - 0.5)  # and not vacuous


def test_examples_parse_and_the_docs_page_names_every_key():
    from properties.certify.spec import CERTIFY_KEYS  # the parser's own list

    page = (ROOT / "docs" / "certify.md").read_text(encoding="utf-8")
    for key in (*CERTIFY_KEYS, "box", "key", "low", "high"):
        assert re.search(rf"\b{key}\b", page), key
    examples = sorted(EXAMPLES.glob("*.toml"))
    specs = [p for p in examples if p.name != "parallel.toml"]
    assert len(specs) == 4
    for p in specs:
        spec = load_certify_spec(p)
        assert spec.method in page and p.name in page


def test_float_path_is_the_simulators_trajectory_bit_for_bit():
    import math

    from avo_verify.scenario import resolve_scenario
    from avo_verify.simulator import simulate
    from properties.certify import float_path as fp

    sc = resolve_scenario(PARALLEL)
    law = fused_law(load_controller("straight"))
    res = simulate(sc, load_controller("straight"), record=True)
    rover = res.trajectory.rover[0]
    x, y, p, prev, mode_prev = fp.new_paths(1, *sc.rover.position, sc.rover.heading)
    los, mode = np.empty(1), np.zeros(1, dtype=np.int8)
    arrive, run = np.zeros(1, dtype=np.bool_), np.ones(1, dtype=np.bool_)
    steer = (law.feedforward, law.jump_limit, law.restart_on_switch)
    rv = (sc.rover.speed, sc.rover.c, math.inf, sc.sim.dt)
    goal = (*sc.goal.position, sc.goal.radius)
    n = int(res.metrics["steps"][0])
    for k in range(n):
        fp.los_angles(x, y, *sc.goal.position, los)
        fp.steer_and_step(x, y, p, prev, mode_prev, los.copy(), mode, run, steer, rv, goal, arrive)
        assert (x[0], y[0], p[0]) == tuple(rover[k + 1])
    assert arrive[0] and res.metrics["reached_goal"][0]
