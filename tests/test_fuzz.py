"""Fuzzing, shrinking, counterexample files, replay, corpus, the CLI and the benchmark."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from adversaries import CHASER

import avo_verify.cli as core_cli
from avo_verify.registry import load_controller
from avo_verify.scenario import load_scenario, resolve_scenario
from avo_verify.sensing import NoiseConfig
from avo_verify.simulator import Batch, simulate
from properties.falsify import (
    MUTANTS,
    ControllerSpec,
    DelayedSensor,
    Evaluator,
    SensorInTheLoop,
    cem_search,
    uniform_search,
)
from properties.fuzz import FuzzUsageError, fuzz, load_counterexample, parse_noise, replay
from properties.strategies import Case, case_sensor


@pytest.fixture
def cli(monkeypatch):
    """``avo_verify.cli.main``, with a test mutant ``chaser`` registered."""
    monkeypatch.setitem(
        MUTANTS, "chaser", ControllerSpec("chaser", CHASER, doc="heads for obstacles")
    )
    return core_cli.main


def fuzz_argv(method: str, family: str, budget: int | str, out: Path, **opts: object) -> list[str]:
    """``avo-verify fuzz`` arguments; ``opts`` are further options (``batch=32`` is
    ``--batch 32``)."""
    argv = ["fuzz", "--method", method, "--family", family, "--budget", str(budget)]
    for k, v in opts.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return [*argv, "--out", str(out)]


def _only_counterexample(out: Path) -> Path:
    files = sorted((out / "counterexamples").glob("*.toml"))
    assert len(files) == 1, files
    return files[0]


# --------------------------------------------------------------------------------------
# Planted failures, shrinking, replay
# --------------------------------------------------------------------------------------


def test_planted_failure_straight_head_on_is_found_shrunk_and_replays(cli, tmp_path) -> None:
    out = tmp_path / "fz"
    code = cli(fuzz_argv("straight", "head-on", "30", out, seed="1"))
    assert code == 1
    doc = json.loads((out / "fuzz.json").read_text())
    assert doc["found"] and doc["simulations"] >= 1
    entry = doc["counterexamples"][0]
    path = out / entry["file"]
    cx = load_counterexample(path)
    assert cx.case.scenario.n_obstacles == 1
    assert entry["robustness"] == cx.robustness < 0
    assert entry["worst_robustness"] <= entry["robustness"]
    o = cx.case.scenario.obstacles[0]
    for v in (*o.position, o.heading_deg, o.speed, o.radius):  # simplest numbers
        assert v == float(f"{v:.2g}")
    # the file is a scenario file once [replay] is stripped: the scenario loader rejects it
    # as is (unknown top-level key), and our loader reads it
    with pytest.raises(Exception, match="replay"):
        load_scenario(path)
    # replay: same numbers, bit for bit
    rp = tmp_path / "rp"
    assert cli(["replay", str(path), "--out", str(rp)]) == 1  # still violated
    metrics = json.loads((rp / "metrics.json").read_text())
    assert metrics["min_separation"] - metrics["scenario"]["safety"]["min_separation"] == (
        cx.robustness
    )
    assert metrics["replay"]["reproduced"] is True and metrics["method"] == "straight"
    assert (rp / "trajectory.csv").read_text().startswith("t,x,y,psi,tau")


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["cem", "hypothesis"])
def test_shrinking_keeps_only_the_obstacle_that_matters(tmp_path, strategy) -> None:
    report = fuzz(
        "straight",
        "swarm",
        "min_separation",
        budget=40,
        seed=2,
        out=tmp_path,
        strategy=strategy,
        batch_size=32,
    )
    assert report.found
    cx = load_counterexample(tmp_path / report.counterexamples[0]["file"])
    assert cx.case.scenario.n_obstacles == 1  # 8 obstacles in the family
    assert cx.robustness < 0 and cx.worst_robustness <= cx.robustness
    ev = Evaluator("straight", "min_separation")
    assert ev.single(cx.case)[0] == cx.robustness


@pytest.mark.slow
def test_replay_is_exact_for_a_noisy_delayed_mutant(cli, tmp_path) -> None:
    """Noise, noise seed and a sensing delay all go through the replay."""
    noise = NoiseConfig(position_sigma=0.3, detection_probability=0.7)
    fam_case = Case(resolve_scenario("crossing"), noise, 12345)
    ev = Evaluator("avo-delay", "min_separation")
    rob, _ = ev.single(fam_case)
    from properties.fuzz import Counterexample, dumps_counterexample

    path = tmp_path / "cx.toml"
    path.write_text(
        dumps_counterexample(Counterexample(fam_case, "avo-delay", "min_separation", rob, rob))
    )
    cx = load_counterexample(path)
    assert cx.case.noise == noise and cx.case.noise_seed == 12345
    result = replay(path, tmp_path / "rp")
    assert result.reproduced and result.robustness == rob
    metrics = json.loads((tmp_path / "rp" / "metrics.json").read_text())
    assert metrics["min_separation"] - 5.0 == rob
    assert metrics["replay"]["delay_steps"] == MUTANTS["avo-delay"].delay_steps
    # and the noise matters: the perfect-sensing run differs
    assert Evaluator("avo-delay", "min_separation").single(Case(fam_case.scenario))[0] != rob


@pytest.mark.slow
def test_the_replay_path_equals_the_batched_search_path() -> None:
    noise = NoiseConfig(position_sigma=0.2, detection_probability=0.8)
    sc = resolve_scenario("crossing")
    cases = [Case(sc, noise, s) for s in (3, 4, 5)]
    ev = Evaluator("avo-delay", "min_separation")
    batched = ev.robustness(cases)
    singles = [ev.single(c)[0] for c in cases]
    assert list(batched) == singles
    assert len(set(singles)) > 1  # the seeds matter


# --------------------------------------------------------------------------------------
# Determinism and the negative control
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("strategy", ["hypothesis", "cem", "random"])
def test_same_seed_same_counterexample(tmp_path, strategy) -> None:
    texts, docs = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        fuzz(
            "straight",
            "crossing",
            "min_separation",
            budget=40,
            seed=7,
            out=out,
            strategy=strategy,
            batch_size=16,
        )
        texts.append(_only_counterexample(out).read_text())
        docs.append(json.loads((out / "fuzz.json").read_text()))
    assert texts[0] == texts[1]
    assert docs[0]["simulations"] == docs[1]["simulations"]
    assert docs[0]["counterexamples"][0]["file"] == docs[1]["counterexamples"][0]["file"]


@pytest.mark.parametrize("strategy", ["hypothesis", "random", "cem"])
def test_receding_never_yields_a_counterexample(cli, tmp_path, strategy) -> None:
    # the Hypothesis search runs one example per simulation: stay within the ci profile's 40
    budget = "40" if strategy == "hypothesis" else "64"
    for method in ("chaser", "straight"):
        out = tmp_path / f"{method}"
        code = cli(
            fuzz_argv(method, "receding-fast", budget, out, seed="3", strategy=strategy, batch="32")
        )
        doc = json.loads((out / "fuzz.json").read_text())
        assert code == 0 and not doc["found"] and doc["counterexamples"] == []
        assert doc["search_simulations"] == int(budget)
        assert doc["worst_robustness_seen"] is None
        assert not list((out / "counterexamples").glob("*.toml"))


@pytest.mark.slow
def test_searches_on_receding_see_only_margins_above_one_metre() -> None:
    for search in (uniform_search, cem_search):
        res = search(
            "receding", Evaluator(ControllerSpec("chaser", CHASER), "no_collision"), 96, 0, 32
        )
        assert not res.found and res.best_robustness >= 1.0 + 5.0 - 2.5 - 1e-9
        assert res.simulations == 96


def test_cem_needs_fewer_simulations_than_random_on_a_rare_failure() -> None:
    cem, rnd = [], []
    for seed in range(3):
        for search, sink in ((cem_search, cem), (uniform_search, rnd)):
            res = search(
                "crossing-wide",
                Evaluator("straight", "min_separation"),
                1200,
                seed,
                32,
                stop_on_first=True,
            )
            sink.append(res.sims_to_first if res.found else 1200)
    assert np.median(cem) * 2 < np.median(rnd)
    assert max(cem) < 1200


# --------------------------------------------------------------------------------------
# Corpus
# --------------------------------------------------------------------------------------


def test_corpus_is_replayed_first_and_collects_new_counterexamples(cli, tmp_path) -> None:
    corpus = tmp_path / "corpus"
    first = tmp_path / "first"
    assert cli(fuzz_argv("straight", "head-on", "20", first, corpus=str(corpus))) == 1
    stored = sorted(corpus.glob("*.toml"))
    assert len(stored) == 1
    # a later run on a family where nothing can fail still fails: the corpus entry does
    later = tmp_path / "later"
    assert (
        cli(fuzz_argv("straight", "receding", "8", later, strategy="random", corpus=str(corpus)))
        == 1
    )
    doc = json.loads((later / "fuzz.json").read_text())
    assert doc["corpus"][0]["still_fails"] and doc["found"]
    # fixed: a method that avoids the obstacle passes the corpus entry
    fixed = tmp_path / "fixed"
    assert cli(fuzz_argv("avo", "receding", "8", fixed, strategy="random", corpus=str(corpus))) == 0
    doc = json.loads((fixed / "fuzz.json").read_text())
    assert doc["corpus"][0]["still_fails"] is False and doc["corpus"][0]["robustness"] >= 0
    assert sorted(corpus.glob("*.toml")) == stored


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--family", "nope"], "unknown family"),
        (["--property", "nope"], "unknown property"),
        (["--budget", "0"], "budget"),
        (["--noise", "loudness=3"], "--noise"),
        (["--noise", "detection_probability=2"], "detection_probability"),
        (["--method", "no-such-method"], "unknown method"),
    ],
)
def test_bad_fuzz_input_exits_2_with_a_message(cli, tmp_path, capsys, args, message) -> None:
    base = {"--method": "straight", "--family": "head-on", "--out": str(tmp_path / "o")}
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    argv = ["fuzz", *[x for kv in base.items() for x in kv], "--budget", base.get("--budget", "5")]
    assert cli(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_bad_counterexample_files_exit_2(cli, tmp_path, capsys) -> None:
    plain = tmp_path / "plain.toml"
    plain.write_text((Path(__file__).parents[1] / "examples" / "paper.toml").read_text())
    assert cli(["replay", str(plain), "--out", str(tmp_path / "o")]) == 2
    assert "[replay]" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(
        plain.read_text() + '\n[replay]\nmethod = "straight"\nproperty = '
        '"min_separation"\nrobustness = 1.0\ncolour = "red"\n'
    )
    assert cli(["replay", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "replay.colour" in capsys.readouterr().err
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    (corpus / "x.toml").write_text("not toml = = =")
    assert cli(fuzz_argv("straight", "head-on", "4", tmp_path / "f", corpus=str(corpus))) == 2
    assert "x.toml" in capsys.readouterr().err
    with pytest.raises(FuzzUsageError):
        parse_noise("position_sigma")
    assert parse_noise("none").is_perfect


# --------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------


def test_delayed_sensor_hands_over_estimates_k_steps_old() -> None:
    sc = resolve_scenario("crossing")
    k = 4
    r = simulate(sc, load_controller("straight"), sensor=DelayedSensor(steps=k), record=True)
    est, true = r.trajectory.estimates[0], r.trajectory.obstacles[0]
    n = int(r.trajectory.active[0].sum()) - 1
    assert np.array_equal(est[k:n], true[: n - k])
    assert np.array_equal(est[:k], np.repeat(true[:1], k, axis=0))
    assert not np.array_equal(est[k:n], true[k:n])


def test_sensor_in_the_loop_equals_the_simulator_sensor() -> None:
    noise = NoiseConfig(position_sigma=0.5, detection_probability=0.6)
    sc = resolve_scenario("paper")
    batch = Batch.from_scenarios([sc])
    seeds = np.array([77])
    direct = simulate(batch, load_controller("avo"), sensor=case_sensor(noise), seeds=seeds)
    loop = simulate(sc, SensorInTheLoop(load_controller("avo"), case_sensor(noise), batch, seeds))
    for key in ("min_separation", "path_length", "mode_switches", "control_effort"):
        assert direct.metrics[key][0] == loop.metrics[key][0]
