"""The batched, fixed-step simulator.

One call runs ``B`` episodes with ``M`` obstacles each as arrays (no Python loop over
episodes). Every step: the sensor turns true obstacle states into estimates, the controller
answers with held heading commands, the rover is advanced exactly (:mod:`avo_verify.model`),
the obstacles move at constant velocity, and the metrics are updated from the true motion.

Continuous-time separation
--------------------------
Over one step the relative position of an obstacle is taken as the straight segment between
the two samples and its minimum is found in closed form (:func:`geometry.segment_closest`), so
a pass between samples is not missed. The obstacle's motion is exactly linear; the rover's
arc deviates from its chord by about the sagitta ``v dt |dpsi| / 8`` (``dpsi`` the step's
heading change), which bounds the error of the reported minimum. For the paper's rover
(``v = 0.0444 m/s``, ``dt = 1 s``, ``c = 0.5 1/s``) the built-ins turn up to 1.54 rad in one
step (``avo-paper`` in ``converging``; 1.24 rad for every method in the first step of
``goal-behind``, 0.62 rad for ``avo`` elsewhere): 8.5 mm, 6.9 mm and 3.4 mm. The exact
deviation of the integrated arc from its chord at those turns is 8.1, 6.6 and 3.4 mm.

Episodes end at the goal (entering the goal circle, located on the step's chord to a fraction
of a step) or at their ``t_max``; an ended episode is frozen and its metrics stop changing.

Metrics (per episode; every value computed from the simulated motion)
---------------------------------------------------------------------
``min_separation`` (m, centre to centre, continuous minimum), ``min_separation_time`` (s),
``min_separation_obstacle`` (index), ``collided`` (some obstacle closer than the sum of the
radii), ``violated`` (closer than the safety distance), ``reached_goal``, ``time_to_goal``
(s, NaN when not reached), ``path_length`` (m, sum of step chords up to the goal entry),
``path_efficiency`` (straight-line distance to the goal circle over the path length, NaN when
not reached), ``mode_switches``, ``max_turn_rate`` (rad/s), ``control_effort`` (integral of
``psi'^2``, rad^2/s), ``steps``, ``goal_distance_min`` (m, continuous), and the diagnostic
counts ``solver_failures``, ``fallback_steps``, ``slack_steps``. Without obstacles
``min_separation`` is ``+inf``, ``min_separation_time`` NaN and ``min_separation_obstacle`` -1
(JSON writers turn both non-finite values into ``null``).

Wall-clock metrics end in ``_wall``: ``step_compute_us_median_wall`` and
``step_compute_us_p99_wall`` are the median and 99th percentile, over the steps an episode
ran, of the controller's ``act`` time for that step divided by the number of active episodes
(for a batch of one, exactly the per-step compute time).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ._jit import kernel
from .controller import Controller, ControllerError, ControlOutput, Observation
from .geometry import segment_closest_xy
from .model import rover_step_xy
from .scenario import Scenario

__all__ = [
    "METRIC_NAMES",
    "WALL_METRIC_NAMES",
    "Batch",
    "ControllerError",
    "PerfectSensor",
    "Sensor",
    "SimResult",
    "Trajectory",
    "simulate",
]

METRIC_NAMES: tuple[str, ...] = (
    "min_separation",
    "min_separation_time",
    "min_separation_obstacle",
    "collided",
    "violated",
    "reached_goal",
    "time_to_goal",
    "path_length",
    "path_efficiency",
    "mode_switches",
    "max_turn_rate",
    "control_effort",
    "steps",
    "goal_distance_min",
    "solver_failures",
    "fallback_steps",
    "slack_steps",
)
"""Deterministic per-episode metrics: the same seed gives the same values everywhere."""

WALL_METRIC_NAMES: tuple[str, ...] = ("step_compute_us_median_wall", "step_compute_us_p99_wall")
"""Wall-clock metrics (machine-dependent): the controller's compute time per step, in us."""


@dataclass(frozen=True)
class Batch:
    """Per-episode parameters of a batch, as arrays (units as in :class:`Observation`).

    All episodes share ``dt`` and the number of obstacles ``M``; everything else may differ
    per episode (campaigns perturb scenarios).
    """

    rover0: np.ndarray  # (B, 3)
    speed: np.ndarray  # (B,)
    c: np.ndarray  # (B,)
    omega_max: np.ndarray  # (B,)
    rover_radius: np.ndarray  # (B,)
    goal: np.ndarray  # (B, 2)
    goal_radius: np.ndarray  # (B,)
    obstacles0: np.ndarray  # (B, M, 4)
    obstacle_radii: np.ndarray  # (B, M)
    safety_distance: np.ndarray  # (B,)
    n_steps: np.ndarray  # (B,) int
    dt: float

    def __post_init__(self) -> None:
        # the compiled kernels want contiguous float64 (and int64 steps)
        for name, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                dtype = np.int64 if name == "n_steps" else np.float64
                object.__setattr__(self, name, np.ascontiguousarray(value, dtype=dtype))
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def size(self) -> int:
        """Batch size B."""
        return self.rover0.shape[0]

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles M."""
        return self.obstacles0.shape[1]

    @classmethod
    def from_scenarios(cls, scenarios: Sequence[Scenario]) -> Batch:
        """A batch with one episode per scenario (same ``dt`` and ``M`` required)."""
        if not scenarios:
            raise ValueError("a batch needs at least one scenario")
        dts = {s.sim.dt for s in scenarios}
        ms = {s.n_obstacles for s in scenarios}
        if len(dts) != 1 or len(ms) != 1:
            raise ValueError("scenarios of one batch must share sim.dt and the obstacle count")
        m = ms.pop()
        return cls(
            rover0=np.array([[*s.rover.position, s.rover.heading] for s in scenarios]),
            speed=np.array([s.rover.speed for s in scenarios]),
            c=np.array([s.rover.c for s in scenarios]),
            omega_max=np.array(
                [np.inf if s.rover.omega_max is None else s.rover.omega_max for s in scenarios]
            ),
            rover_radius=np.array([s.rover.radius for s in scenarios]),
            goal=np.array([s.goal.position for s in scenarios], dtype=float),
            goal_radius=np.array([s.goal.radius for s in scenarios]),
            obstacles0=np.stack([s.obstacle_states() for s in scenarios]).reshape(
                len(scenarios), m, 4
            ),
            obstacle_radii=np.array(
                [[o.radius for o in s.obstacles] for s in scenarios], dtype=float
            ).reshape(len(scenarios), m),
            safety_distance=np.array([s.safety.min_separation for s in scenarios]),
            n_steps=np.array([s.sim.n_steps for s in scenarios], dtype=np.int64),
            dt=dts.pop(),
        )

    @classmethod
    def repeat(cls, scenario: Scenario, n: int) -> Batch:
        """``n`` identical episodes of one scenario."""
        one = cls.from_scenarios([scenario])
        return cls(
            **{
                k: (np.repeat(v, n, axis=0) if isinstance(v, np.ndarray) else v)
                for k, v in one.__dict__.items()
            }
        )


class Sensor(Protocol):
    """Turns true obstacle states into what the controller sees."""

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        """Prepare for a batch (``seeds``: one integer per episode, or None)."""

    def observe(
        self, t: float, rover: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(estimates (B, M, 4), covariances (B, M, 4, 4), visible (B, M))``."""


class PerfectSensor:
    """Exact obstacle states, zero covariance, everything visible."""

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        b, m = batch.size, batch.n_obstacles
        self._cov = _readonly(np.zeros((b, m, 4, 4)))
        self._visible = _readonly(np.ones((b, m), dtype=bool))

    def observe(
        self, t: float, rover: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return obstacles, self._cov, self._visible


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass
class Trajectory:
    """Recorded samples, episode-major. Row ``k`` is time ``t[k] = k dt``.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times (s).
    rover : ndarray, shape (B, T, 3)
        ``(x, y, psi)`` (m, m, rad).
    tau : ndarray, shape (B, T)
        The command applied from ``t[k]`` (rad); NaN on the last row and after the end.
    mode : ndarray of int8, shape (B, T)
        The controller's mode from ``t[k]`` (-1 after the end).
    obstacles : ndarray, shape (B, T, M, 4)
        True obstacle states.
    estimates : ndarray, shape (B, T, M, 4)
        What the controller saw at ``t[k]`` (NaN on the last row).
    active : ndarray of bool, shape (B, T)
        True on the samples an episode reached while running (its last sample included).
    """

    t: np.ndarray
    rover: np.ndarray
    tau: np.ndarray
    mode: np.ndarray
    obstacles: np.ndarray
    estimates: np.ndarray
    active: np.ndarray


@dataclass
class SimResult:
    """Per-episode metrics ``(B,)`` by name and, when recorded, the trajectory."""

    metrics: dict[str, np.ndarray]
    trajectory: Trajectory | None
    batch: Batch
    info: dict[str, Any] = field(default_factory=dict)

    def episode_metrics(self, b: int) -> dict[str, Any]:
        """Metrics of episode ``b`` as JSON-ready Python values (NaN becomes None)."""
        out: dict[str, Any] = {}
        for k in METRIC_NAMES + WALL_METRIC_NAMES:
            v = self.metrics[k][b]
            if isinstance(v, np.bool_ | bool):
                out[k] = bool(v)
            elif np.issubdtype(type(v), np.integer):
                out[k] = int(v)
            else:
                out[k] = None if not np.isfinite(v) else float(v)
        return out


def _check_output(out: Any, b: int, active: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(out, ControlOutput):
        raise ControllerError(
            f"controller {name!r} returned {type(out).__name__}, not ControlOutput"
        )
    tau = np.asarray(out.tau, dtype=float)
    if tau.shape != (b,):
        raise ControllerError(
            f"controller {name!r} returned tau of shape {tau.shape}, expected ({b},)"
        )
    bad = active & ~np.isfinite(tau)
    if bad.any():
        raise ControllerError(
            f"controller {name!r} returned a non-finite tau for episode "
            f"{int(np.flatnonzero(bad)[0])}"
        )
    return tau


@kernel
def _advance(
    state,
    obstacles,
    tau,
    mode,
    prev_mode,
    first,
    active,
    speed,
    c,
    omega,
    goal,
    goal_radius,
    dt,
    t,
    per_obs_min,
    min_sep,
    min_sep_time,
    min_sep_obs,
    goal_min,
    path_length,
    max_turn,
    effort,
    mode_switches,
    steps,
    time_to_goal,
    arrive,
):  # pragma: no cover - compiled; tested through simulate()
    """One step of every active episode: exact rover step, obstacle step, goal entry on the
    chord, continuous separation over the step, metric updates. Mutates its arguments."""
    B, M = obstacles.shape[0], obstacles.shape[1]
    for b in range(B):
        arrive[b] = False
        if not active[b]:
            continue
        x0, y0 = state[b, 0], state[b, 1]
        x1, y1, p1, rate, eff = rover_step_xy(
            x0, y0, state[b, 2], tau[b], speed[b], c[b], omega[b], dt
        )
        cx, cy = x1 - x0, y1 - y0
        g0x, g0y = goal[b, 0] - x0, goal[b, 1] - y0
        _, dg = segment_closest_xy(g0x, g0y, goal[b, 0] - x1, goal[b, 1] - y1)
        goal_min[b] = min(goal_min[b], dg)
        s_end = 1.0
        if dg <= goal_radius[b]:
            # smallest s in [0, 1] with |g0 - s chord| = r
            arrive[b] = True
            a = cx * cx + cy * cy
            bq = -2.0 * (g0x * cx + g0y * cy)
            cq = g0x * g0x + g0y * g0y - goal_radius[b] * goal_radius[b]
            root = (-bq - math.sqrt(max(bq * bq - 4.0 * a * cq, 0.0))) / (2.0 * a) if a > 0 else 0.0
            s_end = min(max(root, 0.0), 1.0)
        for i in range(M):
            ox0, oy0 = obstacles[b, i, 0], obstacles[b, i, 1]
            ox1, oy1 = ox0 + obstacles[b, i, 2] * dt, oy0 + obstacles[b, i, 3] * dt
            d0x, d0y = ox0 - x0, oy0 - y0
            d1x, d1y = ox1 - x1, oy1 - y1
            s, _ = segment_closest_xy(d0x, d0y, d1x, d1y)
            s = min(s, s_end)
            ex, ey = d0x + (d1x - d0x) * s, d0y + (d1y - d0y) * s
            dist = math.sqrt(ex * ex + ey * ey)
            per_obs_min[b, i] = min(per_obs_min[b, i], dist)
            if dist < min_sep[b]:
                min_sep[b], min_sep_time[b], min_sep_obs[b] = dist, t + s * dt, i
            obstacles[b, i, 0], obstacles[b, i, 1] = ox1, oy1
        path_length[b] += math.sqrt(cx * cx + cy * cy) * s_end
        max_turn[b] = max(max_turn[b], rate)
        effort[b] += eff
        if not first and mode[b] != prev_mode[b]:
            mode_switches[b] += 1
        steps[b] += 1
        if arrive[b]:
            time_to_goal[b] = t + s_end * dt
        state[b, 0], state[b, 1], state[b, 2] = x1, y1, p1


def _compute_time_metrics(step_us: np.ndarray, steps: np.ndarray) -> dict[str, np.ndarray]:
    """Per-episode median and p99 of the per-step compute time (us) over its own steps."""
    med = np.full(steps.shape, np.nan)
    p99 = np.full(steps.shape, np.nan)
    for n in np.unique(steps[steps > 0]):
        lo, hi = np.percentile(step_us[:n], [50.0, 99.0])
        med[steps == n], p99[steps == n] = lo, hi
    return {"step_compute_us_median_wall": med, "step_compute_us_p99_wall": p99}


def simulate(
    batch: Batch | Scenario,
    controller: Controller,
    *,
    sensor: Sensor | None = None,
    seeds: np.ndarray | None = None,
    record: bool = False,
) -> SimResult:
    """Run a batch of episodes to the goal or ``t_max``.

    Parameters
    ----------
    batch : Batch or Scenario
        The episodes (a Scenario is one episode).
    controller : Controller
        Batched controller; reset here before the first step.
    sensor : Sensor, optional
        Defaults to :class:`PerfectSensor`.
    seeds : ndarray of int, shape (B,), optional
        Per-episode seeds handed to the sensor and the controller.
    record : bool
        Keep the full trajectory (memory ``~ B T (10 + 8 M)`` floats).

    Returns
    -------
    SimResult

    Raises
    ------
    ControllerError
        If the controller raises or returns an unusable command.
    """
    if isinstance(batch, Scenario):
        batch = Batch.from_scenarios([batch])
    sensor = sensor or PerfectSensor()
    B, M, dt = batch.size, batch.n_obstacles, batch.dt
    name = getattr(controller, "name", type(controller).__name__)
    sensor.reset(batch, seeds)
    try:
        controller.reset(B, None if seeds is None else np.asarray(seeds))
    except Exception as exc:  # surfaced to the user, never swallowed
        raise ControllerError(f"controller {name!r} failed in reset: {exc!r}") from exc

    state = batch.rover0.astype(float).copy()
    obstacles = batch.obstacles0.astype(float).copy()
    goal = batch.goal
    sum_radii = batch.rover_radius[:, None] + batch.obstacle_radii
    dist_goal0 = np.hypot(*(goal - state[:, :2]).T)
    active = dist_goal0 > batch.goal_radius

    # metrics
    d0 = np.hypot(*(obstacles[..., :2] - state[:, None, :2]).transpose(2, 0, 1))
    per_obs_min = d0.copy() if M else np.full((B, 0), np.inf)
    min_sep = per_obs_min.min(axis=1) if M else np.full(B, np.inf)
    min_sep_time = np.zeros(B) if M else np.full(B, np.nan)  # no obstacle: no such time
    min_sep_obs = (per_obs_min.argmin(axis=1) if M else np.full(B, -1)).astype(np.int64)
    reached = ~active
    time_to_goal = np.where(reached, 0.0, np.nan)
    path_length = np.zeros(B)
    mode_switches = np.zeros(B, dtype=np.int64)
    max_turn = np.zeros(B)
    effort = np.zeros(B)
    steps = np.zeros(B, dtype=np.int64)
    goal_min = dist_goal0.copy()
    counts = {k: np.zeros(B, dtype=np.int64) for k in ("solver_failed", "fallback", "slack_used")}
    prev_mode = np.zeros(B, dtype=np.int8)
    arrive = np.zeros(B, dtype=np.bool_)

    ro = dict(
        goal=_readonly(goal),
        goal_radius=_readonly(batch.goal_radius),
        obstacle_radii=_readonly(batch.obstacle_radii),
        rover_radius=_readonly(batch.rover_radius),
        speed=_readonly(batch.speed),
        c=_readonly(batch.c),
        omega_max=_readonly(batch.omega_max),
        safety_distance=_readonly(batch.safety_distance),
    )
    rec: dict[str, list[np.ndarray]] = {
        k: [] for k in ("rover", "tau", "mode", "obs", "est", "act")
    }

    n_max = int(batch.n_steps.max())
    step_us: list[float] = []
    k = 0
    for k in range(n_max):
        if not active.any():
            break
        t = k * dt
        est, cov, visible = sensor.observe(t, state, obstacles)
        obs = Observation(
            t=t,
            dt=dt,
            rover=_readonly(state.copy()),  # copies: a controller may keep them
            obstacles=_readonly(np.array(est, dtype=float)),
            covariances=cov,
            visible=visible,
            active=_readonly(active),
            **ro,
        )
        t_act = time.perf_counter()
        try:
            out = controller.act(obs)
        except ControllerError:
            raise
        except Exception as exc:
            raise ControllerError(f"controller {name!r} raised at t = {t:g} s: {exc!r}") from exc
        step_us.append((time.perf_counter() - t_act) * 1e6 / max(int(active.sum()), 1))
        tau = _check_output(out, B, active, name)
        tau = np.where(active, tau, state[:, 2])
        mode = np.ascontiguousarray(out.mode, dtype=np.int8)
        if mode.shape != (B,):
            raise ControllerError(f"controller {name!r} returned mode of shape {mode.shape}")
        for key in counts:
            flag = out.info.get(key)
            if flag is not None:
                counts[key] += (np.asarray(flag, dtype=bool) & active).astype(np.int64)

        if record:
            rec["rover"].append(state.copy())
            rec["tau"].append(np.where(active, tau, np.nan))
            rec["mode"].append(np.where(active, mode, -1).astype(np.int8))
            rec["obs"].append(obstacles.copy())
            rec["est"].append(np.where(active[:, None, None], est, np.nan))
            rec["act"].append(active.copy())
        _advance(
            state,
            obstacles,
            np.ascontiguousarray(tau),
            mode,
            prev_mode,
            k == 0,
            active,
            batch.speed,
            batch.c,
            batch.omega_max,
            goal,
            batch.goal_radius,
            dt,
            t,
            per_obs_min,
            min_sep,
            min_sep_time,
            min_sep_obs,
            goal_min,
            path_length,
            max_turn,
            effort,
            mode_switches,
            steps,
            time_to_goal,
            arrive,
        )
        reached |= arrive
        prev_mode = mode
        active = active & ~arrive & (k + 1 < batch.n_steps)

    trajectory = None
    if record:
        run = np.stack(rec["act"], axis=1) if rec["act"] else np.zeros((B, 0), dtype=bool)
        rec["rover"].append(state.copy())
        rec["tau"].append(np.full(B, np.nan))
        rec["mode"].append(np.full(B, -1, dtype=np.int8))
        rec["obs"].append(obstacles.copy())
        rec["est"].append(np.full((B, M, 4), np.nan))
        # sample k is active when the episode ran the step starting or ending there
        act = np.zeros((B, run.shape[1] + 1), dtype=bool)
        act[:, :-1] |= run
        act[:, 1:] |= run
        act[:, 0] = True
        trajectory = Trajectory(
            t=np.arange(act.shape[1]) * dt,
            rover=np.stack(rec["rover"], axis=1),
            tau=np.stack(rec["tau"], axis=1),
            mode=np.stack(rec["mode"], axis=1),
            obstacles=np.stack(rec["obs"], axis=1),
            estimates=np.stack(rec["est"], axis=1),
            active=act,
        )

    ideal = np.maximum(dist_goal0 - batch.goal_radius, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        efficiency = np.where(reached, np.where(path_length > 0, ideal / path_length, 1.0), np.nan)
    collided = (per_obs_min < sum_radii).any(axis=1) if M else np.zeros(B, dtype=bool)
    metrics = {
        "min_separation": min_sep,
        "min_separation_time": min_sep_time,
        "min_separation_obstacle": min_sep_obs.astype(np.int64),
        "collided": collided,
        "violated": min_sep < batch.safety_distance,
        "reached_goal": reached,
        "time_to_goal": time_to_goal,
        "path_length": path_length,
        "path_efficiency": efficiency,
        "mode_switches": mode_switches,
        "max_turn_rate": max_turn,
        "control_effort": effort,
        "steps": steps,
        "goal_distance_min": goal_min,
        "solver_failures": counts["solver_failed"],
        "fallback_steps": counts["fallback"],
        "slack_steps": counts["slack_used"],
        "per_obstacle_min_separation": per_obs_min,
        **_compute_time_metrics(np.asarray(step_us), steps),
    }
    return SimResult(metrics=metrics, trajectory=trajectory, batch=batch, info={"last_step": k})
