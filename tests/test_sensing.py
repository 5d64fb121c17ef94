"""Measurement models and the noisy, tracked sensor (avo_verify.sensing)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scenarios import origin_scenario

from avo_verify.controller import ControlOutput
from avo_verify.geometry import segment_closest
from avo_verify.registry import load_controller
from avo_verify.scenario import Obstacle, Scenario, resolve_scenario
from avo_verify.sensing import (
    DRAWS_PER_OBSTACLE,
    MIN_TRACKER_SIGMA,
    NoiseConfig,
    NoisySensor,
    measure,
    perturb_seed_sequence,
    sensor_seed_sequence,
    tracker_sigma,
)
from avo_verify.simulator import METRIC_NAMES, Batch, PerfectSensor, simulate


def tiny(t_max: float = 150.0) -> Scenario:
    """A short scenario: three crossing obstacles, the rover at 0.5 m/s to (40, 0)."""
    return origin_scenario(
        (40.0, 0.0),
        0.5,
        1.0,
        goal_radius=1.0,
        min_separation=4.0,
        t_max=t_max,
        obstacles=(
            Obstacle((15.0, 9.0), -90.0, 0.3, 1.0),
            Obstacle((25.0, -12.0), 90.0, 0.25, 1.0),
            Obstacle((45.0, 5.0), 190.0, 0.2, 1.0),
        ),
        name="tiny",
    )


def assert_metrics_equal(a: dict, b: dict) -> None:
    for k in (*METRIC_NAMES, "per_obstacle_min_separation"):
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k


NOISY = NoiseConfig(
    position_sigma=0.4,
    range_sigma=0.2,
    bearing_sigma_deg=1.0,
    detection_range=30.0,
    detection_probability=0.8,
    accel_sigma=0.01,
)


# --------------------------------------------------------------------------- zero noise


@pytest.mark.parametrize("method", ["avo", "vo", "straight"])
@pytest.mark.parametrize("scenario", ["tiny", "paper", "swarm"])
def test_zero_noise_reproduces_the_noiseless_run_exactly(method, scenario):
    s = tiny() if scenario == "tiny" else resolve_scenario(scenario)
    batch = Batch.repeat(s, 2)
    seeds = np.array([4, 9])
    perfect = simulate(batch, load_controller(method), sensor=PerfectSensor(), seeds=seeds)
    # the tracker parameters must not matter when there is nothing to filter
    cfg = NoiseConfig(accel_sigma=0.3, init_velocity_sigma=2.0)
    assert cfg.is_perfect
    zero = simulate(batch, load_controller(method), sensor=NoisySensor(cfg, 123), seeds=seeds)
    assert_metrics_equal(zero.metrics, perfect.metrics)


def test_a_filter_at_zero_noise_would_not_reproduce_the_truth():
    # why the zero-noise case bypasses the filter: an effectively unlimited but finite range
    # sends the exact positions through the tracker, whose tracks start with zero velocity
    s = tiny()
    perfect = simulate(s, load_controller("avo"), record=True)
    cfg = NoiseConfig(detection_range=1e9)
    assert not cfg.is_perfect
    tracked = simulate(s, load_controller("avo"), sensor=NoisySensor(cfg, 0), record=True)
    est = tracked.trajectory.estimates[0, :-1]
    truth = tracked.trajectory.obstacles[0, :-1]
    assert np.array_equal(est[0, :, 2:], np.zeros((3, 2)))  # initiated at rest
    assert not np.array_equal(est[0, :, 2:], truth[0, :, 2:])
    np.testing.assert_allclose(est[:, :, :2], truth[:, :, :2], atol=1e-6)  # positions exact
    assert perfect.metrics["min_separation"][0] != tracked.metrics["min_separation"][0]


# --------------------------------------------------------------------------- streams


def test_the_sensor_draws_from_the_sensor_child_of_seed_and_episode():
    # contract: episode e's noise comes from SeedSequence([seed, e]).spawn(2)[1]
    seed, episode = 77, 5
    ss = np.random.SeedSequence([seed, episode]).spawn(2)
    assert np.array_equal(
        sensor_seed_sequence(seed, episode).generate_state(4), ss[1].generate_state(4)
    )
    assert np.array_equal(
        perturb_seed_sequence(seed, episode).generate_state(4), ss[0].generate_state(4)
    )
    s = tiny()
    m = s.n_obstacles
    cfg = NoiseConfig(position_sigma=0.5, detection_probability=0.5, detection_range=1e9)
    sensor = NoisySensor(cfg, seed)
    batch = Batch.from_scenarios([s])
    sensor.reset(batch, np.array([episode]))
    draws = np.random.Generator(np.random.PCG64(ss[1])).standard_normal(
        (100, m, DRAWS_PER_OBSTACLE)
    )
    rover = batch.rover0.copy()
    truth = batch.obstacles0.copy()
    thr = -0.0  # Phi^-1(0.5)
    for k in range(100):
        z = measure(rover[:, :2], truth, draws[None, k], cfg)
        expected = truth[0, :, :2] + 0.5 * draws[k, :, 3:5]
        detected = draws[k, :, 0] < thr
        np.testing.assert_array_equal(np.isfinite(z[0, :, 0]), detected)
        np.testing.assert_array_equal(z[0][detected], expected[detected])
        sensor.observe(k * 1.0, rover, truth)
    # and the sensor saw exactly those detections: tracks start at the first detection
    first = np.argmax(draws[:, :, 0] < thr, axis=0)
    sensor.reset(batch, np.array([episode]))
    for k in range(int(first.max()) + 1):
        _, _, visible = sensor.observe(k * 1.0, rover, truth)
        np.testing.assert_array_equal(visible[0], first <= k)


def _run_sensor(cfg, seed, batch, episodes, steps):
    sensor = NoisySensor(cfg, seed)
    sensor.reset(batch, episodes)
    rover = batch.rover0.copy()
    obs = batch.obstacles0.copy()
    out = []
    for k in range(steps):
        mean, cov, vis = sensor.observe(k * batch.dt, rover, obs)
        out.append((mean.copy(), cov.copy(), vis.copy()))
        obs[..., :2] += obs[..., 2:] * batch.dt
        rover[:, 0] += 0.5 * batch.dt
    return out


@given(
    episodes=st.lists(st.integers(0, 10_000), min_size=2, max_size=9, unique=True),
    pick=st.integers(0, 8),
    seed=st.integers(0, 2**32),
    steps=st.integers(1, 150),
)
def test_an_episodes_noise_does_not_depend_on_its_batch(episodes, pick, seed, steps):
    s = tiny()
    pick = pick % len(episodes)
    big = _run_sensor(NOISY, seed, Batch.repeat(s, len(episodes)), np.array(episodes), steps)
    one = _run_sensor(NOISY, seed, Batch.repeat(s, 1), np.array([episodes[pick]]), steps)
    for (m1, c1, v1), (mb, cb, vb) in zip(one, big, strict=True):
        assert np.array_equal(v1[0], vb[pick])
        assert np.array_equal(m1[0], mb[pick], equal_nan=True)
        assert np.array_equal(c1[0], cb[pick], equal_nan=True)
    # and different episodes get different noise
    other = (pick + 1) % len(episodes)
    both = [(mb, vb[pick] & vb[other]) for mb, _, vb in big if (vb[pick] & vb[other]).any()]
    if both:
        assert any(not np.array_equal(mb[pick][c], mb[other][c]) for mb, c in both)


def test_simulated_episodes_do_not_depend_on_the_batch_composition():
    # whole closed loop: AVO on tracked estimates, episodes alone vs in one batch
    rng = np.random.default_rng(3)
    scenarios = []
    for _ in range(5):
        s = tiny()
        obs = tuple(
            Obstacle(
                (o.position[0] + rng.normal(0, 1), o.position[1] + rng.normal(0, 1)),
                o.heading_deg + rng.normal(0, 5),
                o.speed,
                o.radius,
            )
            for o in s.obstacles
        )
        scenarios.append(s.with_obstacles(obs))
    episodes = np.array([12, 3, 40, 7, 0])
    together = simulate(
        Batch.from_scenarios(scenarios),
        load_controller("avo"),
        sensor=NoisySensor(NOISY, 5),
        seeds=episodes,
    )
    for j, (s, e) in enumerate(zip(scenarios, episodes, strict=True)):
        alone = simulate(
            Batch.from_scenarios([s]),
            load_controller("avo"),
            sensor=NoisySensor(NOISY, 5),
            seeds=np.array([e]),
        )
        for k in (*METRIC_NAMES, "per_obstacle_min_separation"):
            a, b = np.asarray(alone.metrics[k])[0], np.asarray(together.metrics[k])[j]
            assert np.array_equal(a, b, equal_nan=True), (k, j)


# --------------------------------------------------------------------------- truth vs estimates


class Spy:
    """Wraps a controller and records what it saw."""

    def __init__(self, inner):
        self.inner = inner
        self.name = "spy"
        self.seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def reset(self, n, seed=None):
        self.inner.reset(n, seed)

    def act(self, obs) -> ControlOutput:
        self.seen.append((obs.obstacles.copy(), obs.covariances.copy(), obs.visible.copy()))
        return self.inner.act(obs)

    def describe(self):
        return {}


def test_the_controller_sees_tracked_estimates_and_the_metrics_use_the_truth():
    s = tiny()
    spy = Spy(load_controller("avo"))
    r = simulate(s, spy, sensor=NoisySensor(NOISY, 1), seeds=np.array([0]), record=True)
    tr = r.trajectory
    n = len(spy.seen)
    est = np.stack([e for e, _, _ in spy.seen])[:, 0]
    vis = np.stack([v for _, _, v in spy.seen])[:, 0]
    cov = np.stack([c for _, c, _ in spy.seen])[:, 0]
    # the true obstacles move exactly at constant velocity: the sensor did not touch them
    t = tr.t[: n + 1]
    states = s.obstacle_states()
    expect = states[None, :, :2] + states[None, :, 2:] * t[:, None, None]
    np.testing.assert_allclose(tr.obstacles[0, : n + 1, :, :2], expect, atol=1e-9)
    # obstacle 2 starts 45 m away, beyond the 30 m range: not visible at first
    assert not vis[0, 2] and vis[:, 2].any()
    # a track, once initialised, stays visible (coasting through dropouts)
    for i in range(3):
        first = int(np.argmax(vis[:, i]))
        assert vis[first:, i].all()
        assert np.isnan(est[:first, i]).all() and np.isfinite(est[first:, i]).all()
        assert np.isfinite(cov[first:, i]).all() and (cov[first:, i, 0, 0] > 0).all()
    # the estimates differ from the truth, by about the measurement noise
    err = np.hypot(*(est[..., :2] - tr.obstacles[0, :n, :, :2])[vis].T)
    assert err.min() > 0.0 and 0.05 < np.sqrt(np.mean(err**2)) < 3.0
    # the metric is the continuous minimum of the TRUE distances along the recorded run (the
    # last step is cut at the goal entry, so it lies between the two recomputations)
    d0 = tr.obstacles[0, :n, :, :2] - tr.rover[0, :n, None, :2]
    d1 = tr.obstacles[0, 1 : n + 1, :, :2] - tr.rover[0, 1 : n + 1, None, :2]
    _, seg = segment_closest(d0, d1)
    ms = r.metrics["min_separation"][0]
    assert seg.min() - 1e-9 <= ms <= seg[:-1].min() + 1e-9
    est_min = np.nanmin(np.hypot(*(est[..., :2] - tr.rover[0, :n, None, :2]).T))
    assert abs(est_min - ms) > 1e-6  # what the controller believed is not what is reported


def test_zero_sigma_with_dropouts_keeps_the_filter_finite():
    # R = 0 and Q = 0 would make the innovation covariance singular; the sigma floor avoids it
    cfg = NoiseConfig(detection_probability=0.6)
    spy = Spy(load_controller("avo"))
    simulate(tiny(), spy, sensor=NoisySensor(cfg, 2), seeds=np.array([0]))
    for est, cov, vis in spy.seen:
        assert np.isfinite(est[vis]).all() and np.isfinite(cov[vis]).all()
    est, _, vis = spy.seen[-1]
    assert vis.all()
    assert tracker_sigma(cfg, 10.0) == MIN_TRACKER_SIGMA


# --------------------------------------------------------------------------- measurement model


def _draws(rng, shape):
    return rng.standard_normal((*shape, DRAWS_PER_OBSTACLE))


def test_detection_probability_and_range():
    rng = np.random.default_rng(0)
    n = 200_000
    rover = np.zeros((n, 2))
    truth = np.zeros((n, 2, 2))
    truth[:, 0] = (10.0, 0.0)  # inside the range
    truth[:, 1] = (0.0, 20.000001)  # just outside
    cfg = NoiseConfig(detection_range=20.0, detection_probability=0.3)
    z = measure(rover, truth, _draws(rng, (n, 2)), cfg)
    hits = np.isfinite(z[:, 0, 0])
    # binomial: sd = sqrt(0.3 * 0.7 / n) = 0.001; six sd
    assert abs(hits.mean() - 0.3) < 0.006
    assert not np.isfinite(z[:, 1]).any()
    np.testing.assert_array_equal(z[hits, 0], truth[hits, 0])  # no noise configured
    always = measure(rover, truth, _draws(rng, (n, 2)), NoiseConfig(detection_range=20.0))
    assert np.isfinite(always[:, 0]).all()
    never = measure(rover, truth, _draws(rng, (n, 2)), NoiseConfig(detection_probability=0.0))
    assert not np.isfinite(never).any()


def test_range_bearing_noise_is_radial_and_tangential():
    rng = np.random.default_rng(1)
    n = 100_000
    rover = np.tile([3.0, -2.0], (n, 1))
    r_true = 50.0
    ang = 0.7
    truth = (rover + r_true * np.array([math.cos(ang), math.sin(ang)]))[:, None, :]
    cfg = NoiseConfig(range_sigma=0.3, bearing_sigma_deg=2.0)
    z = measure(rover, truth, _draws(rng, (n, 1)), cfg)[:, 0]
    rel = z - rover
    r = np.hypot(rel[:, 0], rel[:, 1])
    b = np.arctan2(rel[:, 1], rel[:, 0])
    assert np.std(r) == pytest.approx(0.3, rel=0.02)
    assert np.mean(r) == pytest.approx(r_true, abs=0.01)
    assert np.std(b) == pytest.approx(math.radians(2.0), rel=0.02)
    # Cartesian noise alone: per-axis sigma, isotropic
    cz = measure(rover, truth, _draws(rng, (n, 1)), NoiseConfig(position_sigma=0.7))[:, 0]
    err = cz - truth[:, 0]
    np.testing.assert_allclose(err.std(axis=0), [0.7, 0.7], rtol=0.02)
    assert abs(np.corrcoef(err.T)[0, 1]) < 0.02


def test_tracker_sigma_bounds_the_range_bearing_noise():
    cfg = NoiseConfig(position_sigma=0.3, range_sigma=0.4, bearing_sigma_deg=1.0)
    r_ref = np.array([1.0, 100.0])
    got = tracker_sigma(cfg, r_ref)
    tangential = 100.0 * math.radians(1.0)
    np.testing.assert_allclose(got, [math.hypot(0.3, 0.4), math.hypot(0.3, tangential)])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("position_sigma", -0.1),
        ("range_sigma", math.nan),
        ("bearing_sigma_deg", math.inf),
        ("accel_sigma", -1.0),
        ("detection_probability", 1.5),
        ("detection_probability", -0.1),
        ("detection_range", 0.0),
        ("detection_range", math.nan),
        ("init_velocity_sigma", 0.0),
        ("position_sigma", True),
    ],
)
def test_noise_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**{field: value})


def test_observe_out_of_order_is_an_error():
    s = tiny()
    sensor = NoisySensor(NOISY, 0)
    batch = Batch.from_scenarios([s])
    sensor.reset(batch, None)
    sensor.observe(0.0, batch.rover0, batch.obstacles0)
    with pytest.raises(RuntimeError, match="step 1"):
        sensor.observe(5.0, batch.rover0, batch.obstacles0)


def test_the_noise_block_size_is_only_a_speed_knob(monkeypatch):
    import avo_verify.sensing as sensing

    s = tiny()
    batch = Batch.repeat(s, 3)
    eps = np.array([2, 8, 5])
    default = _run_sensor(NOISY, 9, batch, eps, 120)
    monkeypatch.setattr(sensing, "BLOCK_STEPS", 8)  # 15 generator calls instead of 1
    assert sensing.block_steps(3, 3) == 8
    small = _run_sensor(NOISY, 9, batch, eps, 120)
    for (m1, c1, v1), (m2, c2, v2) in zip(default, small, strict=True):
        assert np.array_equal(v1, v2)
        assert np.array_equal(m1, m2, equal_nan=True) and np.array_equal(c1, c2, equal_nan=True)
