"""The fused episode loop: sensing, tracking, the decision and the rover step, compiled.

:func:`avo_verify.simulator.simulate` steps a batch from Python: per step it asks the sensor
for estimates, builds an :class:`~avo_verify.controller.Observation`, calls the controller and
then the compiled rover step. For the compiled controllers that is mostly overhead: most of
a noisy campaign episode's CPU went to sensing and tracking in small numpy calls, not to the
simulation itself (the fused and stepwise figures of ``avo-verify bench``, in
``benchmarks/results/``). This module runs the same steps in one compiled loop per block of steps
(:func:`_run_steps`): the measurement model of :func:`avo_verify.sensing.measure`, the track
bank of :class:`avo_verify.tracking.TrackBank` (its per-track Kalman step,
:func:`avo_verify.tracking.kf_track`), the controller's decision
(:func:`avo_verify.adaptive_vo.decide_one`, :func:`avo_verify.velocity_obstacle.vo_heading`,
or the LOS law for ``straight``), the heading law of :class:`avo_verify.guidance.HeadingLaw`,
and :func:`avo_verify.advance.advance`. Finished
episodes are skipped, their noise is not even drawn.

Same numbers
------------
Every function on the path is the one the step-by-step simulator uses, or (the measurement and
the heading law, a few lines each) the same operations in the same order on scalars; the
noise is the same standard normals (the per-episode streams of
:func:`avo_verify.sensing.sensor_seed_sequence`, drawn in the same order, or the input vector
of rare-event estimation, :class:`avo_verify.sensing.NoisySensor` ``inputs``). A test runs
every built-in scenario, every fused controller and several noise models both ways and
requires every deterministic metric to be equal, bit for bit.

Which runs are fused
--------------------
:func:`fused_law` decides: the controller must be exactly an
:class:`~avo_verify.adaptive_vo.AdaptiveVO` (``avo``, ``avo-paper``, ``avo-ua`` and every
parameter option), a :class:`~avo_verify.guidance.StraightLine`, or a class a comparator
registered with :func:`register_fused_law` (``comparators.vo`` registers ``vo``, ``vo-single``
and ``vo-ua``, whose decision is :func:`avo_verify.velocity_obstacle.vo_heading`); not a
subclass (a subclass may change ``act``). The sensor must offer a feed (:class:`SensorFeed`:
``PerfectSensor`` and ``NoisySensor``, not subclasses that override ``observe``), the run must
not record a trajectory, and the batch must have no recorded tracks. Everything else (the
solver-based comparators, user controllers) runs step by step as before.

Wall-clock metrics
------------------
``step_compute_us_*_wall`` keep their meaning, the decision's time per step over the active
episodes: the loop reads ``clock_gettime(CLOCK_MONOTONIC)`` (the clock of
``time.perf_counter``) around the decisions of each step; what they measure is now the
compiled decision, not a Python call.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import types

from ._jit import kernel, refcount_free_kernel
from .adaptive_vo import AdaptiveVO, decide_one
from .advance import METRIC_ARRAYS, LoopArrays, advance
from .geometry import wrap_angle_xy
from .guidance import StraightLine, los_angle
from .measurement import measure_xy
from .risk import margin_batch
from .tracking import kf_track
from .velocity_obstacle import vo_heading

__all__ = [
    "KIND_VO",
    "FusedLaw",
    "FusedState",
    "SensorFeed",
    "fused_law",
    "fused_state",
    "fused_steps",
    "register_fused_law",
    "run_fused",
]

KIND_STRAIGHT = 0
KIND_AVO = 1
KIND_VO = 2

_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))
_CLOCK = getattr(time, "CLOCK_MONOTONIC", -1)
AVAILABLE = sys.platform.startswith("linux") and _CLOCK >= 0
"""The loop reads the clock through libc's ``clock_gettime`` (Linux); elsewhere nothing is
fused."""


@dataclass(frozen=True)
class FusedLaw:
    """A compiled controller's decision, as numbers the fused loop takes.

    Attributes
    ----------
    kind : int
        ``KIND_AVO``, ``KIND_VO`` or ``KIND_STRAIGHT``.
    feedforward : bool
        The heading law's ``psi_d' / c`` term.
    jump_limit : float
        The heading law's discontinuity limit (rad).
    codes : ndarray of int64
        AVO's option codes (:func:`avo_verify.adaptive_vo._kernel_codes`).
    risk_p : tuple of float
        Risk-index bounds (:meth:`avo_verify.risk.RiskParams.bounds`).
    threshold : float
        ``C_t``.
    hold_side : bool
    kappa : float
        Chance-constraint quantile; NaN for no tightening.
    restart_on_switch : bool
        No derivative term on a step whose mode differs from the last.
    offsets : ndarray
        ``KIND_VO``: the heading grid (:func:`avo_verify.velocity_obstacle.heading_offsets`).
    horizon : float
        ``KIND_VO``: the cones' truncation (s).
    single : bool
        ``KIND_VO``: the first-colliding obstacle's cone only.
    margin_cap : float
        Each chance-constraint margin at most ``margin_cap * C_s`` (``inf``: no cap).
    """

    kind: int
    feedforward: bool
    jump_limit: float
    codes: np.ndarray = field(default_factory=lambda: np.zeros(7, dtype=np.int64))
    risk_p: tuple[float, ...] = (0.0,) * 6
    threshold: float = 0.0
    hold_side: bool = False
    kappa: float = math.nan
    restart_on_switch: bool = False
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(1))
    horizon: float = math.inf
    single: bool = False
    margin_cap: float = math.inf

    def numbers(self) -> tuple[Any, ...]:
        """The tuple :func:`_run_steps` takes."""
        return (
            self.kind,
            self.codes,
            self.risk_p,
            float(self.threshold),
            bool(self.hold_side),
            float(self.kappa),
            bool(self.feedforward),
            float(self.jump_limit),
            bool(self.restart_on_switch),
            np.ascontiguousarray(self.offsets, dtype=float),
            float(self.horizon),
            bool(self.single),
            float(self.margin_cap),
        )


def _avo_law(c: AdaptiveVO) -> FusedLaw:
    p = c.params
    return FusedLaw(
        kind=KIND_AVO,
        codes=c._codes,
        risk_p=c._risk,
        threshold=float(p.risk.threshold),
        hold_side=bool(p.hold_side),
        kappa=math.nan if c._kappa is None else float(c._kappa),
        feedforward=c.law.feedforward,
        jump_limit=c.law.jump_limit,
        restart_on_switch=not p.derivative_on_switch,
        margin_cap=c.margin_cap,
    )


def _straight_law(c: StraightLine) -> FusedLaw:
    return FusedLaw(kind=KIND_STRAIGHT, feedforward=c.law.feedforward, jump_limit=c.law.jump_limit)


_LAWS: dict[type, Callable[[Any], FusedLaw]] = {AdaptiveVO: _avo_law, StraightLine: _straight_law}
"""Controller classes the loop can run, by exact type."""


def register_fused_law(cls: type, make: Callable[[Any], FusedLaw]) -> None:
    """Let the loop run controllers of exactly ``cls``: ``make(controller)`` gives their law.

    For a comparator whose decision is one of the loop's kinds (``comparators.vo`` registers
    :class:`~comparators.vo.VelocityObstacle` as ``KIND_VO``); the core cannot import it.
    """
    _LAWS[cls] = make


def fused_law(controller: Any) -> FusedLaw | None:
    """The compiled decision of ``controller``, or None when it must run step by step."""
    make = _LAWS.get(type(controller))
    return make(controller) if make is not None and AVAILABLE else None


@dataclass
class SensorFeed:
    """What the fused loop needs of a sensor, after its ``reset``.

    Attributes
    ----------
    perfect : bool
        True states, zero covariance, everything visible (no tracker, no draws).
    noise : tuple of float
        ``(Phi^-1(detection_probability), range_sigma, bearing_sigma, position_sigma,
        detection_range)`` (-, m, rad, m, m).
    F, Q, R, P_init : ndarray
        The track bank's transition (4, 4), process noise (1, 4, 4), measurement noise
        (1 or B M, 2, 2) and initial covariance (B M, 4, 4).
    block : int
        Steps per buffer of draws.
    draws : callable
        ``draws(k0, active)``: the standard normals of steps ``k0 .. k0 + block - 1``,
        shape (B, block, M, 5), drawn for the ``active`` rows (the others may hold anything).
        Called with ``k0 = 0, block, 2 block, ...`` in order.
    """

    perfect: bool
    noise: tuple[float, ...] = (0.0,) * 5
    F: np.ndarray | None = None
    Q: np.ndarray | None = None
    R: np.ndarray | None = None
    P_init: np.ndarray | None = None
    block: int = 1 << 30
    draws: Callable[[int, np.ndarray], np.ndarray] | None = None


@kernel
def _now_ns(buf):  # pragma: no cover - compiled
    _clock_gettime(buf[2], buf.ctypes.data)
    return buf[0] * 1_000_000_000 + buf[1]


@refcount_free_kernel
def _observe_row(b, k0, k, draws, noise, track, obstacles, state):  # pragma: no cover
    """Measure episode ``b``'s obstacles at step ``k`` and advance its tracks
    (:func:`avo_verify.measurement.measure_xy`, then what
    :meth:`avo_verify.tracking.TrackBank.step` does for one row). The track means and
    covariances are the controller's estimates (the arrays share memory); a track that has
    not started holds NaN, as ``TrackBank.step`` returns it."""
    F, Q, R, P_init, x, P, init, z = track
    M = obstacles.shape[1]
    j = k - k0
    for i in range(M):
        n = b * M + i
        zx, zy, detected = measure_xy(
            state[b, 0], state[b, 1], obstacles[b, i, 0], obstacles[b, i, 1], draws[b, j, i], noise
        )
        if init[n]:
            z[n, 0], z[n, 1] = zx, zy
            kf_track(n, x, P, z, F, Q, R, detected)
        elif detected:
            init[n] = True
            x[n, 0], x[n, 1], x[n, 2], x[n, 3] = zx, zy, 0.0, 0.0
            for p in range(4):
                for q in range(4):
                    P[n, p, q] = P_init[n, p, q]


@refcount_free_kernel
def _steer_rows(steer, ins, outs, scratch, active, dt):  # pragma: no cover - compiled
    """The decision and the heading law of every active row of one step (``tau``, the
    command, is set for every row: the heading itself for a finished one). Returns -1, or the
    first row whose command is not finite (the rows after it are not steered).

    Compiled without refcounts, so AVO's decision is inlined at no per-row cost
    (:data:`avo_verify._jit.inlined_refcount_free_kernel`), which a call from the refcounting
    loop would add to every row."""
    kind, feedforward, jump_limit, restart, prev, tau, c, offsets, horizon, single = steer
    state, speed, goal, est, vis, safety, margin = ins[:7]
    mode_prev = ins[12]
    psi_des, mode = outs[0], outs[1]
    for b in range(state.shape[0]):
        if not active[b]:
            tau[b] = state[b, 2]
            continue
        if kind == 1:
            decide_one(b, ins, outs, scratch)
        elif kind == 2:
            h, choice, _ = vo_heading(
                b, state, speed, goal, est, vis, safety, margin, offsets, horizon, single
            )
            psi_des[b] = h
            mode[b] = 0 if choice == 0 else 1
        else:
            psi_des[b] = los_angle(state[b, 0], state[b, 1], goal[b, 0], goal[b, 1])
            mode[b] = 0
        psi = state[b, 2]
        target = psi + wrap_angle_xy(psi_des[b] - psi)
        if feedforward:
            change = wrap_angle_xy(psi_des[b] - prev[b])
            rate = change / dt
            if math.isnan(prev[b]) or abs(change) > jump_limit:
                rate = 0.0
            elif restart and mode[b] != mode_prev[b]:
                rate = 0.0
            tau[b] = target + rate / c[b]
        else:
            tau[b] = target
        prev[b] = psi_des[b]
        if not math.isfinite(tau[b]):
            return b
    return -1


@kernel
def _run_steps(
    k0, k1, draws, perfect, noise, track, law, sim, ctrl, metrics, step_us, clock
):  # pragma: no cover - compiled; tested against simulate()'s step-by-step path
    """Steps ``k0 .. k1 - 1`` of every active episode. Returns ``(k, status)``: status 0 ran
    them all (``k = k1 - 1``), 1 stopped at ``k`` with no episode left, 2 stopped at ``k``
    on a non-finite command (episode in ``ctrl``'s last slot)."""
    kind, codes, risk_p, threshold, hold_side, kappa, feedforward, jump_limit, restart = law[:9]
    offsets, horizon, single, margin_cap = law[9:]
    (state, obstacles, active, reached, n_steps, dt, rover, safety, est, cov, vis) = sim
    speed, c, goal = rover[0], rover[1], rover[3]
    (prev, side, mode_prev, mode, psi_des, tau, margin, out_i, out_f, circ, bad) = ctrl
    inside, tcpa, dcpa, dist = circ
    B, M = obstacles.shape[0], obstacles.shape[1]
    scratch = np.empty((4, M))
    steer = (kind, feedforward, jump_limit, restart, prev, tau, c, offsets, horizon, single)
    ins = (state, speed, goal, est, vis, safety, margin, risk_p, threshold, codes, hold_side)
    ins = (*ins, side, mode_prev)  # the sides are updated in place: prev_side is side
    outs = (psi_des, mode, side, out_i, out_f, inside, tcpa, dcpa, dist)
    arrive = np.zeros(B, dtype=np.bool_)
    s_end = np.ones(B)
    for k in range(k0, k1):
        n_active = 0
        for b in range(B):
            n_active += active[b]
        if n_active == 0:
            return k, 1
        t = k * dt
        if not perfect:
            for b in range(B):
                if active[b]:
                    _observe_row(b, k0, k, draws, noise, track, obstacles, state)
        t0 = _now_ns(clock)
        if kind != 0 and not math.isnan(kappa):
            margin_batch(state, est, cov, vis, kappa, margin)
            if margin_cap < math.inf:
                for b in range(B):
                    for i in range(M):
                        margin[b, i] = min(margin[b, i], margin_cap * safety[b])
        b_bad = _steer_rows(steer, ins, outs, scratch, active, dt)
        if b_bad >= 0:
            bad[0] = b_bad
            return k, 2
        step_us[k] = (_now_ns(clock) - t0) * 1e-3 / n_active
        advance(state, obstacles, tau, mode, mode_prev, k == 0, active, rover, dt, t, metrics,
                arrive, s_end)  # fmt: skip
        for b in range(B):
            if active[b]:
                reached[b] = reached[b] or arrive[b]
                mode_prev[b] = mode[b]
                active[b] = not arrive[b] and k + 1 < n_steps[b]
    return k1 - 1, 0


def run_fused(
    batch: Any, law: FusedLaw, feed: SensorFeed, run: LoopArrays
) -> tuple[int, np.ndarray, int]:
    """Run a batch to its end in the fused loop; mutates ``run``'s arrays.

    Parameters
    ----------
    batch : avo_verify.simulator.Batch
        The episodes (no recorded tracks).
    law : FusedLaw
    feed : SensorFeed
        From the sensor, after its ``reset``.
    run : LoopArrays
        The simulator's arrays at ``t = 0``.

    Returns
    -------
    last_step : int
        The step index the simulator's loop would end on.
    step_us : ndarray, shape (n_max,)
        Decision time per step over the active episodes (us).
    bad : int
        -1, or the batch row whose command was not finite (the run stopped there).
    """
    B, M, dt = batch.size, batch.n_obstacles, batch.dt
    n_max = int(batch.n_steps.max())
    state, obstacles, active, metrics = run.state, run.obstacles, run.active, run.metrics
    if feed.perfect:
        track: tuple[Any, ...] = _empty_track()
        est = obstacles  # the true states, read before the step moves them
        cov = np.zeros((B, M, 4, 4))
        vis = np.ones((B, M), dtype=np.bool_)
    else:
        assert feed.F is not None and feed.Q is not None and feed.R is not None
        assert feed.P_init is not None
        x = np.full((B * M, 4), np.nan)  # the estimates themselves, NaN until a track starts
        P = np.full((B * M, 4, 4), np.nan)
        init = np.zeros(B * M, dtype=np.bool_)
        est, cov, vis = x.reshape(B, M, 4), P.reshape(B, M, 4, 4), init.reshape(B, M)
        track = (feed.F, feed.Q, feed.R, feed.P_init, x, P, init, np.zeros((B * M, 2)))
    circ = tuple(np.full((B, M), np.nan) for _ in range(3))
    ctrl = (
        np.full(B, np.nan),
        np.zeros(B),
        np.zeros(B, dtype=np.int8),
        np.zeros(B, dtype=np.int8),
        np.empty(B),
        np.empty(B),
        np.zeros((B, M)),
        np.zeros((B, 2), dtype=np.int64),
        np.zeros((B, 5)),
        (np.zeros((B, M), dtype=np.bool_), *circ),
        np.full(1, -1, dtype=np.int64),
    )
    sim = (
        state,
        obstacles,
        active,
        run.reached,
        batch.n_steps.astype(np.int64),
        float(dt),
        run.rover,
        np.ascontiguousarray(batch.safety_distance, dtype=float),
        est,
        cov,
        vis,
    )
    step_us = np.zeros(max(n_max, 0))
    clock = np.array([0, 0, _CLOCK], dtype=np.int64)
    none = np.zeros((B, 1, M, 5))
    k0, last = 0, 0
    while k0 < n_max:
        k1 = min(k0 + feed.block, n_max)
        draws = none if feed.perfect or feed.draws is None else feed.draws(k0, active)
        last, status = _run_steps(
            k0, k1, draws, feed.perfect, feed.noise, track, law.numbers(), sim, ctrl,
            metrics, step_us, clock,
        )  # fmt: skip
        if status == 2:
            return last, step_us, int(ctrl[-1][0])
        if status == 1:
            break
        k0 = k1
    return last, step_us, -1


def _empty_track() -> tuple[Any, ...]:
    """Placeholder track arrays for a perfect sensor (the loop never reads them)."""
    return (
        np.eye(4),
        np.zeros((1, 4, 4)),
        np.zeros((1, 2, 2)),
        np.zeros((0, 4, 4)),
        np.zeros((0, 4)),
        np.zeros((0, 4, 4)),
        np.zeros(0, dtype=np.bool_),
        np.zeros((0, 2)),
    )


# --- resumable form (adaptive multilevel splitting, :mod:`avo_verify.estimate.ams`) ---------

_ROW_FIELDS = (
    "state", "obstacles", "active", "reached", "n_steps", "speed", "c", "omega", "goal",
    "goal_radius", "safety", "x", "P", "init", "z", "Q", "R", "P_init", "prev", "side",
    "mode_prev", "mode", "psi_des", "tau", "margin", "out_i", "out_f", "inside", "tcpa", "dcpa",
    "dist", *("m_" + str(i) for i in range(11)),
)  # fmt: skip
"""Every per-episode array of :class:`FusedState` (first axis ``B``, or ``B M`` for tracks)."""


@dataclass
class FusedState:
    """The complete state of a batch of episodes in the fused loop, resumable and copyable.

    ``arrays`` holds every per-episode array the loop reads or writes (:data:`_ROW_FIELDS`:
    rover, true obstacles, the track bank's means, covariances and matrices, the controller's
    memory, the metrics in :data:`avo_verify.advance.METRIC_ARRAYS` order as ``m_0 ..
    m_10``); ``F`` is shared. The sensor's future noise is not part of it: every call of
    :func:`fused_steps` is given its draws. Copying rows (:meth:`rows`) gives episodes that
    continue exactly as the originals would with the same draws (a test).
    """

    arrays: dict[str, np.ndarray]
    F: np.ndarray
    perfect: bool
    noise: tuple[float, ...]
    dt: float

    @property
    def size(self) -> int:
        """Episodes B."""
        return int(self.arrays["state"].shape[0])

    @property
    def n_obstacles(self) -> int:
        """Obstacles M."""
        return int(self.arrays["obstacles"].shape[1])

    def rows(self, idx: np.ndarray) -> FusedState:
        """A deep copy of episodes ``idx`` (in that order; repeats allowed)."""
        idx = np.asarray(idx, dtype=np.int64)
        B, M = self.size, self.n_obstacles
        out: dict[str, np.ndarray] = {}
        for name, a in self.arrays.items():
            per = a.shape[0] // B if B else 1
            if per == 1:
                out[name] = np.ascontiguousarray(a[idx])
            else:  # track arrays: B M rows
                r = a.reshape(B, M, *a.shape[1:])[idx]
                out[name] = np.ascontiguousarray(r.reshape(len(idx) * M, *a.shape[1:]))
        return FusedState(out, self.F, self.perfect, self.noise, self.dt)

    @classmethod
    def concat(cls, parts: list[FusedState]) -> FusedState:
        """The episodes of ``parts`` in one batch (same M, dt and sensor)."""
        head = parts[0]
        arrays = {
            k: np.ascontiguousarray(np.concatenate([p.arrays[k] for p in parts]))
            for k in head.arrays
        }
        return cls(arrays, head.F, head.perfect, head.noise, head.dt)


def fused_state(batch: Any, feed: SensorFeed, run: LoopArrays) -> FusedState:
    """The :class:`FusedState` of a batch at ``t = 0`` (the arrays :func:`run_fused` builds).

    Parameters
    ----------
    batch : avo_verify.simulator.Batch
    feed : SensorFeed
        From the sensor, after its ``reset``.
    run : LoopArrays
        The simulator's arrays at ``t = 0``.
    """
    B, M = batch.size, batch.n_obstacles
    n = B * M
    if feed.perfect:
        F, Q, R = np.eye(4), np.zeros((n, 4, 4)), np.zeros((n, 2, 2))
        P_init = np.zeros((n, 4, 4))
    else:
        assert feed.F is not None and feed.Q is not None and feed.R is not None
        assert feed.P_init is not None
        F = feed.F
        Q = np.ascontiguousarray(np.broadcast_to(feed.Q, (n, 4, 4)))
        R = np.ascontiguousarray(np.broadcast_to(feed.R, (n, 2, 2)))
        P_init = np.ascontiguousarray(feed.P_init)
    speed, c, omega, goal, goal_radius, rover_radius, obstacle_radii, rover_safety = run.rover
    a: dict[str, np.ndarray] = {
        "state": run.state,
        "obstacles": run.obstacles,
        "active": run.active,
        "reached": run.reached,
        "n_steps": batch.n_steps.astype(np.int64),
        "speed": speed,
        "c": c,
        "omega": omega,
        "goal": goal,
        "goal_radius": goal_radius,
        "rover_radius": rover_radius,
        "obstacle_radii": obstacle_radii,
        "rover_safety": rover_safety,
        "safety": np.ascontiguousarray(batch.safety_distance, dtype=float),
        "x": np.full((n, 4), np.nan),
        "P": np.full((n, 4, 4), np.nan),
        "init": np.zeros(n, dtype=np.bool_),
        "z": np.zeros((n, 2)),
        "Q": Q,
        "R": R,
        "P_init": P_init,
        "prev": np.full(B, np.nan),
        "side": np.zeros(B),
        "mode_prev": np.zeros(B, dtype=np.int8),
        "mode": np.zeros(B, dtype=np.int8),
        "psi_des": np.empty(B),
        "tau": np.empty(B),
        "margin": np.zeros((B, M)),
        "out_i": np.zeros((B, 2), dtype=np.int64),
        "out_f": np.zeros((B, 5)),
        "inside": np.zeros((B, M), dtype=np.bool_),
        **{k: np.full((B, M), np.nan) for k in ("tcpa", "dcpa", "dist")},
    }
    for i, m in enumerate(run.metrics):
        a[f"m_{i}"] = m
    return FusedState(a, F, feed.perfect, feed.noise, float(batch.dt))


def fused_steps(
    fs: FusedState, law: FusedLaw, k0: int, k1: int, draws: np.ndarray
) -> tuple[int, int, int]:
    """Run kernel steps ``k0 .. k1 - 1`` of every active episode of ``fs`` (in place).

    ``k`` is the loop's step index: it sets the time ``k dt`` of the time metrics, the end
    ``k + 1 < n_steps`` and whether the step is the first (``k == 0``: no mode switch
    counted). An episode resumed at its step ``s > 0`` can run with ``k0 >= 1`` and its
    ``n_steps`` shifted by ``k0 - s`` (then its time metrics are shifted by ``(s - k0) dt``).

    Parameters
    ----------
    draws : ndarray, shape (B, k1 - k0, M, 5)
        The sensor's standard normals of these steps (ignored for a perfect sensor).

    Returns
    -------
    (k, status, bad) : as the compiled loop: status 0 all ran, 1 no episode left at ``k``,
    2 a non-finite command at ``k`` from episode ``bad`` (else -1).
    """
    a = fs.arrays
    B, M = fs.size, fs.n_obstacles
    est = a["obstacles"] if fs.perfect else a["x"].reshape(B, M, 4)
    cov = np.zeros((B, M, 4, 4)) if fs.perfect else a["P"].reshape(B, M, 4, 4)
    vis = np.ones((B, M), dtype=np.bool_) if fs.perfect else a["init"].reshape(B, M)
    track = (fs.F, a["Q"], a["R"], a["P_init"], a["x"], a["P"], a["init"], a["z"])
    rover = (a["speed"], a["c"], a["omega"], a["goal"], a["goal_radius"], a["rover_radius"],
             a["obstacle_radii"], a["rover_safety"])  # fmt: skip
    sim = (a["state"], a["obstacles"], a["active"], a["reached"], a["n_steps"], fs.dt, rover,
           a["safety"], est, cov, vis)  # fmt: skip
    circ = (a["inside"], a["tcpa"], a["dcpa"], a["dist"])
    bad = np.full(1, -1, dtype=np.int64)
    ctrl = (a["prev"], a["side"], a["mode_prev"], a["mode"], a["psi_des"], a["tau"],
            a["margin"], a["out_i"], a["out_f"], circ, bad)  # fmt: skip
    metrics = tuple(a[f"m_{i}"] for i in range(len(METRIC_ARRAYS)))
    step_us = np.zeros(max(k1, 1))
    clock = np.array([0, 0, _CLOCK], dtype=np.int64)
    if fs.perfect or draws.shape[1] == 0:
        draws = np.zeros((B, max(k1 - k0, 1), M, 5))
    k, status = _run_steps(
        k0, k1, np.ascontiguousarray(draws), fs.perfect, fs.noise, track, law.numbers(), sim,
        ctrl, metrics, step_us, clock,
    )  # fmt: skip
    return int(k), int(status), int(bad[0])
