"""Falsification: search a family's box for cases that violate a property.

The search minimises the property's robustness (:mod:`properties.properties`) over the unit
cube of a family (:mod:`properties.families`); a case with negative robustness is a
counterexample. The searches share one driver (:func:`run_search`: same family box, same
budget accounting, one seeded ``numpy.random.Generator`` for every draw) and differ only in
how they propose the next block of points (:class:`Proposer`), so their numbers compare:

* ``random`` (:func:`uniform_search`): blocks of ``batch_size`` independent uniform points;
* ``cem`` (:func:`cem_search`): the cross-entropy method below;
* ``cmaes`` (:func:`cmaes_search`): CMA-ES through the ``cma`` library, with restarts.

Every block or population is **one** batched ``simulate`` call over its scenarios
(:meth:`avo_verify.simulator.Batch.from_scenarios`; a family has a fixed ``M`` and ``dt``).
The budget is counted in simulations (episodes); a search stops when the budget is spent, or
(``stop_on_first``) after the block in which it found its first counterexample.
:attr:`SearchResult.sims_to_first` counts whole blocks (every simulation of that block was
paid for); :attr:`SearchResult.first_at` counts up to the counterexample itself, in the order
the points were drawn (what a sequential run of the same points spends; the benchmark's count).

Cross-entropy method
--------------------
A diagonal Gaussian ``N(mu, diag(sigma^2))`` over the unit cube, seeded
(``numpy.random.default_rng(seed)``). Generation 0 is uniform on the cube (the same
distribution as the random baseline's blocks); each later generation draws ``batch_size``
points from the Gaussian, clipped to the cube. The elites are the ``ceil(elite_frac n)``
lowest-robustness points of the current generation together with the previous elites
(elitist, so the best point found so far is never forgotten); then
``mu <- a mean_w(elites) + (1 - a) mu`` and ``sigma <- a std_w(elites) + (1 - a) sigma``
with smoothing ``a``, rank weights ``w_i ~ log(n_e + 1) - log(i)`` (the best elite weighs
most) and ``sigma >= min_std``. When every ``sigma`` has collapsed below
``restart_std`` without a counterexample, the search restarts from the uniform distribution
and forgets its elites (the best case stays recorded). Noise seeds (for noisy sensing) are
drawn per point and are not optimised: the Gaussian is over the continuous scenario
parameters only.

CMA-ES
------
Hansen's covariance matrix adaptation evolution strategy, the ``cma`` package's
``CMAEvolutionStrategy`` driven by ask/tell (:class:`CMASettings`): population
``4 + floor(3 ln d)`` (8 in 4 dimensions), initial step 0.25 of the box, the library's
``BoundTransform`` for the cube's bounds, its stop rules (``tolx`` 1e-3, ``tolfun`` 1e-4 m,
stagnation) triggering a restart. Each (re)start spends one generation of uniform points and
centres the strategy on the best of them. On the closed-form test objective
(``tests/test_falsify_search.py``: a ball of radius 0.08 in the 4-D cube, 2e-4 of its volume)
it needs a median of 88 simulations over 5 seeds (CEM: 82); uniform sampling's median is the
budget, 1500 (3 of its 5 runs found nothing).

Methods and mutants
-------------------
:func:`resolve_method` turns a method name into a :class:`ControllerSpec`: a controller
found by name in the registry, its parameters and a sensing delay. Every controller is built
by :func:`avo_verify.registry.load_controller` (this package never imports ``comparators``);
:data:`MUTANTS` adds the weakened variants of the falsification benchmark (``vo-short``,
``cbf-aggressive``, ``avo-delay``, ``avo-delay1``, ``mpc-short``: a registered controller with
other parameters or a sensing delay; ``avo-blind``, ``avo-kmh``: the unmodified ``avo`` behind
a perception bug of :mod:`properties.perception`). A new mutant is one :func:`register_mutant`
call (any registered controller, any parameters, any sensing delay, any sensor wrapper as
``perception``), and a new sensor model is a
:class:`~avo_verify.sensing.NoiseConfig`: neither needs a change here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from avo_verify.controller import Controller, ControlOutput, Observation
from avo_verify.registry import load_controller
from avo_verify.sensing import NoiseConfig
from avo_verify.simulator import Batch, SimResult, simulate
from properties.families import Family, get_family
from properties.perception import BlindSectorSensor, SensorWrapper, VelocityScaleSensor
from properties.properties import Property, get_property
from properties.strategies import PERFECT, Case, case_sensor, corner_tags

__all__ = [
    "MUTANTS",
    "SEARCHES",
    "CEMSettings",
    "CMASettings",
    "ControllerSpec",
    "DelayedSensor",
    "Evaluator",
    "Proposer",
    "SearchResult",
    "SensorInTheLoop",
    "cem_search",
    "cmaes_search",
    "register_mutant",
    "resolve_method",
    "run_search",
    "uniform_search",
]


# --------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------


class DelayedSensor(SensorWrapper):
    """A Sensor wrapper that hands the controller what the inner sensor saw ``steps`` steps
    ago (``steps * dt`` seconds of latency).

    The inner sensor is called at every step, in order (a tracker keeps running); its outputs
    are copied into a ring buffer. During the first ``steps`` steps the controller gets the
    first observation (the sensor has nothing older).

    Parameters
    ----------
    inner : Sensor, optional
        The sensor whose outputs are delayed (default :class:`~avo_verify.simulator.PerfectSensor`).
    steps : int
        Delay in steps (>= 0; 0 passes the inner sensor through).
    """

    def __init__(self, inner: Any = None, steps: int = 1) -> None:
        if int(steps) != steps or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        super().__init__(inner)
        self.steps = int(steps)
        self._buf: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        super().reset(batch, seeds)
        self._buf = []

    def change(
        self, est: np.ndarray, cov: np.ndarray, vis: np.ndarray, rover: np.ndarray,
        obstacles: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        if self.steps == 0:
            return est, cov, vis
        self._buf.append((np.array(est, copy=True), np.array(cov, copy=True), np.array(vis)))
        if len(self._buf) > self.steps + 1:
            self._buf.pop(0)
        return self._buf[0]


class SensorInTheLoop:
    """A controller that runs a sensor on the (true) states it observes, then the inner one.

    ``simulate(scenario, SensorInTheLoop(c, sensor, batch, seeds))`` with the default perfect
    sensor gives exactly the numbers of ``simulate(batch, c, sensor=sensor, seeds=seeds)``:
    the simulator's perfect sensor hands the true states over, and this wrapper calls the
    sensor with the same ``(t, rover, obstacles)`` the simulator would. It lets a noisy or
    delayed case go through :func:`avo_verify.runner.run_single` (as a controller object) by
    exactly the path of :meth:`Evaluator.single`.

    Parameters
    ----------
    inner : Controller
        The controller under test.
    sensor : Sensor
        What the controller should see through.
    batch : Batch
        The batch the sensor is reset with.
    seeds : ndarray of int, optional
        Per-episode seeds for the sensor (and ``seeds[0]`` for the inner controller's reset,
        as the simulator passes it).
    """

    def __init__(self, inner: Controller, sensor: Any, batch: Batch, seeds: Any = None) -> None:
        self.inner, self.sensor, self.batch = inner, sensor, batch
        self.seeds = None if seeds is None else np.asarray(seeds, dtype=np.int64)
        self.name = getattr(inner, "name", type(inner).__name__)

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.sensor.reset(self.batch, self.seeds)
        self.inner.reset(n_episodes, None if self.seeds is None else int(self.seeds[0]))

    def act(self, obs: Observation) -> ControlOutput:
        est, cov, vis = self.sensor.observe(obs.t, obs.rover, obs.obstacles)
        est = np.array(est, dtype=float)
        est.flags.writeable = False
        return self.inner.act(replace(obs, obstacles=est, covariances=cov, visible=vis))

    def describe(self) -> dict[str, Any]:
        describe = getattr(self.inner, "describe", None)
        inner = describe() if callable(describe) else {}
        return {**inner, "sensor": type(self.sensor).__name__}


# --------------------------------------------------------------------------------------
# Methods and mutants
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerSpec:
    """A controller under test, how to build it from the registry and how it senses.

    Attributes
    ----------
    name : str
        The name counterexample files record (``resolve_method(name)`` rebuilds it).
    controller_name : str
        Registered controller name or ``package.module:attribute``
        (:func:`avo_verify.registry.load_controller`).
    params : mapping
        Keyword arguments of the controller's factory (a mutant's weakened settings).
    delay_steps : int
        Sensing delay (steps) put between the sensor and the controller
        (:class:`DelayedSensor`); 0 for none.
    perception : callable, optional
        A perception bug: ``perception(sensor)`` returns a sensor wrapping it
        (:mod:`properties.perception`), applied before the delay; None for none.
    doc : str
        What the method (or mutant) is.
    """

    name: str
    controller_name: str
    params: Mapping[str, Any] = field(default_factory=dict, compare=False)
    delay_steps: int = 0
    doc: str = ""
    perception: Callable[[Any], Any] | None = field(default=None, compare=False)

    def controller(self) -> Controller:
        """A fresh controller."""
        return load_controller(self.controller_name, **self.params)

    def sensor(
        self, noise: NoiseConfig = PERFECT, campaign_seed: int = 0, inputs: Any = None
    ) -> Any:
        """The sensor for a noise model (and campaign seed, or given sensor normals
        ``inputs`` ``(B, T, M, 5)``), through :attr:`perception`, delayed by
        :attr:`delay_steps`."""
        base = case_sensor(noise, campaign_seed, inputs)
        if self.perception is not None:
            base = self.perception(base)
        return DelayedSensor(base, self.delay_steps) if self.delay_steps else base


VO_SHORT_HORIZON = 10.0
"""``vo-short``: VO cones truncated at 10 s (default 240 s)."""
CBF_AGGRESSIVE_GAIN = 2.0
"""``cbf-aggressive``: class-K gains ``a1 = a2 = 2`` 1/s (default 0.05 1/s)."""
AVO_DELAY_STEPS = 2
"""``avo-delay``: AVO seeing obstacle estimates 2 steps old."""
MPC_SHORT_HORIZON = 2
"""``mpc-short``: MPC with a 2-step horizon (default 20)."""
AVO_BLIND_SECTOR = (-22.0, -16.0)
"""deg: ``avo-blind``'s dead zone, 16-22 deg to the right of the heading
(:class:`properties.perception.BlindSectorSensor`). A crossing obstacle of the benchmark's
families (0.1-0.5 x the rover's speed, from the right) on a collision course keeps a bearing
between -30 and -3 deg; 22 % of the (angle, speed) box puts it in this sector. The mutant
fails at 0.061 %, 0.037 % and 0.024 % of ``crossing-clear``, ``-rare`` and ``-sparse``
(8,192 uniform points, ``benchmarks/falsify_regions.py``): near-exact collision courses only,
since ``avo`` turns as soon as it sees the obstacle."""
AVO_KMH_SCALE = 1.0 / 3.6
"""``avo-kmh``: obstacle velocities divided by 3.6 (a km/h -> m/s conversion applied to values
already in m/s; :class:`properties.perception.VelocityScaleSensor`). It fails by centimetres
at 2.2 %, 0.64 % and 0.20 % of ``crossing-clear``, ``-rare`` and ``-sparse``, a quarter of
their encounters (8,192 uniform points)."""

MUTANTS: dict[str, ControllerSpec] = {}


def register_mutant(spec: ControllerSpec) -> ControllerSpec:
    """Make a weakened variant available by name (``--method NAME``); returns it."""
    MUTANTS[spec.name] = spec
    return spec


register_mutant(
    ControllerSpec(
        "vo-short",
        "vo",
        {"time_horizon": VO_SHORT_HORIZON, "name": "vo-short"},
        doc=f"VO, time horizon {VO_SHORT_HORIZON:g} s",
    )
)
register_mutant(
    ControllerSpec(
        "cbf-aggressive",
        "cbf",
        {"a1": CBF_AGGRESSIVE_GAIN, "a2": CBF_AGGRESSIVE_GAIN, "name": "cbf-aggressive"},
        doc=f"CBF-QP, a1 = a2 = {CBF_AGGRESSIVE_GAIN:g} 1/s",
    )
)
register_mutant(
    ControllerSpec(
        "avo-delay",
        "avo",
        {"name": "avo-delay"},
        AVO_DELAY_STEPS,
        f"AVO, sensing delayed {AVO_DELAY_STEPS} steps",
    )
)
register_mutant(
    ControllerSpec(
        "avo-delay1",
        "avo",
        {"name": "avo-delay1"},
        1,
        "AVO, sensing delayed 1 step",
    )
)
register_mutant(
    ControllerSpec(
        "avo-blind",
        "avo",
        {"name": "avo-blind"},
        doc=f"AVO behind a sensor blind {-AVO_BLIND_SECTOR[1]:g}-{-AVO_BLIND_SECTOR[0]:g} deg "
        "to the right of the heading (a mis-mounted sensor's dead zone)",
        perception=lambda inner: BlindSectorSensor(inner, *AVO_BLIND_SECTOR),
    )
)
register_mutant(
    ControllerSpec(
        "avo-kmh",
        "avo",
        {"name": "avo-kmh"},
        doc="AVO whose planner converts the tracker's velocities from km/h although they are "
        "in m/s: every obstacle looks 3.6 times slower",
        perception=lambda inner: VelocityScaleSensor(inner, AVO_KMH_SCALE),
    )
)
register_mutant(
    ControllerSpec(
        "mpc-short",
        "mpc",
        {"horizon": MPC_SHORT_HORIZON, "name": "mpc-short"},
        doc=f"MPC, horizon {MPC_SHORT_HORIZON} steps",
    )
)


def resolve_method(name: str | ControllerSpec) -> ControllerSpec:
    """A :class:`ControllerSpec` from a mutant name, a registered controller or a plugin spec.

    Raises
    ------
    avo_verify.registry.UnknownController
        If the name is neither a mutant nor loadable.
    """
    if isinstance(name, ControllerSpec):
        return name
    if name in MUTANTS:
        return MUTANTS[name]
    load_controller(name)  # fail now, with the registry's message, on a bad name
    return ControllerSpec(name, name)


# --------------------------------------------------------------------------------------
# The harness
# --------------------------------------------------------------------------------------


class Evaluator:
    """Robustness of cases under one method and property, counting simulations.

    Cases that share the obstacle count, the step and the noise model run as one batch;
    the controller instance is reused (``simulate`` resets it).

    Parameters
    ----------
    method : ControllerSpec or str
    prop : Property or str

    Attributes
    ----------
    simulations : int
        Episodes simulated so far.
    calls : int
        Batched ``simulate`` calls so far.
    """

    def __init__(self, method: ControllerSpec | str, prop: Property | str) -> None:
        self.method = resolve_method(method)
        self.prop = get_property(prop)
        self.simulations = 0
        self.calls = 0
        self._controller: Controller | None = None

    def _ctrl(self) -> Controller:
        if self._controller is None:
            self._controller = self.method.controller()
        return self._controller

    def simulate(self, cases: Sequence[Case]) -> SimResult:
        """One batched simulation of cases that share ``M``, ``dt`` and the noise model."""
        batch = Batch.from_scenarios([c.scenario for c in cases])
        seeds = np.array([c.noise_seed for c in cases], dtype=np.int64)
        noise, cseed = cases[0].noise, cases[0].campaign_seed
        if any(c.noise != noise or c.campaign_seed != cseed for c in cases):
            raise ValueError("one batch needs one noise model and one campaign seed")
        given = [c.inputs for c in cases if c.inputs is not None]
        if given and len(given) != len(cases):
            raise ValueError("one batch needs sensor inputs for every case or for none")
        result = simulate(
            batch,
            self._ctrl(),
            sensor=self.method.sensor(noise, cseed, np.stack(given) if given else None),
            seeds=seeds,
            record=self.prop.needs_trajectory,
        )
        self.simulations += len(cases)
        self.calls += 1
        return result

    def robustness(self, cases: Sequence[Case]) -> np.ndarray:
        """Robustness of every case, shape ``(len(cases),)`` (NaN read as +inf)."""
        out = np.empty(len(cases))
        groups: dict[tuple, list[int]] = {}
        for i, c in enumerate(cases):
            recorded = tuple((t.t, t.xy) for t in c.scenario.tracks)  # a batch shares them
            key = (
                c.scenario.n_obstacles,
                c.scenario.sim.dt,
                c.noise,
                c.campaign_seed,
                recorded,
                None if c.inputs is None else c.inputs.shape,
            )
            groups.setdefault(key, []).append(i)
        for idx in groups.values():
            rob = self.prop.robustness(self.simulate([cases[i] for i in idx]))
            out[idx] = np.where(np.isnan(rob), np.inf, rob)
        return out

    def single(self, case: Case) -> tuple[float, SimResult]:
        """Robustness of one case by the replay path: a fresh controller, the sensor in the
        loop (:class:`SensorInTheLoop`), one episode. ``avo-verify replay`` computes exactly
        this; counterexample files record it."""
        result = simulate(case.scenario, self.loop_controller(case), record=True)
        self.simulations += 1
        self.calls += 1
        return float(self.prop.robustness(result)[0]), result

    def loop_controller(self, case: Case) -> SensorInTheLoop:
        """A fresh controller with the case's sensor in the loop (one episode)."""
        return SensorInTheLoop(
            self.method.controller(),
            self.method.sensor(
                case.noise, case.campaign_seed, None if case.inputs is None else case.inputs[None]
            ),
            Batch.from_scenarios([case.scenario]),
            np.array([case.noise_seed], dtype=np.int64),
        )


# --------------------------------------------------------------------------------------
# Searches
# --------------------------------------------------------------------------------------


@dataclass
class SearchResult:
    """What a search found.

    Attributes
    ----------
    strategy : str
        ``"random"``, ``"cem"`` or ``"cmaes"``.
    simulations : int
        Simulations spent.
    sims_to_first : int or None
        Simulations spent up to and including the block of the first counterexample.
    first_at : int or None
        Simulations up to and including the first counterexample itself, in the order the
        points were drawn: what a sequential run of the same points would have spent (the
        points of a block are drawn before any of them is simulated, so stopping inside the
        block is a valid schedule). The benchmark counts this.
    best : Case or None
        The lowest-robustness case seen.
    best_robustness : float
        Its robustness.
    failures : list of (Case, float)
        Every counterexample seen, in order (robustness < 0).
    history : list of float
        The lowest robustness of each block.
    """

    strategy: str
    simulations: int = 0
    sims_to_first: int | None = None
    first_at: int | None = None
    best: Case | None = None
    best_robustness: float = math.inf
    failures: list[tuple[Case, float]] = field(default_factory=list)
    history: list[float] = field(default_factory=list)

    @property
    def found(self) -> bool:
        """A counterexample was found."""
        return bool(self.failures)

    @property
    def worst_robustness(self) -> float:
        """The most negative robustness seen (``best_robustness``)."""
        return self.best_robustness


def _cases(
    family: Family, u: np.ndarray, noise: NoiseConfig, rng: np.random.Generator
) -> list[Case]:
    xs = family.from_unit(u)
    if noise.is_perfect:
        seeds = np.zeros(len(xs), dtype=np.int64)
    else:
        seeds = rng.integers(0, 2**31 - 1, size=len(xs))
    out = []
    for x, s in zip(xs, seeds, strict=True):
        sc = family.scenario(x)
        out.append(Case(sc, noise, int(s), corner_tags(sc, noise), family.name, tuple(x)))
    return out


def _record(res: SearchResult, cases: list[Case], rob: np.ndarray, before: int) -> None:
    """Book one block evaluated after ``before`` simulations."""
    res.simulations = before + len(cases)
    res.history.append(float(rob.min()))
    i = int(np.argmin(rob))
    if rob[i] < res.best_robustness:
        res.best, res.best_robustness = cases[i], float(rob[i])
    bad = np.flatnonzero(rob < 0.0)
    if bad.size and res.sims_to_first is None:
        res.sims_to_first = res.simulations
        res.first_at = before + int(bad[0]) + 1
    res.failures.extend((cases[j], float(rob[j])) for j in bad)


class Proposer(Protocol):
    """How a search chooses its next block of unit-cube points (:func:`run_search`)."""

    block: int
    """Points per block (the population size)."""

    def ask(self, n: int) -> np.ndarray:
        """``n <= block`` points of the unit cube, shape ``(n, dim)``."""
        ...

    def tell(self, u: np.ndarray, rob: np.ndarray) -> None:
        """Robustness ``rob`` of the points ``u`` just asked for."""
        ...


class _Uniform:
    """Independent uniform points."""

    def __init__(self, dim: int, rng: np.random.Generator, block: int) -> None:
        self.dim, self.rng, self.block = dim, rng, block

    def ask(self, n: int) -> np.ndarray:
        return self.rng.random((n, self.dim))

    def tell(self, u: np.ndarray, rob: np.ndarray) -> None:
        pass


@dataclass(frozen=True)
class CEMSettings:
    """Settings of the cross-entropy method (module docstring).

    Attributes
    ----------
    elite_frac : float
        Fraction of a generation kept as elites (0-1].
    smoothing : float
        Weight ``a`` of the new estimate in the mean and std updates (0-1].
    min_std : float
        Floor of every standard deviation (unit-cube units).
    restart_std : float
        Restart from uniform when every std is below this without a counterexample.
    rank_weights : bool
        Weight the elites by rank (``log(n_e + 1) - log(i)``, the best most, as CMA-ES
        recombines) instead of equally; on the benchmark it reaches the failure region about
        a generation sooner.
    """

    elite_frac: float = 0.2
    smoothing: float = 0.7
    min_std: float = 0.02
    restart_std: float = 0.05
    rank_weights: bool = True

    def __post_init__(self) -> None:
        if not (0.0 < self.elite_frac <= 1.0 and 0.0 < self.smoothing <= 1.0):
            raise ValueError("elite_frac and smoothing must be in (0, 1]")


class _CEM:
    """The cross-entropy method's state (module docstring)."""

    def __init__(self, dim: int, rng: np.random.Generator, block: int, s: CEMSettings) -> None:
        self.dim, self.rng, self.block, self.s = dim, rng, block, s
        self.found = False
        self._restart()

    def _restart(self) -> None:
        self.uniform = True
        self.mu = np.full(self.dim, 0.5)
        self.sigma = np.full(self.dim, 1.0 / math.sqrt(12.0))  # the uniform distribution's std
        self.elite_u, self.elite_r = np.zeros((0, self.dim)), np.zeros(0)

    def ask(self, n: int) -> np.ndarray:
        if self.uniform:
            return self.rng.random((n, self.dim))
        z = self.rng.standard_normal((n, self.dim))
        return np.clip(self.mu + self.sigma * z, 0.0, 1.0)

    def tell(self, u: np.ndarray, rob: np.ndarray) -> None:
        s = self.s
        self.found = self.found or bool(np.any(rob < 0.0))
        n_elite = max(2, math.ceil(s.elite_frac * len(u)))
        pool_u = np.concatenate([self.elite_u, u])
        pool_r = np.concatenate([self.elite_r, rob])
        order = np.argsort(pool_r, kind="stable")[:n_elite]
        self.elite_u, self.elite_r = pool_u[order], pool_r[order]
        if s.rank_weights:
            w = np.log(n_elite + 1.0) - np.log(np.arange(1, n_elite + 1))
        else:
            w = np.ones(n_elite)
        w = w / w.sum()
        new_mu = w @ self.elite_u
        new_sigma = np.sqrt(w @ (self.elite_u - new_mu) ** 2)
        a = 1.0 if self.uniform else s.smoothing
        self.mu = a * new_mu + (1.0 - a) * self.mu
        self.sigma = np.maximum(a * new_sigma + (1.0 - a) * self.sigma, s.min_std)
        self.uniform = False
        if not self.found and np.all(self.sigma < s.restart_std):
            self._restart()  # collapsed on a local minimum (the best case stays recorded)


@dataclass(frozen=True)
class CMASettings:
    """Settings of the CMA-ES search (:class:`_CMAES`).

    Attributes
    ----------
    sigma0 : float
        Initial step size (unit-cube units; the box is 1 wide).
    popsize : int or None
        Population per generation; None for the library's default ``4 + floor(3 ln d)``
        (8 in 4 dimensions, 9 in 6).
    tolx : float
        A run restarts when every coordinate's step is below this (unit-cube units) ...
    tolfun : float
        ... or the robustness of the last generations varies by less than this (m).
    """

    sigma0: float = 0.25
    popsize: int | None = None
    tolx: float = 1e-3
    tolfun: float = 1e-4

    def __post_init__(self) -> None:
        if not (0.0 < self.sigma0 <= 1.0):
            raise ValueError(f"sigma0 must be in (0, 1], got {self.sigma0!r}")
        if self.popsize is not None and (int(self.popsize) != self.popsize or self.popsize < 2):
            raise ValueError(f"popsize must be an integer >= 2, got {self.popsize!r}")


class _CMAES:
    """CMA-ES (library ``cma``, N. Hansen's reference implementation) over the unit cube,
    with local restarts.

    A run starts with one generation of uniform points (from the search's seeded generator:
    the first points of the random baseline with the same seed) and centres CMA-ES on the
    best of them with step ``sigma0``; the library's ``BoundTransform`` keeps the Gaussian's
    samples in ``[0, 1]^d``. Every normal draw comes from the search's
    ``numpy.random.Generator`` (the ``randn`` option), never from numpy's global state, so a
    seed fixes the whole run. When the library's stop rules fire (``tolx``, ``tolfun``,
    stagnation), the run restarts with a new uniform generation; the best case stays recorded
    in the :class:`SearchResult`. Robustness ``+inf`` (a NaN trace) is told as 1e6 m.
    """

    def __init__(self, dim: int, rng: np.random.Generator, s: CMASettings) -> None:
        self.dim, self.rng, self.s = dim, rng, s
        self.block = s.popsize or 4 + int(3 * math.log(dim))
        self.es: Any = None
        self.restarts = 0

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    def ask(self, n: int) -> np.ndarray:
        if self.es is None:
            return self.rng.random((n, self.dim))
        return np.array(self.es.ask(n))

    def tell(self, u: np.ndarray, rob: np.ndarray) -> None:
        f = np.where(np.isfinite(rob), rob, 1e6)
        if self.es is None:
            import cma  # slow import: cma (and only a CMA-ES search needs it)

            opts = {
                "bounds": [0.0, 1.0],
                "popsize": self.block,
                "randn": self._randn,
                "seed": math.nan,  # every draw is from self.rng, through randn
                "tolx": self.s.tolx,
                "tolfun": self.s.tolfun,
                "verbose": -9,
                "verb_log": 0,
                "verb_disp": 0,
            }
            self.es = cma.CMAEvolutionStrategy(u[int(np.argmin(f))], self.s.sigma0, opts)
            return
        if len(u) < self.block:
            return  # the budget's last, partial generation: nothing follows it
        self.es.tell(list(u), list(f))
        if self.es.stop():
            self.es = None
            self.restarts += 1


def _check(budget: int, batch_size: int) -> None:
    if int(budget) != budget or budget < 1:
        raise ValueError(f"budget must be a positive number of simulations, got {budget!r}")
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")


SEARCHES: tuple[str, ...] = ("random", "cem", "cmaes")
"""The strategies :func:`run_search` knows."""


def run_search(
    strategy: str,
    family: Family | str,
    evaluator: Evaluator,
    budget: int,
    seed: int,
    batch_size: int = 32,
    noise: NoiseConfig = PERFECT,
    stop_on_first: bool = False,
    settings: CEMSettings | CMASettings | None = None,
) -> SearchResult:
    """Search the family's box for low robustness, one batched simulation per block.

    Parameters
    ----------
    strategy : {"random", "cem", "cmaes"}
        Uniform blocks, the cross-entropy method, or CMA-ES (module docstring).
    family : Family or str
    evaluator : Evaluator
        Method and property (its simulation counter is read and advanced).
    budget : int
        Most simulations to spend.
    seed : int
        Seed of the one ``numpy.random.default_rng`` every draw comes from.
    batch_size : int
        Points per block for ``random`` and ``cem`` (one batched simulation); CMA-ES uses its
        :attr:`CMASettings.popsize`.
    noise : NoiseConfig
        Sensor model; noise seeds are drawn per point (not optimised).
    stop_on_first : bool
        Stop after the block with the first counterexample.
    settings : CEMSettings or CMASettings, optional
        The strategy's settings (defaults: ``CEMSettings()``, ``CMASettings()``).
    """
    _check(budget, batch_size)
    fam = get_family(family)
    rng = np.random.default_rng(seed)
    proposer: Proposer
    if strategy == "random":
        proposer = _Uniform(fam.dim, rng, batch_size)
    elif strategy == "cem":
        if not isinstance(settings, CEMSettings | None):
            raise TypeError(f"search 'cem' takes CEMSettings, got {type(settings).__name__}")
        proposer = _CEM(fam.dim, rng, batch_size, settings or CEMSettings())
    elif strategy == "cmaes":
        if not isinstance(settings, CMASettings | None):
            raise TypeError(f"search 'cmaes' takes CMASettings, got {type(settings).__name__}")
        proposer = _CMAES(fam.dim, rng, settings or CMASettings())
    else:
        raise ValueError(f"unknown search {strategy!r} (choose from {', '.join(SEARCHES)})")
    res = SearchResult(strategy)
    while res.simulations < budget:
        before = res.simulations
        u = proposer.ask(min(proposer.block, budget - before))
        cases = _cases(fam, u, noise, rng)
        rob = evaluator.robustness(cases)
        _record(res, cases, rob, before)
        if stop_on_first and res.found:
            break
        proposer.tell(u, rob)
    return res


def uniform_search(
    family: Family | str, evaluator: Evaluator, budget: int, seed: int, *args: Any, **kw: Any
) -> SearchResult:
    """Uniform random sampling of the family's box: ``run_search("random", ...)``."""
    return run_search("random", family, evaluator, budget, seed, *args, **kw)


def cem_search(
    family: Family | str, evaluator: Evaluator, budget: int, seed: int, *args: Any, **kw: Any
) -> SearchResult:
    """The cross-entropy method over the unit cube: ``run_search("cem", ...)``."""
    return run_search("cem", family, evaluator, budget, seed, *args, **kw)


def cmaes_search(
    family: Family | str, evaluator: Evaluator, budget: int, seed: int, *args: Any, **kw: Any
) -> SearchResult:
    """CMA-ES with restarts over the unit cube: ``run_search("cmaes", ...)``."""
    return run_search("cmaes", family, evaluator, budget, seed, *args, **kw)
