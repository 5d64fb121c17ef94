"""The CI gate (`avo-verify gate`): verdicts, statistics, outputs, counterexamples, bad specs.

Dogfooding: the shipped example specs run here as users run them (AVO passes
``examples/gate/avo.toml``; ``straight`` fails ``examples/gate/straight_fails.toml``), copied to
a temporary directory so that a fuzz corpus never lands in the checkout. Gate runs are small
(built-in scenarios with tens to a few hundred batched episodes, the serial executor).
"""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from cli_help import help_and_imports
from hypothesis import given
from hypothesis import strategies as st
from scenario_text import edit

from avo_verify.campaign import CampaignPlan, PerturbConfig, episode_scenario, run_chunk
from avo_verify.cli import main
from avo_verify.scenario import resolve_scenario
from avo_verify.sensing import NoiseConfig
from avo_verify.stats import clopper_pearson_upper, sprt_llr
from properties.gate import (
    FamilyPlan,
    GateSpec,
    SequentialRule,
    family_episode_scenario,
    load_gate_spec,
    run_family_chunk,
    run_gate,
    sequential_stop,
    sprt_parameters,
)
from properties.gate.junit import JUnitCase, JUnitSuite, junit_xml, xml_safe

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
GATE_EXAMPLES = EXAMPLES / "gate"

try:  # an independent JUnit reader, when installed (not a dependency)
    import junitparser
except ImportError:  # pragma: no cover - depends on the environment
    junitparser = None


def _spec(tmp_path: Path, body: str, name: str = "gate.toml") -> Path:
    p = tmp_path / name
    p.write_text(body, encoding="utf-8")
    return p


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["gate", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _junit_counts(path: Path) -> tuple[ET.Element, int, int, int]:
    """Parse a JUnit file and check that every declared count matches the content."""
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert suites
    total = fails = skips = 0
    for s in suites:
        cases = s.findall("testcase")
        nf = sum(1 for c in cases if c.find("failure") is not None)
        ns = sum(1 for c in cases if c.find("skipped") is not None)
        assert int(s.get("tests")) == len(cases)
        assert int(s.get("failures")) == nf
        assert int(s.get("skipped")) == ns
        assert int(s.get("errors")) == 0
        for c in cases:
            assert c.get("name") and c.get("classname")
            assert float(c.get("time")) >= 0.0
        total, fails, skips = total + len(cases), fails + nf, skips + ns
    assert int(root.get("tests")) == total
    assert int(root.get("failures")) == fails
    assert int(root.get("skipped")) == skips
    if junitparser is not None:
        xml = junitparser.JUnitXml.fromfile(str(path))
        assert sum(1 for s in xml for _ in s) == total
    return root, total, fails, skips


HEAD_ON = """\
[[gate.scenario]]
scenario = "head-on"
episodes = {episodes}

[noise]
position_sigma = 0.2

[perturb]
obstacle_position_sigma = 1.0

[[requirement]]
property = "min_separation"
"""
"""The one noisy head-on entry and the start of a min_separation requirement ({episodes})."""

SMALL = (
    """\
[gate]
controller = "{controller}"
seed = {seed}
executor = "serial"
{extra}
"""
    + HEAD_ON
    + """\
max_violation_rate = 0.6          # loose: 4 clean episodes can show it

[[requirement]]
min_separation_at_least = 2.5
"""
)

SEQUENTIAL = (
    """\
[gate]
controller = "straight"
seed = 3
sequential = true
{executor}

"""
    + HEAD_ON.replace("{episodes}", "40")
    + "max_violation_rate = 0.1\n"
)


# --------------------------------------------------------------------------- dogfooding


@pytest.mark.slow
def test_avo_passes_the_example_spec(tmp_path, capsys):
    spec = tmp_path / "avo.toml"
    shutil.copyfile(GATE_EXAMPLES / "avo.toml", spec)
    code, out, err = _run(
        capsys,
        spec,
        "--json",
        tmp_path / "gate.json",
        "--junit",
        tmp_path / "junit.xml",
        "--counterexamples",
        tmp_path / "cx",
    )
    assert code == 0, out + err
    assert "GATE PASSED" in out and "FAIL" not in out
    doc = _json(tmp_path / "gate.json")
    assert doc["passed"] is True and doc["exit_code"] == 0 and doc["checks_failed"] == 0
    # 6 requirements x 3 scenarios, plus the fuzz requirement
    assert doc["checks_total"] == len(doc["checks"]) == 19
    assert all(c["status"] == "PASS" for c in doc["checks"])
    # every rate check carries its rule's exact operating characteristic
    rates = [c for c in doc["checks"] if c["kind"].endswith("_rate")]
    assert len(rates) == 4 * 3
    for c in rates:
        ch = c["characteristic"]
        assert ch["episodes"] == 200 and ch["sequential"] is False
        assert 0.0 < ch["pass_probability_at_limit"] <= 0.05
        if c["kind"] == "min_success_rate":
            assert c["bound"] < ch["rate_at_90_percent_pass"] < 1.0
        else:
            assert 0.0 < ch["rate_at_90_percent_pass"] < c["bound"]
    assert "P(PASS) 0.0264 at the limit" in out  # BinomCDF(4; 200, 0.05): 4/200 passes
    root = ET.parse(tmp_path / "junit.xml").getroot()
    case_props = [
        {p.get("name"): p.get("value") for p in case.iter("property")}
        for case in root.iter("testcase")
    ]
    assert sum("pass_probability_at_limit" in p for p in case_props) == 12
    assert [s["episodes_used"] for s in doc["scenarios"]] == [200, 200, 200]
    assert doc["fuzz"]["simulations"] >= 64 and doc["fuzz"]["found"] == 0
    # the numbers are the stated statistics of the stated counts
    for c in doc["checks"]:
        if c["kind"] == "max_violation_rate":
            assert c["measured"] == pytest.approx(
                clopper_pearson_upper(c["failures"], c["episodes"], 0.95), rel=1e-12
            )
            assert c["margin"] == pytest.approx(c["bound"] - c["measured"])
        if c["kind"] == "min_success_rate":
            ok = c["episodes"] - c["failures"]
            assert c["measured"] == pytest.approx(
                1.0 - clopper_pearson_upper(c["episodes"] - ok, c["episodes"], 0.95), rel=1e-12
            )
        if c["kind"] == "min_separation_at_least":
            assert c["measured"] > 5.0  # AVO keeps C_s = 5 m on these episodes
    _, total, fails, _ = _junit_counts(tmp_path / "junit.xml")
    assert (total, fails) == (19, 0)
    assert not list((tmp_path / "cx").glob("*.toml"))  # nothing failed: nothing to replay


def test_straight_fails_the_example_spec_and_the_sprt_stops_early(tmp_path, capsys):
    spec = tmp_path / "straight_fails.toml"
    shutil.copyfile(GATE_EXAMPLES / "straight_fails.toml", spec)
    code, out, _ = _run(capsys, spec, "--json", tmp_path / "s.json")
    assert code == 1
    assert "GATE FAILED" in out and "SPRT reject @ 5" in out
    doc = _json(tmp_path / "s.json")
    assert doc["passed"] is False and doc["exit_code"] == 1
    assert doc["checks_failed"] == doc["checks_total"] == 4
    for s in doc["scenarios"]:
        # every episode violates: each multiplies the likelihood ratio by p1/p0 = 2, and
        # Wald's threshold (1 - beta)/alpha = 19 is passed at the 5th (2^5 = 32 > 19 > 16)
        assert s["episodes_used"] == 5 and s["episodes_requested"] == 300
        assert s["episodes_simulated"] == 8  # the first chunk of [gate].chunk = 8
        assert s["stopped_early"] is True
    for c in doc["checks"]:
        assert c["decided_by"] == "sprt" and c["sprt"]["decision"] == "reject"
        assert c["sprt"]["decided_at"] == 5 and c["failures"] == 5
        assert (c["sprt"]["p0"], c["sprt"]["p1"]) == pytest.approx((0.025, 0.05))
        assert (c["sprt"]["alpha"], c["sprt"]["beta"]) == pytest.approx((0.05, 0.05))

    # after an SPRT decision the verdict shows the LLR against its two thresholds
    assert "LLR +3.47 (5/5) SPRT reject @ 5" in out  # 5 log 2
    assert "PASS <= -2.996 < LLR < 2.944 <= FAIL" in out  # log 0.05, log 19
    for c in doc["checks"]:
        assert c["measured"] == pytest.approx(5 * math.log(2.0), rel=1e-12)
        assert c["margin"] == pytest.approx(math.log(0.05) - 5 * math.log(2.0), rel=1e-12)
        assert c["sprt"]["thresholds"] == pytest.approx([math.log(0.05), math.log(19.0)])
        # the truncated SPRT's exact characteristic at its cap of 300 (the Clopper-Pearson
        # fallback it replaces gave 0.044 here and up to 0.067 at other caps)
        ch = c["characteristic"]
        assert ch["sequential"] is True and ch["episodes"] == 300
        assert ch["pass_probability_at_limit"] == pytest.approx(
            SequentialRule(0.025, 0.05, 0.05, 0.05, 300).pass_probability([0.05])[0], abs=1e-15
        )
        assert ch["pass_probability_at_limit"] <= 0.05

    # the clearly safe controller on the same spec: accepted at the first n with
    # n log(0.95 / 0.975) <= log(0.05), i.e. after 116 clean episodes (Wald's 114 has a
    # likelihood-ratio threshold of beta / (1 - alpha), which lets P(PASS) exceed beta)
    code, out, _ = _run(capsys, spec, "--controller", "avo", "--json", tmp_path / "a.json")
    assert code == 0, out
    doc = _json(tmp_path / "a.json")
    n_accept = math.ceil(math.log(0.05) / math.log(0.95 / 0.975))
    assert n_accept == 116
    for s in doc["scenarios"]:
        assert s["episodes_used"] == n_accept < s["episodes_requested"]
    for c in doc["checks"]:
        assert c["sprt"]["decision"] == "accept" and c["sprt"]["decided_at"] == n_accept
        assert c["status"] == "PASS" and c["failures"] == 0
        assert c["measured"] <= math.log(0.05) < c["measured"] - math.log(0.95 / 0.975)
    assert f"decided after {n_accept} of at most 300 episodes" in out


# --------------------------------------------------------------------------- seeds, executors


def _load(tmp_path: Path, body: str) -> GateSpec:
    return load_gate_spec(_spec(tmp_path, body))


def test_fixed_gate_runs_the_campaign_episodes(tmp_path):
    """Episode i comes from SeedSequence([seed, i]) exactly as in a campaign chunk."""
    spec = _load(tmp_path, SMALL.format(controller="avo", seed=7, episodes=24, extra=""))
    with open(tmp_path / "log.txt", "w", encoding="utf-8") as log:
        out = run_gate(spec, stream=log, work=tmp_path / "work")
    run = out.runs[0]
    plan = CampaignPlan(spec.source, 7, resolve_scenario("head-on"), spec.noise, spec.perturb)
    ref = run_chunk(plan, list(range(24)), ["avo"]).results["avo"]
    np.testing.assert_array_equal(run.columns["episode"], np.arange(24))
    for col in ("min_separation", "violated", "collided", "time_to_goal", "steps"):
        np.testing.assert_array_equal(run.columns[col], ref[col])
    # robustness of min_separation is the metric minus C_s, per episode
    np.testing.assert_array_equal(
        run.robustness["min_separation"],
        ref["min_separation"] - plan.scenario.safety.min_separation,
    )
    # the campaign store is kept in --work
    assert (tmp_path / "work" / "campaigns" / "00-head-on" / "episodes.csv").is_file()
    # a different seed gives different episodes (the seed is used)
    plan2 = CampaignPlan(spec.source, 8, resolve_scenario("head-on"), spec.noise, spec.perturb)
    other = run_chunk(plan2, list(range(24)), ["avo"]).results["avo"]
    assert not np.array_equal(other["min_separation"], ref["min_separation"])


@pytest.mark.slow
def test_sequential_results_do_not_depend_on_chunks_or_executor(tmp_path):
    variants = (
        'executor = "serial"\nchunk = 3',
        'executor = "serial"\nchunk = 16',
        'executor = "local"\nworkers = 2\nchunk = 4',
    )
    outs = []
    for i, executor in enumerate(variants):
        d = tmp_path / f"s{i}"
        d.mkdir()
        spec = _load(d, SEQUENTIAL.format(executor=executor))
        with open(d / "log.txt", "w", encoding="utf-8") as log:
            outs.append(run_gate(spec, stream=log))
    used = {o.runs[0].episodes_used for o in outs}
    assert used == {5}  # straight is rejected at the 5th episode whatever the chunking
    simulated = [o.runs[0].episodes_simulated for o in outs]
    assert simulated == [6, 16, 8]  # whole rounds: 2 chunks of 3, 1 of 16, 2 workers x 4
    ref = outs[0].runs[0].columns
    for o in outs[1:]:
        for col in ("episode", "min_separation", "violated", "steps"):
            np.testing.assert_array_equal(o.runs[0].columns[col], ref[col])
    for o in outs:
        assert [c.status for c in o.checks] == ["FAIL"]
        assert o.checks[0].sprt["decision"] == "reject" and o.checks[0].sprt["decided_at"] == 5


def _reference_stop(tests, breaches, cap):
    """Brute force: the first n at which the stopping rule holds on the first n episodes."""
    paths = []
    for rule, f in tests:
        p0, p1 = rule.p0, rule.p1
        lo, hi = math.log(rule.beta), math.log((1 - rule.beta) / rule.alpha)
        k = np.cumsum(f[:cap])
        llr = np.asarray(sprt_llr(k, np.arange(1, cap + 1), p0, p1))
        paths.append((llr, lo, hi))
    for n in range(1, cap + 1):
        rejected, decided = False, []
        for llr, lo, hi in paths:
            cross = np.flatnonzero((llr[:n] >= hi) | (llr[:n] <= lo))
            decided.append(cross.size > 0)
            if cross.size and llr[cross[0]] >= hi:
                rejected = True
        if any(np.asarray(b[:n]).any() for b in breaches):
            rejected = True
        if rejected or (paths and all(decided)):
            return n
    return cap


@given(
    data=st.data(),
    cap=st.integers(1, 60),
    n_tests=st.integers(0, 3),
    n_breaches=st.integers(0, 2),
    chunk=st.integers(1, 25),
)
def test_sequential_stop_matches_brute_force_and_ignores_chunking(
    data, cap, n_tests, n_breaches, chunk
):
    def indicators(densities: list[float]) -> np.ndarray:
        density = data.draw(st.sampled_from(densities))
        u = data.draw(st.lists(st.floats(0.0, 1.0), min_size=cap, max_size=cap))
        return np.asarray(u) < density

    tests = []
    for _ in range(n_tests):
        p1 = data.draw(st.floats(0.05, 0.6))
        ind = data.draw(st.floats(0.1, 0.9))
        rule = SequentialRule(ind * p1, p1, 0.05, 0.1, cap)
        tests.append((rule, indicators([0.0, 0.03, 0.3, 1.0])))
    breaches = [indicators([0.0, 0.02, 0.2]) for _ in range(n_breaches)]
    expected = _reference_stop(tests, breaches, cap)
    assert sequential_stop(tests, breaches, cap, cap) == expected
    done, got = 0, None
    while got is None:
        done = min(cap, done + chunk)
        got = sequential_stop(tests, breaches, done, cap)
    assert got == expected and got <= done


def test_sprt_parameters_are_the_documented_choice():
    assert sprt_parameters(0.05, 0.95) == pytest.approx((0.025, 0.05, 0.05, 0.05))
    assert sprt_parameters(0.2, 0.9, 0.25) == pytest.approx((0.05, 0.2, 0.1, 0.1))
    assert sprt_parameters(1.0, 0.95) is None  # a limit of 1: nothing to test


# --------------------------------------------------------------------------- families


def test_family_episodes_are_seeded_and_batch_independent():
    from properties.families import get_family

    nz = NoiseConfig(position_sigma=0.3)
    plan = FamilyPlan("t", 11, "crossing", nz, PerturbConfig(obstacle_heading_sigma_deg=2.0))
    a, pa = family_episode_scenario(plan, 3)
    b, pb = family_episode_scenario(plan, 3)
    _, pc = family_episode_scenario(plan, 4)
    assert a == b and pa == pb and pa != pc
    fam = get_family("crossing")
    assert np.all(fam.lows <= np.asarray(pa)) and np.all(np.asarray(pa) <= fam.highs)
    # [perturb] is applied on top of the family's scenario
    plain = family_episode_scenario(FamilyPlan("t", 11, "crossing", nz, PerturbConfig()), 3)[0]
    assert plain.obstacles[0].position == a.obstacles[0].position
    assert plain.obstacles[0].heading_deg != a.obstacles[0].heading_deg
    whole = run_family_chunk(plan, range(8), ["avo"]).results["avo"]
    part = run_family_chunk(plan, range(4, 8), ["avo"]).results["avo"]
    for col in ("min_separation", "steps", "reached_goal"):
        np.testing.assert_array_equal(whole[col][4:], part[col])


# --------------------------------------------------------------------------- counterexamples


@pytest.mark.slow
def test_counterexamples_are_replayable_scenario_files(tmp_path, capsys):
    from properties.fuzz import load_counterexample, replay

    body = SMALL.format(controller="straight", seed=0, episodes=12, extra="max_counterexamples = 2")
    spec = _spec(tmp_path, body)
    code, out, _ = _run(
        capsys, spec, "--counterexamples", tmp_path / "cx", "--json", tmp_path / "g.json"
    )
    assert code == 1
    doc = _json(tmp_path / "g.json")
    files = doc["counterexamples"]
    # two requirements on one scenario, at most 2 episodes each; the worst-separation
    # requirement reuses the same (episode, property) files when they coincide
    assert 2 <= len(files) <= 4
    gate_spec = load_gate_spec(spec)
    for entry in files:
        path = Path(entry["file"])
        assert path.parent == tmp_path / "cx" and path.is_file()
        assert entry["replay"] == f"avo-verify replay {path} --out out/replay/{path.stem}"
        assert entry["replay"] in out
        cx = load_counterexample(path)
        e = entry["episode"]
        assert cx.method == "straight" and cx.property == "min_separation"
        assert cx.case.noise_seed == e and cx.case.noise == gate_spec.noise
        assert cx.extra["strategy"] == "gate-monte-carlo" and f"episode {e}" in cx.extra["note"]
        plan = CampaignPlan(str(spec), 0, resolve_scenario("head-on"), gate_spec.noise,
                            gate_spec.perturb)  # fmt: skip
        assert cx.case.scenario.obstacles == episode_scenario(plan, e).obstacles
        # seed 0: the replay's noise stream is the Monte Carlo one, so everything is exact
        assert entry["exact"] is True and entry["replay_fails"] is True
        assert cx.robustness == entry["monte_carlo_robustness"] < 0
        res = replay(path, tmp_path / "replay" / path.stem)
        assert res.reproduced and not res.holds
        # and the command the gate printed, as a user runs it: exit 1, the property still fails
        argv = entry["replay"].split()[1:]
        argv[argv.index("--out") + 1] = str(tmp_path / "cli-replay" / path.stem)
        assert main(argv) == 1
        replayed = _json(tmp_path / "cli-replay" / path.stem / "metrics.json")
        assert replayed["replay"]["reproduced"] is True
    # the JUnit failure of the rate requirement carries the replay commands
    assert "avo-verify replay" in out


def test_noisy_counterexamples_with_another_seed_replay_their_own_noise(tmp_path, capsys):
    from properties.fuzz import load_counterexample, replay

    body = SMALL.format(controller="straight", seed=5, episodes=6, extra="max_counterexamples = 1")
    code, _, _ = _run(
        capsys, _spec(tmp_path, body), "--counterexamples", tmp_path / "cx", "--json",
        tmp_path / "g.json",
    )  # fmt: skip
    assert code == 1
    for entry in _json(tmp_path / "g.json")["counterexamples"]:
        cx = load_counterexample(entry["file"])
        assert cx.robustness == entry["replay_robustness"]
        assert cx.worst_robustness == min(
            entry["replay_robustness"], entry["monte_carlo_robustness"]
        )
        # the file keeps the gate's seed, so the replay sees the Monte Carlo run's noise
        assert cx.case.campaign_seed == 5
        assert entry["exact"] is True
        assert entry["replay_robustness"] == entry["monte_carlo_robustness"]
        assert replay(entry["file"], tmp_path / "r").robustness == cx.robustness


# --------------------------------------------------------------------------- fuzz and corpus


@pytest.mark.slow
def test_fuzz_requirement_and_corpus(tmp_path, capsys):
    body = SMALL.format(controller="straight", seed=0, episodes=8, extra="") + (
        '\n[fuzz]\nfamily = "head-on"\nbudget = 16\nstrategy = "random"\ncorpus = "corpus"\n'
    )
    spec = _spec(tmp_path, body)
    code, _, _ = _run(
        capsys, spec, "--json", tmp_path / "a.json", "--counterexamples", tmp_path / "cx"
    )
    assert code == 1
    doc = _json(tmp_path / "a.json")
    fz = [c for c in doc["checks"] if c["kind"] == "fuzz"]
    assert len(fz) == 1 and fz[0]["status"] == "FAIL" and fz[0]["failures"] >= 1
    assert fz[0]["scenario"] == "fuzz:head-on"
    fuzz_files = [c for c in doc["counterexamples"] if c["source"] == "fuzz"]
    assert fuzz_files and all(Path(c["file"]).is_file() for c in fuzz_files)
    assert (tmp_path / "cx" / "fuzz.json").is_file()
    corpus = sorted((tmp_path / "corpus").glob("*.toml"))
    assert corpus  # the new counterexample went into the corpus
    # the worst case covers the corpus too: one more check, on every corpus file
    corp = [c for c in doc["checks"] if c["scenario"] == "corpus"]
    assert len(corp) == 1 and corp[0]["episodes"] == len(corpus)
    assert corp[0]["kind"] == "min_separation_at_least" and corp[0]["measured"] < 2.5
    # a second run replays the corpus first
    code, _, _ = _run(capsys, spec, "--json", tmp_path / "b.json")
    doc = _json(tmp_path / "b.json")
    assert code == 1 and doc["fuzz"]["corpus_replayed"] >= len(corpus)
    assert doc["fuzz"]["corpus_still_failing"] == doc["fuzz"]["corpus_replayed"]


# --------------------------------------------------------------------------- user controllers


@pytest.mark.slow
def test_user_controller_by_module_attribute(tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.syspath_prepend(str(GATE_EXAMPLES / "my_controller"))
    body = SMALL.format(controller="avo", seed=0, episodes=64, extra="").replace(
        "max_violation_rate = 0.6", "max_violation_rate = 0.05"
    )
    spec = _spec(tmp_path, body)
    # the naive example plugin swerves too late on some head-on encounters
    code, out, _ = _run(
        capsys, spec, "--controller", "user_controller:BatchedKeepRight", "--json",
        tmp_path / "k.json",
    )  # fmt: skip
    doc = _json(tmp_path / "k.json")
    assert code == 1 and doc["gate"]["controller"] == "user_controller:BatchedKeepRight"
    viol = next(c for c in doc["checks"] if c["kind"] == "max_violation_rate")
    assert viol["failures"] >= 1
    # the example package's policy passes the same spec (its own gate.toml is in examples)
    code, out, _ = _run(capsys, spec, "--controller", "my_controller.policy:Policy")
    assert code == 0, out
    assert "controller my_controller.policy:Policy" in out
    shipped = load_gate_spec(GATE_EXAMPLES / "my_controller" / "gate.toml")
    assert shipped.controller == "my_controller.policy:Policy"
    assert {e.kind for e in shipped.scenarios} == {"scenario", "family"}


# --------------------------------------------------------------------------- outputs


def test_junit_json_and_terminal_of_a_failing_gate(tmp_path, capsys):
    body = SMALL.format(controller="straight", seed=0, episodes=10, extra="")
    code, out, _ = _run(
        capsys, _spec(tmp_path, body), "--junit", tmp_path / "j.xml", "--json",
        tmp_path / "g.json", "--counterexamples", tmp_path / "cx",
    )  # fmt: skip
    assert code == 1
    root, total, fails, skips = _junit_counts(tmp_path / "j.xml")
    assert (total, fails, skips) == (2, 2, 0)
    for case in root.iter("testcase"):
        failure = case.find("failure")
        assert failure is not None and failure.get("message")
        assert "measured" in failure.text and "avo-verify replay" in failure.text
        for line in failure.text.splitlines():
            if line.strip().startswith("avo-verify replay"):
                assert Path(line.split()[2]).is_file()
    suite = root.find("testsuite")
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["controller"] == "straight" and props["seed"] == "0"
    # the terminal verdict: one line per check, plain text
    table = [ln for ln in out.splitlines() if ln.strip().endswith(("PASS", "FAIL"))]
    assert len(table) == 2 and all("head-on" in ln for ln in table)
    assert "\x1b[" not in out and "GATE FAILED: 2 of 2 checks failed" in out
    assert max(len(ln) for ln in out.splitlines() if "avo-verify replay" not in ln) <= 130
    doc = _json(tmp_path / "g.json")
    assert doc["checks_failed"] == 2 and doc["scenarios"][0]["episodes_used"] == 10
    worst = next(c for c in doc["checks"] if c["kind"] == "min_separation_at_least")
    assert worst["measured"] < 2.5 and worst["margin"] == pytest.approx(worst["measured"] - 2.5)


def test_github_step_summary_is_appended(tmp_path, capsys, monkeypatch):
    summary = tmp_path / "summary.md"
    summary.write_text("earlier step\n", encoding="utf-8")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    body = SMALL.format(controller="straight", seed=0, episodes=6, extra="")
    spec = _spec(tmp_path, body)
    assert _run(capsys, spec)[0] == 1
    assert _run(capsys, spec, "--controller", "avo")[0] == 0
    text = summary.read_text(encoding="utf-8")
    assert text.startswith("earlier step\n")
    first, second = text.index("## avo-verify gate FAILED"), text.index("## avo-verify gate PASSED")
    assert first < second  # appended in order, nothing overwritten
    assert "| requirement | scenario | measured | bound | margin | result |" in text
    assert "| min_separation violation rate | head-on |" in text and "**FAIL**" in text
    # the companion PNG of the operating characteristic, linked from the summary
    png = tmp_path / "summary-characteristic.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"]({png.name})" in text and "P(PASS) at the limit" in text


def test_step_summary_is_not_written_without_the_variable(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    monkeypatch.chdir(tmp_path)
    body = SMALL.format(controller="straight", seed=0, episodes=4, extra="")
    assert _run(capsys, _spec(tmp_path, body))[0] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gate.toml"]


@given(
    texts=st.lists(st.text(max_size=40), min_size=1, max_size=5),
    failed=st.lists(st.booleans(), min_size=1, max_size=5),
)
def test_junit_writer_survives_any_text(texts, failed):
    cases = [
        JUnitCase(
            name=t or "x",
            classname=f"c.{t}",
            failure=(t + "<&>\"'") if f else None,
            failure_text=t,
            system_out=t,
        )
        for t, f in zip(texts, failed * len(texts), strict=False)
    ]
    doc = junit_xml([JUnitSuite("suite " + texts[0], cases, 1.5, "2024-06-01T00:00:00")], texts[0])
    root = ET.fromstring(doc.encode("utf-8"))
    tcs = root.findall("testsuite/testcase")
    assert len(tcs) == len(cases)
    assert int(root.get("failures")) == sum(c.failed for c in cases)
    for el, c in zip(tcs, cases, strict=True):
        assert el.get("name") == xml_safe(c.name)
        f = el.find("failure")
        assert (f is not None) == c.failed
        if c.failed:
            assert f.get("message") == xml_safe(c.failure)
            assert (f.text or "") == xml_safe(c.failure_text)


def test_xml_safe_replaces_only_what_xml_cannot_carry():
    assert xml_safe("a\x00b\x1fc\td\ne\r\nf\r") == "a\ufffdb\ufffdc\td\ne\nf\n"
    assert xml_safe("é ✓ \U0001f600") == "é ✓ \U0001f600"


# --------------------------------------------------------------------------- bad specs

GOOD = """\
[gate]
controller = "straight"
seed = 0
[[gate.scenario]]
scenario = "head-on"
episodes = 100
[[requirement]]
property = "min_separation"
max_violation_rate = 0.1
"""


def _rep(old: str, new: str) -> str:
    return edit(old, new)(GOOD)


def _gate(line: str) -> str:
    return _rep("seed = 0\n", f"seed = 0\n{line}\n")


def _req(body: str) -> str:
    return GOOD + "[[requirement]]\n" + body + "\n"


def _fuzz(body: str) -> str:
    return GOOD + '[fuzz]\nfamily = "head-on"\n' + body + "\n"


SCENARIO0 = "gate.scenario[0]"
BAD = [
    # (what, the spec, the key the message must name after "FILE: ")
    ("unknown table", GOOD + "[extra]\nx = 1\n", "extra"),
    ("unknown gate key", _gate("sede = 1"), "gate.sede"),
    ("missing seed", _rep("seed = 0\n", ""), "gate.seed"),
    ("negative seed", _rep("seed = 0", "seed = -1"), "gate.seed"),
    ("missing controller", _rep('controller = "straight"\n', ""), "gate.controller"),
    ("unknown controller", _rep('"straight"', '"stright"'), "gate.controller"),
    ("plugin not importable", _rep('"straight"', '"no_such_mod:X"'), "gate.controller"),
    ("confidence 1", _gate("confidence = 1.0"), "gate.confidence"),
    ("bad executor", _gate('executor = "gpu"'), "gate.executor"),
    ("zero workers", _gate("workers = 0"), "gate.workers"),
    ("indifference 1.5", _gate("indifference = 1.5"), "gate.indifference"),
    ("sequential as text", _gate('sequential = "yes"'), "gate.sequential"),
    ("negative episodes", _rep("episodes = 100", "episodes = -5"), f"{SCENARIO0}.episodes"),
    ("zero episodes", _rep("episodes = 100", "episodes = 0"), f"{SCENARIO0}.episodes"),
    ("float episodes", _rep("episodes = 100", "episodes = 1.5"), f"{SCENARIO0}.episodes"),
    (
        "no scenario",
        _rep('[[gate.scenario]]\nscenario = "head-on"\nepisodes = 100\n', ""),
        "gate.scenario",
    ),
    ("unknown scenario", _rep('"head-on"', '"head-of"'), f"{SCENARIO0}.scenario"),
    ("unknown family", _rep('scenario = "head-on"', 'family = "head-of"'), f"{SCENARIO0}.family"),
    (
        "scenario and family",
        _rep('scenario = "head-on"', 'scenario = "paper"\nfamily = "swarm"'),
        SCENARIO0,
    ),
    (
        "scenario key typo",
        _rep("episodes = 100", "episodes = 100\nepisode = 3"),
        f"{SCENARIO0}.episode",
    ),
    ("misspelt property", _rep('"min_separation"', '"min_seperation"'), "requirement[0].property"),
    ("trajectory property", _rep('"min_separation"', '"no_chattering"'), "requirement[0].property"),
    ("rate above 1", _rep("= 0.1", "= 1.5"), "requirement[0].max_violation_rate"),
    ("negative rate", _rep("= 0.1", "= -0.1"), "requirement[0].max_violation_rate"),
    ("zero rate", _rep("= 0.1", "= 0"), "requirement[0].max_violation_rate"),
    ("rate as text", _rep("= 0.1", '= "0.1"'), "requirement[0].max_violation_rate"),
    ("success rate 1", _req("min_success_rate = 1.0"), "requirement[1].min_success_rate"),
    ("success rate 2", _req("min_success_rate = 2"), "requirement[1].min_success_rate"),
    (
        "negative distance",
        _req("min_separation_at_least = -1"),
        "requirement[1].min_separation_at_least",
    ),
    ("zero time", _req("max_step_us_p99 = 0"), "requirement[1].max_step_us_p99"),
    ("two kinds", _req("max_step_us_p99 = 1.0\nmin_success_rate = 0.5"), "requirement[1]"),
    ("no kind", _req('property = "reach_goal"'), "requirement[1]"),
    ("requirement typo", _req("max_step_us_p999 = 1.0"), "requirement[1].max_step_us_p999"),
    (
        "property not used",
        _req('property = "reach_goal"\nmax_step_us_p99 = 5.0'),
        "requirement[1].property",
    ),
    ("rate needs property", _req("max_violation_rate = 0.2"), "requirement[1].property"),
    ("single requirement table", _rep("[[requirement]]", "[requirement]"), "requirement"),
    ("no requirement", GOOD.split("[[requirement]]")[0], "requirement"),
    ("infeasible episodes", _rep("episodes = 100", "episodes = 20"), f"{SCENARIO0}.episodes"),
    ("noise sigma", GOOD + "[noise]\nposition_sigma = -1.0\n", "noise.position_sigma"),
    ("noise key", GOOD + "[noise]\nposition_sgima = 1.0\n", "noise.position_sgima"),
    (
        "noise probability",
        GOOD + "[noise]\ndetection_probability = 1.5\n",
        "noise.detection_probability",
    ),
    ("perturb key", GOOD + "[perturb]\nobstacle_speed = 1.0\n", "perturb.obstacle_speed"),
    ("fuzz missing budget", _fuzz(""), "fuzz.budget"),
    ("fuzz zero budget", _fuzz("budget = 0"), "fuzz.budget"),
    ("fuzz strategy", _fuzz('budget = 5\nstrategy = "grid"'), "fuzz.strategy"),
    ("fuzz family", GOOD + '[fuzz]\nfamily = "head-of"\nbudget = 5\n', "fuzz.family"),
    ("fuzz property", _fuzz('budget = 5\nproperty = "x"'), "fuzz.property"),
    ("fuzz key", _fuzz("budget = 5\nbugdet = 5"), "fuzz.bugdet"),
    ("not toml", "[gate\n", "not valid TOML"),
]


@pytest.mark.parametrize(("what", "text", "key"), BAD, ids=[b[0] for b in BAD])
def test_bad_specs_exit_2_naming_file_and_key(tmp_path, capsys, what, text, key):
    spec = _spec(tmp_path, text, "bad gate.toml")
    code, out, err = _run(capsys, spec)
    assert code == 2, out + err
    assert f"{spec}: {key}" in err or (key == "not valid TOML" and f"{spec}: not valid TOML" in err)
    assert "Traceback" not in err and out == ""


def test_bad_usage_exits_2(tmp_path, capsys):
    good = _spec(tmp_path, GOOD)
    code, _, err = _run(capsys, good, "--controller", "nope")
    assert code == 2 and f"{good}: --controller: unknown method 'nope'" in err
    code, _, err = _run(capsys, tmp_path / "missing.toml")
    assert code == 2 and "missing.toml: cannot read file" in err
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "x").write_text("x")
    code, _, err = _run(capsys, good, "--work", tmp_path / "work")
    assert code == 2 and "not empty" in err
    with pytest.raises(SystemExit) as exc:
        main(["gate"])
    assert exc.value.code == 2


def test_gate_help_imports_nothing_heavy():
    heavy = ("numba", "scipy", "properties.gate", "avo_verify.campaign", "properties.fuzz",
             "properties.properties", "hypothesis")  # fmt: skip
    text, loaded = help_and_imports("gate", heavy)
    assert "--counterexamples DIR" in text
    assert loaded == []


# --------------------------------------------------------------------------- examples


def test_example_files_are_valid_and_the_workflow_runs_the_gate():
    avo = load_gate_spec(GATE_EXAMPLES / "avo.toml")
    straight = load_gate_spec(GATE_EXAMPLES / "straight_fails.toml")
    assert avo.controller == "avo" and not avo.sequential and avo.fuzz is not None
    assert straight.controller == "straight" and straight.sequential
    pkg = GATE_EXAMPLES / "my_controller"
    assert (pkg / "my_controller" / "__init__.py").is_file()
    assert (pkg / "my_controller" / "policy.py").is_file()
    import tomllib

    meta = tomllib.loads((pkg / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["project"]["entry-points"]["avo_verify.controllers"]["my-controller"] == (
        "my_controller.policy:Policy"
    )
    wf = (GATE_EXAMPLES / "github-actions.yml").read_text(encoding="utf-8")
    for needle in (
        "pip install -e .",
        "avo-verify gate examples/gate/avo.toml",
        "--junit",
        "--counterexamples",
        "actions/upload-artifact",
        "if: always()",
    ):
        assert needle in wf
    import yaml  # PyYAML: in the test extra

    doc = yaml.safe_load(wf)
    steps = doc["jobs"]["gate"]["steps"]

    def index(pred) -> int:
        return next(i for i, s in enumerate(steps) if pred(s))

    checkout = index(lambda s: s.get("uses", "").startswith("actions/checkout"))
    install = index(lambda s: "pip install -e ." in s.get("run", ""))
    gate = index(lambda s: "avo-verify gate examples/gate/avo.toml" in s.get("run", ""))
    upload = index(lambda s: s.get("uses", "").startswith("actions/upload-artifact"))
    # checkout, install, gate, then the upload, which runs even when the gate failed and
    # keeps the directory the gate wrote its JUnit, JSON and counterexamples to
    assert checkout < install < gate < upload
    assert steps[upload]["if"] == "always()"
    out_dir = steps[upload]["with"]["path"].rstrip("/")
    for flag in ("--junit", "--json", "--counterexamples"):
        arg = steps[gate]["run"].split(flag, 1)[1].split()[0]
        assert arg.startswith(out_dir + "/"), (flag, arg, out_dir)
