"""Episodes as deterministic, batched functions of one standard-normal vector ``u``.

Layout of ``u`` (dimension :attr:`InputModel.dim`), in this order:

1. ``5 + 4 M`` perturbation normals (rover x, y, heading; goal x, y; per obstacle x, y,
   heading, speed), present when ``[perturb]`` has a positive sigma: the scenario is
   :func:`avo_verify.campaign.perturbed_by` ``(base, perturb, u[:5 + 4 M])``;
2. ``T M 5`` sensor normals (step, obstacle, then detection, range, bearing, x, y), present
   when the noise model is not perfect, with ``T = sim.n_steps`` the most steps an episode
   runs: :class:`avo_verify.sensing.NoisySensor` consumes them through its ``inputs``
   argument. Detection dropouts go through the normal CDF: the obstacle is detected when
   ``u < Phi^-1(detection_probability)``.

A campaign's episode ``i`` is ``g(u_i)`` with ``u_i`` = :meth:`InputModel.campaign_inputs`:
the perturbation block is the draw of the perturbation stream of ``SeedSequence([seed, i])``
that the campaign accepted, the sensor block the first ``T M 5`` normals of its sensor stream
(the campaign's draw order is unchanged, so no campaign number moves; a test compares).

Rejected perturbations
----------------------
A campaign rejects a perturbation that overlaps the rover with an obstacle at ``t = 0``,
gives an obstacle a negative speed or starts the rover inside the goal, and draws again: its
perturbation is the standard normal *truncated* to the accepted set ``A``. A fixed-dimension
``g`` cannot redraw, so here a rejected ``u`` is an invalid input: it is not simulated and
its robustness is ``+inf`` (never a failure). The estimators then estimate
``P(failure and A)`` under the untruncated normal, and :func:`acceptance_probability`
(crude Monte Carlo on the perturbation alone: no simulation, :data:`ACCEPTANCE_DRAWS` draws)
gives ``P(A)``; the campaign's failure probability is their ratio (``run.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..campaign import MAX_PERTURB_ATTEMPTS, PerturbConfig, perturbed_by
from ..registry import load_controller
from ..scenario import Scenario
from ..sensing import (
    DRAWS_PER_OBSTACLE,
    NoiseConfig,
    NoisySensor,
    perturb_seed_sequence,
    sensor_normals,
)
from ..simulator import Batch, SimResult, simulate

__all__ = [
    "ACCEPTANCE_DRAWS",
    "BASIC_PROPERTIES",
    "InputModel",
    "Robustness",
    "acceptance_probability",
    "basic_robustness",
]

Robustness = Callable[[SimResult], np.ndarray]
"""A property's robustness of every episode of a simulation (m; < 0 is a failure)."""

ACCEPTANCE_DRAWS = 2**20
"""Perturbation draws of :func:`acceptance_probability`."""

BASIC_PROPERTIES = ("min_separation", "no_collision", "reach_goal")
"""Properties this layer computes itself (the CLI resolves the others through ``properties``)."""


def basic_robustness(name: str) -> Robustness:
    """Robustness of a basic property from the simulator's metrics (as
    :func:`avo_verify.runner.basic_properties`: min separation minus ``C_s``; the smallest
    per-obstacle separation minus the radii; goal radius minus the closest goal distance).

    Raises
    ------
    KeyError
        For a name not in :data:`BASIC_PROPERTIES`.
    """

    def min_separation(r: SimResult) -> np.ndarray:
        return np.asarray(r.metrics["min_separation"]) - r.batch.safety_distance

    def no_collision(r: SimResult) -> np.ndarray:
        per = np.asarray(r.metrics["per_obstacle_min_separation"])
        radii = r.batch.rover_radius[:, None] + r.batch.obstacle_radii
        return (per - radii).min(axis=1) if per.shape[1] else np.full(per.shape[0], np.inf)

    def reach_goal(r: SimResult) -> np.ndarray:
        return r.batch.goal_radius - np.asarray(r.metrics["goal_distance_min"])

    table = {f.__name__: f for f in (min_separation, no_collision, reach_goal)}
    return table[name]


@dataclass
class InputModel:
    """``u -> robustness`` for one method, scenario, perturbation and noise model.

    Parameters
    ----------
    scenario : Scenario
        The base scenario.
    method : str
        Controller name or ``package.module:attribute``.
    noise : NoiseConfig
    perturb : PerturbConfig
    robustness : callable
        ``SimResult -> (B,)`` robustness (NaN read as ``+inf``).
    needs_trajectory : bool
        Record trajectories (STL properties need them).
    chunk : int
        Episodes per batched ``simulate`` call (memory bound).
    executor : Executor, optional
        The toolkit's executor (:class:`avo_verify.campaign.Executor`): a call is cut into
        one task per worker (at most ``chunk`` rows each) run there; the numbers do not depend
        on it (each row is a deterministic episode). Its tasks rebuild the model from
        ``property_ref``.
    property_ref : tuple, optional
        ``(resolver, name)``, a picklable module-level ``resolver(name) -> (robustness,
        needs_trajectory)``, for the executor's workers (default: the basic property of
        ``robustness``' name).

    Attributes
    ----------
    simulations : int
        Episodes simulated so far (rejected inputs are not simulated and not counted).
    """

    scenario: Scenario
    method: str
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    robustness: Robustness = field(default_factory=lambda: basic_robustness("min_separation"))
    needs_trajectory: bool = False
    chunk: int = 4096
    executor: Any = None
    property_ref: tuple[Callable[[str], tuple[Robustness, bool]], str] | None = None
    simulations: int = 0

    def __post_init__(self) -> None:
        self._controller = load_controller(self.method)

    @property
    def n_perturb(self) -> int:
        """Perturbation dimensions (0 without ``[perturb]``)."""
        return 0 if self.perturb.is_zero else 5 + 4 * self.scenario.n_obstacles

    @property
    def n_steps(self) -> int:
        """Steps of sensor noise in ``u`` (the scenario's ``sim.n_steps``)."""
        return int(self.scenario.sim.n_steps)

    @property
    def n_sensor(self) -> int:
        """Sensor dimensions (0 for perfect sensing)."""
        if self.noise.is_perfect:
            return 0
        return self.n_steps * self.scenario.n_obstacles * DRAWS_PER_OBSTACLE

    @property
    def dim(self) -> int:
        """Dimension of ``u``."""
        return self.n_perturb + self.n_sensor

    def scenario_of(self, u: np.ndarray) -> Scenario | None:
        """The scenario of one input (None when the perturbation is rejected)."""
        if not self.n_perturb:
            return self.scenario
        return perturbed_by(self.scenario, self.perturb, np.asarray(u[: self.n_perturb]))

    def sensor_inputs(self, u: np.ndarray) -> np.ndarray | None:
        """The sensor block of inputs ``(..., dim)`` as ``(..., T, M, 5)`` (None if perfect)."""
        if not self.n_sensor:
            return None
        u = np.asarray(u, dtype=float)
        shape = (self.n_steps, self.scenario.n_obstacles, DRAWS_PER_OBSTACLE)
        return u[..., self.n_perturb :].reshape(*u.shape[:-1], *shape)

    def campaign_inputs(self, seed: int, episode: int) -> np.ndarray:
        """``u_i`` of campaign episode ``episode`` (see the module docstring), shape (dim,)."""
        parts = []
        if self.n_perturb:
            rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(seed, episode)))
            for _ in range(MAX_PERTURB_ATTEMPTS):  # the campaign's own loop
                n = rng.standard_normal(self.n_perturb)
                if perturbed_by(self.scenario, self.perturb, n) is not None:
                    parts.append(n)
                    break
            else:
                raise ValueError(f"{MAX_PERTURB_ATTEMPTS} perturbations in a row rejected")
        if self.n_sensor:
            m = self.scenario.n_obstacles
            parts.append(sensor_normals(seed, episode, self.n_steps, m).ravel())
        return np.concatenate(parts) if parts else np.zeros(0)

    def simulate(self, u: np.ndarray) -> tuple[np.ndarray, SimResult | None]:
        """Simulate inputs ``u`` of shape ``(n, dim)`` (one batch; rejected rows skipped).

        Returns
        -------
        robustness : ndarray, shape (n,)
            ``+inf`` for rejected inputs and NaN robustness.
        result : SimResult or None
            The simulation of the accepted rows (None if none).
        """
        u = np.atleast_2d(np.asarray(u, dtype=float))
        if u.shape[1] != self.dim:
            raise ValueError(f"inputs must have {self.dim} columns, got {u.shape[1]}")
        scenarios = [self.scenario_of(row) for row in u]
        ok = np.array([s is not None for s in scenarios], dtype=bool)
        rob = np.full(len(u), np.inf)
        if not ok.any():
            return rob, None
        batch = Batch.from_scenarios([s for s in scenarios if s is not None])
        inputs = self.sensor_inputs(u[ok])
        sensor = None if inputs is None else NoisySensor(self.noise, inputs=inputs)
        result = simulate(batch, self._controller, sensor=sensor, record=self.needs_trajectory)
        self.simulations += int(ok.sum())
        r = np.asarray(self.robustness(result), dtype=float)
        rob[ok] = np.where(np.isnan(r), np.inf, r)
        return rob, result

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Robustness of inputs ``(n, dim)``, simulated in chunks of :attr:`chunk`."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        out = np.empty(len(u))
        ex = self.executor
        if ex is not None and ex.kind != "serial" and ex.parallelism > 1 and len(u) > 1:
            ref = self.property_ref or (_basic_pair, self.robustness.__name__)
            head = (self.scenario, self.method, self.noise, self.perturb, ref)
            rows = min(self.chunk, -(-len(u) // ex.parallelism))
            tasks = [(*head, u[s : s + rows]) for s in range(0, len(u), rows)]
            for k, (rob, n) in enumerate(ex.map(_evaluate_rows, tasks)):
                out[k * rows : (k + 1) * rows] = rob
                self.simulations += n
            return out
        for s in range(0, len(u), self.chunk):
            out[s : s + self.chunk] = self.simulate(u[s : s + self.chunk])[0]
        return out


def _basic_pair(name: str) -> tuple[Robustness, bool]:
    return basic_robustness(name), False


def _evaluate_rows(
    scenario: Scenario,
    method: str,
    noise: NoiseConfig,
    perturb: PerturbConfig,
    ref: tuple[Callable[[str], tuple[Robustness, bool]], str],
    u: np.ndarray,
) -> tuple[np.ndarray, int]:
    """An executor task: robustness of rows ``u`` and the episodes simulated."""
    robustness, needs_traj = ref[0](ref[1])
    model = InputModel(scenario, method, noise, perturb, robustness, needs_traj)
    rob = model(u)
    return rob, model.simulations


def acceptance_probability(
    model: InputModel, seed: int, draws: int = ACCEPTANCE_DRAWS
) -> tuple[float, float]:
    """``P(A)``, the probability that a perturbation draw is accepted, and its CoV.

    Crude Monte Carlo over ``draws`` perturbation vectors (vectorised re-statement of the
    rule of :func:`avo_verify.campaign.perturbed_by`; no simulation). Exactly ``(1, 0)``
    without a perturbation, or when its sigmas cannot produce a rejection.
    """
    if not model.n_perturb:
        return 1.0, 0.0
    sc, p = model.scenario, model.perturb
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x41CCE97]))
    n = rng.standard_normal((int(draws), model.n_perturb))
    rx = sc.rover.position[0] + p.rover_position_sigma * n[:, 0]
    ry = sc.rover.position[1] + p.rover_position_sigma * n[:, 1]
    gx = sc.goal.position[0] + p.goal_position_sigma * n[:, 3]
    gy = sc.goal.position[1] + p.goal_position_sigma * n[:, 4]
    ok = np.hypot(gx - rx, gy - ry) > sc.goal.radius
    for j, o in enumerate(sc.obstacles):
        q = n[:, 5 + 4 * j : 9 + 4 * j]
        ox = o.position[0] + p.obstacle_position_sigma * q[:, 0]
        oy = o.position[1] + p.obstacle_position_sigma * q[:, 1]
        ok &= o.speed + p.obstacle_speed_sigma * q[:, 3] >= 0.0
        ok &= np.hypot(ox - rx, oy - ry) >= o.radius + sc.rover.radius
    a = float(ok.mean())
    if a == 0.0:
        return 0.0, math.inf
    return a, math.sqrt((1.0 - a) / (a * draws))
