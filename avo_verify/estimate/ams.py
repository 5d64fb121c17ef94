"""Adaptive multilevel splitting (AMS): rare failures driven by the noise of every step.

A population of ``N`` replicas of a stochastic process is run; each has a score path
``xi_0 <= xi_1 <= ...`` (a running maximum of how close it has come to the failure set;
failure is ``xi > 0``) and its final score ``Z``. One iteration takes the level ``z`` = the
``k``-th smallest ``Z``; every replica with ``Z <= z`` (all the ties at the level, ``K >= k``
of them) is killed and replaced by a copy of a survivor chosen uniformly (independently, with
replacement), taken at the first step its score exceeded ``z`` and continued with fresh noise.
It stops when the ``k``-th smallest score is a failure (``z >= 0``), or when every replica
ties at the level (extinction: the estimate is 0). The estimate of one run is

    ``p = prod_q (1 - K_q / N) * #{Z_i > 0} / N``

the unbiased form of Brehier, Gazeau, Goudenege, Lelievre and Rousset (Ann. Appl. Probab.
2016; Cerou and Guyader 2007 for AMS), which kills every tie at the level as here. Its
idealised relative variance (a perfect score, ``k = 1``) is about ``|ln p| / N``; a score
far from the committor is worse, so the error is not taken from that formula.

Error and interval
------------------
``R`` independent runs (each unbiased) are averaged: the relative error is the standard
error of the mean over it (``s / sqrt(R) / mean``), the interval is log-normal at that
coefficient of variation with a Student-t quantile of ``R - 1`` degrees of freedom (it stays
positive). The stopping rule (:func:`ams_rounds`: target relative error after at least
:data:`MIN_RUNS` runs, or the budget) is checked after every run, in run order, so it does
not depend on the workers; its coverage is measured (``tests/test_estimate_ams.py`` on the
random walk, ``avo-verify bench rare`` on a scenario).

Randomness
----------
Everything is drawn from seeded streams: fresh replica ``i`` of run ``r`` from
``SeedSequence([seed, r, 0, i])``, the copy made into slot ``i`` at iteration ``q`` from
``SeedSequence([seed, r, q + 1, i])``, the survivors chosen at iteration ``q`` from
``SeedSequence([seed, r, q + 1, SELECT])``. The same seed gives the same estimate on any
executor and worker count (a test).

Systems
-------
The driver (:func:`ams_run`) sees a :class:`SplittingSystem`: the 1-D Gaussian random walk
(:class:`RandomWalk`, the validation case, exact reference by quadrature) and the episodes of
the simulator (:mod:`.ams_episodes`) go through the same code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy import stats

__all__ = [
    "MIN_RUNS",
    "ROUND",
    "SELECT",
    "AmsRounds",
    "AmsRun",
    "RandomWalk",
    "Replica",
    "SplittingSystem",
    "ams_rounds",
    "ams_run",
    "combine_runs",
    "random_walk_probability",
    "random_walk_task",
    "run_summary",
    "t_lognormal_interval",
]

SELECT = 0x5E1EC7
"""Last word of the seed of the survivors' choice (module docstring)."""
ROUND = 4
"""Independent runs computed at a time on an executor."""
MIN_RUNS = 8
"""Fewest independent runs behind a stated error (the t interval's degrees of freedom)."""
MAX_ITERATIONS = 100_000
"""Safety stop of one run (an iteration removes at least one replica below the level)."""


@dataclass
class Replica:
    """One replica: its score path and what its system needs to resume it.

    Attributes
    ----------
    path : ndarray
        Score after ``0, 1, ...`` steps (non-decreasing; failure is ``> 0``).
    handle : object
        The system's resumable state.
    """

    path: np.ndarray
    handle: Any = None

    @property
    def score(self) -> float:
        """Final score ``Z``."""
        return float(self.path[-1])

    def first_above(self, level: float) -> int:
        """First step whose score exceeds ``level`` (the path must end above it)."""
        return int(np.searchsorted(self.path, level, side="right"))


class SplittingSystem(Protocol):
    """What :func:`ams_run` needs of a process.

    Attributes
    ----------
    simulated_steps : int
        Steps simulated so far (replays included).
    fresh_steps : int
        Steps of the replicas run from the start (the episode-equivalent's unit).
    fresh_runs : int
        Replicas run from the start.
    """

    simulated_steps: int
    fresh_steps: int
    fresh_runs: int

    def fresh(self, keys: list[tuple[int, ...]]) -> list[Replica]:
        """Replicas run from the start, replica ``j``'s noise from ``SeedSequence(keys[j])``."""
        ...

    def clone(
        self, parents: list[Replica], steps: list[int], keys: list[tuple[int, ...]]
    ) -> list[Replica]:
        """Copies of ``parents[j]`` at step ``steps[j]`` continued with fresh noise."""
        ...


@dataclass
class AmsRun:
    """One AMS run.

    Attributes
    ----------
    probability : float
        The unbiased estimate (module docstring).
    levels : list of float
        The levels ``z_q``.
    killed : list of int
        ``K_q``.
    failures : int
        Final replicas in the failure set.
    extinct : bool
        Every replica tied at a level (estimate 0).
    replicas : list of Replica
        The final population.
    """

    probability: float
    levels: list[float]
    killed: list[int]
    failures: int
    extinct: bool
    replicas: list[Replica] = field(repr=False, default_factory=list)


def ams_run(system: SplittingSystem, n: int, k: int, seed: int, run: int) -> AmsRun:
    """One AMS run of ``n`` replicas killing at least ``k`` per iteration (module docstring).

    Parameters
    ----------
    system : SplittingSystem
    n : int
        Replicas (``>= 2``).
    k : int
        Rank of the level (``1 <= k < n``).
    seed, run : int
        The seed words of every draw of this run.
    """
    if not 1 <= k < n:
        raise ValueError(f"need 1 <= k < n, got k = {k}, n = {n}")
    reps = system.fresh([(seed, run, 0, i) for i in range(n)])
    log_c, levels, killed_counts, extinct = 0.0, [], [], False
    for q in range(MAX_ITERATIONS):
        z = np.array([r.score for r in reps])
        level = float(np.sort(z)[k - 1])
        if level >= 0.0:
            break
        killed = np.flatnonzero(z <= level)
        if len(killed) == n:
            extinct = True
            break
        survivors = np.flatnonzero(z > level)
        rng = np.random.default_rng(np.random.SeedSequence([seed, run, q + 1, SELECT]))
        parents = survivors[rng.integers(0, len(survivors), size=len(killed))]
        steps = [reps[j].first_above(level) for j in parents]
        new = system.clone(
            [reps[j] for j in parents], steps, [(seed, run, q + 1, int(i)) for i in killed]
        )
        for i, r in zip(killed, new, strict=True):
            reps[i] = r
        log_c += math.log1p(-len(killed) / n)
        levels.append(level)
        killed_counts.append(len(killed))
    else:
        raise RuntimeError(f"AMS did not end in {MAX_ITERATIONS} iterations")
    fails = sum(r.score > 0.0 for r in reps)
    p = 0.0 if extinct else math.exp(log_c) * fails / n
    return AmsRun(p, levels, killed_counts, int(0 if extinct else fails), extinct, reps)


def run_summary(system: SplittingSystem, run: AmsRun, index: int) -> dict[str, Any]:
    """One run's record: its estimate, levels, the killed, the costs so far of ``system``."""
    return {
        "run": index,
        "probability": run.probability,
        "levels": len(run.levels),
        "killed": int(sum(run.killed)),
        "failures": run.failures,
        "extinct": run.extinct,
        "simulated_steps": system.simulated_steps,
        "fresh_steps": system.fresh_steps,
        "fresh_runs": system.fresh_runs,
    }


@dataclass
class AmsRounds:
    """Independent runs to a target error (module docstring, "Error and interval").

    Attributes
    ----------
    runs : list of dict
        :func:`run_summary` of every run (each on its own system: costs are per run).
    probability, relative_error : float
        Mean of the runs and its coefficient of variation.
    ci_low, ci_high : float
        :func:`t_lognormal_interval`.
    simulated_steps : int
    mean_episode_steps : float
        Mean steps of the replicas run from the start.
    """

    runs: list[dict[str, Any]]
    probability: float
    relative_error: float
    ci_low: float
    ci_high: float
    simulated_steps: int
    mean_episode_steps: float

    @property
    def simulations(self) -> float:
        """Episode-equivalents: ``simulated_steps / mean_episode_steps``."""
        return self.simulated_steps / self.mean_episode_steps


def ams_rounds(
    task: Callable[[int], dict[str, Any]],
    budget: float,
    target: float,
    confidence: float,
    mapper: Callable[[Callable[[int], dict[str, Any]], list[int]], list[Any]] | None = None,
) -> AmsRounds:
    """Independent runs ``task(0), task(1), ...`` (each a :func:`run_summary`) in order, until
    the relative error is at most ``target`` after at least :data:`MIN_RUNS` runs, or the
    next run would pass ``budget`` episode-equivalents at the mean cost of those done (the
    first run always runs). ``mapper(task, indices)`` computes :data:`ROUND` runs at a time
    (an executor's map); the rule walks them in order and drops those after its stop, so
    the runs kept do not depend on it (the dropped runs' cost is not in the estimate's)."""
    runs: list[dict[str, Any]] = []

    def stop() -> bool:
        if not runs:
            return False
        steps = sum(r["simulated_steps"] for r in runs)
        unit = sum(r["fresh_steps"] for r in runs) / sum(r["fresh_runs"] for r in runs)
        if len(runs) >= MIN_RUNS and combine_runs([r["probability"] for r in runs])[1] <= target:
            return True
        return steps / unit * (1 + 1 / len(runs)) > budget

    while not stop():
        if mapper is None:
            runs.append(task(len(runs)))
            continue
        for r in mapper(task, list(range(len(runs), len(runs) + ROUND))):
            if stop():
                break
            runs.append(r)
    steps = sum(r["simulated_steps"] for r in runs)
    mean_steps = sum(r["fresh_steps"] for r in runs) / sum(r["fresh_runs"] for r in runs)
    p, cov = combine_runs([r["probability"] for r in runs])
    lo, hi = t_lognormal_interval(p, cov, len(runs), confidence)
    return AmsRounds(runs, p, cov, lo, hi, steps, mean_steps)


def t_lognormal_interval(p: float, cov: float, runs: int, confidence: float) -> tuple[float, float]:
    """``p exp(-+ t s)``, ``s = sqrt(ln(1 + cov^2))``, ``t`` the Student-t quantile of
    ``runs - 1`` degrees of freedom; ``(0, 1)`` when there is nothing to build it from."""
    if p <= 0.0 or runs < 2 or not math.isfinite(cov):
        return 0.0, 1.0
    t = float(stats.t.ppf(0.5 + confidence / 2.0, runs - 1))
    s = math.sqrt(math.log1p(cov * cov))
    return p * math.exp(-t * s), min(1.0, p * math.exp(t * s))


def combine_runs(estimates: list[float]) -> tuple[float, float]:
    """Mean of independent run estimates and its coefficient of variation (inf below 2
    runs or at a zero mean)."""
    e = np.asarray(estimates, dtype=float)
    m = float(e.mean()) if e.size else math.nan
    if e.size < 2 or m <= 0.0:
        return m, math.inf
    return m, float(e.std(ddof=1) / math.sqrt(e.size) / m)


# --- the validation case ---------------------------------------------------------------------


@dataclass
class RandomWalk:
    """``X_0 = 0``, ``X_j = X_{j-1} + sigma xi_j`` for ``j = 1 .. steps``; failure is
    ``max_j X_j >= a``. The score is ``max_{i <= j} X_i - a`` (a running maximum); its state
    is ``X_j`` itself, so a copy resumes exactly (no replay).

    Attributes
    ----------
    a : float
        The level (multiples of ``sigma``).
    steps : int
    sigma : float
    """

    a: float
    steps: int
    sigma: float = 1.0
    simulated_steps: int = 0
    fresh_steps: int = 0
    fresh_runs: int = 0

    def _continue(self, x0: float, path0: np.ndarray, key: tuple[int, ...]) -> Replica:
        j0 = len(path0) - 1
        n = self.steps - j0
        gen = np.random.default_rng(np.random.SeedSequence(list(key)))
        x = x0 + self.sigma * np.cumsum(gen.standard_normal(n))
        score = np.maximum.accumulate(np.concatenate([path0[-1:], x - self.a]))[1:]
        hit = np.flatnonzero(score >= 0.0)  # stop at the failure (>= a fails)
        end = int(hit[0]) + 1 if hit.size else n
        self.simulated_steps += end
        # the failure set {X >= a} as score > 0: a hit of exactly a (probability 0) counts
        path = np.concatenate([path0, score[:end]])
        if hit.size and path[-1] == 0.0:
            path[-1] = np.nextafter(0.0, 1.0)
        xs = np.concatenate([np.full(len(path0), np.nan), x[:end]])
        xs[j0] = x0
        return Replica(path, xs)

    def fresh(self, keys: list[tuple[int, ...]]) -> list[Replica]:
        out = [self._continue(0.0, np.array([-self.a]), k) for k in keys]
        self.fresh_runs += len(keys)
        self.fresh_steps += sum(len(r.path) - 1 for r in out)
        return out

    def clone(
        self, parents: list[Replica], steps: list[int], keys: list[tuple[int, ...]]
    ) -> list[Replica]:
        out = []
        for par, s, key in zip(parents, steps, keys, strict=True):
            xs = par.handle
            out.append(self._continue(float(xs[s]), par.path[: s + 1], key))
        return out


def random_walk_probability(a: float, steps: int, points: int = 801) -> float:
    """``P(max_{j <= steps} X_j >= a)`` for the standard Gaussian walk (sigma = 1), by
    Gauss-Legendre quadrature of the killed transition kernel on ``[-L, a]`` with
    ``L = a + 8 sqrt(steps)`` (the tail below is below 1e-15).

    Hand-written: no library gives the finite-horizon crossing probability of a discrete
    Gaussian walk (Brownian formulas are the continuous limit). Its accuracy is checked in
    the tests by doubling ``points`` and against crude Monte Carlo.
    """
    lo = -(a + 8.0 * math.sqrt(steps))
    x, w = np.polynomial.legendre.leggauss(points)
    y = lo + (x + 1.0) * (a - lo) / 2.0
    w = w * (a - lo) / 2.0
    kern = stats.norm.pdf(y[:, None] - y[None, :])  # density to y_i from y_j
    f = stats.norm.pdf(y)  # density of X_1 on the grid
    for _ in range(steps - 1):
        f = kern @ (w * f)
    survive = float(w @ f)
    return 1.0 - survive


def random_walk_task(a: float, steps: int, n: int, k: int, seed: int, run: int) -> dict[str, Any]:
    """One AMS run on :class:`RandomWalk` ``(a, steps)``: its :func:`run_summary`."""
    system = RandomWalk(a, steps)
    return run_summary(system, ams_run(system, n, k, seed, run), run)
