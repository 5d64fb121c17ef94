"""The batched, fixed-step simulator.

One call runs ``B`` episodes with ``M`` obstacles each as arrays (no Python loop over
episodes). Every step: the sensor turns true obstacle states into estimates, the controller
answers with held heading commands, the rover is advanced exactly (:mod:`avo_verify.model`),
the obstacles move (at constant velocity, or along their recorded track), and the metrics are
updated from the true motion.

Recorded tracks
---------------
An obstacle from a recorded track (:mod:`avo_verify.tracks`) moves linearly between its
samples and exists only from its first sample to its last. Its true state is NaN while it is
absent: sensors see nothing there (``visible`` False) and the separation metrics ignore it.
Episodes of a batch share the recorded samples (``Batch.track_t``, ``track_xy``, one copy);
each episode has its own transform of every track (rigid rotation about the first sample,
offset, time offset and time scale: ``track_time_offset``, ``track_time_scale``,
``track_affine``). Over a step, the separation from a track is minimised in closed form on
every sub-interval between the step's ends, the track's sample times and its first and last
sample (the relative motion is linear on each), so an obstacle that appears mid-step is
counted from its first sample and one that leaves mid-step up to its last.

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
``psi'^2``, rad^2/s), ``steps``, ``goal_distance_min`` (m, continuous), the diagnostic
counts ``solver_failures``, ``fallback_steps``, ``slack_steps``, and the severity of the
closest encounter: ``violation_depth`` (m, ``C_s`` minus ``min_separation``, 0 without a
violation), ``time_inside_cs`` (s, the total time the separation to some obstacle is below
``C_s``, exact on every step's linear relative motion), ``cpa_relative_speed`` (m/s, the
relative speed of the step's chord at the minimum separation, NaN without obstacles) and
``ttc_min`` (s, the smallest time to collision, separation down to the sum of the radii,
under constant velocities from the true states at the start of any step; NaN, ``null`` in
JSON, when never on a collision course). :mod:`avo_verify.advance` gives the closed forms.
Without obstacles ``min_separation`` is ``+inf``, ``min_separation_time`` and
``cpa_relative_speed`` NaN and ``min_separation_obstacle`` -1 (JSON writers turn the
non-finite values into ``null``).

Two paths, one set of numbers
-----------------------------
The loop below steps from Python and serves every controller and sensor. The compiled
controllers (those :func:`avo_verify.fused.fused_law` knows: exactly
:class:`~avo_verify.adaptive_vo.AdaptiveVO`, :class:`~avo_verify.guidance.StraightLine`, and
the classes a comparator registered, VO's) under :class:`PerfectSensor` or
:class:`~avo_verify.sensing.NoisySensor`, without recorded tracks or a recorded trajectory,
run instead in the fused episode loop of :mod:`avo_verify.fused` (one compiled call per block
of steps; 3.0x less CPU per noisy campaign episode, ``avo-verify bench``). Both call the same
compiled step (:func:`avo_verify.advance.advance`) and give the same deterministic metrics
bit for bit (``tests/test_fused.py``); ``simulate(..., fused=False)`` forces the Python loop.

Reactive agents (:mod:`avo_verify.agents`: obstacle rows after the constant-velocity ones,
their velocity re-decided from the true states before the sensor looks at every step) and a
rover that can brake (``Batch.unicycle``, :mod:`avo_verify.unicycle`: ``advance_unicycle``
with the controller's optional speed command) run in the step-by-step loop only.

Wall-clock metrics end in ``_wall``: ``step_compute_us_median_wall`` and
``step_compute_us_p99_wall`` are the median and 99th percentile, over the steps an episode
ran, of the controller's ``act`` time for that step divided by the number of active episodes
(for a batch of one, exactly the per-step compute time); in the fused loop, the compiled
decision's time for that step, read with ``clock_gettime``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ._jit import kernel
from .advance import (
    LoopArrays,
    advance,
    new_metrics,
    rover_params,
)
from .agents import Agent, AgentStepper
from .controller import Controller, ControllerError, ControlOutput, Observation, checked_command
from .fused import SensorFeed, fused_law, run_fused
from .scenario import Scenario
from .track_motion import track_fields, track_step, track_velocities
from .unicycle import advance_unicycle, speed_command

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
    "violation_depth",
    "time_inside_cs",
    "cpa_relative_speed",
    "ttc_min",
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
    # recorded tracks: the last N of the M obstacles (see the module docstring)
    track_t: np.ndarray | None = None  # (N, K) sample times, track clock (s), shared
    track_xy: np.ndarray | None = None  # (N, K, 2) recorded positions (m), shared
    track_n: np.ndarray | None = None  # (N,) int samples per track (rows padded after)
    track_time_offset: np.ndarray | None = None  # (B, N) track time at t = 0 (s)
    track_time_scale: np.ndarray | None = None  # (B, N) track s per scenario s
    track_affine: np.ndarray | None = None  # (B, N, 4) cos, sin, bx, by: R p + b (m)
    # reactive agents (avo_verify.agents): the A obstacle rows before the tracks, shared
    # policies, goals and parameters; positions and radii per episode in the arrays above
    agents: tuple[Agent, ...] = ()
    agent_goal: np.ndarray | None = None  # (B, A, 2) each episode's agent goals (m)
    # a rover that can brake (avo_verify.unicycle): shared flag, per-episode bounds
    unicycle: bool = False
    max_speed: np.ndarray | None = None  # (B,) m/s (default: speed)
    accel_max: np.ndarray | None = None  # (B,) m/s^2 (default: 0)

    _SHARED = ("track_t", "track_xy", "track_n")

    def __post_init__(self) -> None:
        b = self.rover0.shape[0]
        empty = {
            "track_t": (0, 1),
            "track_xy": (0, 1, 2),
            "track_n": (0,),
            "track_time_offset": (b, 0),
            "track_time_scale": (b, 0),
            "track_affine": (b, 0, 4),
        }
        for name, shape in empty.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(shape))
        if self.agent_goal is None:
            goals = [a.goal for a in self.agents]
            object.__setattr__(
                self,
                "agent_goal",
                np.tile(np.array(goals, dtype=float).reshape(1, -1, 2), (b, 1, 1)),
            )
        if self.max_speed is None:
            object.__setattr__(self, "max_speed", np.array(self.speed, dtype=float))
        if self.accel_max is None:
            object.__setattr__(self, "accel_max", np.zeros(b))
        # the compiled kernels want contiguous float64 (and int64 counts)
        for name, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                dtype = np.int64 if name in ("n_steps", "track_n") else np.float64
                object.__setattr__(self, name, np.ascontiguousarray(value, dtype=dtype))
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def size(self) -> int:
        """Batch size B."""
        return self.rover0.shape[0]

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles M (constant-velocity ones first, then the N tracks)."""
        return self.obstacles0.shape[1]

    @property
    def n_agents(self) -> int:
        """Number A of reactive agents: the obstacle rows ``M - N - A .. M - N``."""
        return len(self.agents)

    @property
    def n_tracks(self) -> int:
        """Number N of obstacles that follow recorded tracks (the last N of the M)."""
        assert self.track_n is not None  # __post_init__ fills every track field
        return self.track_n.shape[0]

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
        agents = scenarios[0].agents
        shapes = [a.shape() for a in agents]
        if any([a.shape() for a in s.agents] != shapes for s in scenarios[1:]):
            raise ValueError(
                "scenarios of one batch must share their agents but for positions and goals"
            )
        if len({s.rover.model for s in scenarios}) != 1:
            raise ValueError("scenarios of one batch must share rover.model")
        unicycle = scenarios[0].rover.model == "unicycle"
        tracks = track_fields(scenarios)
        states0 = tracks.pop("_states0")
        return cls(
            **tracks,
            rover0=np.array([[*s.rover.position, s.rover.heading] for s in scenarios]),
            speed=np.array([s.rover.speed for s in scenarios]),
            c=np.array([s.rover.c for s in scenarios]),
            omega_max=np.array(
                [np.inf if s.rover.omega_max is None else s.rover.omega_max for s in scenarios]
            ),
            rover_radius=np.array([s.rover.radius for s in scenarios]),
            goal=np.array([s.goal.position for s in scenarios], dtype=float),
            goal_radius=np.array([s.goal.radius for s in scenarios]),
            obstacles0=np.concatenate(
                (
                    np.stack([s.obstacle_states() for s in scenarios]).reshape(
                        len(scenarios), m - tracks["track_n"].shape[0], 4
                    ),
                    states0,
                ),
                axis=1,
            ),
            obstacle_radii=np.array(
                [
                    [
                        *(o.radius for o in s.obstacles),
                        *(a.radius for a in s.agents),
                        *(tr.radius for tr in s.tracks),
                    ]
                    for s in scenarios
                ],
                dtype=float,
            ).reshape(len(scenarios), m),
            safety_distance=np.array([s.safety.min_separation for s in scenarios]),
            n_steps=np.array([s.sim.n_steps for s in scenarios], dtype=np.int64),
            dt=dts.pop(),
            agents=agents,
            agent_goal=np.array(
                [[a.goal for a in s.agents] for s in scenarios], dtype=float
            ).reshape(len(scenarios), len(agents), 2),
            unicycle=unicycle,
            max_speed=np.array([s.rover.max_speed or s.rover.speed for s in scenarios]),
            accel_max=np.array([s.rover.accel_max or 0.0 for s in scenarios]),
        )

    @classmethod
    def repeat(cls, scenario: Scenario, n: int) -> Batch:
        """``n`` identical episodes of one scenario."""
        one = cls.from_scenarios([scenario])
        return cls(
            **{  # type: ignore[arg-type]  # each field gets back a value of its own type
                k: (np.repeat(v, n, axis=0) if isinstance(v, np.ndarray) else v)
                for k, v in one.__dict__.items()
                if k not in cls._SHARED
            },
            **{k: getattr(one, k) for k in cls._SHARED},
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
    """Exact obstacle states, zero covariance, visible wherever the obstacle is present (a
    recorded track is absent, NaN, outside its first and last sample)."""

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        b, m = batch.size, batch.n_obstacles
        self._cov = _readonly(np.zeros((b, m, 4, 4)))
        self._visible = _readonly(np.ones((b, m), dtype=bool))
        self._tracks = batch.n_tracks > 0

    def fused_feed(self) -> SensorFeed | None:
        """This sensor for the fused episode loop (None for a subclass that changes
        :meth:`observe`)."""
        return SensorFeed(perfect=True) if type(self).observe is PerfectSensor.observe else None

    def observe(
        self, t: float, rover: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._tracks:
            return obstacles, self._cov, _readonly(~np.isnan(obstacles[..., 0]))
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
    return checked_command(out.tau, b, active, name, "tau")


@kernel
def _prefix_quantiles(x, lengths, q, out):  # pragma: no cover - compiled
    """``out[j, :]`` = the ``q`` quantiles (numpy's default, linear) of ``x[:lengths[j]]``
    for increasing ``lengths``: one insertion-sorted pass over ``x`` instead of a
    ``np.percentile`` per length (170 of them in a 250-episode chunk, 8 % of its time)."""
    srt = np.empty(x.shape[0])
    n = 0
    for j in range(lengths.shape[0]):
        while n < lengths[j]:
            v = x[n]
            i = n
            while i > 0 and srt[i - 1] > v:
                srt[i] = srt[i - 1]
                i -= 1
            srt[i] = v
            n += 1
        for m in range(q.shape[0]):
            pos = q[m] * (n - 1)
            lo = math.floor(pos)
            hi = min(lo + 1, n - 1)
            t = pos - lo
            a, b = srt[lo], srt[hi]
            out[j, m] = a + (b - a) * t if t < 0.5 else b - (b - a) * (1.0 - t)


def _compute_time_metrics(step_us: np.ndarray, steps: np.ndarray) -> dict[str, np.ndarray]:
    """Per-episode median and p99 of the per-step compute time (us) over its own steps."""
    med = np.full(steps.shape, np.nan)
    p99 = np.full(steps.shape, np.nan)
    ran = steps > 0
    lengths = np.unique(steps[ran]).astype(np.int64)
    qs = np.empty((lengths.size, 2))
    _prefix_quantiles(np.asarray(step_us, dtype=float), lengths, np.array([0.5, 0.99]), qs)
    row = np.searchsorted(lengths, steps[ran])
    med[ran], p99[ran] = qs[row, 0], qs[row, 1]
    return {"step_compute_us_median_wall": med, "step_compute_us_p99_wall": p99}


def _step_loop(
    batch: Batch,
    controller: Controller,
    sensor: Sensor,
    name: str,
    run: LoopArrays,
    counts: dict[str, np.ndarray],
    rec: dict[str, list[np.ndarray]] | None,
) -> tuple[int, list[float], np.ndarray]:
    """The step-by-step loop of :func:`simulate` (any controller and sensor); mutates
    ``run``'s arrays, returns ``(last step, per-step act time (us), obstacles)``."""
    B, M, dt = batch.size, batch.n_obstacles, batch.dt
    state, obstacles, active, reached = run.state, run.obstacles, run.active, run.reached
    rover, metrics = run.rover, run.metrics
    n_tr = batch.n_tracks
    mcv = M - n_tr
    if n_tr:  # constant-velocity rows and track rows advance in separate kernels
        cv, trk = obstacles[:, :mcv].copy(), obstacles[:, mcv:].copy()
        cursor = np.zeros((B, n_tr), dtype=np.int64)
        assert batch.track_t is not None and batch.track_xy is not None  # see Batch.n_tracks
        track_v = track_velocities(batch.track_t, batch.track_xy)
        track_vmax = np.hypot(track_v[..., 0], track_v[..., 1]).max(axis=1)
        prev_xy = np.empty((B, 3))
        radii = batch.rover_radius[:, None] + batch.obstacle_radii[:, mcv:]
        severity = (batch.speed, radii, batch.safety_distance, *metrics[11:15])
    per_obs_min, min_sep, min_sep_time, min_sep_obs = metrics[:4]
    prev_mode = np.zeros(B, dtype=np.int8)
    arrive = np.zeros(B, dtype=np.bool_)
    s_end = np.ones(B)
    ro = dict(
        goal=_readonly(batch.goal),
        goal_radius=_readonly(batch.goal_radius),
        obstacle_radii=_readonly(batch.obstacle_radii),
        rover_radius=_readonly(batch.rover_radius),
        speed=_readonly(batch.speed),
        c=_readonly(batch.c),
        omega_max=_readonly(batch.omega_max),
        safety_distance=_readonly(batch.safety_distance),
    )
    n_max = int(batch.n_steps.max())
    step_us: list[float] = []
    k = 0
    first = mcv - batch.n_agents
    stepper = AgentStepper(batch.agents, first, batch.agent_goal) if batch.n_agents else None
    speed_now = batch.speed.copy()  # the braking rover's current speed (m/s)
    if batch.unicycle:
        assert batch.max_speed is not None and batch.accel_max is not None  # __post_init__
        ro |= dict(max_speed=_readonly(batch.max_speed), accel_max=_readonly(batch.accel_max))
    for k in range(n_max):
        if not active.any():
            break
        t = k * dt
        if stepper is not None:  # agents decide from the true states, then move like obstacles
            stepper.decide(
                dt, state, batch.speed, batch.rover_radius, cv if n_tr else obstacles, active
            )
        if n_tr:
            obstacles = np.concatenate((cv, trk), axis=1)
        est, cov, visible = sensor.observe(t, state, obstacles)
        obs = Observation(
            t=t,
            dt=dt,
            rover=_readonly(state.copy()),  # copies: a controller may keep them
            obstacles=_readonly(np.array(est, dtype=float)),
            covariances=cov,
            visible=visible,
            active=_readonly(active.copy()),
            **(ro | ({"speed": _readonly(speed_now.copy())} if batch.unicycle else {})),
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

        if rec is not None:
            rec["rover"].append(state.copy())
            rec["tau"].append(np.where(active, tau, np.nan))
            rec["mode"].append(np.where(active, mode, -1).astype(np.int8))
            rec["obs"].append(obstacles.copy())
            rec["est"].append(np.where(active[:, None, None], est, np.nan))
            rec["act"].append(active.copy())
        if n_tr:
            prev_xy[:] = state
        if batch.unicycle:  # the braking rover: its own step (avo_verify.unicycle)
            u = speed_command(out, B, active, name, speed_now)
            advance_unicycle(
                state, speed_now, u, batch.accel_max, batch.max_speed, cv if n_tr else obstacles,
                np.ascontiguousarray(tau), mode, prev_mode, k == 0, active, rover, dt, t, metrics,
                arrive, s_end,
            )  # fmt: skip
        else:
            advance(
                state, cv if n_tr else obstacles, np.ascontiguousarray(tau), mode, prev_mode,
                k == 0, active, rover, dt, t, metrics, arrive, s_end,
            )  # fmt: skip
        if n_tr:
            track_step(
                prev_xy,
                state,
                s_end,
                active,
                batch.track_t,
                batch.track_xy,
                track_v,
                track_vmax,
                batch.track_n,
                batch.track_time_offset,
                batch.track_time_scale,
                batch.track_affine,
                dt,
                t,
                mcv,
                trk,
                cursor,
                per_obs_min,
                min_sep,
                min_sep_time,
                min_sep_obs,
                severity,
            )
        reached |= arrive
        prev_mode = mode
        active &= ~arrive & (k + 1 < batch.n_steps)
    if n_tr:
        obstacles = np.concatenate((cv, trk), axis=1)
    return k, step_us, obstacles


def simulate(
    batch: Batch | Scenario,
    controller: Controller,
    *,
    sensor: Sensor | None = None,
    seeds: np.ndarray | None = None,
    record: bool = False,
    fused: bool = True,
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
    fused : bool
        Run the compiled controllers in the fused episode loop (:mod:`avo_verify.fused`)
        when it applies (default); False always steps from Python. Both give the same
        deterministic metrics, bit for bit (a test).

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
    sum_radii = batch.rover_radius[:, None] + batch.obstacle_radii
    dist_goal0 = np.hypot(*(batch.goal - state[:, :2]).T)
    rover = rover_params(batch)
    metrics, active = new_metrics(state, obstacles, dist_goal0, batch.goal_radius)
    per_obs_min, min_sep, min_sep_time, min_sep_obs, goal_min, path_length = metrics[:6]
    max_turn, effort, mode_switches, steps, time_to_goal = metrics[6:11]
    inside_time, cpa_speed, ttc_min = metrics[11:14]
    reached = ~active
    counts = {k: np.zeros(B, dtype=np.int64) for k in ("solver_failed", "fallback", "slack_used")}
    rec: dict[str, list[np.ndarray]] = {
        k: [] for k in ("rover", "tau", "mode", "obs", "est", "act")
    }

    # the fused loop has no agents: a batch with agents steps from Python
    plain = not record and not batch.n_tracks and not batch.n_agents and not batch.unicycle
    law = fused_law(controller) if fused and plain else None
    feed = getattr(sensor, "fused_feed", lambda: None)() if law is not None else None
    run = LoopArrays(state, obstacles, active, reached, rover, metrics)
    if law is not None and feed is not None:
        k, step_times, bad = run_fused(batch, law, feed, run)
        if bad >= 0:
            raise ControllerError(
                f"controller {name!r} returned a non-finite tau for episode {bad}"
            )
        step_us = step_times[: k + 1]
    else:
        k, step_us, obstacles = _step_loop(
            batch, controller, sensor, name, run, counts, rec if record else None
        )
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
        "violation_depth": np.maximum(batch.safety_distance - min_sep, 0.0),
        "time_inside_cs": inside_time,
        "cpa_relative_speed": cpa_speed,
        "ttc_min": np.where(np.isinf(ttc_min), np.nan, ttc_min),
        "per_obstacle_min_separation": per_obs_min,
        **_compute_time_metrics(np.asarray(step_us), steps),
    }
    return SimResult(metrics=metrics, trajectory=trajectory, batch=batch, info={"last_step": k})
