"""Hypothesis strategies for test cases of collision-avoidance controllers.

A drawn test case is a :class:`Case`: a validated scenario, a sensor noise model
(:class:`avo_verify.sensing.NoiseConfig`; perfect sensing by default) and the noise seed of the
episode, so that a failing case found by Hypothesis replays exactly (the same noise seed gives
the same measurements: :func:`case_sensor`). Use them in your own pytest suite::

    from hypothesis import given
    from properties.strategies import cases, simulate_case

    @given(cases())
    def test_my_controller_keeps_its_distance(case):
        result = simulate_case(case, MyController())
        assert result.metrics["min_separation"][0] >= case.scenario.safety.min_separation

(``examples/test_my_controller.py`` is a complete example.)

Two families of strategies:

* :func:`cases` / :func:`scenarios` build scenarios **from scratch** (the paper's rover,
  a goal 15-40 m away in any direction, zero to ``max_obstacles`` obstacles placed around the
  path) and weight in the corner cases of :data:`CORNER_CASES`;
* :func:`family_cases` draws a point of a family's box (:mod:`properties.families`) and a
  subset of its obstacles (so that shrinking can remove obstacles), keeping the family's
  geometry (the ``receding`` negative control stays impossible to violate).

Corner cases
------------
Every case carries the corner cases it *actually* contains, found by inspecting the scenario
and the noise (:func:`corner_tags`), not by remembering what was intended, and reports each to
Hypothesis with ``hypothesis.event("corner: <tag>")`` (shown by
``pytest --hypothesis-show-statistics``). The tags:

``zero relative velocity``
    an obstacle moves exactly with the rover's initial velocity.
``obstacle faster than rover``
    an obstacle's speed exceeds the rover's.
``closest approach between samples``
    on the initial straight courses an obstacle's closest approach (DCPA below ``C_s``) falls
    between two samples (at a quarter to three quarters of a step), where a sampled monitor
    would overestimate the separation.
``heading exactly +-pi from the goal``
    the rover starts facing exactly away from the goal (``|wrap(psi - psi_LOS)| = pi`` in
    floating point; the goal is put on an axis so that the difference is exact).
``coincident obstacles``
    two obstacles with identical state (position and velocity).
``detection dropouts``
    the sensor misses detections (``detection_probability < 1``) of at least one obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from hypothesis import event
from hypothesis import strategies as st

from avo_verify.geometry import cpa_xy, wrap_angle
from avo_verify.scenario import Goal, Obstacle, Rover, Safety, Scenario, SimSettings
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import Batch, PerfectSensor, SimResult, simulate
from properties.families import OBSTACLE_SPEED, ROVER_SPEED, Family, get_family

__all__ = [
    "CORNER_CASES",
    "NOISE_CAMPAIGN_SEED",
    "PERFECT",
    "Case",
    "case_sensor",
    "cases",
    "corner_tags",
    "family_cases",
    "noise_configs",
    "scenarios",
    "simulate_case",
]

ZERO_RELATIVE_VELOCITY = "zero relative velocity"
FASTER_OBSTACLE = "obstacle faster than rover"
BETWEEN_SAMPLES = "closest approach between samples"
HEADING_PI = "heading exactly +-pi from the goal"
COINCIDENT = "coincident obstacles"
DROPOUTS = "detection dropouts"

CORNER_CASES: tuple[str, ...] = (
    ZERO_RELATIVE_VELOCITY,
    FASTER_OBSTACLE,
    BETWEEN_SAMPLES,
    HEADING_PI,
    COINCIDENT,
    DROPOUTS,
)
"""The corner cases :func:`cases` weights in (and :func:`corner_tags` recognises)."""

PERFECT = NoiseConfig()
"""Perfect sensing."""

NOISE_CAMPAIGN_SEED = 0
"""Campaign seed of the noise streams: a case's ``noise_seed`` is the episode index handed to
:class:`avo_verify.sensing.NoisySensor`, so its measurements come from
``SeedSequence([NOISE_CAMPAIGN_SEED, noise_seed])`` whatever batch it runs in."""


@dataclass(frozen=True)
class Case:
    """One test case: scenario, sensor noise and the noise seed.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario (true initial states, rover, goal, settings).
    noise : NoiseConfig
        The sensor model (perfect by default).
    noise_seed : int
        The episode's noise stream (>= 0); irrelevant for perfect sensing.
    tags : frozenset of str
        The corner cases the case contains (:func:`corner_tags`).
    family : str
        The family it was drawn from ("" for scratch cases).
    params : tuple of float
        The family parameter vector ("()" for scratch cases).
    campaign_seed : int
        The campaign seed of the noise streams: the measurements come from
        ``SeedSequence([campaign_seed, noise_seed])``. Fuzzing uses
        :data:`NOISE_CAMPAIGN_SEED`; a gate's Monte Carlo episode keeps its gate's seed, so
        the episode replays with the very noise it failed with.
    inputs : ndarray, shape (T, M, 5), optional
        The sensor's standard normals themselves (a rare-event estimate's failing input,
        ``replay.inputs``); they replace the seeded streams (``noise_seed`` is then unused).
    """

    scenario: Scenario
    noise: NoiseConfig = PERFECT
    noise_seed: int = 0
    tags: frozenset[str] = field(default_factory=frozenset)
    family: str = ""
    params: tuple[float, ...] = ()
    campaign_seed: int = NOISE_CAMPAIGN_SEED
    inputs: np.ndarray | None = field(default=None, compare=False, repr=False)

    def with_scenario(self, scenario: Scenario) -> Case:
        """The same case with another scenario (tags recomputed)."""
        return replace(self, scenario=scenario, tags=corner_tags(scenario, self.noise))

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary (noise parameters, seed, tags, family point)."""
        return {
            "noise": self.noise.to_dict(),
            "noise_seed": self.noise_seed,
            "campaign_seed": self.campaign_seed,
            "tags": sorted(self.tags),
            "family": self.family,
            "params": list(self.params),
        }


# --------------------------------------------------------------------------------------
# Sensors and simulation of cases
# --------------------------------------------------------------------------------------


def case_sensor(
    noise: NoiseConfig, campaign_seed: int = NOISE_CAMPAIGN_SEED, inputs: np.ndarray | None = None
):
    """The sensor of a noise model: :class:`~avo_verify.simulator.PerfectSensor` for perfect
    sensing, else :class:`avo_verify.sensing.NoisySensor` with the campaign seed (pass the
    cases' ``noise_seed`` s as ``seeds``), or with given sensor normals ``inputs`` of shape
    ``(B, T, M, 5)``."""
    if noise.is_perfect:
        return PerfectSensor()

    if inputs is not None:
        return NoisySensor(noise, inputs=inputs)
    return NoisySensor(noise, seed=campaign_seed)


def simulate_case(case: Case, controller: Any, record: bool = False) -> SimResult:
    """Simulate one case (one episode) with a controller instance.

    Parameters
    ----------
    case : Case
    controller : Controller
        A batched controller (see :func:`avo_verify.registry.load_controller`).
    record : bool
        Keep the trajectory (needed by STL properties).
    """
    return simulate(
        Batch.from_scenarios([case.scenario]),
        controller,
        sensor=case_sensor(case.noise, case.campaign_seed),
        seeds=np.array([case.noise_seed], dtype=np.int64),
        record=record,
    )


# --------------------------------------------------------------------------------------
# Corner-case inspection
# --------------------------------------------------------------------------------------


def _straight_line_cpa(sc: Scenario, o: Obstacle) -> tuple[float, float]:
    """TCPA (s) and DCPA (m) of an obstacle against the rover's initial velocity."""

    h = sc.rover.heading
    vx, vy = o.velocity
    dx = o.position[0] - sc.rover.position[0]
    dy = o.position[1] - sc.rover.position[1]
    return cpa_xy(dx, dy, vx - sc.rover.speed * math.cos(h), vy - sc.rover.speed * math.sin(h))


def corner_tags(scenario: Scenario, noise: NoiseConfig = PERFECT) -> frozenset[str]:
    """The corner cases of :data:`CORNER_CASES` that a scenario (and noise) contains.

    Parameters
    ----------
    scenario : Scenario
    noise : NoiseConfig
        The sensor model of the case.

    Returns
    -------
    frozenset of str
        Tags from :data:`CORNER_CASES`.
    """
    tags: set[str] = set()
    r = scenario.rover
    rv = (r.speed * math.cos(r.heading), r.speed * math.sin(r.heading))
    dt = scenario.sim.dt
    states = [(o.position, o.velocity) for o in scenario.obstacles]
    for o in scenario.obstacles:
        if o.velocity == rv:
            tags.add(ZERO_RELATIVE_VELOCITY)
        if o.speed > r.speed:
            tags.add(FASTER_OBSTACLE)
        tcpa, dcpa = _straight_line_cpa(scenario, o)
        frac = (tcpa / dt) % 1.0
        if 0.0 < tcpa < scenario.sim.t_max and dcpa < scenario.safety.min_separation:
            if 0.25 <= frac <= 0.75:
                tags.add(BETWEEN_SAMPLES)
    if len(set(states)) < len(states):
        tags.add(COINCIDENT)
    los = math.atan2(
        scenario.goal.position[1] - r.position[1], scenario.goal.position[0] - r.position[0]
    )
    if abs(abs(float(wrap_angle(r.heading - los))) - math.pi) <= 1e-12:
        tags.add(HEADING_PI)
    if noise.detection_probability < 1.0 and scenario.obstacles:
        tags.add(DROPOUTS)
    return frozenset(tags)


def _tagged(case: Case) -> Case:
    for tag in sorted(case.tags):
        event(f"corner: {tag}")
    if not case.tags:
        event("corner: none")
    return case


# --------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------


def noise_configs(dropouts: bool = True) -> st.SearchStrategy[NoiseConfig]:
    """Sensor models: Cartesian noise 0-0.5 m and, with ``dropouts``, detection
    probability 0.3-1 (perfect sensing included)."""
    prob = st.floats(0.3, 1.0) if dropouts else st.just(1.0)
    return st.builds(
        lambda s, p: NoiseConfig(position_sigma=s, detection_probability=p),
        st.one_of(st.just(0.0), st.floats(0.0, 0.5)),
        st.one_of(st.just(1.0), prob),
    )


_SPEED = ROVER_SPEED


def _rover(heading_deg: float) -> Rover:
    return Rover(position=(0.0, 0.0), heading_deg=heading_deg, speed=_SPEED, c=0.5, radius=1.5)


@st.composite
def _scratch(draw: st.DrawFn, max_obstacles: int, corner: str | None) -> Case:
    dist = draw(st.floats(15.0, 40.0))  # goal distance (m)
    if corner == HEADING_PI:
        # the goal on an axis and the heading exactly opposite: the difference is pi exactly
        axis = draw(
            st.sampled_from(
                [(1.0, 0.0, 180.0), (-1.0, 0.0, 0.0), (0.0, 1.0, -90.0), (0.0, -1.0, 90.0)]
            )
        )
        goal = (axis[0] * dist, axis[1] * dist)
        heading = axis[2]
    else:
        bearing = draw(st.floats(-180.0, 180.0))  # goal bearing (deg)
        b = math.radians(bearing)
        goal = (dist * math.cos(b), dist * math.sin(b))
        heading = draw(st.one_of(st.just(bearing), st.floats(-180.0, 180.0)))  # heading (deg)
    gb = math.atan2(goal[1], goal[0])
    n_min = 2 if corner == COINCIDENT else (1 if corner else 0)
    n = draw(st.integers(n_min, max(max_obstacles, n_min)))  # obstacles
    obstacles = []
    for _ in range(n):
        f = draw(st.floats(0.25, 0.9))  # along the way to the goal
        lateral = draw(st.floats(-15.0, 15.0))
        px = f * goal[0] - lateral * math.sin(gb)
        py = f * goal[1] + lateral * math.cos(gb)
        obstacles.append(
            Obstacle(
                position=(px, py),
                heading_deg=draw(st.floats(-180.0, 180.0)),
                speed=draw(st.floats(0.0, 2.0 * OBSTACLE_SPEED)),
                radius=draw(st.sampled_from([0.5, 1.0, 2.0])),
            )
        )
    rv_heading = heading
    if corner == ZERO_RELATIVE_VELOCITY:
        obstacles[0] = replace(obstacles[0], heading_deg=rv_heading, speed=_SPEED)
    elif corner == FASTER_OBSTACLE:
        ratio = draw(st.floats(1.2, 3.0))  # speed ratio
        obstacles[0] = replace(obstacles[0], speed=ratio * _SPEED)
    elif corner == BETWEEN_SAMPLES:
        # a near head-on pass on the initial course whose closest approach is mid-step
        heading = math.degrees(gb)
        k = draw(st.integers(40, 200))  # step of the closest approach
        ratio = draw(st.floats(1.0, 3.0))  # speed ratio
        miss = draw(st.floats(0.0, 3.0))  # miss distance (m)
        t_star = (k + 0.5) * 1.0
        closing = (1.0 + ratio) * _SPEED
        ex, ey = math.cos(gb), math.sin(gb)
        # rover at t*: v t* along the course; obstacle there too, offset by `miss`
        px = ex * closing * t_star - ey * miss
        py = ey * closing * t_star + ex * miss
        obstacles[0] = Obstacle(
            position=(px, py), heading_deg=heading + 180.0, speed=ratio * _SPEED, radius=1.0
        )
    elif corner == COINCIDENT:
        obstacles[1] = obstacles[0]
    noise = PERFECT
    # sensing is drawn independently of the geometry (a dropout may meet any corner), and
    # always for the dropout corner
    if corner == DROPOUTS or draw(st.booleans()):  # noisy sensing
        noise = NoiseConfig(
            position_sigma=draw(st.floats(0.0, 0.3)),
            detection_probability=draw(st.floats(0.3, 0.95)),
        )
    t_max = math.ceil(1.6 * dist / _SPEED)
    sc = Scenario(
        rover=_rover(heading),
        goal=Goal(position=goal, radius=0.5),
        safety=Safety(min_separation=5.0),
        sim=SimSettings(dt=1.0, t_max=float(t_max)),
        name="scratch",
        description=f"drawn by properties.strategies.cases (corner: {corner or 'none'})",
    )
    obstacles = [o for o in obstacles if math.dist(o.position, (0.0, 0.0)) >= o.radius + 1.5]
    if corner == COINCIDENT and len(obstacles) < 2:
        obstacles = [obstacles[0], obstacles[0]] if obstacles else []
    sc = sc.with_obstacles(tuple(obstacles))
    seed = draw(st.integers(0, 2**31 - 1))  # noise seed
    return Case(sc, noise, seed, corner_tags(sc, noise))


def cases(max_obstacles: int = 4, corner_weight: float = 0.6) -> st.SearchStrategy[Case]:
    """Scenarios from scratch with the corner cases of :data:`CORNER_CASES` weighted in.

    Parameters
    ----------
    max_obstacles : int
        Most obstacles per scenario (>= 2 so that coincident obstacles can occur).
    corner_weight : float
        Probability (0-1) that a draw plants one of the corner cases (each equally likely);
        the rest are plain random scenarios (which may contain corner cases by chance).

    Returns
    -------
    SearchStrategy of Case
        Cases with perfect sensing except the dropout corner; each reports its corner tags
        with ``hypothesis.event``.
    """
    if max_obstacles < 2:
        raise ValueError("max_obstacles must be >= 2")
    if not 0.0 <= corner_weight <= 1.0:
        raise ValueError("corner_weight must be in [0, 1]")
    n_plain = (
        0
        if corner_weight == 1.0
        else max(1, round(len(CORNER_CASES) * (1.0 - corner_weight) / max(corner_weight, 1e-9)))
    )
    options: list[str | None] = [None] * n_plain + list(CORNER_CASES)
    if corner_weight == 0.0:
        options = [None]
    # a wide integer reduced modulo the options: closer to uniform than sampled_from under
    # Hypothesis' generation heuristics, and it still shrinks towards index 0 (no corner)
    choice = st.integers(0, 2**16 - 1).map(lambda i: options[i % len(options)])
    return choice.flatmap(lambda c: _scratch(max_obstacles, c)).map(_tagged)


def scenarios(max_obstacles: int = 4, corner_weight: float = 0.6) -> st.SearchStrategy[Scenario]:
    """The scenarios of :func:`cases` (noise dropped)."""
    return cases(max_obstacles, corner_weight).map(lambda c: c.scenario)


def family_cases(
    family: str | Family,
    noise: NoiseConfig | st.SearchStrategy[NoiseConfig] | None = None,
    subsets: bool = True,
) -> st.SearchStrategy[Case]:
    """Cases of a family: a point of its box and (optionally) a subset of its obstacles.

    Parameters
    ----------
    family : str or Family
        The family (:func:`properties.families.get_family`).
    noise : NoiseConfig or strategy of NoiseConfig, optional
        Sensor model of the cases (default perfect sensing).
    subsets : bool
        Half of the draws keep a non-empty subset of the family's obstacles; Hypothesis
        shrinks towards fewer obstacles through it. The other half keep them all.

    Returns
    -------
    SearchStrategy of Case
        With ``family`` and ``params`` set; events report corner tags.
    """
    fam = get_family(family)
    params = st.tuples(*(st.floats(p.low, p.high) for p in fam.params))
    m = fam.n_obstacles
    everything = st.just(tuple(range(m)))
    if subsets and m > 1:
        some = st.lists(st.integers(0, m - 1), min_size=1, max_size=m, unique=True).map(
            lambda xs: tuple(sorted(xs))
        )
        keep = st.one_of(some, everything)
    else:
        keep = everything
    if noise is None:
        noise_st: st.SearchStrategy[NoiseConfig] = st.just(PERFECT)
    elif isinstance(noise, NoiseConfig):
        noise_st = st.just(noise)
    else:
        noise_st = noise

    def build(x: tuple[float, ...], kept: tuple[int, ...], nz: NoiseConfig, seed: int) -> Case:
        sc = fam.scenario(x)
        if len(kept) < m:
            sc = sc.with_obstacles(tuple(sc.obstacles[i] for i in kept))
        return Case(sc, nz, seed, corner_tags(sc, nz), fam.name, tuple(float(v) for v in x))

    return st.builds(build, params, keep, noise_st, st.integers(0, 2**31 - 1)).map(_tagged)
