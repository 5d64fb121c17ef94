"""The gate's exact operating characteristic and its sound sequential rule.

The dynamic programme is checked against three independent computations: the binomial
distribution (fixed-sample rule), enumeration of every outcome sequence through the real
stopping code (short caps), and Monte Carlo runs of the real stopping and checking code.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from avo_verify.cli import main
from avo_verify.stats import required_episodes
from avo_verify.tomlspec import SpecDocument
from properties.gate import (
    GateSpec,
    ScenarioEntry,
    ScenarioRun,
    SequentialRule,
    characteristics,
    parse_gate_spec,
    pass_probability,
    rate_at_pass_probability,
    sequential_rule,
    sequential_stop,
)
from properties.gate.checks import _rate_check
from properties.gate.sequential import sprt_paths

KEYS = [
    "requirement",
    "scenario",
    "kind",
    "limit",
    "confidence",
    "episodes",
    "sequential",
    "pass_probability_at_limit",
    "points",
]


def _gate(
    requirement: str, episodes: int, *, sequential: bool = False, confidence: float = 0.95
) -> GateSpec:
    kind, value = requirement.split("=")
    req = {"property": "min_separation" if "violation" in kind else "reach_goal"}
    req[kind.strip()] = float(value)
    doc = {
        "gate": {
            "controller": "straight",
            "seed": 0,
            "confidence": confidence,
            "sequential": sequential,
            "scenario": [{"scenario": "head-on", "episodes": episodes}],
        },
        "requirement": [req],
    }
    return parse_gate_spec(SpecDocument(doc, "test.toml"))


def _one_sided_upper(k: int, n: int, confidence: float) -> float:
    """scipy's exact interval: the one-sided upper bound at c is the two-sided one's at
    2c - 1."""
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=2 * confidence - 1, method="exact")
    return float(ci.high)


# --------------------------------------------------------------------------- fixed sample


@pytest.mark.parametrize(
    ("requirement", "n", "confidence"),
    [
        ("max_violation_rate = 0.05", 200, 0.95),
        ("max_violation_rate = 0.02", 400, 0.9),
        ("max_violation_rate = 0.2", 61, 0.99),
        ("min_success_rate = 0.9", 150, 0.95),
        ("min_success_rate = 0.7", 90, 0.8),
    ],
)
def test_fixed_sample_curve_is_the_binomial_probability(requirement, n, confidence):
    spec = _gate(requirement, n, confidence=confidence)
    r = spec.requirements[0]
    success = r.kind == "min_success_rate"
    limit = 1.0 - r.bound if success else r.bound
    passing = [k for k in range(n + 1) if _one_sided_upper(k, n, confidence) <= limit * (1 + 1e-12)]
    rates = np.linspace(0.5 * r.bound, 1.0, 41) if success else np.linspace(0, 3 * r.bound, 41)
    p_fail = 1.0 - rates if success else rates
    expected = np.array([stats.binom.pmf(passing, n, p).sum() for p in p_fail])
    got = pass_probability(spec, r, n, rates)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    at = float(pass_probability(spec, r, n, [r.bound])[0])
    assert at <= 1 - confidence
    # the 90 % rate: P(PASS) crosses 0.9 there (to the grid search's resolution)
    x = rate_at_pass_probability(spec, r, n)
    step = 1e-6 * max(r.bound, 1e-3)
    inside, outside = (x + step, x - 10 * step) if success else (x - step, x + 10 * step)
    assert pass_probability(spec, r, n, [inside])[0] >= 0.9 - 1e-9
    assert pass_probability(spec, r, n, [outside])[0] < 0.9


# --------------------------------------------------------------------------- sequential


def _wald_with_clopper_pearson_fallback(limit: float, cap: int) -> float:
    """P(PASS | p = limit) of the rule the gate ran before: Wald's thresholds, and an SPRT
    undecided at the cap handed to the fixed-sample Clopper-Pearson rule."""
    p0, p1, a = limit / 2, limit, 0.05
    paths = sprt_paths(p0, p1, math.log(a / (1 - a)), math.log((1 - a) / a), cap, [p1], 0.0)
    ks = paths.k0 + np.arange(paths.undecided.shape[1])
    ok = np.array([_one_sided_upper(int(k), cap, 0.95) <= limit for k in ks])
    return float(paths.accepted[0] + paths.undecided[0][ok].sum())


def test_the_old_fallback_exceeded_beta_and_the_dynamic_programme_reproduces_it():
    # the old rule's figures, by an independent computation: 0.044, 0.055, 0.067 at caps
    # 300, 500, 650
    for cap, figure in ((300, 0.044), (500, 0.055), (650, 0.067)):
        assert _wald_with_clopper_pearson_fallback(0.05, cap) == pytest.approx(figure, abs=6e-4)


@pytest.mark.slow
@pytest.mark.parametrize("limit", [0.01, 0.02, 0.05, 0.1, 0.2])
def test_sequential_pass_probability_at_the_limit_is_at_most_one_minus_confidence(limit):
    for cap in (60, 100, 250, 650, 1215, 2000, 5000):
        rule = sequential_rule(limit, 0.95, 0.5, cap)
        at, beyond = rule.pass_probability([limit, 1.5 * limit])
        assert at <= 0.05, (limit, cap, at)
        assert beyond <= at  # monotone: worse controllers pass less often
        if cap >= required_episodes(limit, 0.95):
            assert rule.terminal >= 0  # a clean run can pass at the cap: the spec is feasible
    # and the rule keeps power: at the indifference rate p0 = limit / 2 a long cap passes
    # with at least the untruncated SPRT's 1 - alpha (up to Wald's approximation)
    assert sequential_rule(0.05, 0.95, 0.5, 5000).pass_probability([0.025])[0] > 0.95


@settings(max_examples=25, deadline=None)
@given(
    limit=st.floats(0.2, 0.6),
    indifference=st.floats(0.2, 0.8),
    confidence=st.floats(0.7, 0.95),
    cap=st.integers(1, 11),
    rate=st.floats(0.0, 1.0),
)
def test_dynamic_programme_equals_enumeration_of_every_outcome_sequence(
    limit, indifference, confidence, cap, rate
):
    rule = sequential_rule(limit, confidence, indifference, cap)
    exact = 0.0
    at_limit = 0.0
    for seq in itertools.product((False, True), repeat=cap):
        f = np.asarray(seq, dtype=bool)
        test = rule.start()
        test.update(f)
        stop = sequential_stop([(rule, f)], [], cap, cap)
        assert stop == (test.n if test.decision != "continue" else cap)
        if test.passed:
            k = int(f.sum())
            exact += rate**k * (1 - rate) ** (cap - k)
            at_limit += limit**k * (1 - limit) ** (cap - k)
    got = rule.pass_probability([rate, limit])
    assert got[0] == pytest.approx(exact, abs=1e-12)
    assert got[1] == pytest.approx(at_limit, abs=1e-12)
    assert at_limit <= 1 - confidence + 1e-12


def _entry(cap: int) -> ScenarioEntry:
    return ScenarioEntry(0, "head-on", "scenario", "head-on", cap)


def _check_of(spec: GateSpec, fail: np.ndarray, cap: int):
    """The gate's own stopping and checking code on one scenario's failure indicators."""
    r = spec.requirements[0]
    rule = sequential_rule(r.failure_limit, spec.confidence, spec.indifference, cap)
    done, n = 0, None
    while n is None:  # rounds of 64 episodes, as the runner feeds them
        done = min(cap, done + 64)
        n = sequential_stop([(rule, fail)], [], done, cap)
    run = ScenarioRun(_entry(cap), {}, {}, n, done, 0.0, "test")
    return _rate_check(r, run, spec, fail[:n], np.zeros(n))


@pytest.mark.parametrize("rate_factor", [1.0, 0.5])
def test_monte_carlo_of_the_real_stopping_code_agrees_with_the_exact_figure(rate_factor):
    cap, runs = 650, 3000
    spec = _gate("max_violation_rate = 0.05", cap, sequential=True)
    p = 0.05 * rate_factor
    rng = np.random.default_rng(20261214)
    passed = 0
    for _ in range(runs):
        check = _check_of(spec, rng.random(cap) < p, cap)
        assert check.status in ("PASS", "FAIL")
        passed += check.passed
    exact = float(pass_probability(spec, spec.requirements[0], cap, [p])[0])
    ci = stats.binomtest(passed, runs).proportion_ci(0.999, method="exact")
    assert ci.low <= exact <= ci.high, (passed / runs, exact)


def test_a_check_undecided_at_the_cap_follows_the_terminal_boundary():
    cap = 300
    spec = _gate("max_violation_rate = 0.05", cap, sequential=True)
    rule = sequential_rule(0.05, 0.95, 0.5, cap)
    t = rule.terminal
    assert 0 <= t < cap
    # failures spread evenly keep the LLR between its thresholds until the cap
    for k, status in ((t, "PASS"), (t + 1, "FAIL")):
        fail = np.zeros(cap, dtype=bool)
        fail[np.linspace(0, cap - 1, k).astype(int)] = True
        test = rule.start()
        test.update(fail)
        assert test.at_cap
        check = _check_of(spec, fail, cap)
        assert check.status == status and check.decided_by == "sprt terminal"
        assert check.measured == k and check.margin == t - k
        assert check.compared_to == f"<= {t} failures"
        assert check.sprt["terminal_max_failures"] == t


def test_undecided_when_the_scenario_stopped_early_is_a_third_state():
    spec = _gate("max_violation_rate = 0.05", 300, sequential=True)
    run = ScenarioRun(_entry(300), {}, {}, 10, 16, 0.0, "test")
    check = _rate_check(spec.requirements[0], run, spec, np.zeros(10, bool), np.zeros(10))
    assert check.status == "UNDECIDED" and not check.passed and check.undecided
    d = check.to_dict()
    assert (d["status"], d["passed"], d["undecided"]) == ("UNDECIDED", False, True)


# --------------------------------------------------------------------------- CLI


def test_characteristic_command_end_to_end(tmp_path, capsys):
    spec = tmp_path / "g.toml"
    spec.write_text(
        """
[gate]
controller = "avo"
seed = 0
sequential = true

[[gate.scenario]]
scenario = "head-on"
episodes = 650

[[gate.scenario]]
family = "crossing"
episodes = 300

[[requirement]]
property = "min_separation"
max_violation_rate = 0.05

[[requirement]]
min_success_rate = 0.9

[[requirement]]
min_separation_at_least = 3.0
""",
        encoding="utf-8",
    )
    out_json = tmp_path / "c.json"
    code = main(["gate", str(spec), "--characteristic", "--json", str(out_json)])
    text = capsys.readouterr().out
    assert code == 0
    assert "GATE" not in text and "P(PASS" in text  # no episode ran, no verdict
    doc = json.loads(out_json.read_text(encoding="utf-8"))
    assert list(doc) == ["characteristics"]
    chars = doc["characteristics"]
    assert [(c["requirement"], c["scenario"]) for c in chars] == [
        ("min_separation violation rate", "head-on"),
        ("min_separation violation rate", "family:crossing"),
        ("reach_goal success rate", "head-on"),
        ("reach_goal success rate", "family:crossing"),
    ]
    for c in chars:
        assert list(c) == KEYS
        assert c["sequential"] is True and c["confidence"] == 0.95
        assert c["pass_probability_at_limit"] <= 0.05
        xs = [x for x, _ in c["points"]]
        assert xs == sorted(xs) and c["limit"] in xs
        if c["kind"] == "max_violation_rate":
            assert xs[0] == 0.0 and xs[-1] >= 3 * c["limit"] - 1e-12
        else:
            assert xs[0] == pytest.approx(0.5 * c["limit"]) and xs[-1] == 1.0
        at = dict(map(tuple, c["points"]))[c["limit"]]
        assert at == c["pass_probability_at_limit"]
    # the same figure as the rule itself, at the cap of 650 (before: 0.067)
    assert chars[0]["episodes"] == 650
    rule = SequentialRule(0.025, 0.05, 0.05, 0.05, 650)
    assert chars[0]["pass_probability_at_limit"] == pytest.approx(
        rule.pass_probability([0.05])[0], abs=1e-15
    )


def test_characteristic_command_rejects_a_bad_spec(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text(
        '[gate]\ncontroller = "avo"\nseed = 0\nconfidence = 1.5\n'
        '[[gate.scenario]]\nscenario = "head-on"\nepisodes = 100\n'
        '[[requirement]]\nproperty = "min_separation"\nmax_violation_rate = 0.05\n',
        encoding="utf-8",
    )
    code = main(["gate", str(spec), "--characteristic"])
    err = capsys.readouterr().err
    assert code == 2
    assert str(spec) in err and "gate.confidence" in err and "Traceback" not in err
    assert not Path(tmp_path / "c.json").exists()


# --------------------------------------------------------------------------- the manual


def test_the_manual_documents_every_key_the_parser_accepts_and_its_example_parses(
    tmp_path, monkeypatch
):
    from properties.gate import spec as gate_spec

    examples = Path(__file__).resolve().parents[1] / "examples" / "gate"
    monkeypatch.syspath_prepend(str(examples / "my_controller"))
    monkeypatch.syspath_prepend(str(examples))  # regression.toml's mutants:StaleObstacles

    text = (Path(__file__).resolve().parents[1] / "docs" / "gate-spec.md").read_text("utf-8")
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    spec = tmp_path / "manual.toml"
    spec.write_text(block, encoding="utf-8")
    parsed = gate_spec.load_gate_spec(spec)  # the manual's example is a valid spec
    assert {r.kind for r in parsed.requirements} == set(gate_spec.KINDS)
    for keys in (
        gate_spec._GATE_KEYS,
        gate_spec._SCENARIO_KEYS,
        gate_spec._FUZZ_KEYS,
        gate_spec._REQUIREMENT_KEYS,
    ):
        for key in keys:
            assert f"\n{key} =" in block or f"# {key} =" in block or key == "scenario", key
    # every example spec in examples/gate parses, and its characteristic is sound
    for example in sorted(
        (Path(__file__).resolve().parents[1] / "examples" / "gate").rglob("*.toml")
    ):
        if example.name == "pyproject.toml":
            continue
        s = gate_spec.load_gate_spec(example)
        for c in characteristics(s):
            assert c.pass_probability_at_limit <= 1 - s.confidence, (example, c)


def test_fixed_sample_cutoff_by_bisection_equals_the_count_by_count_rule():
    from properties.gate.characteristic import _fixed_kmax, fixed_rate_passes, fixed_rate_statistic

    for n in (10_001, 23_457):
        for kind, bound in (
            ("max_violation_rate", 0.05),
            ("min_success_rate", 0.9),
            ("max_violation_rate", 0.0004),
        ):
            k = np.arange(n + 1)
            ok = fixed_rate_passes(kind, fixed_rate_statistic(kind, k, n, 0.95), bound)
            expected = int(np.flatnonzero(ok)[-1]) if ok.any() else -1
            assert _fixed_kmax(kind, bound, n, 0.95) == expected
