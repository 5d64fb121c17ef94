"""The searches of properties.falsify on a closed-form objective, their determinism, and the
falsification benchmark's JSON contract, censoring and base check (tiny settings)."""

from __future__ import annotations

import numpy as np
import pytest

from avo_verify.bench.falsification import ROW_KEYS, BenchCase, run_falsification_bench
from properties.falsify import CEMSettings, CMASettings, Evaluator, run_search
from properties.families import get_family
from properties.search import DEFAULT_STRATEGY

TARGET = np.array([0.83, 0.21, 0.64, 0.37])
"""The centre of the failure ball of :class:`Ball`, in the unit cube of ``crossing``."""


class Ball:
    """A closed-form robustness over the 4-D unit cube of ``crossing``: the distance of the
    point from :data:`TARGET` minus ``radius``. Negative in a ball of volume
    ``pi^2 r^4 / 2`` (2.0e-4 for r = 0.08): uniform sampling needs 5,000 points on average."""

    def __init__(self, radius: float = 0.08) -> None:
        self.radius = radius
        self.simulations = 0
        self.family = get_family("crossing")

    def robustness(self, cases: list) -> np.ndarray:
        u = self.family.to_unit(np.array([c.params for c in cases]))
        self.simulations += len(cases)
        return np.linalg.norm(u - TARGET, axis=1) - self.radius


def _first(strategy: str, seed: int, budget: int = 1500) -> int:
    res = run_search(strategy, "crossing", Ball(), budget, seed, 32, stop_on_first=True)
    return res.first_at if res.found else budget


def test_cmaes_finds_a_small_ball_much_sooner_than_uniform_sampling() -> None:
    cma = [_first("cmaes", s) for s in range(5)]
    rnd = [_first("random", s) for s in range(5)]
    assert max(cma) < 1500  # every CMA-ES run found the ball
    # uniform needs ~5,000 on average: most of its runs are censored at 1500
    assert np.median(cma) * 4 < np.median(rnd)


def test_the_counterexample_is_in_the_ball_and_first_at_counts_inside_the_block() -> None:
    res = run_search("cmaes", "crossing", Ball(), 1500, 3, stop_on_first=True)
    assert res.found
    case, rob = res.failures[0]
    u = get_family("crossing").to_unit(case.params)
    assert np.linalg.norm(u - TARGET) < 0.08 and rob < 0
    block = CMASettings().popsize or 4 + int(3 * np.log(4))
    assert res.sims_to_first - block < res.first_at <= res.sims_to_first == res.simulations


@pytest.mark.parametrize("strategy", ["random", "cem", "cmaes"])
def test_same_seed_same_search_whatever_numpy_global_state(strategy: str) -> None:
    runs = []
    for k in range(2):
        np.random.seed(k)  # noqa: NPY002 (the searches must not draw from the global state)
        res = run_search(strategy, "crossing", Ball(0.02), 200, 11, 16)
        runs.append((res.history, [c.params for c, _ in res.failures], res.best.params))
    assert runs[0] == runs[1]
    other = run_search(strategy, "crossing", Ball(0.02), 200, 12, 16)
    assert other.history != runs[0][0]


def test_searches_share_the_random_baselines_first_points() -> None:
    """Generation 0 of CEM and CMA-ES is the uniform baseline's first block (paired runs)."""
    firsts = []
    for strategy in ("random", "cem", "cmaes"):
        res = run_search(strategy, "crossing", Ball(), 8, 5, 8)
        firsts.append(res.best.params)
    assert firsts[0] == firsts[1] == firsts[2]


def test_unknown_search_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown search"):
        run_search("annealing", "crossing", Ball(), 10, 0)
    with pytest.raises(ValueError, match="sigma0"):
        CMASettings(sigma0=0.0)


@pytest.mark.parametrize(
    ("strategy", "settings"), [("cem", CMASettings()), ("cmaes", CEMSettings())]
)
def test_settings_of_another_search_are_refused_before_any_simulation(
    strategy: str, settings: CEMSettings | CMASettings
) -> None:
    ball = Ball()
    with pytest.raises(TypeError, match=f"search '{strategy}' takes"):
        run_search(strategy, "crossing", ball, 16, 0, 8, settings=settings)
    assert ball.simulations == 0


# --------------------------------------------------------------------------------------
# The benchmark
# --------------------------------------------------------------------------------------


def test_bench_rows_contract_censoring_and_negative_controls() -> None:
    r = run_falsification_bench(quick=True, runs=1, budget=64, batch_size=32, workers=1)
    assert all(tuple(row) == ROW_KEYS for row in r["rows"])
    assert [(row["mutant"], row["family"], row["negative_control"]) for row in r["rows"]] == [
        ("straight", "crossing-clear", False),
        ("vo-short", "crossing-clear", False),
        ("avo-delay", "crossing-clear", False),
        ("straight", "receding-fast", True),
        ("avo", "crossing-rare", True),
    ]
    by = {(row["mutant"], row["family"]): row for row in r["rows"]}
    assert by["straight", "crossing-clear"]["base_also_fails"] is None  # no base
    # controls: no find, by any strategy
    for e in r["mutants"]:
        if e["negative_control"]:
            assert all(e[s]["found"] == 0 for s in ("cem", "cmaes", "random"))
    assert r["targets"]["negative_controls_never_fail"]
    # the mutant == base control uses seeds of its own
    control = next(e for e in r["mutants"] if e["mutant"] == "avo")
    assert control["seeds"] == [1000, 1000]
    # every run's count lies within the budget, and a run that found nothing is at the budget
    for e in r["mutants"]:
        for s in ("cem", "cmaes", "random"):
            assert all(1 <= x <= 64 for x in e[s]["sims"])
            assert e[s]["found"] or e[s]["sims"] == [64]
            assert e[s]["median_is_lower_bound"] == (e[s]["found"] < e[s]["runs"])
    clean = [e for e in r["mutants"] if not e["negative_control"] and e["base_also_fails"] == 0]
    assert r["clean_rows"] == len(clean)
    strict = [e for e in clean if not any(e["base_fails_by_search"].values())]
    assert r["clean_rows_every_search"] == len(strict) <= len(clean)
    censored = sum(e["random"]["runs"] - e["random"]["found"] for e in clean)
    assert r["clean_random_runs_censored"] == censored
    if censored:
        assert "lower bound" in r["clean_ratio_note"]
    assert r["search"] == DEFAULT_STRATEGY == "cem"  # the headline: fuzz's default
    assert r["searches"] == ["cem", "hypothesis", "cmaes"]  # every strategy of fuzz
    if clean and all(e["cem"]["found"] for e in clean):  # then the medians make it
        rnd = np.median([x for e in clean for x in e["random"]["sims"]])
        srch = np.median([x for e in clean for x in e["cem"]["sims"]])
        assert r["clean_ratio"] == pytest.approx(rnd / srch, abs=0.01)
        assert r["clean_ratio_is_lower_bound"] == bool(censored)


def test_base_also_fails_counts_real_runs_of_the_base() -> None:
    """A row whose "base" is ``straight`` (which crossings break) is never clean, and its
    count is what the same search finds on the base with the same seeds."""
    row = BenchCase("avo-delay1", "crossing-clear", "min_separation", "straight", True)
    r = run_falsification_bench(
        runs=3, budget=64, workers=1, searches=("cem",), cases=[row], controls=[]
    )
    expected = sum(
        run_search(
            "cem", "crossing-clear", Evaluator("straight", "min_separation"), 64, s, 32,
            stop_on_first=True,
        ).found
        for s in range(3)
    )  # fmt: skip
    assert expected >= 1  # straight is broken on crossings
    assert r["rows"][0]["base_also_fails"] == expected
    assert r["clean_rows"] == 0 and r["clean_ratio"] is None


def test_bench_refuses_an_unknown_search() -> None:
    with pytest.raises(ValueError, match="searches"):
        run_falsification_bench(runs=1, budget=8, searches=("random",), cases=[], controls=[])
