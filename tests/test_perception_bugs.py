"""The perception-bug mutants of the falsification benchmark (properties.perception):
each differs from its unmodified base exactly where its bug says, their counterexamples replay
as failures of the mutant and not of the base, and their benchmark rows keep the contract."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.bench.falsification import ROW_KEYS, BenchCase, run_falsification_bench
from avo_verify.registry import load_controller
from avo_verify.simulator import Batch, PerfectSensor
from properties.falsify import (
    AVO_BLIND_SECTOR,
    AVO_KMH_SCALE,
    MUTANTS,
    Evaluator,
    resolve_method,
    run_search,
)
from properties.families import get_family
from properties.perception import BlindSectorSensor, VelocityScaleSensor
from properties.strategies import Case

LOW, HIGH = AVO_BLIND_SECTOR


def _observe(sensor, rover: np.ndarray, obstacles: np.ndarray):
    """One ``observe`` after a reset with a real batch of the observation's shape."""
    fam = get_family("crossing-clear")
    sc = fam.scenario(fam.center())
    sc = replace(sc, obstacles=sc.obstacles * obstacles.shape[1])
    sensor.reset(Batch.from_scenarios([sc] * rover.shape[0]), None)
    return sensor.observe(0.0, rover, obstacles)


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-1e3, 1e3),
    y=st.floats(-1e3, 1e3),
    psi=st.floats(-50.0, 50.0),  # unwrapped headings, many turns
    bearing=st.floats(-179.0, 179.0),
    rng=st.floats(0.5, 200.0),
)
def test_blind_sector_drops_exactly_the_obstacles_in_the_sector(x, y, psi, bearing, rng) -> None:
    """An obstacle placed at a bearing relative to the heading is dropped iff the bearing is
    in the sector; the perfect sensor (the base's) sees it everywhere."""
    if min(abs(bearing - LOW), abs(bearing - HIGH)) < 1e-3:
        bearing += 0.01  # away from the boundary, where rounding decides
    a = psi + math.radians(bearing)
    rover = np.array([[x, y, psi]])
    obstacles = np.array([[[x + rng * math.cos(a), y + rng * math.sin(a), 0.3, -0.1]]])
    est, _, vis = _observe(BlindSectorSensor(PerfectSensor(), LOW, HIGH), rover, obstacles)
    _, _, base_vis = _observe(PerfectSensor(), rover, obstacles)
    inside = LOW <= bearing <= HIGH
    assert bool(base_vis[0, 0])
    assert bool(vis[0, 0]) == (not inside)
    if inside:
        assert np.isnan(est[0, 0]).all()  # an invisible row carries no information
    else:
        assert np.array_equal(est, obstacles)


def test_blind_sector_is_per_obstacle_and_relative_to_the_heading() -> None:
    """Two obstacles at +-19 deg: the one on the right (in the sector) is dropped, the one on
    the left is seen; turning the rover by 40 deg to the right moves the left one into it."""
    rover = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.radians(40.0)]])
    b = math.radians(19.0)
    one = [[10 * math.cos(-b), 10 * math.sin(-b), 0, 0], [10 * math.cos(b), 10 * math.sin(b), 0, 0]]
    obstacles = np.array([one, one])
    _, _, vis = _observe(BlindSectorSensor(None, LOW, HIGH), rover, obstacles)
    assert vis.tolist() == [[False, True], [True, False]]


def test_velocity_scale_changes_only_the_velocities() -> None:
    rover = np.array([[1.0, 2.0, 0.3]])
    obstacles = np.array([[[5.0, -3.0, 0.36, -0.72], [9.0, 1.0, 0.0, 0.1]]])
    est, cov, vis = _observe(VelocityScaleSensor(None, AVO_KMH_SCALE), rover, obstacles)
    base = _observe(PerfectSensor(), rover, obstacles)
    assert np.array_equal(est[..., :2], obstacles[..., :2])
    np.testing.assert_allclose(est[..., 2:], obstacles[..., 2:] / 3.6, rtol=1e-15)
    assert np.array_equal(cov, base[1]) and np.array_equal(vis, base[2])
    same, _, _ = _observe(VelocityScaleSensor(None, 1.0), rover, obstacles)
    assert np.array_equal(same, obstacles)
    with pytest.raises(ValueError, match="blind sector"):
        BlindSectorSensor(None, 10.0, -10.0)


@pytest.mark.parametrize("name", ["avo-blind", "avo-kmh"])
def test_perception_mutants_run_the_unmodified_base_controller(name: str) -> None:
    spec = resolve_method(name)
    assert spec.controller_name == "avo" and spec.params == {"name": name}
    assert spec.delay_steps == 0 and spec.perception is not None
    mine, base = spec.controller().describe(), load_controller("avo").describe()
    assert {**mine, "variant": "avo"} == base
    assert MUTANTS[name] is spec and spec.doc


# a collision course (timing 0) whose constant bearing is atan2(-0.4 sin 105, 1 - 0.4 cos 105)
# = -19.3 deg, inside the dead zone; and its mirror image, the obstacle from the left at +19.3
_IN_SECTOR = {"angle": 105.0, "speed_ratio": 0.4, "cross_x": 20.0, "timing": 0.0}


def _rob(method: str, scenario) -> float:
    return Evaluator(method, "min_separation").single(Case(scenario))[0]


def _mirrored(scenario):
    obs = tuple(
        replace(o, position=(o.position[0], -o.position[1]), heading_deg=-o.heading_deg)
        for o in scenario.obstacles
    )
    return replace(scenario, obstacles=obs)


def test_blind_mutant_misses_an_obstacle_in_its_dead_zone_and_not_its_mirror_image() -> None:
    sc = get_family("crossing-clear").scenario(_IN_SECTOR)
    beta = math.degrees(math.atan2(-0.4 * math.sin(math.radians(105)),
                                   1 - 0.4 * math.cos(math.radians(105))))  # fmt: skip
    assert LOW < beta < HIGH
    blind, base, straight = _rob("avo-blind", sc), _rob("avo", sc), _rob("straight", sc)
    assert base >= 0.0  # the base avoids it
    assert blind < -4.0 and blind == pytest.approx(straight, abs=0.5)  # never seen: no turn
    # from the left (outside the sector) the mutant is the base, step for step
    mirror = _mirrored(sc)
    ev_blind = Evaluator("avo-blind", "min_separation")
    ev_base = Evaluator("avo", "min_separation")
    (rb, res_b), (ra, res_a) = ev_blind.single(Case(mirror)), ev_base.single(Case(mirror))
    assert rb == ra >= 0.0
    assert np.array_equal(res_b.trajectory.rover, res_a.trajectory.rover)


def test_kmh_mutant_differs_from_the_base_only_through_the_velocities() -> None:
    """A static obstacle has no velocity to mis-scale: the mutant is the base there; a moving
    one on a collision course makes them differ."""
    sc = get_family("crossing-clear").scenario(_IN_SECTOR)
    static = replace(sc, obstacles=tuple(replace(o, speed=0.0) for o in sc.obstacles))
    kmh = Evaluator("avo-kmh", "min_separation").single(Case(static))[1]
    base = Evaluator("avo", "min_separation").single(Case(static))[1]
    assert np.array_equal(kmh.trajectory.rover, base.trajectory.rover)
    assert _rob("avo-kmh", sc) != _rob("avo", sc)


@pytest.mark.parametrize(
    ("mutant", "family", "strategy", "seed"),
    [("avo-blind", "crossing-clear", "random", 1), ("avo-kmh", "crossing-rare", "cmaes", 0)],
)
def test_a_found_counterexample_fails_the_mutant_and_not_the_base(
    mutant: str, family: str, strategy: str, seed: int
) -> None:
    res = run_search(
        strategy, family, Evaluator(mutant, "min_separation"), 1500, seed, 32, stop_on_first=True
    )
    assert res.found
    case, rob = res.failures[0]
    again, _ = Evaluator(mutant, "min_separation").single(case)  # the replay path
    assert again == pytest.approx(rob, abs=1e-9) and again < 0.0
    assert Evaluator("avo", "min_separation").single(case)[0] >= 0.0
    if mutant == "avo-blind":  # a collision course whose bearing lies in the dead zone
        a, r = math.radians(case.params[0]), case.params[1]
        beta = math.degrees(math.atan2(-r * math.sin(a), 1 - r * math.cos(a)))
        assert LOW - 3.0 < beta < HIGH + 3.0


def test_new_rows_keep_the_contract_and_the_sparse_family_is_described() -> None:
    sep = "min_separation"
    rows = [BenchCase(m, "crossing-sparse", sep, "avo", False) for m in ("avo-blind", "avo-kmh")]
    control = [BenchCase("avo", "crossing-sparse", sep, "avo", False)]
    r = run_falsification_bench(
        runs=1, budget=16, batch_size=8, workers=1, searches=("cmaes",), cases=rows,
        controls=control,
    )  # fmt: skip
    assert [tuple(row) for row in r["rows"]] == [ROW_KEYS] * 3
    assert [(x["mutant"], x["negative_control"]) for x in r["rows"]] == [
        ("avo-blind", False), ("avo-kmh", False), ("avo", True),
    ]  # fmt: skip
    for row in r["rows"]:
        assert row["runs"] == 1 and isinstance(row["base_also_fails"], int)
        assert isinstance(row["negative_control"], bool)
    timing = {p["name"]: p for p in r["families"]["crossing-sparse"]["params"]}["timing"]
    assert (timing["low"], timing["high"]) == (-24000.0, 24000.0)
    assert "dead zone" in r["mutants"][0]["doc"] and "km/h" in r["mutants"][1]["doc"]
    assert r["mutants"][2]["seeds"] == [1000, 1000]
