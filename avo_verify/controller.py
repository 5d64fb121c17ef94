"""The batched Controller protocol (a contract).

One call serves ``B`` episodes at once. A controller receives an :class:`Observation` and
returns a :class:`ControlOutput`. It sees obstacle *estimates* (with covariances and a
visibility mask), never the true states the physics and the metrics use.

Lifecycle: the simulator calls ``reset(n_episodes, seed)`` once before the first step of a
batch, then ``act(obs)`` once per step. A controller keeps whatever per-episode state it needs
(previous desired heading, chosen side, warm starts) in arrays of length ``B``. The
observation's arrays are read-only (writing raises) and are the controller's to keep: the
simulator hands over copies of its state, not views that change after the step.

A user who wants to write one episode at a time implements ``act(obs) -> float`` on an
:class:`EpisodeObservation` and wraps it in :class:`PerEpisode`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "MODE_AVOID",
    "MODE_TARGET",
    "ControlOutput",
    "Controller",
    "ControllerError",
    "EpisodeObservation",
    "Observation",
    "PerEpisode",
    "checked_command",
]


class ControllerError(RuntimeError):
    """A controller returned something unusable (wrong shape, NaN) or raised."""


def checked_command(value: Any, b: int, active: np.ndarray, name: str, what: str) -> np.ndarray:
    """A controller's per-episode command ``what`` (``tau``, ``speed``) as a float array of
    shape ``(b,)``, finite on every ``active`` episode.

    Raises
    ------
    ControllerError
        A wrong shape, or a non-finite value on an active episode (which it names).
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != (b,):
        raise ControllerError(
            f"controller {name!r} returned {what} of shape {arr.shape}, expected ({b},)"
        )
    bad = active & ~np.isfinite(arr)
    if bad.any():
        raise ControllerError(
            f"controller {name!r} returned a non-finite {what} for episode "
            f"{int(np.flatnonzero(bad)[0])}"
        )
    return arr


MODE_TARGET = 0
"""Mode code: target reaching (LOS law)."""
MODE_AVOID = 1
"""Mode code: collision avoidance."""


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one step, batched over ``B`` episodes and ``M`` obstacles.

    Attributes
    ----------
    t : float
        Time (s).
    dt : float
        Control step (s); the command is held over ``[t, t + dt)``.
    rover : ndarray, shape (B, 3)
        Rover states ``(x, y, psi)`` (m, m, rad; ``psi`` unwrapped, a real number).
    goal : ndarray, shape (B, 2)
        Waypoints (m).
    goal_radius : ndarray, shape (B,)
        Radius within which the waypoint counts as reached (m).
    obstacles : ndarray, shape (B, M, 4)
        Obstacle estimates ``(x, y, vx, vy)`` (m, m/s). Rows where ``visible`` is False carry
        no information (they may be NaN).
    covariances : ndarray, shape (B, M, 4, 4)
        Estimate covariances (m^2, m^2/s, m^2/s^2); zeros for perfect sensing.
    visible : ndarray of bool, shape (B, M)
        Whether an estimate exists for the obstacle.
    obstacle_radii : ndarray, shape (B, M)
        Obstacle radii (m).
    rover_radius : ndarray, shape (B,)
        Rover radius (m).
    speed : ndarray, shape (B,)
        The rover's constant speed (m/s); for a rover that can brake, its current speed.
    c : ndarray, shape (B,)
        The heading rate constant (1/s).
    omega_max : ndarray, shape (B,)
        Turn-rate bound (rad/s), ``inf`` where the scenario sets none.
    safety_distance : ndarray, shape (B,)
        The scenario's safety distance ``C_s`` (m), centre to centre.
    active : ndarray of bool, shape (B,)
        Episodes still running; commands for the others are ignored.
    max_speed, accel_max : ndarray, shape (B,), or None
        For a rover that can brake (``rover.model = "unicycle"``): its top speed (m/s) and
        acceleration bound (m/s^2); None for the paper's constant-speed rover. A controller
        that commands speeds (:attr:`ControlOutput.speed`) uses them when they are given.
    """

    t: float
    dt: float
    rover: np.ndarray
    goal: np.ndarray
    goal_radius: np.ndarray
    obstacles: np.ndarray
    covariances: np.ndarray
    visible: np.ndarray
    obstacle_radii: np.ndarray
    rover_radius: np.ndarray
    speed: np.ndarray
    c: np.ndarray
    omega_max: np.ndarray
    safety_distance: np.ndarray
    active: np.ndarray
    max_speed: np.ndarray | None = None
    accel_max: np.ndarray | None = None

    @property
    def n_episodes(self) -> int:
        """Batch size B."""
        return self.rover.shape[0]

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles M."""
        return self.obstacles.shape[1]

    def episode(self, b: int) -> EpisodeObservation:
        """The observation of episode ``b`` alone (copies, so a user cannot mutate ours)."""
        return EpisodeObservation(
            t=float(self.t),
            dt=float(self.dt),
            rover=self.rover[b].copy(),
            speed=float(self.speed[b]),
            c=float(self.c[b]),
            rover_radius=float(self.rover_radius[b]),
            goal=self.goal[b].copy(),
            obstacles=self.obstacles[b].copy(),
            covariances=self.covariances[b].copy(),
            obstacle_radii=self.obstacle_radii[b].copy(),
            visible=self.visible[b].copy(),
            safety_distance=float(self.safety_distance[b]),
            omega_max=float(self.omega_max[b]),
        )


@dataclass(frozen=True)
class EpisodeObservation:
    """One episode's observation, for per-episode controllers (units as in :class:`Observation`).

    ``rover`` is ``(x, y, psi)``; ``obstacles`` is ``(M, 4)`` estimates ``(x, y, vx, vy)``;
    ``visible`` is ``(M,)`` bools; the return value of a per-episode controller is ``tau`` (rad).
    """

    t: float
    dt: float
    rover: np.ndarray
    speed: float
    c: float
    rover_radius: float
    goal: np.ndarray
    obstacles: np.ndarray
    covariances: np.ndarray
    obstacle_radii: np.ndarray
    visible: np.ndarray
    safety_distance: float
    omega_max: float


@dataclass
class ControlOutput:
    """A controller's answer for one step.

    Attributes
    ----------
    tau : ndarray, shape (B,)
        Heading commands (rad), held over the step.
    mode : ndarray of int8, shape (B,)
        :data:`MODE_TARGET` or :data:`MODE_AVOID` (controllers without modes report target
        reaching when they follow the LOS law unmodified and avoidance otherwise).
    info : mapping of str to ndarray (B,)
        Diagnostics. Recognised keys, counted per episode by the simulator:
        ``solver_failed`` (bool), ``fallback`` (bool), ``slack_used`` (bool).
    speed : ndarray, shape (B,), optional
        Speed commands (m/s), held over the step, for a rover that can brake
        (``rover.model = "unicycle"``, :mod:`avo_verify.unicycle`): its speed moves towards
        ``clip(speed, 0, max_speed)`` at the acceleration bound. None (the default, and every
        controller written for the paper's rover) keeps the current speed. Ignored by the
        paper's constant-speed rover.
    """

    tau: np.ndarray
    mode: np.ndarray
    info: Mapping[str, np.ndarray] = field(default_factory=dict)
    speed: np.ndarray | None = None


@runtime_checkable
class Controller(Protocol):
    """A batched controller.

    Attributes
    ----------
    name : str
        The name reports show.
    """

    name: str

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        """Forget all per-episode state and prepare for ``n_episodes`` episodes.

        ``seed`` is what the simulator was given: per-episode seeds of shape ``(B,)`` (a
        campaign passes episode indices) or None. A controller that draws random numbers
        must derive episode ``b``'s stream from ``seed[b]`` alone, so its results do not
        depend on which batch an episode ran in.
        """

    def act(self, obs: Observation) -> ControlOutput:
        """Heading commands for every episode of the batch."""

    def describe(self) -> dict[str, Any]:
        """Every parameter that changes behaviour (reports print it)."""


class PerEpisode:
    """Adapter: a per-episode policy ``f(EpisodeObservation) -> tau`` as a batched Controller.

    It loops over the active episodes in Python, so it is slow for large batches; built-in
    controllers are batched instead.

    Parameters
    ----------
    policy : callable
        ``policy(obs) -> float``, the heading command (rad).
    name : str
        Name for reports.
    factory : callable, optional
        Builds a fresh policy per episode on :meth:`reset` (for stateful per-episode
        controllers); when given, ``policy`` is ignored and one instance serves each episode.
    """

    def __init__(
        self,
        policy: Callable[[EpisodeObservation], float] | None = None,
        name: str = "per-episode",
        factory: Callable[[], Callable[[EpisodeObservation], float]] | None = None,
    ) -> None:
        if policy is None and factory is None:
            raise ValueError("PerEpisode needs a policy or a factory")
        self.name = name
        self._policy = policy
        self._factory = factory
        self._policies: list[Callable[[EpisodeObservation], float]] = []

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        if self._factory is not None:
            self._policies = [self._factory() for _ in range(n_episodes)]
        else:
            assert self._policy is not None
            self._policies = [self._policy] * n_episodes

    def act(self, obs: Observation) -> ControlOutput:
        tau = np.array(obs.rover[:, 2], dtype=float, copy=True)
        for b in np.flatnonzero(obs.active):
            value = self._policies[b](obs.episode(int(b)))
            arr = np.asarray(value)
            if arr.shape != () or not np.issubdtype(arr.dtype, np.number):
                raise ControllerError(
                    f"controller {self.name!r} returned {value!r} (expected one float, tau in rad)"
                )
            if not np.isfinite(arr):
                raise ControllerError(
                    f"controller {self.name!r} returned a non-finite tau {value!r}"
                )
            tau[b] = float(arr)
        return ControlOutput(tau=tau, mode=np.zeros(obs.n_episodes, dtype=np.int8))

    def describe(self) -> dict[str, Any]:
        return {"adapter": "per-episode"}
