"""The fused episode loop gives the step-by-step simulator's numbers, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.adaptive_vo import AdaptiveVO, AdaptiveVOParams
from avo_verify.campaign import PerturbConfig, perturb_scenario
from avo_verify.fused import fused_law
from avo_verify.guidance import StraightLine
from avo_verify.registry import load_controller
from avo_verify.scenario import BUILTIN_SCENARIOS, resolve_scenario
from avo_verify.sensing import NoiseConfig, NoisySensor, sensor_normals
from avo_verify.simulator import METRIC_NAMES, Batch, PerfectSensor, simulate

CARTESIAN = NoiseConfig(
    position_sigma=0.5, accel_sigma=0.001, detection_range=40.0, detection_probability=0.9
)
POLAR = NoiseConfig(
    range_sigma=0.3, bearing_sigma_deg=1.5, detection_probability=0.8, detection_range=20.0
)
NOISES = {"perfect-sensor": None, "cartesian": CARTESIAN, "polar": POLAR}


def _batch(name: str, n: int, seed: int = 3) -> Batch:
    """``n`` perturbed copies of a built-in (different encounters in one batch)."""
    base = resolve_scenario(name)
    rng = np.random.default_rng(seed)
    perturb = PerturbConfig(obstacle_position_sigma=1.0, rover_heading_sigma_deg=3.0)
    return Batch.from_scenarios([perturb_scenario(base, perturb, rng) for _ in range(n)])


def _both(batch: Batch, make, noise: NoiseConfig | None, seed: int = 5, **sensor_kw):
    """The same run through the fused loop and step by step."""
    eps = np.arange(batch.size) + 11
    out = []
    for fused in (True, False):
        sensor = PerfectSensor() if noise is None else NoisySensor(noise, seed, **sensor_kw)
        out.append(simulate(batch, make(), sensor=sensor, seeds=eps, fused=fused))
    return out


def _assert_same(a, b) -> None:
    for key in (*METRIC_NAMES, "per_obstacle_min_separation"):
        np.testing.assert_array_equal(a.metrics[key], b.metrics[key], err_msg=key, strict=True)
    assert a.info == b.info


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
@pytest.mark.parametrize("noise", ["cartesian", "polar"])
def test_every_builtin_with_sensor_noise_gives_the_stepwise_numbers(name, noise):
    fused, stepwise = _both(_batch(name, 6), lambda: load_controller("avo"), NOISES[noise])
    _assert_same(fused, stepwise)


@pytest.mark.parametrize(
    "method",
    ["avo", "avo-paper", "avo-ua", "straight", "avo-least-turn", "avo-no-ff", "vo", "vo-ua"],
)
@pytest.mark.slow
@pytest.mark.parametrize("noise", sorted(NOISES))
def test_every_fused_controller_gives_the_stepwise_numbers(method, noise):
    variants = {
        "avo-least-turn": lambda: AdaptiveVO(AdaptiveVOParams(side="least-turn", hold_side=False)),
        "avo-no-ff": lambda: AdaptiveVO(
            AdaptiveVOParams(feedforward=False, cone_angle="atan2", derivative_on_switch=True)
        ),
    }
    make = variants.get(method, lambda: load_controller(method))
    fused, stepwise = _both(_batch("crossing", 8), make, NOISES[noise])
    _assert_same(fused, stepwise)
    # the wall-clock metrics are measured in the loop, not left empty
    assert np.all(fused.metrics["step_compute_us_median_wall"] > 0.0)


NOISE_MODELS = st.builds(
    NoiseConfig,
    position_sigma=st.floats(0.0, 2.0),
    range_sigma=st.sampled_from([0.0, 0.2]),
    bearing_sigma_deg=st.sampled_from([0.0, 2.0]),
    detection_probability=st.floats(0.3, 1.0),
    detection_range=st.sampled_from([float("inf"), 15.0, 30.0]),
    accel_sigma=st.just(0.002),
)


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    noise=NOISE_MODELS,
    risk_level=st.sampled_from([None, 0.01, 0.2]),
    jump=st.sampled_from([0.1, float("inf")]),
)
@pytest.mark.slow
def test_random_noise_models_and_options_give_the_stepwise_numbers(seed, noise, risk_level, jump):
    params = AdaptiveVOParams(feedforward_jump=jump)
    fused, stepwise = _both(
        _batch("paper", 3, seed % 1000),
        lambda: AdaptiveVO(params, risk_level=risk_level),
        noise,
        seed=seed,
    )
    _assert_same(fused, stepwise)


def test_the_input_vector_of_rare_event_estimation_drives_the_fused_loop():
    batch = _batch("head-on", 4)
    eps = np.arange(batch.size) + 11
    steps = int(batch.n_steps.max())
    u = np.stack([sensor_normals(5, int(e), steps, batch.n_obstacles) for e in eps])
    seeded, stepwise = _both(batch, lambda: load_controller("avo"), CARTESIAN)
    (given_u,) = [simulate(batch, load_controller("avo"), sensor=NoisySensor(CARTESIAN, inputs=u))]
    _assert_same(given_u, seeded)
    _assert_same(seeded, stepwise)


def test_too_short_an_input_vector_fails_the_same_way_on_both_paths():
    batch = _batch("paper", 2)
    u = np.zeros((2, 50, batch.n_obstacles, 5))
    for fused in (True, False):
        with pytest.raises(RuntimeError, match="inputs cover 50 steps"):
            simulate(
                batch, load_controller("avo"), sensor=NoisySensor(CARTESIAN, inputs=u), fused=fused
            )


@pytest.mark.slow
@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_velocity_obstacles_give_the_stepwise_numbers_on_every_builtin(name):
    # several obstacles: vo-single's one cone differs from vo's all cones here
    for method in ("vo", "vo-single", "vo-ua"):
        fused, stepwise = _both(_batch(name, 4), lambda m=method: load_controller(m), CARTESIAN)
        _assert_same(fused, stepwise)


def test_subclasses_and_other_controllers_step_from_python():
    class Tweaked(AdaptiveVO):
        pass

    class LoudSensor(NoisySensor):
        def observe(self, t, rover, obstacles):
            return super().observe(t, rover, obstacles)

    assert fused_law(AdaptiveVO()) is not None and fused_law(StraightLine()) is not None
    assert fused_law(Tweaked()) is None
    assert fused_law(load_controller("vo")) is not None

    class TweakedVO(type(load_controller("vo"))):
        pass

    assert fused_law(TweakedVO()) is None
    assert fused_law(load_controller("orca")) is None
    sensor = LoudSensor(CARTESIAN, 1)
    sensor.reset(_batch("paper", 1), None)
    assert sensor.fused_feed() is None
    assert NoisySensor(CARTESIAN, 1).fused_feed is not None
