"""Recorded obstacle tracks: files, scenarios, exact separation, sensing, batches.

Oracles: the native constant-velocity obstacle (a track sampled from it must give the same
metrics to round-off, every metric, every method), hand-computed geometry (a turning track
whose exact minimum is known), dense sampling (a lower bound no sampled minimum can beat) and
the files the tests write themselves.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenarios import origin_scenario

from avo_verify.campaign import PerturbConfig, perturb_scenario
from avo_verify.controller import ControlOutput
from avo_verify.registry import available, load_controller
from avo_verify.scenario import (
    Obstacle,
    Scenario,
    ScenarioError,
    dumps_scenario,
    load_scenario,
    resolve_scenario,
    save_scenario,
)
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import METRIC_NAMES, Batch, simulate
from avo_verify.tracking import TrackBank
from avo_verify.tracks import Track, TrackError, perturb_track, read_track_file
from properties.falsify import Evaluator
from properties.families import get_family
from properties.strategies import Case


def _scenario(obstacles=(), tracks=(), t_max=20.0, dt=0.4, speed=0.8) -> Scenario:
    return origin_scenario(
        (12.0, 0.0),
        speed,
        0.3,
        min_separation=1.0,
        t_max=t_max,
        c=1.0,
        dt=dt,
        obstacles=obstacles,
        tracks=tracks,
    )


CV_OBSTACLES = (
    Obstacle(position=(11.0, 0.5), heading_deg=180.0, speed=0.6, radius=0.3),  # head-on
    Obstacle(position=(6.0, -5.0), heading_deg=90.0, speed=0.7, radius=0.3),  # crossing
    Obstacle(position=(3.0, -0.2), heading_deg=10.0, speed=0.2, radius=0.3),  # slow, ahead
)


def _as_track(o: Obstacle, times: np.ndarray, ident: int) -> Track:
    vx, vy = o.velocity
    return Track(
        id=ident,
        t=tuple(float(t) for t in times),
        xy=tuple((o.position[0] + vx * t, o.position[1] + vy * t) for t in times),
        radius=o.radius,
    )


def _irregular_times(seed: int, t_end: float) -> np.ndarray:
    """Sample times 0 .. t_end at irregular gaps (0.05 - 0.9 s), not aligned with steps."""
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(0.05, 0.9, size=int(t_end / 0.05) + 2)
    t = np.concatenate(([0.0], np.cumsum(gaps)))
    return t[: int(np.searchsorted(t, t_end)) + 1]


def _assert_same_metrics(a, b, label: str) -> None:
    for k in METRIC_NAMES:
        x, y = a.metrics[k][0], b.metrics[k][0]
        if isinstance(x, np.floating | float) and not isinstance(x, bool | np.bool_):
            assert (np.isnan(x) and np.isnan(y)) or math.isclose(
                x, y, rel_tol=1e-9, abs_tol=1e-9
            ), (label, k, x, y)
        else:
            assert x == y, (label, k, x, y)


# --------------------------------------------------------------------------- equivalence


@pytest.mark.slow
@pytest.mark.parametrize("method", available())
def test_a_constant_velocity_obstacle_written_as_a_track_gives_the_same_metrics(method) -> None:
    native = _scenario(CV_OBSTACLES)
    t_end = native.sim.t_max + native.sim.dt
    tracks = [_as_track(o, _irregular_times(i, t_end), i) for i, o in enumerate(CV_OBSTACLES)]
    as_tracks = _scenario((), tracks)
    mixed = _scenario(CV_OBSTACLES[:1], tracks[1:])  # tracks and CV obstacles in one scenario
    a = simulate(native, load_controller(method))
    assert a.metrics["steps"][0] > 5
    for sc, label in ((as_tracks, "tracks"), (mixed, "mixed")):
        b = simulate(sc, load_controller(method))
        _assert_same_metrics(a, b, f"{method}/{label}")
        assert np.allclose(
            a.metrics["per_obstacle_min_separation"],
            b.metrics["per_obstacle_min_separation"],
            rtol=1e-9,
            atol=1e-9,
        )


def test_the_equivalence_holds_with_noise_and_in_a_perturbed_campaign_batch() -> None:
    """Noisy sensing sees a track as it sees the native obstacle (the same draws)."""
    native = _scenario(CV_OBSTACLES)
    t_end = native.sim.t_max + native.sim.dt
    tracked = _scenario(
        (), [_as_track(o, np.arange(0, t_end + 0.4, 0.4), i) for i, o in enumerate(CV_OBSTACLES)]
    )
    noise = NoiseConfig(position_sigma=0.1, detection_probability=0.9, accel_sigma=0.01)
    seeds = np.arange(4)
    a = simulate(
        Batch.repeat(native, 4), load_controller("avo"), sensor=NoisySensor(noise, 3), seeds=seeds
    )
    b = simulate(
        Batch.repeat(tracked, 4), load_controller("avo"), sensor=NoisySensor(noise, 3), seeds=seeds
    )
    for k in ("min_separation", "path_length", "time_to_goal", "mode_switches"):
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- analytic


def _turning_case() -> tuple[Scenario, dict[str, float]]:
    """A straight rover (1 m/s along +x, dt 1 s) and three tracks with known minima.

    Track 1 turns twice: relative to the rover it comes down (2.2, 12 - 2 t) until t = 4.5,
    then slides across (-0.8 (t - 7.25), 3) until t = 12, then leaves: its exact minimum is
    3 m at t = 7.25 s (between steps; the sampled minimum is 3.0067 m at t = 7 s).
    Track 2 appears at t = 2.5 s (mid-step) 2 m beside the rover and moves away: minimum 2 m
    at 2.5 s, though its line (extrapolated back) passes through the rover at t = 0.5 s.
    Track 3 stands at (12, 0.5) until t = 5.5 s and is gone before the rover passes it:
    minimum sqrt(6.5^2 + 0.5^2) m at 5.5 s.
    """
    tr1 = Track(
        id=1,
        t=(0.0, 4.5, 12.0, 30.0),
        xy=((2.2, 12.0), (6.7, 3.0), (8.2, 3.0), (8.2, 39.0)),
        radius=0.5,
    )
    tr2 = Track(id=2, t=(2.5, 10.0), xy=((2.5, 2.0), (10.0, 9.5)), radius=0.5)
    tr3 = Track(id=3, t=(0.0, 5.5), xy=((12.0, 0.5), (12.0, 0.5)), radius=0.5)
    sc = origin_scenario(
        (100.0, 0.0),
        1.0,
        0.5,
        min_separation=2.5,
        t_max=20.0,
        goal_radius=1.0,
        c=1.0,
        tracks=(tr1, tr2, tr3),
    )
    return sc, {"d1": 3.0, "t1": 7.25, "d2": 2.0, "t2": 2.5, "d3": math.hypot(6.5, 0.5)}


def test_a_turning_track_gives_its_exact_minimum_between_samples_and_steps() -> None:
    sc, want = _turning_case()
    r = simulate(sc, load_controller("straight"))
    per = r.metrics["per_obstacle_min_separation"][0]
    assert per == pytest.approx([want["d1"], want["d2"], want["d3"]], abs=1e-12)
    assert r.metrics["min_separation"][0] == pytest.approx(want["d2"], abs=1e-12)
    assert r.metrics["min_separation_time"][0] == pytest.approx(want["t2"], abs=1e-12)
    assert r.metrics["min_separation_obstacle"][0] == 1
    assert r.metrics["violated"][0] and not r.metrics["collided"][0]
    # without track 2 the minimum is track 1's, at its time between two steps
    r1 = simulate(replace(sc, tracks=sc.tracks[:1]), load_controller("straight"))
    assert r1.metrics["min_separation"][0] == pytest.approx(want["d1"], abs=1e-12)
    assert r1.metrics["min_separation_time"][0] == pytest.approx(want["t1"], abs=1e-12)


def test_a_track_that_reverses_mid_step_is_closest_at_its_turn() -> None:
    """Down ``x = 3.5`` m from ``y = 5`` to ``y = 1.5`` (at t = 3.5 s, mid-step) and back up,
    against the rover at ``(t, 0)``: relative to the rover it moves along ``(u, 1.5 + u)``
    towards the turn and ``(-u, 1.5 + u)`` after it, so the exact minimum is 1.5 m at 3.5 s.
    A chord over the whole step (3 s to 4 s) would say 2 m."""
    sc, _ = _turning_case()
    tr = Track(id=4, t=(0.0, 3.5, 10.0), xy=((3.5, 5.0), (3.5, 1.5), (3.5, 8.0)), radius=0.5)
    r = simulate(replace(sc, tracks=(tr,)), load_controller("straight"))
    assert r.metrics["min_separation"][0] == pytest.approx(1.5, abs=1e-12)
    assert r.metrics["min_separation_time"][0] == pytest.approx(3.5, abs=1e-12)


def test_absent_obstacles_are_nan_in_the_trajectory_and_not_visible() -> None:
    sc, _ = _turning_case()

    class Spy:
        name = "spy"

        def reset(self, b, seeds):
            self.visible, self.rows = [], []

        def act(self, obs):
            self.visible.append(obs.visible[0].copy())
            self.rows.append(obs.obstacles[0].copy())
            return ControlOutput(
                tau=np.zeros(obs.rover.shape[0]), mode=np.zeros(obs.rover.shape[0], np.int8)
            )

    for sensor in (None, NoisySensor(NoiseConfig(position_sigma=0.05), 1)):
        spy = Spy()
        r = simulate(sc, spy, sensor=sensor, record=True)
        vis = np.array(spy.visible)
        t = np.arange(vis.shape[0]) * sc.sim.dt
        np.testing.assert_array_equal(vis[:, 1], (t >= 2.5) & (t <= 10.0))  # 2.5 s to 10 s
        np.testing.assert_array_equal(vis[:, 2], t <= 5.5)  # leaves at 5.5 s
        np.testing.assert_array_equal(vis[:, 0], t <= 30.0)
        tr = r.trajectory.obstacles[0]
        assert np.isnan(tr[:3, 1]).all() and np.isfinite(tr[3:11, 1]).all()
        if sensor is not None:
            # a new obstacle starts a new Kalman track: born at its first detection with the
            # prior's zero velocity (a coasting or re-used track would carry a velocity)
            first = spy.rows[3][1]
            assert first[2] == 0.0 and first[3] == 0.0
            assert np.isnan(spy.rows[6][2]).all()  # the departed one is dropped, not coasted


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-15.0, 15.0), min_size=6, max_size=12),
    st.lists(st.floats(0.05, 3.0), min_size=3, max_size=6),
    st.floats(-4.0, 4.0),
    st.floats(0.3, 2.0),
)
def test_the_continuous_minimum_is_never_above_a_dense_sampling(coords, gaps, t0, scale):
    """Against a straight rover, the reported minimum of a random piecewise-linear track is
    below every densely sampled distance, and within the sampling's resolution of the least."""
    n = min(len(coords) // 2, len(gaps) + 1)
    t = np.concatenate(([0.0], np.cumsum(gaps)))[:n]
    xy = np.array(coords[: 2 * n]).reshape(n, 2) + np.array([6.0, 0.0])
    tr = Track(
        id=0, t=tuple(t), xy=tuple(map(tuple, xy)), radius=0.1, time_offset=t0, time_scale=scale
    )
    if tr.position_at(0.0) is not None and math.dist(tr.position_at(0.0), (0, 0)) < 0.4:
        return
    sc = origin_scenario(
        (1000.0, 0.0),
        1.0,
        0.3,
        min_separation=1.0,
        t_max=14.0,
        goal_radius=1.0,
        c=1.0,
        dt=0.7,
        tracks=(tr,),
    )
    r = simulate(sc, load_controller("straight"))
    got = r.metrics["per_obstacle_min_separation"][0, 0]
    u = np.linspace(0.0, sc.sim.n_steps * sc.sim.dt, 20001)
    tau, p = tr.scenario_times(), tr.scenario_xy()
    present = (u >= tau[0]) & (u <= tau[-1])
    if not present.any():
        assert got == math.inf
        return
    ox, oy = np.interp(u, tau, p[:, 0]), np.interp(u, tau, p[:, 1])
    d = np.hypot(ox - u, oy)[present]
    assert got <= d.min() + 1e-9
    speed = 1.0 + np.abs(np.diff(p, axis=0)).sum(axis=1).max() / np.diff(tau).min()
    assert got >= d.min() - speed * (u[1] - u[0])


# --------------------------------------------------------------------------- files


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@settings(max_examples=25, deadline=None)
@given(
    st.dictionaries(
        st.integers(0, 50),
        st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=6),
        min_size=1,
        max_size=4,
    ),
    st.randoms(use_true_random=False),
)
def test_csv_files_read_back_exactly_with_ids_interleaved(tmp_path_factory, tracks, rnd) -> None:
    rows = [
        (0.5 * k + 0.01 * rnd.random(), i, x, y)
        for i, pts in tracks.items()
        for k, (x, y) in enumerate(pts)
    ]
    rnd.shuffle(rows)
    rows.sort(key=lambda r: r[0])  # time-major, ids interleaved (as ETH/UCY files are)
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    _write(
        path, "x,y,t,id,radius\n" + "".join(f"{x!r},{y!r},{t!r},{i},0.25\n" for t, i, x, y in rows)
    )
    got = read_track_file(path, "csv")
    assert [g.id for g in got] == sorted(tracks)
    for g in got:
        want = sorted((t, x, y) for t, i, x, y in rows if i == g.id)
        assert g.t == tuple(w[0] for w in want) and g.xy == tuple(w[1:] for w in want)
        assert g.radius == 0.25


def test_a_csv_written_by_a_spreadsheet_with_a_byte_order_mark_reads(tmp_path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes("t,id,x,y\r\n0,3,1.5,2\r\n1,3,2.5,2\r\n".encode("utf-8-sig"))
    (tr,) = read_track_file(path, "csv", radius=0.3)
    assert tr.id == 3 and tr.t == (0.0, 1.0) and tr.xy == ((1.5, 2.0), (2.5, 2.0))


BAD_CSV = {
    "missing": ("t,id,x\n0,1,2\n", "line 1", "missing columns y"),
    "non-numeric": ("t,id,x,y\n0,1,0,0\n1,1,abc,0\n", "line 3", "not a number"),
    "decreasing": ("t,id,x,y\n0,1,0,0\n2,1,1,0\n1,1,2,0\n", "line 4", "does not increase"),
    "nan": ("t,id,x,y\n0,1,0,0\n1,1,nan,0\n", "line 3", "finite"),
    "duplicate": ("t,id,x,y\n0,1,0,0\n1,2,5,5\n0,1,3,3\n", "line 4", "duplicate (t, id)"),
    "id": ("t,id,x,y\n0,1.5,0,0\n", "line 2", "integer"),
}


@pytest.mark.parametrize("kind", sorted(BAD_CSV))
def test_bad_track_files_name_the_file_the_line_and_the_reason(tmp_path, kind) -> None:
    text, line, reason = BAD_CSV[kind]
    path = _write(tmp_path / f"{kind}.csv", text)
    with pytest.raises(TrackError) as e:
        read_track_file(path, "csv", radius=0.3)
    msg = str(e.value)
    assert str(path) in msg and f"{line}:" in msg and reason in msg, msg


def test_bad_eth_ucy_lines_and_missing_frame_dt(tmp_path) -> None:
    path = _write(tmp_path / "e.txt", "0\t1\t0.0\t0.0\n10\t1\t1.0\n")
    with pytest.raises(TrackError, match=r"e\.txt: line 2: expected 4 values"):
        read_track_file(path, "eth-ucy", frame_dt=0.04, radius=0.3)
    with pytest.raises(TrackError, match="frame_dt"):
        read_track_file(path, "eth-ucy", radius=0.3)


SCENARIO_HEAD = """
[rover]
position = [0.0, 0.0]
heading_deg = 0.0
speed = 1.0
c = 1.0
radius = 0.3
[goal]
position = [10.0, 0.0]
radius = 0.5
[safety]
min_separation = 1.0
[sim]
dt = 0.4
t_max = 20.0
"""


def test_a_track_overlapping_the_rover_at_its_first_sample_names_file_and_line(tmp_path):
    _write(tmp_path / "t.csv", "t,id,x,y\n-1,7,0.4,0\n0,4,5,5\n1,7,0,0.4\n2,7,3,3\n")
    sc = _write(tmp_path / "s.toml", SCENARIO_HEAD + '[[tracks]]\nfile = "t.csv"\nradius = 0.3\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(sc)
    msg = str(e.value)
    # id 7 is at (0.2, 0.2) at t = 0, on the segment from line 2 (t = -1) to line 4
    assert "t.csv: line 2:" in msg and "id 7 overlaps the rover" in msg, msg


def test_scenarios_with_tracks_load_save_and_reload_losslessly(tmp_path) -> None:
    _write(
        tmp_path / "t.csv",
        "t,id,x,y,radius\n0,1,5,5,0.4\n2,1,6,5,0.4\n0,2,-5,3,0.2\n3,2,-5,-3,0.2\n1,3,8,8,0.3\n",
    )
    text = SCENARIO_HEAD + (
        "[[obstacles]]\nposition = [5.0, -5.0]\nheading_deg = 90.0\nspeed = 0.5\nradius = 0.3\n"
        '[[tracks]]\nfile = "t.csv"\nids = [1, 3]\noffset = [0.5, -0.25]\ntime_offset = 0.5\n'
        "rotation_deg = 30.0\ntime_scale = 1.5\n"
        '[[tracks]]\nfile = "t.csv"\nids = [2]\n'
    )
    sc = load_scenario(_write(tmp_path / "s.toml", text))
    assert sc.n_obstacles == 4 and [t.id for t in sc.tracks] == [1, 3, 2]
    assert sc.tracks[0].offset == (0.5, -0.25) and sc.tracks[2].offset == (0.0, 0.0)
    assert sc.tracks[1].radius == 0.3 and sc.tracks[2].radius == 0.2
    out = tmp_path / "elsewhere" / "saved.toml"
    out.parent.mkdir()
    save_scenario(sc, out)  # inline samples: valid without the track file
    (tmp_path / "t.csv").unlink()
    back = load_scenario(out)
    assert back == sc and dumps_scenario(back) == out.read_text()
    assert "samples = [\n    [0.0, 5.0, 5.0],\n    [2.0, 6.0, 5.0],\n]" in out.read_text()
    r1 = simulate(sc, load_controller("avo"))
    r2 = simulate(back, load_controller("avo"))
    assert r1.metrics["min_separation"][0] == r2.metrics["min_separation"][0]


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ('file = "t.csv"\nradius = 0.3\nbogus = 1\n', "tracks[0].bogus: unknown key"),
        ("radius = 0.3\n", "exactly one of file and samples"),
        ('file = "t.csv"\nradius = 0.3\ntime_scale = 0.0\n', "time_scale: must be > 0"),
        ('file = "t.csv"\nradius = 0.3\nids = [9]\n', "id 9 is not in the file"),
        ('file = "t.csv"\n', "radius: needed"),
        ('file = "t.csv"\nradius = 0.3\nframe_dt = 0.1\n', "only for format"),
        ('file = "none.csv"\nradius = 0.3\n', "cannot read file"),
        ("samples = [[0.0, 5.0, 5.0], [0.0, 6.0, 5.0]]\nradius = 0.3\n", "does not increase"),
    ],
)
def test_bad_tracks_tables_are_reported_with_their_key(tmp_path, table, needle) -> None:
    _write(tmp_path / "t.csv", "t,id,x,y\n0,1,5,5\n1,1,6,6\n")
    path = _write(tmp_path / "s.toml", SCENARIO_HEAD + "[[tracks]]\n" + table)
    with pytest.raises(ScenarioError, match=None) as e:
        load_scenario(path)
    assert needle in str(e.value), str(e.value)


def test_the_builtin_crowd_scenario_is_the_synthetic_eth_ucy_file() -> None:
    sc = resolve_scenario("crowd")
    assert "SYNTHETIC" in sc.description and len(sc.tracks) == 5
    assert {t.id for t in sc.tracks} == {1, 2, 3, 4, 5}
    # frames every 10 at 0.04 s: samples every 0.4 s; walker 2 appears at 2 s
    assert sc.tracks[1].t[0] == pytest.approx(2.0) and np.allclose(np.diff(sc.tracks[1].t), 0.4)
    r = simulate(sc, load_controller("straight"))
    # walker 1 comes head-on 0.4 m beside the line: the straight rover passes it at 0.4 m, t = 7
    assert r.metrics["per_obstacle_min_separation"][0, 0] == pytest.approx(0.4, abs=1e-9)


# --------------------------------------------------------------------------- batches


def test_episodes_share_the_recorded_samples() -> None:
    sc = resolve_scenario("crowd")
    b = Batch.repeat(sc, 500)
    assert b.track_t.shape == (5, 41) and b.track_xy.shape == (5, 41, 2)
    assert b.track_affine.shape == (500, 5, 4) and b.obstacles0.shape == (500, 5, 4)
    assert np.isnan(b.obstacles0[:, 1]).all()  # walker 2 is absent at t = 0
    other = replace(sc, tracks=(replace(sc.tracks[0], xy=sc.tracks[0].xy[::-1]), *sc.tracks[1:]))
    with pytest.raises(ValueError, match="share the recorded tracks"):
        Batch.from_scenarios([sc, other])


@settings(max_examples=40, deadline=None)
@given(
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.floats(-180, 180),
    st.floats(-0.5, 0.5),
)
def test_perturbations_move_a_track_rigidly_and_scale_its_time(shift, rot, dv) -> None:
    tr = resolve_scenario("crowd").tracks[2]  # the walker that turns
    p2 = perturb_track(tr, shift, rot, dv)
    v = tr.mean_speed()
    if 1.0 + dv / v <= 0.0:
        assert p2 is None
        return
    a, b = tr.scenario_xy(), p2.scenario_xy()
    # rigid: every pairwise distance kept; the first sample moves by the shift only
    da = np.hypot(*(a[:, None] - a[None]).transpose(2, 0, 1))
    db = np.hypot(*(b[:, None] - b[None]).transpose(2, 0, 1))
    np.testing.assert_allclose(da, db, atol=1e-9)
    np.testing.assert_allclose(b[0], a[0] + np.array(shift), atol=1e-12)
    # time scaled about t = 0 so that the mean speed changes by dv
    path = np.hypot(*np.diff(b, axis=0).T).sum()
    span = np.ptp(p2.scenario_times())
    assert path / span == pytest.approx(v + dv, rel=1e-9)


def test_campaign_perturbations_perturb_tracks_and_keep_old_streams() -> None:
    sc = resolve_scenario("crowd")
    cfg = PerturbConfig(
        obstacle_position_sigma=0.5, obstacle_heading_sigma_deg=5.0, obstacle_speed_sigma=0.1
    )
    p = perturb_scenario(sc, cfg, np.random.default_rng(1))
    assert all(a.t == b.t and a.xy == b.xy for a, b in zip(p.tracks, sc.tracks, strict=True))
    assert all(
        a.offset != (0.0, 0.0) and a.rotation_deg != 0.0 and a.time_scale != 1.0 for a in p.tracks
    )
    Batch.from_scenarios([sc, p])  # one batch: the samples are shared
    # a scenario without tracks draws exactly what it drew before tracks existed
    paper = resolve_scenario("paper")
    rng = np.random.default_rng(7)
    got = perturb_scenario(paper, PerturbConfig(obstacle_position_sigma=0.5), rng)
    rng2 = np.random.default_rng(7)
    n = rng2.standard_normal(5 + 4 * paper.n_obstacles)
    assert got.obstacles[0].position[0] == paper.obstacles[0].position[0] + 0.5 * n[5]
    assert rng.standard_normal() == rng2.standard_normal()


@settings(max_examples=30, deadline=None)
@given(
    st.integers(0, 2**32 - 1), st.integers(1, 6), st.lists(st.booleans(), min_size=3, max_size=3)
)
def test_a_dropped_kalman_track_restarts_and_the_others_are_untouched(seed, k_drop, mask) -> None:
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(12, 3, 2)) + np.arange(12)[:, None, None] * 0.5
    mk = {"meas_sigma": 0.2, "accel_sigma": 0.05, "init_vel_sigma": 0.3}
    ref, bank = TrackBank((3,), 0.5, **mk), TrackBank((3,), 0.5, **mk)
    drop = np.array(mask)
    for k in range(12):
        if k == k_drop:
            bank.drop(drop)
        m_ref, _, _ = ref.step(z[k])
        m, _, live = bank.step(z[k])
        keep = ~drop if k >= k_drop else np.ones(3, bool)
        np.testing.assert_array_equal(m[keep], m_ref[keep])
        if k == k_drop:  # re-born at this detection: the measurement and a zero velocity
            np.testing.assert_array_equal(m[drop, :2], z[k][drop])
            assert (m[drop, 2:] == 0.0).all() and live.all()


def test_falsification_batches_cases_with_and_without_tracks_apart() -> None:
    """A corpus may mix a track family's cases with constant-velocity ones of the same M and
    dt: they cannot share a batch (their recorded samples differ), and each gets the
    robustness it has alone."""
    cv = Case(get_family("head-on").scenario(get_family("head-on").center()))
    fam = get_family("recorded-track")
    tr = Case(fam.scenario(fam.center()))
    ev = Evaluator("straight", "min_separation")
    both = ev.robustness([cv, tr, cv])
    assert both[0] == both[2] == ev.robustness([cv])[0]
    assert both[1] == ev.robustness([tr])[0]
