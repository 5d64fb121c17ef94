"""The regression gate: a controller against a baseline on the same episodes, and quantiles.

The statistics (:mod:`properties.gate.paired`) are checked against enumeration of every
outcome, against scipy.stats (McNemar's exact test, binomial order-statistic closed forms) and
against Monte Carlo runs of the gate's own stopping and checking code; the gate itself runs
end to end through the CLI on a short noisy scenario (``crossing``, 200 paired episodes):
a mutant of AVO that plans with stale obstacle estimates (``examples/gate/mutants.py``) fails
``no_worse_than_baseline`` against ``avo``, ``avo`` against itself passes.
"""

from __future__ import annotations

import itertools
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from avo_verify.cli import main
from properties.gate import ScenarioEntry, load_gate_spec, sequential_stop
from properties.gate.characteristic import characteristics
from properties.gate.comparisons import comparison_check, rate_difference_bound, sign_test_max
from properties.gate.montecarlo import ScenarioRun
from properties.gate.paired import (
    PairedRule,
    lower_order_index,
    noninferiority_pass_probability,
    noninferiority_passes,
    nuisance_grid,
    pass_table,
    upper_order_index,
)

ROOT = Path(__file__).resolve().parents[1]
GATE_EXAMPLES = ROOT / "examples" / "gate"


@pytest.fixture
def mutants(monkeypatch):
    """``examples/gate`` on ``sys.path`` (``mutants:StaleObstacles``, ``mutants:SmallCircle``)."""
    monkeypatch.syspath_prepend(str(GATE_EXAMPLES))


def _multinomial(b: int, c: int, n: int, p10: float, p01: float) -> float:
    p00 = 1.0 - p10 - p01
    return math.exp(
        math.lgamma(n + 1)
        - math.lgamma(b + 1)
        - math.lgamma(c + 1)
        - math.lgamma(n - b - c + 1)
        + (b * math.log(p10) if b else 0.0)
        + (c * math.log(p01) if c else 0.0)
        + ((n - b - c) * math.log(p00) if n - b - c else 0.0)
    )


# --------------------------------------------------------------------------- the fixed test


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 120),
    margin=st.floats(0.005, 0.4),
    confidence=st.sampled_from([0.8, 0.9, 0.95, 0.99]),
    share=st.sampled_from([0.0, 0.1, 0.5]),
    u=st.floats(0.0, 1.0),
    excess=st.floats(0.0, 0.3),
)
def test_pass_probability_at_or_beyond_the_margin_is_at_most_one_minus_confidence(
    n, margin, confidence, share, u, excess
):
    delta = min(margin + excess, 0.999)
    p01 = float(nuisance_grid(delta, 2)[0] + u * (nuisance_grid(delta, 2)[1]))
    p01 = min(p01, (1.0 - delta) / 2.0)
    p = noninferiority_pass_probability(n, margin, confidence, [p01 + delta], [p01], share)
    assert p[0] <= 1.0 - confidence + 1e-12


@pytest.mark.parametrize("n", [1, 7, 25])
@pytest.mark.parametrize("margin", [0.0, 0.05, 0.2])
def test_exact_pass_probability_equals_enumeration_of_every_outcome(n, margin):
    for p10, p01 in ((0.1, 0.02), (0.3, 0.25), (0.04, 0.0), (0.0, 0.1)):
        exact = 0.0
        for b in range(n + 1):
            for c in range(n + 1 - b):
                if noninferiority_passes(b, c, n, margin, 0.9, 0.1):
                    if (p10 == 0 and b) or (p01 == 0 and c):
                        continue
                    exact += _multinomial(b, c, n, p10, p01)
        got = noninferiority_pass_probability(n, margin, 0.9, [p10], [p01], 0.1)[0]
        assert got == pytest.approx(exact, abs=1e-12)


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 200), data=st.data())
def test_margin_zero_is_mcnemars_exact_one_sided_test(n, data):
    b = data.draw(st.integers(0, n))
    c = data.draw(st.integers(0, n - b))
    s = b + c
    p = stats.binomtest(b, s, 0.5, alternative="less").pvalue if s else 1.0
    assert noninferiority_passes(b, c, n, 0.0, 0.95, 0.1) == (p <= 0.05)


@settings(max_examples=80, deadline=None)
@given(n=st.integers(2, 200), margin=st.floats(0.001, 0.5), data=st.data())
def test_the_pass_set_is_a_down_set_in_candidate_only_failures(n, margin, data):
    b = data.draw(st.integers(0, n - 1))
    c = data.draw(st.integers(0, n - 1 - b))
    if noninferiority_passes(b + 1, c, n, margin, 0.95):
        assert noninferiority_passes(b, c, n, margin, 0.95)
    t = pass_table(n, margin, 0.05, 0.1)
    assert noninferiority_passes(b, c, n, margin, 0.95) == (b <= t[b + c])


def test_the_rate_difference_bound_inverts_the_test():
    for b, c, n in ((0, 0, 200), (3, 1, 200), (20, 0, 200), (5, 9, 80)):
        u = rate_difference_bound(b, c, n, 0.95, 0.1)
        assert 0.0 <= u <= 1.0
        if 0.0 < u < 1.0:
            assert noninferiority_passes(b, c, n, u + 1e-7, 0.95, 0.1)
            assert not noninferiority_passes(b, c, n, max(u - 1e-7, 1e-9), 0.95, 0.1)
    # no discordant pair in 200: the bound is the discordant rate's, 1 - 0.005^(1/200)
    assert rate_difference_bound(0, 0, 200, 0.95, 0.1) == pytest.approx(
        1 - 0.005 ** (1 / 200), abs=2e-9
    )


def test_the_plug_in_conditional_test_is_not_exact_for_a_margin_and_this_one_is():
    """Why the construction bounds the discordant rate: the conditional binomial at ``pi0 =
    1/2 + m / (2 s / n)`` (the margin turned into one on ``pi`` with the observed discordant
    rate) passes a candidate exactly at the margin far more often than 1 - confidence when
    discordant pairs are rare; the exact rule does not, at any nuisance value."""
    n, m, a = 200, 0.05, 0.05
    s = np.arange(n + 1)
    table = np.full(n + 1, -1)
    for k in s[1:]:
        pi0 = min(1.0, 0.5 + m / (2 * k / n))
        ok = np.flatnonzero(stats.binom.cdf(np.arange(k + 1), k, pi0) <= a)
        table[k] = ok[-1] if ok.size else -1
    worst_plug_in = 0.0
    for p01 in nuisance_grid(m, 17):
        d = m + 2 * p01
        cond = np.where(table >= 0, stats.binom.cdf(table, s, (p01 + m) / d), 0.0)
        worst_plug_in = max(worst_plug_in, float(np.sum(stats.binom.pmf(s, n, d) * cond)))
        exact = noninferiority_pass_probability(n, m, 1 - a, [p01 + m], [p01])[0]
        assert exact <= a
    assert worst_plug_in > 2 * a


# --------------------------------------------------------------------------- sequential


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(
    cap=st.integers(3, 8),
    margin=st.floats(0.05, 0.5),
    p10=st.floats(0.0, 0.5),
    p01=st.floats(0.0, 0.4),
)
def test_sequential_dynamic_programme_equals_enumeration(cap, margin, p10, p01):
    rule = PairedRule(margin, 0.8, 0.1, cap, min_look=2)
    assert len(rule.looks) >= 2 and rule.looks[-1] == cap
    exact = 0.0
    p = (1.0 - p10 - p01, p10, p01)
    for seq in itertools.product((0, 1, 2), repeat=cap):
        codes = np.asarray(seq)
        test = rule.start()
        test.update(codes)
        assert test.decision != "continue"  # every path decides by the cap
        stop = sequential_stop([(rule, codes)], [], cap, cap)
        assert stop == test.n
        if test.passed:
            exact += math.prod(p[x] for x in seq)
    assert rule.pass_probability(p10, p01) == pytest.approx(exact, abs=1e-10)


def test_sequential_pass_probability_at_the_margin_is_bounded_at_every_cap():
    for cap in (30, 75, 150, 300):
        for p01 in (0.0, 0.01, 0.05, 0.2):
            rule = PairedRule(0.05, 0.95, 0.1, cap)
            assert rule.pass_probability(p01 + 0.05, p01) <= 0.05 + 1e-12
    assert sum(PairedRule(0.05, 0.95, 0.1, 300).alphas) == pytest.approx(0.05)


def _paired_run(codes: np.ndarray, cap: int, n: int) -> ScenarioRun:
    cand = np.where(codes == 1, -1.0, 1.0)
    base = np.where(codes == 2, -1.0, 1.0)
    both = codes == 3
    cand[both] = base[both] = -1.0
    entry = ScenarioEntry(0, "crossing", "scenario", "crossing", cap)
    return ScenarioRun(
        entry, {}, {"min_separation": cand[:n]}, n, n, 0.0, "test", {},
        {"min_separation": base[:n]},
    )  # fmt: skip


def _spec(tmp_path: Path, sequential: bool, cap: int):
    p = tmp_path / "g.toml"
    p.write_text(
        f"""[gate]
controller = "avo"
baseline = "straight"
seed = 0
sequential = {str(sequential).lower()}
[[gate.scenario]]
scenario = "crossing"
episodes = {cap}
[[requirement]]
property = "min_separation"
no_worse_than_baseline = 0.05
""",
        encoding="utf-8",
    )
    return load_gate_spec(p)


@pytest.mark.parametrize("sequential", [False, pytest.param(True, marks=pytest.mark.slow)])
@pytest.mark.parametrize("cells", [(0.06, 0.01), (0.02, 0.02), (0.05, 0.0)])
def test_monte_carlo_of_the_real_stopping_and_checking_code_agrees_with_the_exact_figure(
    tmp_path, sequential, cells
):
    cap, runs = 150, 1500
    spec = _spec(tmp_path, sequential, cap)
    r = spec.requirements[0]
    p10, p01 = cells
    rng = np.random.default_rng(20261224)
    passed = 0
    for _ in range(runs):  # codes 3: both fail (concordant)
        codes = rng.choice(4, size=cap, p=[0.9 - p10 - p01, p10, p01, 0.1])
        pair = np.where(codes == 3, 0, codes)
        n = cap
        if sequential:
            rule = PairedRule(r.bound, spec.confidence, spec.nuisance_share, cap)
            done, n = 0, None
            while n is None:  # rounds of 16 episodes, as the runner feeds them
                done = min(cap, done + 16)
                n = sequential_stop([(rule, pair)], [], done, cap)
        check = comparison_check(spec, r, _paired_run(codes, cap, n))
        assert check["status"] in ("PASS", "FAIL")
        passed += check["status"] == "PASS"
    exact = float(
        noninferiority_pass_probability(
            cap, r.bound, spec.confidence, [p10], [p01], spec.nuisance_share, sequential
        )[0]
    )
    ci = stats.binomtest(passed, runs).proportion_ci(0.999, method="exact")
    assert ci.low <= exact <= ci.high, (passed / runs, exact)


# --------------------------------------------------------------------------- order statistics


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(1, 400), q=st.floats(0.01, 0.99), confidence=st.sampled_from([0.9, 0.95, 0.99])
)
def test_order_statistic_indices_are_the_binomial_closed_forms(n, q, confidence):
    k = lower_order_index(n, q, confidence)
    if k:
        assert stats.binom.sf(k - 1, n, q) >= confidence
        assert k == n or stats.binom.sf(k, n, q) < confidence
    else:
        assert stats.binom.sf(0, n, q) < confidence  # 1 - (1 - q)^n
        assert 1 - (1 - q) ** n < confidence + 1e-12
    ku = upper_order_index(n, q, confidence)
    if ku:
        assert stats.binom.cdf(ku - 1, n, q) >= confidence
        assert ku == 1 or stats.binom.cdf(ku - 2, n, q) < confidence
    else:
        assert q**n > 1 - confidence - 1e-12


def test_order_statistic_bounds_cover_as_the_closed_form_says():
    """Monte Carlo of the coverage of X_(k) for a continuous metric: P(X_(k) <= xi_q) equals
    P(Binomial(n, q) >= k)."""
    n, q, conf = 120, 0.1, 0.95
    k = lower_order_index(n, q, conf)
    xi = stats.expon.ppf(q)
    rng = np.random.default_rng(3)
    x = np.sort(rng.exponential(size=(20_000, n)), axis=1)[:, k - 1]
    covered = int(np.count_nonzero(x <= xi))
    ci = stats.binomtest(covered, x.size).proportion_ci(0.999)
    assert ci.low <= stats.binom.sf(k - 1, n, q) <= ci.high
    assert stats.binom.sf(k - 1, n, q) >= conf


def test_sign_test_cutoff_is_scipys_binomial_test():
    for n in (5, 6, 40, 201):
        kmax = sign_test_max(n, 0.95)
        for k in range(n + 1):
            p = stats.binomtest(k, n, 0.5, alternative="less").pvalue
            assert (k <= kmax) == (p <= 0.05)


def _quantile_spec(tmp_path: Path, body: str, episodes: int = 200):
    p = tmp_path / "q.toml"
    p.write_text(
        f"""[gate]
controller = "avo"
baseline = "straight"
seed = 0
[[gate.scenario]]
scenario = "crossing"
episodes = {episodes}
[[requirement]]
{body}
""",
        encoding="utf-8",
    )
    return load_gate_spec(p)


@pytest.mark.parametrize("kind", ["at_least", "at_most"])
def test_quantile_check_is_the_order_statistic_and_its_characteristic_the_binomial_cdf(
    tmp_path, kind
):
    n, q = 200, 0.05 if kind == "at_least" else 0.95
    spec = _quantile_spec(
        tmp_path, f'metric = "min_separation"\nquantile = {q}\n{kind} = 4.5', episodes=n
    )
    r = spec.requirements[0]
    rng = np.random.default_rng(7)
    x = 4.5 + rng.normal(0.0, 0.3, n)
    x[:3] = np.nan  # the worst value
    entry = ScenarioEntry(0, "crossing", "scenario", "crossing", n)
    run = ScenarioRun(entry, {"min_separation": x}, {}, n, n, 0.0, "test")
    check = comparison_check(spec, r, run)
    worst = -np.inf if kind == "at_least" else np.inf
    xs = np.sort(np.where(np.isnan(x), worst, x))
    k = (lower_order_index if kind == "at_least" else upper_order_index)(n, q, 0.95)
    assert check["measured"] == xs[k - 1]
    assert check["status"] == ("PASS" if (xs[k - 1] >= 4.5) == (kind == "at_least") else "FAIL")
    (c,) = characteristics(spec)
    pts = np.asarray(c.points)
    closed = (
        stats.binom.cdf(k - 1, n, pts[:, 0])
        if kind == "at_least"
        else stats.binom.cdf(n - k, n, pts[:, 0])
    )
    np.testing.assert_allclose(pts[:, 1], closed, atol=1e-14)
    limit = q if kind == "at_least" else 1 - q
    assert c.limit == pytest.approx(limit)
    at_limit = stats.binom.cdf(k - 1, n, q) if kind == "at_least" else stats.binom.sf(k - 1, n, q)
    assert c.pass_probability_at_limit == pytest.approx(at_limit, abs=1e-14)
    assert c.pass_probability_at_limit <= 0.05


def test_median_order_statistics_compare_the_two_bounds(tmp_path):
    n = 200
    spec = _quantile_spec(
        tmp_path, 'metric = "time_to_goal"\nmedian_no_worse_than_baseline = 0.05', n
    )
    r = spec.requirements[0]
    rng = np.random.default_rng(11)
    y = rng.normal(1000.0, 20.0, n)
    entry = ScenarioEntry(0, "crossing", "scenario", "crossing", n)
    half = 1 - 0.05 / 2
    ku, kl = upper_order_index(n, 0.5, half), lower_order_index(n, 0.5, half)
    assert ku == n + 1 - kl  # the median's bounds are symmetric
    for scale, status in ((1.0, "PASS"), (1.2, "FAIL")):
        x = y * scale + rng.normal(0, 5.0, n)
        run = ScenarioRun(entry, {"time_to_goal": x}, {}, n, n, 0.0, "t", {"time_to_goal": y})
        check = comparison_check(spec, r, run)
        assert check["measured"] == np.sort(x)[ku - 1]
        assert check["bound"] == pytest.approx(1.05 * np.sort(y)[kl - 1])
        assert check["status"] == status
    x = y.copy()
    x[: n // 2 + 1] = np.nan  # most episodes never reach the goal: median +inf
    run = ScenarioRun(entry, {"time_to_goal": x}, {}, n, n, 0.0, "t", {"time_to_goal": y})
    assert comparison_check(spec, r, run)["status"] == "FAIL"


@pytest.mark.parametrize("method", ["order-statistics", "sign-test"])
def test_median_with_higher_is_better_and_the_sign_test(tmp_path, method):
    n = 150
    spec = _quantile_spec(
        tmp_path,
        'metric = "min_separation"\nmedian_no_worse_than_baseline = 0.05\nbetter = "higher"\n'
        f'median_method = "{method}"',
        n,
    )
    r = spec.requirements[0]
    rng = np.random.default_rng(5)
    y = rng.normal(6.0, 0.2, n)
    entry = ScenarioEntry(0, "crossing", "scenario", "crossing", n)
    for scale, status in ((1.0, "PASS"), (0.8, "FAIL")):
        x = y * scale + rng.normal(0, 0.01, n)
        run = ScenarioRun(entry, {"min_separation": x}, {}, n, n, 0.0, "t", {"min_separation": y})
        check = comparison_check(spec, r, run)
        assert check["status"] == status, check
        if method == "sign-test":
            against = int(np.count_nonzero(x <= 0.95 * y))
            assert check["measured"] == against
            p = stats.binomtest(against, n, 0.5, alternative="less").pvalue
            assert (status == "PASS") == (p <= 0.05)
        else:
            half = 1 - 0.05 / 2
            assert check["measured"] == np.sort(x)[lower_order_index(n, 0.5, half) - 1]
            assert check["bound"] == pytest.approx(
                0.95 * np.sort(y)[upper_order_index(n, 0.5, half) - 1]
            )


# --------------------------------------------------------------------------- spec errors


@pytest.mark.parametrize(
    ("body", "key", "reason"),
    [
        ('property = "min_separation"\nno_worse_than_baseline = 0.05', "no_worse_than_baseline",
         "needs a baseline"),
        ('property = "min_separation"\nno_worse_than_baseline = 1.5', "no_worse_than_baseline",
         "[0, 1)"),
        ("no_worse_than_baseline = 0.05", "property", "missing"),
        ('metric = "nope"\nquantile = 0.1\nat_least = 1.0', "metric", "unknown metric"),
        ('metric = "min_separation"\nat_least = 1.0', "quantile", "missing"),
        ('metric = "min_separation"\nquantile = 1.0\nat_least = 1.0', "quantile", ""),
        ('metric = "time_to_goal"\nmedian_no_worse_than_baseline = 0.05\nmedian_method = "x"',
         "median_method", "unknown"),
        ('property = "min_separation"\nmetric = "min_separation"\nquantile = 0.1\nat_least = 1',
         "property", "not used"),
    ],
)  # fmt: skip
def test_a_bad_comparison_requirement_names_the_file_the_key_and_the_reason(
    tmp_path, capsys, body, key, reason
):
    baseline = "" if "needs a baseline" in reason else 'baseline = "straight"\n'
    p = tmp_path / "bad.toml"
    p.write_text(
        f'[gate]\ncontroller = "avo"\n{baseline}seed = 0\n[[gate.scenario]]\n'
        f'scenario = "crossing"\nepisodes = 50\n[[requirement]]\n{body}\n',
        encoding="utf-8",
    )
    assert main(["gate", str(p)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and key in err and reason in err
    assert "Traceback" not in err


def test_quantile_with_sequential_and_too_few_episodes_are_spec_errors(tmp_path, capsys):
    q = 'metric = "min_separation"\nquantile = 0.05\nat_least = 4.5'
    p = tmp_path / "s.toml"
    p.write_text(
        '[gate]\ncontroller = "avo"\nseed = 0\nsequential = true\n[[gate.scenario]]\n'
        f'scenario = "crossing"\nepisodes = 100\n[[requirement]]\n{q}\n',
        encoding="utf-8",
    )
    assert main(["gate", str(p)]) == 2
    assert "sequential" in capsys.readouterr().err
    p.write_text(
        '[gate]\ncontroller = "avo"\nseed = 0\n[[gate.scenario]]\n'
        f'scenario = "crossing"\nepisodes = 20\n[[requirement]]\n{q}\n',
        encoding="utf-8",
    )
    assert main(["gate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "gate.scenario[0].episodes" in err and "too few" in err
    assert main(["gate", str(p), "--baseline", "no.such:thing"]) == 2
    assert "--baseline" in capsys.readouterr().err


# --------------------------------------------------------------------------- end to end


def _regression(tmp_path: Path, **edits: str) -> Path:
    text = (GATE_EXAMPLES / "regression.toml").read_text(encoding="utf-8")
    for old, new in edits.items():
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / "regression.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.slow
def test_a_stale_obstacle_mutant_fails_against_avo_with_replayable_counterexamples(
    tmp_path, capsys, mutants
):
    spec = _regression(tmp_path)
    cx, js, ju = tmp_path / "cx", tmp_path / "g.json", tmp_path / "g.xml"
    code = main(
        ["gate", str(spec), "--json", str(js), "--junit", str(ju), "--counterexamples", str(cx)]
    )
    out = capsys.readouterr().out
    assert code == 1
    assert "controller mutants:StaleObstacles vs baseline avo" in out
    assert "baseline survives it: avo-verify replay" in out
    doc = json.loads(js.read_text(encoding="utf-8"))
    (paired,) = [c for c in doc["checks"] if c["kind"] == "no_worse_than_baseline"]
    assert paired["status"] == "FAIL"
    p = paired["paired"]
    b, c = p["candidate_only_failures"], p["baseline_only_failures"]
    assert (p["controller"], p["baseline"], p["margin"]) == ("mutants:StaleObstacles", "avo", 0.05)
    assert b > c + 0.05 * 200  # noticeably more often than avo, on the same episodes
    assert f"{b} candidate-only and {c} baseline-only" in paired["detail"]
    assert paired["measured"] > 0.05 and paired["measured"] == p["upper_bound"]
    assert paired["characteristic"]["pass_probability_at_limit"] <= 0.05
    # counterexamples: candidate-only failures, each replayed: the candidate fails, avo survives
    files = paired["counterexamples"]
    assert 0 < len(files) <= 5
    for f in files:
        assert f["replay_fails"] and f["baseline_survives"] and f["exact"]
        assert f["baseline_replay_robustness"] >= 0.0
        assert f["episode"] in paired["failing_episodes"]
        assert Path(f["file"]).is_file() and "--method avo" in f["replay_baseline"]
    # the verdict's counts are the JSON's; JUnit carries the names and counts
    root = ET.parse(ju).getroot()
    (case,) = [t for t in root.iter("testcase") if t.get("name") == paired["requirement"]]
    props = {q.get("name"): q.get("value") for q in case.iter("property")}
    assert props["paired_candidate_only_failures"] == str(b)
    assert props["paired_baseline"] == "avo"
    assert float(props["pass_probability_at_limit"]) <= 0.05
    assert case.find("failure") is not None
    # through the replay command: the candidate violates C_s there, the baseline does not
    f = files[0]["file"]
    assert "--allow-plugins" in files[0]["replay"]  # the file names a module:attr controller
    assert main(["replay", f, "--out", str(tmp_path / "rc"), "--allow-plugins"]) == 1
    assert main(["replay", f, "--out", str(tmp_path / "rb"), "--method", "avo"]) == 0
    capsys.readouterr()


@pytest.mark.slow
def test_avo_against_itself_passes_and_the_characteristic_command(
    tmp_path, capsys, mutants, monkeypatch
):
    spec = _regression(tmp_path)
    js = tmp_path / "g.json"
    summary = tmp_path / "summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    code = main(
        [
            "gate",
            str(spec),
            "--controller",
            "avo",
            "--baseline",
            "avo_verify.adaptive_vo:AdaptiveVO",  # simulated again under another name
            "--json",
            str(js),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    doc = json.loads(js.read_text(encoding="utf-8"))
    assert doc["gate"]["baseline"] == "avo_verify.adaptive_vo:AdaptiveVO"
    (paired,) = [c for c in doc["checks"] if c["kind"] == "no_worse_than_baseline"]
    assert paired["paired"]["candidate_only_failures"] == 0
    assert paired["paired"]["baseline_only_failures"] == 0
    assert paired["measured"] == pytest.approx(1 - 0.005 ** (1 / 200), abs=1e-8)
    assert "GATE PASSED" in out
    md = summary.read_text(encoding="utf-8")
    assert "against baseline `avo_verify.adaptive_vo:AdaptiveVO` on the same episodes" in md
    assert "Operating characteristic of the comparison and quantile checks" in md
    assert (tmp_path / "summary-characteristic.png").is_file()
    monkeypatch.delenv("GITHUB_STEP_SUMMARY")
    cj = tmp_path / "c.json"
    assert main(["gate", str(spec), "--characteristic", "--json", str(cj)]) == 0
    text = capsys.readouterr().out
    assert "at the limit 0.05" in text and "least:" in text
    chars = json.loads(cj.read_text(encoding="utf-8"))["characteristics"]
    kinds = {c["kind"] for c in chars}
    assert kinds == {"no_worse_than_baseline", "median_no_worse_than_baseline", "at_least"}
    for c in chars:
        assert c["pass_probability_at_limit"] <= 0.05 + 1e-12
        assert c["axis"]
    (nw,) = [c for c in chars if c["kind"] == "no_worse_than_baseline"]
    worst = dict((x, y) for x, y in nw["points"])
    least = dict((x, y) for x, y in nw["points_least"])
    assert worst[0.05] <= 0.05 and least[0.0] <= worst[0.0]


@pytest.mark.slow
def test_sequential_paired_comparison_stops_early_and_does_not_depend_on_the_chunk(
    tmp_path, capsys, mutants
):
    text = (GATE_EXAMPLES / "regression.toml").read_text(encoding="utf-8")
    head = text.split("[[requirement]]\nmetric")[0]  # the paired requirement only
    head = head.replace('executor = "serial"', 'executor = "serial"\nsequential = true')
    outs = []
    for chunk, controller in ((7, "mutants:StaleObstacles"), (16, "mutants:StaleObstacles"),
                              (16, "avo")):  # fmt: skip
        p = tmp_path / f"s{chunk}{controller[:3]}.toml"
        p.write_text(head.replace("sequential = true", f"sequential = true\nchunk = {chunk}"))
        js = tmp_path / f"{p.stem}.json"
        code = main(["gate", str(p), "--controller", controller, "--json", str(js)])
        capsys.readouterr()
        doc = json.loads(js.read_text(encoding="utf-8"))
        (c,) = doc["checks"]
        outs.append((code, c["status"], c["episodes"], c["paired"]))
    (c7, s7, n7, p7), (c16, s16, n16, p16), (ca, sa, na, pa) = outs
    assert (c7, s7) == (1, "FAIL") and (c16, s16, n16, p16) == (c7, s7, n7, p7)
    assert n7 < 200  # the mutant is rejected at an earlier look
    # avo against itself: no discordant pair, so it passes at the first look whose level
    # admits zero discordant pairs (with margin 0.05 and cap 200, the cap itself)
    rule = PairedRule(0.05, 0.95, 0.1, 200)
    first = next(v for v, t in zip(rule.looks, rule.tables(), strict=True) if t[0] >= 0)
    assert (ca, sa, na) == (0, "PASS", first)
    assert pa["candidate_only_failures"] == pa["baseline_only_failures"] == 0


def test_the_github_actions_example_gates_a_pull_request_against_its_base_branch(
    tmp_path, capsys, monkeypatch
):
    """The workflow's steps, run here: the base branch's ``policy.py`` copied as module
    ``base_policy``, then the gate command with the workflow's options (``--characteristic``
    instead of the episodes, so that no episode runs)."""
    import shlex

    import yaml  # PyYAML: in the test extra

    wf = yaml.safe_load((ROOT / "examples" / "ci" / "github-actions.yml").read_text("utf-8"))
    assert set(wf[True]) == {"pull_request"}  # YAML 1.1 reads the key `on` as True
    steps = wf["jobs"]["regression-gate"]["steps"]
    base = next(s for s in steps if s.get("with", {}).get("path") == "base")
    assert base["with"]["ref"] == "${{ github.event.pull_request.base.sha }}"
    copy = next(s for s in steps if "base_policy.py" in s.get("run", ""))
    src = copy["run"].split("cp ", 1)[1].split()[0].removeprefix("base/")
    gate = next(s for s in steps if "avo-verify gate" in s.get("run", ""))
    assert gate["env"]["PYTHONPATH"].endswith("/baseline")
    argv = shlex.split(gate["run"].replace("\\\n", " "))
    assert argv[:2] == ["avo-verify", "gate"]
    (tmp_path / "baseline").mkdir()
    (tmp_path / "baseline" / "base_policy.py").write_bytes((ROOT / src).read_bytes())
    monkeypatch.syspath_prepend(str(tmp_path / "baseline"))
    monkeypatch.syspath_prepend(str(GATE_EXAMPLES / "my_controller"))
    monkeypatch.chdir(ROOT)
    args = argv[2:]
    for opt in ("--junit", "--counterexamples", "--json"):
        i = args.index(opt)
        del args[i : i + 2]
    assert main(["gate", *args, "--characteristic"]) == 0
    out = capsys.readouterr().out
    assert "min_separation violation rate vs baseline" in out
    assert args[args.index("--baseline") + 1] == "base_policy:Policy"


@settings(max_examples=25, deadline=None)
@given(
    kind=st.sampled_from(["median_no_worse_than_baseline", "at_least", "at_most"]),
    metric=st.sampled_from(["min_separation", "time_to_goal", "path_length", "steps"]),
    value=st.floats(0.0, 0.9),
    q=st.floats(0.02, 0.98),
    better=st.sampled_from(["lower", "higher"]),
    method=st.sampled_from(["order-statistics", "sign-test"]),
    episodes=st.integers(60, 300),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_accepted_metric_requirement_runs_and_its_characteristic_is_bounded(
    tmp_path_factory, kind, metric, value, q, better, method, episodes, seed
):
    if kind == "median_no_worse_than_baseline":
        body = f'metric = "{metric}"\n{kind} = {value!r}\nbetter = "{better}"\n'
        body += f'median_method = "{method}"'
    else:
        body = f'metric = "{metric}"\nquantile = {q!r}\n{kind} = {value!r}'
    tmp = tmp_path_factory.mktemp("any")
    try:
        spec = _quantile_spec(tmp, body, episodes)
    except Exception as exc:  # the schema may refuse (too few episodes): with a reason
        assert "gate.scenario[0].episodes" in str(exc), exc
        return
    r = spec.requirements[0]
    rng = np.random.default_rng(seed)
    x, y = rng.gamma(2.0, 1.0, episodes), rng.gamma(2.0, 1.0, episodes)
    x[rng.random(episodes) < 0.05] = np.nan
    entry = ScenarioEntry(0, "crossing", "scenario", "crossing", episodes)
    run = ScenarioRun(entry, {metric: x}, {}, episodes, episodes, 0.0, "t", {metric: y})
    check = comparison_check(spec, r, run)
    assert check["status"] in ("PASS", "FAIL") and check["episodes"] == episodes
    (c,) = characteristics(spec)
    assert c.pass_probability_at_limit <= 1 - spec.confidence + 1e-12
    assert all(0.0 <= p <= 1.0 for _, p in c.points)
