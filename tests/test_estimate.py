"""Rare-event estimation: the u-map, the estimators against closed forms, crude Monte Carlo
and OpenTURNS, interval coverage, the spec, the CLI and the replayable counterexamples."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.stats import norm

from avo_verify.campaign import CampaignPlan, PerturbConfig, perturbed_by, run_chunk
from avo_verify.cli import main
from avo_verify.estimate import (
    InputModel,
    Problem,
    ce_is,
    chain_gamma,
    crude,
    estimate,
    load_estimate_spec,
    subset,
)
from avo_verify.estimate.analytic import lateral_case, lateral_scenario
from avo_verify.sensing import NoiseConfig, perturb_seed_sequence
from avo_verify.simulator import METRIC_NAMES

ROOT = Path(__file__).resolve().parents[1]


def _within(p_hat: float, cov: float, truth: float, k: float = 4.0) -> bool:
    """``p_hat`` within ``k`` stated log-sigmas of ``truth``."""
    return abs(math.log(p_hat / truth)) <= k * math.sqrt(math.log1p(cov * cov))


def _near_scenario():
    """A short scenario whose perturbation is rejected now and then (obstacle near start)."""
    from dataclasses import replace

    base = lateral_scenario()
    near = replace(base.obstacles[0], position=(2.0, 1.0), heading_deg=90.0, speed=0.3)
    far = replace(base.obstacles[0], position=(15.0, -4.0), heading_deg=90.0, speed=0.2)
    return base.with_obstacles((near, far))


# ------------------------------------------------------------------ the u-map


@pytest.mark.slow
def test_campaign_episode_i_is_g_of_u_i() -> None:
    """Every metric of campaign episodes equals the u-map's at u_i (rejections included)."""
    sc = _near_scenario()
    perturb = PerturbConfig(obstacle_position_sigma=1.0, rover_heading_sigma_deg=5.0)
    noise = NoiseConfig(position_sigma=0.7, detection_probability=0.8)
    seed, episodes = 11, list(range(12))
    chunk = run_chunk(CampaignPlan("<t>", seed, sc, noise, perturb), episodes, ["avo"])
    model = InputModel(sc, "avo", noise, perturb)
    assert model.dim == 5 + 4 * 2 + 40 * 2 * 5
    u = np.stack([model.campaign_inputs(seed, e) for e in episodes])
    _, result = model.simulate(u)
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(
            np.asarray(result.metrics[name]), chunk.results["avo"][name], err_msg=name
        )
    # the campaign rejected some first draws here: u_i is the accepted one, not the first
    rejected = 0
    for e in episodes:
        rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(seed, e)))
        rejected += perturbed_by(sc, perturb, rng.standard_normal(model.n_perturb)) is None
    assert rejected >= 1


@pytest.mark.slow
def test_rejected_input_is_never_a_failure_and_acceptance_matches() -> None:
    sc = _near_scenario()
    perturb = PerturbConfig(obstacle_position_sigma=1.0)
    model = InputModel(sc, "straight", perturb=perturb)
    u = np.random.default_rng(0).standard_normal((400, model.dim))
    rob = model(u)
    ok = np.array([perturbed_by(sc, perturb, row[: model.n_perturb]) is not None for row in u])
    assert (~ok).any() and np.all(np.isinf(rob[~ok])) and np.all(np.isfinite(rob[ok]))
    assert model.simulations == int(ok.sum())
    from avo_verify.estimate import acceptance_probability

    a, cov = acceptance_probability(model, 3)
    # obstacle 0 overlaps the rover when its offset lands within 1 m of the rover's centre
    assert a < 1.0 and abs(a - ok.mean()) < 4 * math.sqrt(a * (1 - a) / 400) + 4 * a * cov


# ------------------------------------------------------------------ analytic cases


@pytest.mark.slow
@pytest.mark.parametrize("p", [1e-3, 1e-5, 1e-6])
def test_ce_is_on_the_lateral_case(p: float) -> None:
    case = lateral_case(p)
    assert math.isclose(case.probability, p, rel_tol=1e-9)
    model = InputModel(case.scenario, "straight", perturb=case.perturb)
    r = ce_is(Problem(model, model.dim, np.random.default_rng(1), 20_000))
    assert r.relative_error <= 0.1 and r.simulations <= 20_000
    assert _within(r.probability, r.relative_error, p)
    # the most likely failure is the slab's edge nearest the origin: |u_y| about -Phi^-1(p)
    best = r.failures.u[0]
    assert abs(best[6] - (5.0 - 20.0) / case.sigma) < 0.3
    assert r.failures.robustness[0] < 0


def test_lateral_min_separation_is_the_offset() -> None:
    """The closed form's premise, on the real simulator: min separation = |lateral offset|."""
    case = lateral_case(1e-3)
    model = InputModel(case.scenario, "straight", perturb=case.perturb)
    u = np.random.default_rng(5).standard_normal((200, model.dim))
    rob = model(u)
    np.testing.assert_allclose(rob, np.abs(20.0 + case.sigma * u[:, 6]) - 5.0, atol=1e-9)


def test_subset_on_the_lateral_case() -> None:
    case = lateral_case(1e-5)
    model = InputModel(case.scenario, "straight", perturb=case.perturb)
    r = subset(
        Problem(model, model.dim, np.random.default_rng(2), 6_000, target_relative_error=0.5)
    )
    assert r.extra["reached_failure_level"]
    assert _within(r.probability, r.relative_error, 1e-5)
    assert len({lv["run"] for lv in r.steps}) == r.extra["runs"]
    ths = [lv["threshold"] for lv in r.steps if lv["run"] == 0]
    assert ths == sorted(ths, reverse=True) and ths[-1] == 0.0


# ------------------------------------------------------------------ coverage and spread


def _slab(sigma: float):
    return lambda u: np.abs(20.0 + sigma * u[:, 0]) - 5.0


def test_ce_is_interval_covers_at_about_its_rate() -> None:
    """200 seeds on the lateral limit state at 1e-6 (numpy, no simulator)."""
    case = lateral_case(1e-6)
    g = _slab(case.sigma)
    est, cov, hit = [], [], 0
    for s in range(200):
        r = ce_is(Problem(g, 3, np.random.default_rng(s), 20_000))
        est.append(r.probability)
        cov.append(r.relative_error)
        hit += r.ci_low <= case.probability <= r.ci_high
    est_a = np.array(est)
    assert abs(est_a.mean() / case.probability - 1) < 4 * est_a.std() / est_a.mean() / math.sqrt(
        200
    )
    assert 0.88 <= hit / 200 <= 0.99
    ratio = (est_a.std(ddof=1) / est_a.mean()) / float(np.mean(cov))
    assert 0.8 <= ratio <= 1.25  # stated relative error matches the spread


def test_subset_relative_error_matches_spread() -> None:
    """100 seeds of subset simulation at 1e-4 on a linear limit state in 10 dimensions."""
    beta = -norm.ppf(1e-4)
    g = lambda u: beta - u.sum(axis=1) / math.sqrt(u.shape[1])  # noqa: E731
    est, cov, upper, hit = [], [], [], 0
    for s in range(100):
        r = subset(
            Problem(g, 10, np.random.default_rng(s), 5_000, target_relative_error=1.0), samples=1000
        )
        est.append(r.probability)
        cov.append(r.relative_error)
        upper.append(r.extra["relative_error_upper"])
        hit += r.ci_low <= 1e-4 <= r.ci_high
    est_a = np.array(est)
    assert abs(est_a.mean() / 1e-4 - 1) < 4 * est_a.std() / est_a.mean() / 10
    ratio = (est_a.std(ddof=1) / est_a.mean()) / float(np.mean(cov))
    # Au & Beck's CoV neglects the correlation between levels: it may understate, not double
    assert 0.8 <= ratio <= 1.5
    assert est_a.std(ddof=1) / est_a.mean() <= np.mean(upper)  # Au & Beck's bracket holds
    assert hit / 100 >= 0.85


def test_chain_gamma() -> None:
    # independent indicators: gamma about 0; chains stuck at their seed: gamma = Ns - 1
    rng = np.random.default_rng(0)
    assert abs(chain_gamma(rng.random((2000, 10)) < 0.1)) < 0.1
    stuck = np.repeat(rng.random((500, 1)) < 0.3, 10, axis=1)
    assert math.isclose(chain_gamma(stuck), 9.0, rel_tol=1e-9)


# ------------------------------------------------------------------ crude MC and OpenTURNS


@pytest.mark.slow
def test_subset_agrees_with_crude_on_a_sensor_noise_case() -> None:
    """AVO behind a noisy, dropping sensor (200 inputs) at about 1e-2."""
    sc = lateral_scenario(offset=1.0)  # the obstacle 1 m off the path: AVO must avoid
    model = InputModel(sc, "avo", NoiseConfig(position_sigma=1.5, detection_probability=0.9))
    assert model.dim == 40 * 5
    c = crude(
        Problem(model, model.dim, np.random.default_rng(0), 30_000, target_relative_error=0.0)
    )
    assert 2e-3 < c.probability < 5e-2
    s = subset(
        Problem(model, model.dim, np.random.default_rng(1), 8_000, target_relative_error=0.1)
    )
    assert s.extra["reached_failure_level"]
    lc, ls = math.log1p(c.relative_error**2), math.log1p(s.relative_error**2)
    assert abs(math.log(s.probability / c.probability)) <= 4 * math.sqrt(lc + ls)
    assert c.ci_low <= s.probability <= c.ci_high or _within(
        s.probability, s.relative_error, c.probability
    )


@pytest.mark.slow
def test_openturns_subset_sampling_oracle() -> None:
    """A curved toy limit state, g = 4 - u2 + 0.1 u1^2 (p = 2.32e-5 by quadrature): ours and
    OpenTURNS' SubsetSampling (an independent implementation of the same method, whose
    estimate and CoV are both comparable) agree within their stated errors."""
    import openturns as ot

    def gfun(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return 4.0 - x[:, 1] + 0.1 * x[:, 0] ** 2

    truth = integrate.quad(lambda a: norm.pdf(a) * norm.sf(4 + 0.1 * a * a), -12, 12)[0]
    f = ot.PythonFunction(2, 1, func_sample=lambda x: gfun(x)[:, None])
    event = ot.ThresholdEvent(
        ot.CompositeRandomVector(f, ot.RandomVector(ot.Normal(2))), ot.Less(), 0.0
    )
    ot.RandomGenerator.SetSeed(7)
    algo = ot.SubsetSampling(event)
    algo.setMaximumOuterSampling(4000)
    algo.run()
    res = algo.getResult()
    p_ot, cov_ot = res.getProbabilityEstimate(), res.getCoefficientOfVariation()
    assert _within(p_ot, cov_ot, truth)
    for fn in (subset, ce_is):
        r = fn(Problem(gfun, 2, np.random.default_rng(3), 20_000))
        both = math.sqrt(math.log1p(r.relative_error**2) + math.log1p(cov_ot**2))
        assert abs(math.log(r.probability / p_ot)) <= 4 * both, fn.__name__
        assert _within(r.probability, r.relative_error, truth)


# ------------------------------------------------------------------ spec, CLI, replay


def _spec(tmp_path: Path, body: str) -> Path:
    (tmp_path / "lateral-offset.toml").write_text(
        (ROOT / "examples/estimate/lateral-offset.toml").read_text()
    )
    p = tmp_path / "spec.toml"
    p.write_text(body)
    return p


GOOD = """\
[estimate]
method = "straight"
scenario = "lateral-offset.toml"
property = "min_separation"
seed = 5
budget = 6000
algorithm = "auto"
target_relative_error = 0.1
[perturb]
obstacle_position_sigma = 4.854064659549052
"""


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("budget = 6000", "budget = 5"), "estimate.budget"),
        (('algorithm = "auto"', 'algorithm = "magic"'), "estimate.algorithm"),
        (('property = "min_separation"', 'property = "nope"'), "estimate.property"),
        (("seed = 5", "seed = -1"), "estimate.seed"),
        (("seed = 5", "seeds = 5"), "estimate.seeds"),
        (
            ("obstacle_position_sigma = 4.854064659549052", "obstacle_position_sigma = -1"),
            "perturb.obstacle_position_sigma",
        ),
        (
            ("obstacle_position_sigma = 4.854064659549052", "obstacle_position_sigma = 0"),
            "[perturb]",
        ),
        (('method = "straight"', 'method = "no-such"'), "estimate.method"),
    ],
)
def test_bad_spec_exits_2_naming_file_and_key(tmp_path, capsys, edit, key) -> None:
    spec = _spec(tmp_path, GOOD.replace(*edit))
    assert main(["estimate", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(spec) in err and key in err and "Traceback" not in err


def test_ce_is_refuses_sensor_dimensions(tmp_path) -> None:
    body = GOOD.replace('"auto"', '"ce-is"').replace('"lateral-offset.toml"', '"paper"')
    spec = _spec(tmp_path, body + "[noise]\nposition_sigma = 1.0\n")
    with pytest.raises(Exception, match=r"estimate\.algorithm"):
        load_estimate_spec(spec)


@pytest.mark.slow
def test_cli_writes_estimate_report_and_replayable_counterexamples(tmp_path, capsys) -> None:
    spec = _spec(tmp_path, GOOD)
    out = tmp_path / "out"
    assert main(["estimate", str(spec), "--out", str(out)]) == 0
    doc = json.loads((out / "estimate.json").read_text())
    for k in (
        "probability",
        "ci_low",
        "ci_high",
        "relative_error",
        "simulations",
        "algorithm",
        "iterations",
        "crude_equivalent_simulations",
        "variance_reduction",
    ):
        assert k in doc, k
    assert doc["algorithm"] == "ce-is" and doc["ci_low"] < doc["probability"] < doc["ci_high"]
    assert _within(doc["probability"], doc["relative_error"], 1e-3)
    assert doc["simulations"] <= 6000
    assert math.isclose(
        doc["crude_equivalent_simulations"],
        (1 - doc["probability"]) / (doc["probability"] * doc["relative_error"] ** 2),
    )
    assert (out / "report.md").read_text().count("estimate") >= 1
    assert "<svg" in (out / "report.html").read_text()
    files = doc["counterexamples"]
    assert files and files[0].startswith("counterexamples/000-")
    # most likely first: |u|^2 ascending in the notes; each replays to its robustness exactly
    norms = []
    for f in files:
        text = (out / f).read_text()
        norms.append(float(text.split("|u|^2 = ")[1].split(" ")[0]))
        rep = tmp_path / f"rep-{len(norms)}"
        assert main(["replay", str(out / f), "--out", str(rep)]) == 1
        m = json.loads((rep / "metrics.json").read_text())
        assert m["replay"]["reproduced"] is True and m["replay"]["robustness"] < 0
    assert norms == sorted(norms)


def test_sensor_noise_counterexample_replays_with_its_inputs(tmp_path) -> None:
    sc = lateral_scenario(offset=1.0)
    p = tmp_path / "sc.toml"
    from avo_verify.scenario import dumps_scenario

    p.write_text(dumps_scenario(sc))
    spec = tmp_path / "spec.toml"
    spec.write_text(
        '[estimate]\nmethod = "avo"\nscenario = "sc.toml"\nproperty = "min_separation"\n'
        'seed = 2\nbudget = 3000\nalgorithm = "subset"\ntarget_relative_error = 0.5\n'
        "[noise]\nposition_sigma = 1.5\ndetection_probability = 0.9\n"
    )
    out = estimate(load_estimate_spec(spec), tmp_path / "out")
    assert out.result.failures.count > 0 and out.counterexamples
    f = tmp_path / "out" / out.counterexamples[0]
    assert f.with_suffix(".npy").is_file()
    assert main(["replay", str(f), "--out", str(tmp_path / "rep")]) == 1
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["replay"]["reproduced"] is True


@pytest.mark.slow
def test_compare_estimate_shows_the_estimate_beside_clopper_pearson(tmp_path) -> None:
    """`compare --estimate`: methods with < 10 violations get an estimate in the report."""
    from avo_verify.scenario import dumps_scenario

    sc = tmp_path / "sc.toml"
    sc.write_text(dumps_scenario(lateral_scenario(offset=1.0)))
    out = tmp_path / "cmp"
    args = ["compare", str(sc), "--methods", "avo,straight", "--episodes", "20"]
    args += ["--noise-sigma", "1.5", "--seed", "3", "--executor", "serial"]
    assert main([*args, "--estimate", "4000", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    est = json.loads((out / "estimates.json").read_text())
    # straight ignores its sensor and passes at 1 m: 20/20 violations, no estimate needed
    assert summary["methods"]["straight"]["violations"] == 20 and "straight" not in est
    assert summary["methods"]["avo"]["violations"] < 10
    e = est["avo"]
    # auto: subset simulation behind a noisy sensor (ams only when named)
    assert e["label"] == "estimate" and e["algorithm"] == "subset" and e["simulations"] <= 4000
    assert e["crude_violations"] == summary["methods"]["avo"]["violations"]
    md = (out / "report.md").read_text()
    assert "an estimate, not a bound" in md and "Clopper-Pearson" in md
    assert f"{e['probability']:.3g}" in md
    assert "an estimate, not a bound" in (out / "report.html").read_text()


@pytest.mark.slow
def test_same_estimate_on_every_executor(tmp_path) -> None:
    """serial vs a local pool of 2 workers: the same estimate, bit for bit."""
    from avo_verify.campaign import Executor

    spec = load_estimate_spec(_spec(tmp_path, GOOD))
    serial = estimate(spec)
    with Executor("local", 2) as ex:
        pooled = estimate(spec, executor=ex)
    assert math.isfinite(serial.result.probability)
    assert pooled.result.probability == serial.result.probability
    assert pooled.result.relative_error == serial.result.relative_error
    assert pooled.simulations == serial.simulations


@settings(max_examples=12, deadline=None)
@given(
    rows=st.lists(
        st.lists(st.floats(-4, 4, allow_nan=False), min_size=209, max_size=209),
        min_size=2,
        max_size=5,
    )
)
@pytest.mark.slow
def test_each_row_is_its_own_episode(rows) -> None:
    """g(u) of a row does not depend on the batch it runs in (perturbation + sensor noise)."""
    model = InputModel(
        lateral_scenario(offset=3.0),
        "avo",
        NoiseConfig(position_sigma=0.5, detection_probability=0.7),
        PerturbConfig(obstacle_position_sigma=1.0, obstacle_speed_sigma=0.1),
    )
    u = np.array(rows)
    together = model(u)
    alone = np.array([model(row[None, :])[0] for row in u])
    np.testing.assert_array_equal(together, alone)


@settings(max_examples=40, deadline=None)
@given(
    key=st.sampled_from(["budget", "confidence", "target_relative_error", "seed"]),
    value=st.one_of(
        st.integers(-10, 10**6), st.floats(allow_nan=True), st.text(max_size=3), st.booleans()
    ),
)
@pytest.mark.slow
def test_spec_values_are_accepted_or_named(tmp_path_factory, key, value) -> None:
    """Any value either parses or raises an InputError naming estimate.KEY."""
    import tomli_w

    from avo_verify.errors import InputError

    d = tmp_path_factory.mktemp("s")
    doc = {
        "estimate": {
            "method": "straight",
            "scenario": "paper",
            "property": "min_separation",
            "seed": 1,
            "budget": 1000,
            key: value,
        },
        "perturb": {"obstacle_position_sigma": 1.0},
    }
    p = d / "s.toml"
    try:
        p.write_text(tomli_w.dumps(doc))
    except (TypeError, ValueError):  # not representable in TOML
        return
    try:
        spec = load_estimate_spec(p)
    except InputError as exc:
        assert exc.key == f"estimate.{key}" and exc.source == str(p)
    else:
        assert getattr(spec, key) == value


def test_family_and_registered_property_through_the_cli_resolvers(tmp_path) -> None:
    """`family = ...` takes the family's centre scenario; any registered property resolves,
    and its robustness is what the properties layer computes."""
    from avo_verify.api import family_centre as _family_centre
    from avo_verify.api import property_resolver as estimate_property
    from properties.families import get_family

    spec_path = tmp_path / "s.toml"
    spec_path.write_text(
        '[estimate]\nmethod = "straight"\nfamily = "head-on"\nproperty = "safe_and_reach"\n'
        "seed = 1\nbudget = 1000\n[perturb]\nobstacle_position_sigma = 1.0\n"
    )
    spec = load_estimate_spec(spec_path, estimate_property, _family_centre)
    fam = get_family("head-on")
    assert spec.scenario == fam.scenario(fam.center())
    model = InputModel(spec.scenario, "straight", perturb=spec.perturb, robustness=spec.robustness)
    u = np.random.default_rng(0).standard_normal((3, model.dim))
    from properties.properties import get_property

    _, result = model.simulate(u)
    np.testing.assert_array_equal(model(u), get_property("safe_and_reach").robustness(result))
    with pytest.raises(Exception, match=r"estimate\.family"):
        load_estimate_spec(spec_path)  # no resolver: families live in the properties layer
