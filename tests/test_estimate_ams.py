"""Adaptive multilevel splitting: the random walk against its quadrature reference, the
interval's coverage, the resumable fused loop against ``simulate``, the replay, worker
independence, the spec and the CLI, and agreement with crude Monte Carlo on sensor noise."""

from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from avo_verify.campaign import Executor
from avo_verify.cli import main
from avo_verify.errors import InputError
from avo_verify.estimate import load_estimate_spec
from avo_verify.estimate.ams import (
    RandomWalk,
    ams_rounds,
    ams_run,
    random_walk_probability,
    random_walk_task,
    run_summary,
    t_lognormal_interval,
)
from avo_verify.estimate.ams_episodes import STRIDE, EpisodeSystem
from avo_verify.estimate.ams_spec import ams_estimate
from avo_verify.registry import load_controller
from avo_verify.scenario import resolve_scenario
from avo_verify.sensing import DRAWS_PER_OBSTACLE, NoiseConfig, NoisySensor
from avo_verify.simulator import Batch, simulate

ROOT = Path(__file__).resolve().parents[1]
A_1E3 = 14.23
"""Level of the 20-step standard walk crossed with probability 1.0e-3 (quadrature)."""


# ------------------------------------------------------------------ the random walk


def test_quadrature_reference_converged_and_matches_crude() -> None:
    """The reference does not move when the grid doubles, and crude Monte Carlo (exact
    Clopper-Pearson 99.9 % interval, error rate 1e-3) contains it at a moderate level."""
    p1, p2 = random_walk_probability(A_1E3, 20, 1602), random_walk_probability(A_1E3, 20)
    assert abs(p1 / p2 - 1.0) < 1e-8
    assert abs(p2 - 1e-3) < 1e-6
    a, n = 6.0, 100_000
    x = np.random.default_rng(3).standard_normal((n, 20)).cumsum(axis=1).max(axis=1)
    k = int((x >= a).sum())
    lo = stats.beta.ppf(0.0005, k, n - k + 1)
    hi = stats.beta.ppf(0.9995, k + 1, n - k)
    assert lo <= random_walk_probability(a, 20) <= hi


def test_ams_run_is_unbiased_on_the_walk() -> None:
    """200 runs (N = 50, k = 5) at 1e-3: their mean within 4 standard errors of the reference
    (a normal-approximation error rate of 6e-5); a biased splitting (ties not killed, the
    product of (1 - k/N)) would be off by its tie fraction."""
    p = random_walk_probability(A_1E3, 20)
    est = [ams_run(RandomWalk(A_1E3, 20), 50, 5, 17, r).probability for r in range(200)]
    se = np.std(est, ddof=1) / math.sqrt(len(est))
    assert abs(np.mean(est) - p) <= 4.0 * se
    assert se / p < 0.1  # the test has power: a 40 % bias would fail it


@pytest.mark.slow
def test_interval_coverage_on_the_walk_over_100_seeds() -> None:
    """The stated 95 % interval of :func:`ams_rounds` (the spec's rule: rounds, target 10 %,
    budget 1,000 episode-equivalents) covers the 1e-3 reference in at least 88 of 100 seeds:
    with a true coverage of 95 % that fails with probability binom.cdf(87, 100, .95)."""
    p = random_walk_probability(A_1E3, 20)
    hit = 0
    for seed in range(100):
        r = ams_rounds(partial(random_walk_task, A_1E3, 20, 50, 5, seed), 1000, 0.1, 0.95)
        hit += r.ci_low <= p <= r.ci_high
    assert stats.binom.cdf(87, 100, 0.95) < 0.01
    assert hit >= 88, f"coverage {hit} / 100"


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(4, 40),
    k=st.integers(1, 10),
    seed=st.integers(0, 2**32),
    a=st.floats(0.5, 8.0),
)
def test_ams_run_invariants(n: int, k: int, seed: int, a: float) -> None:
    """Any run: levels increase, at least k killed each time, the estimate is the product
    formula, in [0, 1], and the same seed gives the same run."""
    k = min(k, n - 1)
    r1 = ams_run(RandomWalk(a, 10), n, k, seed, 0)
    r2 = ams_run(RandomWalk(a, 10), n, k, seed, 0)
    assert r1.probability == r2.probability and r1.levels == r2.levels
    assert all(b > c for b, c in zip(r1.levels[1:], r1.levels[:-1], strict=False))
    assert all(kk >= k for kk in r1.killed)
    assert 0.0 <= r1.probability <= 1.0
    if not r1.extinct:
        prod = math.prod(1 - kk / n for kk in r1.killed)
        assert r1.probability == pytest.approx(prod * r1.failures / n, rel=1e-12)
    for rep in r1.replicas:
        assert np.all(np.diff(rep.path) >= 0)  # running maxima


def test_t_lognormal_interval() -> None:
    """Positive, containing p, wider than the normal-quantile one; uninformative below 2."""
    lo, hi = t_lognormal_interval(1e-3, 0.2, 8, 0.95)
    z = stats.norm.ppf(0.975)
    s = math.sqrt(math.log1p(0.04))
    assert 0 < lo < 1e-3 < hi and lo < 1e-3 * math.exp(-z * s)
    assert t_lognormal_interval(1e-3, 0.2, 1, 0.95) == (0.0, 1.0)
    assert t_lognormal_interval(0.0, math.inf, 8, 0.95) == (0.0, 1.0)


def test_rounds_do_not_depend_on_the_mapper() -> None:
    """The same runs through an executor's map as in this process."""
    task = partial(random_walk_task, 8.0, 20, 30, 3, 4)
    serial = ams_rounds(task, 400, 0.05, 0.95)
    with Executor("local", 2) as ex:
        pooled = ams_rounds(
            task,
            400,
            0.05,
            0.95,
            lambda fn, idx: ex.map(random_walk_task, [(8.0, 20, 30, 3, 4, i) for i in idx]),
        )
    assert serial.runs == pooled.runs
    assert serial.probability == pooled.probability


# ------------------------------------------------------------------ episodes


def _head_on(sigma: float = 0.3):
    return resolve_scenario("head-on"), NoiseConfig(position_sigma=sigma)


def test_fresh_replica_is_the_simulators_episode_bit_for_bit() -> None:
    """A fresh replica's minimum separation and steps equal ``simulate``'s (fused and step by
    step) given the same normals (the replica's stream drawn in blocks of STRIDE)."""
    sc, noise = _head_on()
    system = EpisodeSystem(sc, "avo", noise, score="separation")
    key = (5, 0, 0, 3)
    rep = system.fresh([key])[0]
    gen = np.random.default_rng(np.random.SeedSequence(list(key)))
    t = -(-sc.sim.n_steps // STRIDE) * STRIDE
    u = gen.standard_normal((t, sc.n_obstacles, DRAWS_PER_OBSTACLE))
    for fused in (True, False):
        r = simulate(
            Batch.from_scenarios([sc]),
            load_controller("avo"),
            sensor=NoisySensor(noise, inputs=u[None]),
            fused=fused,
        )
        assert r.metrics["min_separation"][0] == rep.handle.metrics["min_separation"]
        assert int(r.metrics["steps"][0]) == len(rep.path) - 1
        assert rep.score == -(r.metrics["min_separation"][0] - sc.safety.min_separation)


def test_copy_replays_the_parents_path_then_diverges() -> None:
    """A copy at step s (not a snapshot step) has the parent's score path up to s, bit for
    bit, and its own after; the replay's steps are counted in the cost."""
    sc, noise = _head_on()
    system = EpisodeSystem(sc, "avo", noise)
    parent = system.fresh([(1, 0, 0, 0)])[0]
    before = system.simulated_steps
    s = 3 * STRIDE + 7
    child = system.clone([parent], [s], [(1, 0, 1, 0)])[0]
    assert np.array_equal(child.path[: s + 1], parent.path[: s + 1])
    assert not np.array_equal(child.path, parent.path)
    assert system.simulated_steps - before == 7 + (len(child.path) - 1 - s)
    # a copy of the copy, at a later step, replays the copy's own noise
    grand = system.clone([child], [s + 40], [(1, 0, 2, 0)])[0]
    assert np.array_equal(grand.path[: s + 41], child.path[: s + 41])


@pytest.mark.parametrize("score", ["separation", "predicted"])
def test_scores_are_running_maxima_and_fail_exactly(score: str) -> None:
    """Score paths never decrease, and a replica's final score is > 0 exactly when its
    minimum separation is below C_s."""
    sc, noise = _head_on(0.5)
    system = EpisodeSystem(sc, "avo", noise, score=score)
    reps = system.fresh([(2, 0, 0, i) for i in range(60)])
    fails = 0
    for r in reps:
        assert np.all(np.diff(r.path) >= 0)
        failed = r.handle.metrics["min_separation"] < sc.safety.min_separation
        assert (r.score > 0) == failed
        fails += failed
    assert fails > 0  # the case exercises both sides


def _spec_text(
    ams: str = "ams_replicas = 10\nams_kill = 2", noise: str = "[noise]\nposition_sigma = 0.3"
) -> str:
    return f"""
[estimate]
method = "avo"
scenario = "head-on"
property = "min_separation"
seed = 3
budget = 100
{ams}

{noise}
"""


def test_spec_auto_keeps_subset_and_bad_keys_name_the_key(tmp_path) -> None:
    """auto is subset with sensor noise (ams only when named: the benchmark measured it
    weaker); a bad ams key is an InputError naming the file and the key."""
    f = tmp_path / "e.toml"
    f.write_text(_spec_text(), encoding="utf-8")
    assert load_estimate_spec(f).resolved_algorithm == "subset"
    f.write_text(_spec_text('algorithm = "ams"'), encoding="utf-8")
    assert load_estimate_spec(f).resolved_algorithm == "ams"
    f.write_text(_spec_text().replace('"avo"', '"orca"'), encoding="utf-8")
    assert load_estimate_spec(f).resolved_algorithm == "subset"
    bad = {
        "ams_replicas = 10\nams_kill = 10": "ams_kill",
        'ams_score = "closest"': "ams_score",
        'algorithm = "ams"\nams_replicas = 5': "ams_replicas",
        'algorithm = "ams"\nproperty_extra = 1': "property_extra",
    }
    for ams, key in bad.items():
        f.write_text(_spec_text(ams), encoding="utf-8")
        with pytest.raises(InputError) as info:
            load_estimate_spec(f)
        assert key in str(info.value) and "e.toml" in str(info.value)
    for ams, noise in (
        ('algorithm = "ams"', "[perturb]\nobstacle_position_sigma = 1.0"),
        ('algorithm = "ams"\nmethod_ = 1', "[noise]\nposition_sigma = 0.3"),
    ):
        f.write_text(_spec_text(ams, noise), encoding="utf-8")
        with pytest.raises(InputError):
            load_estimate_spec(f)
    text = _spec_text('algorithm = "ams"', "[noise]\nposition_sigma = 0.3")
    f.write_text(text.replace('"min_separation"', '"reach_goal"'), encoding="utf-8")
    with pytest.raises(InputError, match=r"estimate\.algorithm"):
        load_estimate_spec(f)
    f.write_text(_spec_text('algorithm = "ams"', "[perturb]\nobstacle_position_sigma = 1.0"))
    with pytest.raises(InputError, match=r"estimate\.algorithm"):
        load_estimate_spec(f)


def test_cli_estimate_ams_writes_json_and_report(tmp_path, capsys) -> None:
    """``avo-verify estimate`` with ams: exit 0, estimate.json with the AMS fields, the
    report; a malformed ams key exits 2 without a traceback."""
    f = tmp_path / "e.toml"
    f.write_text(_spec_text('algorithm = "ams"\nams_replicas = 10\nams_kill = 2'), encoding="utf-8")
    out = tmp_path / "o"
    assert main(["estimate", str(f), "--out", str(out)]) == 0
    doc = json.loads((out / "estimate.json").read_text())
    assert doc["algorithm"] == "ams" and doc["runs"] == len(doc["iterations"]) >= 2
    assert doc["simulations"] == round(doc["simulated_steps"] / doc["mean_episode_steps"])
    # the budget rule: the last run started while the projected cost was within the budget
    before = doc["iterations"][-2]["samples"]
    assert before * (1 + 1 / (doc["runs"] - 1)) <= 100
    assert doc["score"] == "predicted"
    assert (out / "report.md").exists()
    f.write_text(_spec_text("ams_kill = 0"), encoding="utf-8")
    capsys.readouterr()
    assert main(["estimate", str(f), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "ams_kill" in err and "Traceback" not in err


@pytest.mark.slow
def test_estimate_does_not_depend_on_workers(tmp_path) -> None:
    """The same spec serially and on a 2-worker pool: the same estimate.json numbers."""
    f = tmp_path / "e.toml"
    f.write_text(_spec_text(), encoding="utf-8")
    spec = load_estimate_spec(f)
    a = ams_estimate(spec)
    with Executor("local", 2) as ex:
        b = ams_estimate(spec, ex)
    assert a.to_dict() == b.to_dict()


@pytest.mark.slow
def test_agrees_with_crude_at_1e2_on_sensor_noise() -> None:
    """Head-on, AVO behind a 0.3 m noisy sensor (about 1.6e-2): the AMS estimate and 20,000
    crude episodes agree within 3.5 combined standard errors (normal error rate 5e-4)."""
    sc, noise = _head_on(0.3)
    r = simulate(
        Batch.repeat(sc, 20_000), load_controller("avo"), sensor=NoisySensor(noise, seed=99)
    )
    k = int((r.metrics["min_separation"] < sc.safety.min_separation).sum())
    pc = k / 20_000
    se_c = math.sqrt(pc * (1 - pc) / 20_000)
    task = partial(_episode_task, sc, noise)
    est = ams_rounds(task, 3000, 0.1, 0.95)
    se_a = est.probability * est.relative_error
    assert abs(est.probability - pc) <= 3.5 * math.hypot(se_a, se_c)
    assert est.relative_error < 0.5  # an informative estimate, not an extinct one


def _episode_task(sc, noise, run: int):
    system = EpisodeSystem(sc, "avo", noise)
    return run_summary(system, ams_run(system, 100, 10, 8, run), run)
