"""Campaigns end to end: spec validation, storage, executors, worker death, kill and resume."""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_help import FakeTTY, help_and_imports
from kill_run import held_env, run_and_kill
from scenario_text import edit, scenario_toml, write_spec_dir

from avo_verify.campaign import (
    DB_NAME,
    CampaignError,
    SpecError,
    deterministic_columns,
    episode_scenario,
    load_spec,
    perturb_scenario,
    read_episodes_csv,
    run_campaign,
    run_chunk,
)
from avo_verify.campaign.run import SERIAL_MAX_RUNS, choose_executor
from avo_verify.cli import main
from avo_verify.registry import load_controller
from avo_verify.sensing import perturb_seed_sequence
from avo_verify.simulator import METRIC_NAMES, Batch, simulate
from avo_verify.stats import (
    clopper_pearson,
    mcnemar_exact,
    wilcoxon_paired,
    zero_failure_upper_bound,
)

ROOT = Path(__file__).resolve().parents[1]
EPISODES = 24
METHODS = ["avo", "vo", "straight"]

OBSTACLES = [(15.0, 9.0, -90.0, 0.3), (25.0, -12.0, 90.0, 0.25), (45.0, 5.0, 190.0, 0.2)]
SCENARIO = scenario_toml("tiny", goal=(40.0, 0.0), t_max=150.0, obstacles=OBSTACLES)

SPEC = """\
[campaign]
seed = 11
episodes = {episodes}
methods = {methods}
scenario = "tiny.toml"
confidence = 0.9

[noise]
position_sigma = 0.6
range_sigma = 0.2
bearing_sigma_deg = 1.0
detection_range = 30.0
detection_probability = 0.8
accel_sigma = 0.01

[perturb]
obstacle_position_sigma = 1.5
obstacle_heading_sigma_deg = 8.0
obstacle_speed_sigma = 0.03
rover_heading_sigma_deg = 2.0
"""


def write_spec(d: Path, text: str | None = None, name: str = "spec.toml") -> Path:
    text = text if text is not None else SPEC.format(episodes=EPISODES, methods=json.dumps(METHODS))
    return write_spec_dir(d, "tiny.toml", SCENARIO, name, text)


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    return write_spec(tmp_path_factory.mktemp("spec")).resolve()


@pytest.fixture(scope="module")
def reference(spec_path, tmp_path_factory) -> Path:
    """An uninterrupted run in this process, all episodes in one chunk."""
    out = tmp_path_factory.mktemp("ref") / "out"
    code = main(["campaign", str(spec_path), "--out", str(out), "--executor", "serial",
                 "--chunk-size", str(EPISODES)])  # fmt: skip
    assert code == 0  # a completed campaign exits 0, though `straight` collides
    return out


def assert_same_results(a: Path, b: Path) -> None:
    x, y = read_episodes_csv(a / "episodes.csv"), read_episodes_csv(b / "episodes.csv")
    assert list(x) == list(y)
    for m in x:
        cols = deterministic_columns(x[m])
        assert cols == deterministic_columns(y[m])
        for c in cols:
            assert np.array_equal(x[m][c], y[m][c], equal_nan=x[m][c].dtype.kind == "f"), (m, c)


def stored_pairs(out: Path) -> list[tuple[str, int]]:
    with sqlite3.connect(out / DB_NAME) as conn:
        return [(m, int(e)) for m, e in conn.execute("SELECT method, episode FROM episodes")]


def assert_complete_once(out: Path) -> None:
    pairs = stored_pairs(out)
    assert len(pairs) == len(set(pairs)) == EPISODES * len(METHODS)
    assert set(pairs) == {(m, e) for m in METHODS for e in range(EPISODES)}


# --------------------------------------------------------------------------- spec validation


GOOD = SPEC.format(episodes=4, methods=json.dumps(["avo"]))


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (edit("[campaign]", "[campaign]\nfoo = 1"), "campaign.foo"),
        (lambda s: s + "\n[extra]\nx = 1\n", "extra"),
        (edit("episodes = 4", 'episodes = "four"'), "campaign.episodes"),
        (edit("episodes = 4", "episodes = 0"), "campaign.episodes"),
        (edit("seed = 11", "seed = true"), "campaign.seed"),
        (edit("seed = 11", "seed = -1"), "campaign.seed"),
        (edit("seed = 11\n", ""), "campaign.seed"),
        (edit("confidence = 0.9", "confidence = 1.0"), "campaign.confidence"),
        (edit('["avo"]', '["avo", "no-such-method"]'), "campaign.methods[1]"),
        (edit('["avo"]', '["avo", "avo"]'), "campaign.methods[1]"),
        (edit('["avo"]', "[]"), "campaign.methods"),
        (edit('"tiny.toml"', '"missing.toml"'), "campaign.scenario"),
        (edit("position_sigma = 0.6", "position_sigma = -0.6"), "noise.position_sigma"),
        (edit("bearing_sigma_deg = 1.0", 'bearing_sigma_deg = "1"'), "noise.bearing_sigma_deg"),
        (edit("probability = 0.8", "probability = 1.5"), "noise.detection_probability"),
        (edit("probability = 0.8", "probability = -0.2"), "noise.detection_probability"),
        (edit("accel_sigma = 0.01", "accel_sigma = nan"), "noise.accel_sigma"),
        (edit("[noise]", "[noise]\ngain = 2"), "noise.gain"),
        (lambda s: s[: s.index("[noise]")], "[noise]"),
        (lambda s: s[s.index("[noise]") :], "[campaign]"),
        (edit("[campaign]", "[campaigns]"), "campaigns"),
        (
            edit("obstacle_position_sigma = 1.5", "obstacle_position_sigma = -1"),
            "perturb.obstacle_position_sigma",
        ),
        (edit("[perturb]", "[perturb]\nwind = 1.0"), "perturb.wind"),
        (lambda s: "perturb = 3\n" + s[: s.index("[perturb]")], "[perturb]"),
    ],
)
def test_bad_spec_exits_2_naming_the_file_and_key(tmp_path, capsys, edit, key):
    spec = write_spec(tmp_path, edit(GOOD))
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{spec}: {key}:" in err, err
    assert "Traceback" not in err
    assert not out.exists()  # validated before anything is written


def test_bad_toml_and_bad_scenario_file_exit_2(tmp_path, capsys):
    spec = write_spec(tmp_path, GOOD.replace("[noise]", "[noise"))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert f"{spec}: not valid TOML" in capsys.readouterr().err
    spec = write_spec(tmp_path, GOOD)
    (tmp_path / "tiny.toml").write_text(SCENARIO.replace("speed = 0.5", "speed = -0.5"))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "tiny.toml: rover.speed:" in capsys.readouterr().err


def test_spec_error_is_a_scenario_error_and_builtin_scenarios_resolve(tmp_path):
    from avo_verify.scenario import ScenarioError

    assert issubclass(SpecError, ScenarioError)
    spec = load_spec(write_spec(tmp_path, GOOD.replace('"tiny.toml"', '"paper"')))
    assert spec.scenario.name == "paper" and spec.noise.position_sigma == 0.6
    assert spec.confidence == 0.9 and spec.methods == ("avo",)


# --------------------------------------------------------------------------- directories


def test_refuses_an_existing_directory_without_resume(reference, spec_path, capsys):
    before = {p.name: p.read_bytes() for p in reference.iterdir() if p.is_file()}
    assert main(["campaign", str(spec_path), "--out", str(reference)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--resume" in err
    after = {p.name: p.read_bytes() for p in reference.iterdir() if p.is_file()}
    assert before["episodes.csv"] == after["episodes.csv"]
    assert before["summary.json"] == after["summary.json"]


def test_resume_needs_a_store_and_the_same_spec(reference, spec_path, tmp_path, capsys):
    assert main(["campaign", str(spec_path), "--out", str(tmp_path / "new"), "--resume"]) == 2
    assert "no campaign.sqlite" in capsys.readouterr().err
    text = SPEC.format(episodes=EPISODES, methods=json.dumps(METHODS))
    changed = write_spec(tmp_path, text.replace("seed = 11", "seed = 12"))
    assert main(["campaign", str(changed), "--out", str(reference), "--resume"]) == 2
    assert "differs" in (err := capsys.readouterr().err) and "seed" in err
    # resuming a finished campaign runs nothing and rewrites the same results
    csv_before = (reference / "episodes.csv").read_bytes()
    assert main(["campaign", str(spec_path), "--out", str(reference), "--resume"]) == 0
    assert (reference / "episodes.csv").read_bytes() == csv_before


# --------------------------------------------------------------------------- summary


def test_summary_schema_and_numbers_recomputed_from_the_csv(reference):
    s = json.loads((reference / "summary.json").read_text())
    rows = read_episodes_csv(reference / "episodes.csv")
    conf = s["confidence"]
    assert conf == 0.9
    assert list(s["methods"]) == METHODS
    for m, d in rows.items():
        got = s["methods"][m]
        n = d["episode"].size
        assert n == EPISODES and got["episodes"] == n
        assert np.array_equal(d["episode"], np.arange(n)) and (d["seed"] == 11).all()
        for name, col, ci in (
            ("violations", "violated", "violation_ci"),
            ("collisions", "collided", "collision_ci"),
            ("reached", "reached_goal", "success_ci"),
        ):
            k = int(d[col].sum())
            assert got[name] == k
            assert got[ci] == [float(v) for v in clopper_pearson(k, n, conf)]
        k = int(d["violated"].sum())
        assert got["violation_rate"] == k / n
        if k == 0:
            assert got["violation_upper_bound"] == zero_failure_upper_bound(n, conf)
            assert "not a proof" in got["violation_statement"]
        sep = d["min_separation"]
        assert got["min_separation"]["min"] == sep.min()
        assert got["min_separation"]["p05"] == np.percentile(sep, 5)
        assert got["min_separation"]["median"] == np.median(sep)
        ttg = d["time_to_goal"][d["reached_goal"]]
        assert got["time_to_goal"]["median"] == (np.median(ttg) if ttg.size else None)
        assert got["solver_failures"] == int(d["solver_failures"].sum())
        # the flags are the metrics' own thresholds, recomputed from the distances
        assert np.array_equal(d["violated"], d["min_separation"] < 4.0)
    # not constants: the straight line collides in most episodes here, AVO in none
    assert s["methods"]["straight"]["collisions"] > EPISODES // 2
    assert s["methods"]["avo"]["collisions"] == 0
    pairs = {p["method"]: p for p in s["pairs"]}
    assert set(pairs) == {"vo", "straight"} and all(p["reference"] == "avo" for p in s["pairs"])
    for m, p in pairs.items():
        mc = mcnemar_exact(rows["avo"]["violated"], rows[m]["violated"])
        wx = wilcoxon_paired(rows["avo"]["min_separation"], rows[m]["min_separation"])
        assert {k: p["mcnemar_violations"][k] for k in mc} == mc
        assert {k: p["wilcoxon_min_separation"][k] for k in wx} == wx
        assert p["mcnemar_violations"]["pvalue_holm"] >= mc["pvalue"]
    assert pairs["straight"]["mcnemar_violations"]["b01"] == EPISODES - int(
        rows["avo"]["violated"].sum()
    )


def test_zero_noise_campaign_equals_the_noiseless_runs(tmp_path):
    text = '[campaign]\nseed = 3\nepisodes = 3\nmethods = ["avo", "vo"]\n'
    text += 'scenario = "tiny.toml"\n[noise]\n'
    spec = load_spec(write_spec(tmp_path, text))
    out = run_campaign(spec, tmp_path / "out", executor="serial", progress=False).out
    rows = read_episodes_csv(out / "episodes.csv")
    for m in ("avo", "vo"):
        ref = simulate(Batch.repeat(spec.scenario, 1), load_controller(m)).metrics
        for c in METRIC_NAMES:
            want = np.asarray(ref[c])[0]
            got = rows[m][c]
            assert np.array_equal(got, np.full(3, want), equal_nan=got.dtype.kind == "f"), c


# --------------------------------------------------------------------------- randomness


def test_episode_draws_come_from_seed_and_index_and_are_shared_by_methods(spec_path):
    spec = load_spec(spec_path)
    plan = spec.plan()
    rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(11, 5)))
    assert episode_scenario(plan, 5) == perturb_scenario(spec.scenario, spec.perturb, rng)
    assert episode_scenario(plan, 5) == episode_scenario(spec, 5)
    assert episode_scenario(plan, 5) != episode_scenario(plan, 6) != spec.scenario
    # common random numbers: a method's result does not depend on which others ran with it
    both = run_chunk(plan, [5, 2, 9], ["avo", "straight"])
    alone = run_chunk(plan, [9], ["straight"])
    for c in METRIC_NAMES:
        a, b = both.results["straight"][c][2], alone.results["straight"][c][0]
        assert np.array_equal(a, b, equal_nan=True), c


def test_rejected_perturbations_never_overlap_the_rover(spec_path):
    spec = load_spec(spec_path)
    from dataclasses import replace

    wild = replace(spec.perturb, obstacle_position_sigma=12.0, obstacle_speed_sigma=0.5)
    for e in range(60):
        rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(1, e)))
        s = perturb_scenario(spec.scenario, wild, rng)
        for o in s.obstacles:
            assert o.speed >= 0.0
            assert np.hypot(*np.subtract(o.position, s.rover.position)) >= o.radius + 1.0
    impossible = replace(spec.perturb, obstacle_speed_sigma=1e9, obstacle_position_sigma=0.0)
    bad = replace(spec.scenario, obstacles=spec.scenario.obstacles * 30)
    with pytest.raises(SpecError, match="perturb"):
        perturb_scenario(bad, impossible, np.random.default_rng(0))


# --------------------------------------------------------------------------- executors


@pytest.mark.parametrize(
    ("executor", "workers", "chunk"),
    [("local", 1, 5), ("local", 2, 7), ("dask://", 2, 4)],
)
@pytest.mark.slow
def test_every_executor_worker_count_and_chunk_size_gives_the_same_results(
    reference, spec_path, tmp_path, executor, workers, chunk
):
    out = tmp_path / "out"
    with contextlib.ExitStack() as stack:
        if executor == "dask://":  # join a running scheduler (a real LocalCluster here)
            from distributed import LocalCluster

            cluster = stack.enter_context(
                LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None)
            )
            executor = "dask://" + cluster.scheduler_address.removeprefix("tcp://")
        outcome = run_campaign(
            spec_path, out, executor=executor, workers=workers, chunk_size=chunk, progress=False
        )
    assert outcome.chunks == -(-EPISODES // chunk)
    assert_complete_once(out)
    assert_same_results(reference, out)
    with sqlite3.connect(out / DB_NAME) as conn:
        log = conn.execute("SELECT worker, numba_cache_hits, numba_cache_misses FROM chunks")
        log = log.fetchall()
    assert len({w for w, _, _ in log}) <= workers
    # the workers loaded the compiled kernels from numba's cache instead of compiling them
    assert all(h > 0 and m == 0 for _, h, m in log), log


def test_the_automatic_executor_runs_a_small_campaign_here_with_the_same_results(
    reference, spec_path, tmp_path
):
    # 24 episodes x 3 compiled methods: below SERIAL_MAX_RUNS, so no pool is started
    outcome = run_campaign(spec_path, tmp_path / "out", workers=2, progress=False)
    assert outcome.executor == "serial"
    assert_complete_once(tmp_path / "out")
    assert_same_results(reference, tmp_path / "out")
    with sqlite3.connect(tmp_path / "out" / DB_NAME) as conn:
        workers = {w for (w,) in conn.execute("SELECT worker FROM chunks")}
    assert workers == {f"{platform.node()}:{os.getpid()}"}  # this very process
    # an explicit pool is honoured however small the campaign
    pooled = run_campaign(spec_path, tmp_path / "pool", executor="local", workers=2,
                          progress=False)  # fmt: skip
    assert pooled.executor == "local"
    with sqlite3.connect(tmp_path / "pool" / DB_NAME) as conn:
        workers = {w for (w,) in conn.execute("SELECT worker FROM chunks")}
    assert f"{platform.node()}:{os.getpid()}" not in workers
    assert_same_results(reference, tmp_path / "pool")


@pytest.mark.parametrize(
    ("executor", "runs", "methods", "workers", "want"),
    [
        ("auto", SERIAL_MAX_RUNS, ("avo", "vo"), 2, "serial"),
        ("auto", SERIAL_MAX_RUNS + 1, ("avo",), 2, "local"),
        ("auto", 10**6, ("avo", "straight"), 1, "serial"),  # one worker: a pool never pays
        ("auto", 2, ("avo", "mpc"), 2, "local"),  # a solver per step: the pool pays at once
        ("auto", 2, ("my-plugin",), 1, "local"),
        ("local", 1, ("avo",), 2, "local"),
        ("dask", 1, ("avo",), 2, "dask"),
        ("serial", 10**6, ("mpc",), 2, "serial"),
    ],
)
def test_choose_executor_applies_only_to_auto(executor, runs, methods, workers, want):
    assert choose_executor(executor, runs, methods, workers) == want


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["dask", "local"])
def test_a_worker_that_dies_mid_chunk_has_its_chunk_run_again(
    reference, spec_path, tmp_path, monkeypatch, executor
):
    marker = tmp_path / "crashed"
    monkeypatch.setenv("AVO_VERIFY_TEST_CRASH_EPISODE", "9")
    monkeypatch.setenv("AVO_VERIFY_TEST_CRASH_MARKER", str(marker))
    out = tmp_path / "out"
    run_campaign(spec_path, out, executor=executor, workers=2, chunk_size=4, progress=False)
    assert marker.exists()  # a worker process really died (os._exit) on episode 9's chunk
    assert int(marker.read_text()) != os.getpid()
    assert_complete_once(out)
    assert_same_results(reference, out)


@pytest.mark.slow
def test_kill_9_then_resume_loses_and_duplicates_nothing(reference, spec_path, tmp_path):
    out = tmp_path / "out"
    # the worker holds on the chunk with episode 12 (until a file that never appears), so the
    # kill below is guaranteed to come mid-run, after chunks 0-3 (episodes 0-11) are stored
    env = held_env(12, tmp_path / "never")
    cmd = [sys.executable, "-m", "avo_verify.cli", "campaign", str(spec_path), "--out",
           str(out), "--executor", "local", "--workers", "1", "--chunk-size", "3"]  # fmt: skip
    want = 12 * len(METHODS)
    run_and_kill(cmd, ROOT, env, out / DB_NAME, want, timeout=120.0)
    stored = stored_pairs(out)
    assert want <= len(stored) < EPISODES * len(METHODS)
    assert not (out / "episodes.csv").exists()
    # resume (here on another executor and chunk size: neither changes the results)
    assert main(["campaign", str(spec_path), "--out", str(out), "--resume",
                 "--executor", "serial", "--chunk-size", "5"]) == 0  # fmt: skip
    assert_complete_once(out)
    assert_same_results(reference, out)
    assert set(stored) <= set(stored_pairs(out))


# --------------------------------------------------------------------------- progress, CLI


@pytest.mark.parametrize("ci", [None, "true"])
def test_progress_bar_only_on_a_tty_outside_ci(tmp_path, monkeypatch, ci):
    spec = write_spec(tmp_path, GOOD)
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    tty, pipe = FakeTTY(), io.StringIO()
    run_campaign(spec, tmp_path / "a", executor="serial", stream=tty)
    run_campaign(spec, tmp_path / "b", executor="serial", stream=pipe)
    assert pipe.getvalue() == ""
    if ci is None:
        assert "episodes/s" in tty.getvalue() and "4/4" in tty.getvalue()
    else:
        assert tty.getvalue() == ""


def test_campaign_help_imports_nothing_heavy():
    heavy = ("numba", "numpy", "dask", "distributed", "scipy", "avo_verify.campaign")
    text, loaded = help_and_imports("campaign", heavy)
    assert "--resume" in text and "--chunk-size" in text
    assert loaded == []


def test_bad_executor_and_workers_exit_2(spec_path, tmp_path, capsys):
    assert main(["campaign", str(spec_path), "--out", str(tmp_path / "x"),
                 "--executor", "spark"]) == 2  # fmt: skip
    assert "--executor" in capsys.readouterr().err
    with pytest.raises(CampaignError, match="--workers"):
        run_campaign(spec_path, tmp_path / "y", workers=0)


def test_a_scenario_without_obstacles_summarises_without_separations(tmp_path, capsys):
    no_obs = SCENARIO[: SCENARIO.index("[[obstacles]]")]
    text = GOOD.replace('methods = ["avo"]', 'methods = ["avo", "straight"]')
    spec = write_spec(tmp_path, text)
    (tmp_path / "tiny.toml").write_text(no_obs)
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--executor", "serial"]) == 0
    assert "min separation min n/a" in capsys.readouterr().out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["methods"]["avo"]["min_separation"]["n"] == 0
    assert s["methods"]["avo"]["violations"] == 0 and s["methods"]["avo"]["reached"] == 4
    assert s["pairs"][0]["wilcoxon_min_separation"] is None
    assert s["pairs"][0]["mcnemar_violations"]["discordant"] == 0


def test_the_store_records_spec_seed_versions_and_start_time(reference, spec_path):
    with sqlite3.connect(reference / DB_NAME) as conn:
        meta = dict(conn.execute("SELECT key, value FROM meta"))
        mode = conn.execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"
    assert meta["spec_text"] == spec_path.read_text()
    assert meta["seed"] == "11"
    versions = json.loads(meta["versions"])
    assert set(versions) >= {"numpy", "scipy", "numba", "avo-verify"}
    assert versions["numpy"] == np.__version__
    assert meta["started_at"].endswith("+00:00") and meta["finished_at"] >= meta["started_at"]
    assert "[[obstacles]]" in meta["scenario_toml"]
