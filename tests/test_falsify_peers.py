"""The falsification benchmark beside its peers (``avo_verify.bench.falsification``,
``peers``): PSY-TaLiRo's
optimizers run for real in their own virtual environment (``sh benchmarks/peers/make_venvs.sh``),
counted the same way as the toolkit's searches; every fuzz strategy is in the benchmark with
fuzz's default as the headline; shifted boxes are the same scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from avo_verify.bench.falsification import (
    PEER_SEED_OFFSET,
    PEER_VENV_COMMAND,
    PEERS,
    BenchCase,
    _peer_task,
    peer_python,
    rescore,
    run_falsification_bench,
)
from properties.falsify import Evaluator, run_search
from properties.families import get_family
from properties.search import DEFAULT_STRATEGY, STRATEGIES
from properties.search.hypothesis_search import hypothesis_search

needs_staliro = pytest.mark.skipif(
    not peer_python("staliro").exists(),
    reason=f"no PSY-TaLiRo environment (create it with `{PEER_VENV_COMMAND}`)",
)
ROW = BenchCase("straight", "crossing-clear", "min_separation", None, True)


@needs_staliro
@pytest.mark.slow
def test_peer_counts_are_simulations_up_to_a_real_counterexample() -> None:
    """Each peer run's count is its cost-function calls up to the first negative cost, and the
    point it reports fails under the project's own evaluator."""
    for peer in PEERS:
        runs = _peer_task("straight", "crossing-clear", "min_separation", peer, (0, 1), 64)
        assert len(runs) == 2
        fam = get_family("crossing-clear")
        for r in runs:
            assert 1 <= r["sims"] <= 64 and r["simulations"] <= 64
            if r["found"]:
                assert r["sims"] == r["simulations"]  # min_cost=0.0 stops at the first
                x = np.array(r["first_params"])
                assert np.all(x >= fam.lows) and np.all(x <= fam.highs)
                from properties.strategies import PERFECT, Case, corner_tags

                sc = fam.scenario(x)
                case = Case(sc, PERFECT, 0, corner_tags(sc, PERFECT), fam.name, tuple(x))
                assert Evaluator("straight", "min_separation").robustness([case])[0] < 0.0
            else:
                assert r["sims"] == 64 and r["first_params"] is None
    # the same seed gives the same run (PSY-TaLiRo's seeded rng)
    a = _peer_task("straight", "crossing-clear", "min_separation", "staliro-uniform", (3,), 64)
    b = _peer_task("straight", "crossing-clear", "min_separation", "staliro-uniform", (3,), 64)
    assert a[0]["sims"] == b[0]["sims"] and a[0]["first_params"] == b[0]["first_params"]


@needs_staliro
@pytest.mark.slow
def test_bench_with_peers_reports_every_searcher_per_row_and_the_peer_ratio() -> None:
    r = run_falsification_bench(runs=2, budget=48, workers=1, cases=[ROW], controls=[], peers=True)
    e = r["mutants"][0]
    assert e["searchers"] == [*r["searches"], "random", *PEERS]
    for s in e["searchers"]:
        m = e[s]
        assert set(m) >= {"found", "runs", "median_sims", "censored"}
        assert m["runs"] == 2 and m["censored"] == 2 - m["found"]
        assert m["median_sims"] == float(np.median(m["sims"]))
    for p in PEERS:
        assert e[p]["seeds"] == [PEER_SEED_OFFSET, 1 + PEER_SEED_OFFSET]
    # straight has no base: the row is not clean, so the pooled headlines are empty
    assert r["peer_ratio"] is None and r["clean_rows"] == 0
    best = min(PEERS, key=lambda p: (e[p]["median_sims"], p))
    want = round(e[best]["median_sims"] / e[r["search"]]["median_sims"], 2)
    assert e["peer_ratio"] == want and e["best_peer"] == best


def test_a_missing_peer_environment_names_the_command(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("AVO_VERIFY_PEER_STALIRO", str(tmp_path / "nope" / "python"))
    assert peer_python("staliro") == tmp_path / "nope" / "python"
    with pytest.raises(ValueError, match=r"make_venvs\.sh"):
        run_falsification_bench(runs=1, budget=8, cases=[ROW], controls=[], peers=True)
    with pytest.raises(ValueError, match="peers must name"):
        run_falsification_bench(runs=1, budget=8, cases=[ROW], controls=[], peers=["verifai"])


def test_the_benchmark_runs_every_fuzz_strategy_with_the_default_as_headline() -> None:
    r = run_falsification_bench(runs=1, budget=16, workers=1, cases=[ROW], controls=[])
    assert r["search"] == DEFAULT_STRATEGY == "cem"
    assert set(r["searches"]) | {"random"} == set(STRATEGIES)
    assert r["peers"] == [] and "staliro-uniform" not in r["mutants"][0]


def test_hypothesis_search_counts_like_the_batched_searches() -> None:
    """first_at is the count of distinct simulations up to the first failure; never more than
    the budget; the same seed gives the same count."""
    counts = []
    for _ in range(2):
        ev = Evaluator("straight", "min_separation")
        res, shrunk = hypothesis_search("crossing-clear", ev, 40, 5, stop_on_first=True)
        assert ev.simulations == res.simulations <= 40
        if res.found:
            assert res.first_at == res.simulations  # stopped at the first failure
            assert shrunk == res.failures[0][0] and res.failures[0][1] < 0.0
        counts.append(res.first_at)
    assert counts[0] == counts[1]
    ev = Evaluator("avo", "min_separation")
    res, _ = hypothesis_search("receding-fast", ev, 25, 0)
    assert not res.found and ev.simulations <= 25


def test_a_shifted_box_holds_the_same_scenarios() -> None:
    """The unit-cube searches see the same scenarios (up to round-off) on the shifted box:
    their robustness agrees to 1e-9 m point by point."""
    a, b = get_family("crossing-rare"), get_family("crossing-rare-shifted")
    assert b.names[3] == "timing_shifted" and (b.lows[3] <= 0.0 <= b.highs[3]) is not False
    ra = run_search("random", a, Evaluator("avo-kmh", "min_separation"), 64, 4, 64)
    rb = run_search("random", b, Evaluator("avo-kmh", "min_separation"), 64, 4, 64)
    assert ra.best_robustness == pytest.approx(rb.best_robustness, abs=1e-9)
    # the simple values of the shifted axis are no encounter: timing 0 of the base is
    # timing_shifted = 2718.28, and timing_shifted = 0 is 2718 s early
    x = b.center()
    x[3] = 0.0
    ev = Evaluator("straight", "min_separation")
    from properties.strategies import PERFECT, Case, corner_tags

    sc = b.scenario(x)
    assert (
        ev.robustness([Case(sc, PERFECT, 0, corner_tags(sc, PERFECT), b.name, tuple(x))])[0] > 1.0
    )


def test_bench_cli_refuses_a_bad_budget(capsys) -> None:
    import avo_verify.cli as core_cli

    assert core_cli.main(["bench", "falsification", "--budget", "0"]) == 2
    assert "--budget" in capsys.readouterr().err


@needs_staliro
@pytest.mark.slow
def test_bench_cli_with_peers_writes_every_searcher_of_every_row(tmp_path) -> None:
    """End to end: ``bench falsification --peers --json`` in one run."""
    import json

    import avo_verify.cli as core_cli

    out = tmp_path / "f.json"
    argv = ["bench", "falsification", "--quick", "--peers", "--runs", "1", "--budget", "12"]
    assert core_cli.main([*argv, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["peers"] == list(PEERS) and doc["budget"] == 12 and doc["runs"] == 1
    for e in doc["mutants"]:
        want = [*doc["searches"], "random"] + ([] if e["negative_control"] else list(PEERS))
        assert e["searchers"] == want
        assert all(e[s]["runs"] == 1 for s in want)
    assert "targets_missed" in doc and "peer_ratio" in doc and "shifted_peer_ratio" in doc


def test_rescore_pools_the_same_runs_under_another_headline() -> None:
    """Every search's ``headline_by_search`` entry is what :func:`rescore` gives, and
    rescoring with the run's own headline changes nothing."""
    row = BenchCase("avo-delay", "crossing-clear", "min_separation", "avo", True)
    r = run_falsification_bench(runs=2, budget=24, workers=1, cases=[row], controls=[])
    same = rescore(r, r["search"])
    for k in ("clean_ratio", "clean_rows", "rows", "targets_missed", "peer_ratio"):
        assert same[k] == r[k]
    for s in r["searches"]:
        other = rescore(r, s)
        assert other["search"] == s
        assert other["clean_ratio"] == r["headline_by_search"][s]["clean_ratio"]
        assert other["clean_rows"] == r["headline_by_search"][s]["clean_rows"]
        base = r["mutants"][0]["base_fails_by_search"][s]
        assert other["rows"][0]["base_also_fails"] == base
        assert other["clean_rows"] == int(base == 0)
    with pytest.raises(ValueError, match="headline"):
        rescore(r, "random")
