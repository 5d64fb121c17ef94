"""The closed loop in interval arithmetic: every cell of a batch from ``t = 0`` to its end.

The loop mirrors :func:`avo_verify.fused._run_steps` with a perfect sensor (noiseless: the
controller sees the true obstacle states, no tracker runs) step by step: the decision, the
heading law of :func:`avo_verify.fused._steer_rows`, the exact rover step, the obstacles'
constant-velocity step, the goal entry and the continuous separation over the step of
:func:`avo_verify.advance.advance`.

Two forms. Where the box ranges over obstacle keys only (:func:`_enclose_point`), the rover
starts at one float state; while every decision is settled to a branch whose desired heading
depends on the rover alone, every point of the cell drives the same float path, which is
computed per cell by the simulator's own kernels (:mod:`properties.certify.float_path`), and
only the obstacles and the decisions are intervals. Where the box ranges over rover or goal
keys (:func:`_enclose_boxes`), the rover step, the heading law and the LOS are enclosed too
(:class:`~properties.certify.dynamics.RoverStep`); that form loses the correlation between the
rover's position and its heading (the wrapping effect) and gives up after some hundred steps.

Decisions. A decision of the controller is *settled* on a cell when the same branch is taken
at every point of it; then the enclosure continues with that branch. Where a decision is not
settled the enclosure of the cell stops (``unsettled`` records the step) and the driver
splits the cell. What is settled here:

- ``straight``: no decision; the heading law's wrap of the angle difference (a jump by
  ``2 pi`` where the difference crosses ``+-pi``).
- ``avo``, ``avo-ua``, ``avo-paper``: the target-reaching mode, settled when the risk index's
  upper bound is below ``C_t`` (the flag of eq. 11 fails, whatever the circle) or when no
  obstacle can be inside the circle by rules (1), (3), (4) (the LOS is not obstructed,
  whatever the risk); the heading law's jump limit. The avoidance mode (the circle's rules,
  ``R``, the cone angle, the side choice) is *not* enclosed: a cell where AVO may switch to
  it is unsettled from that step on. This is the partial part of the certifier.
- ``vo``, ``vo-single``, ``vo-ua`` (a point rover only): the grid heading ``k`` returned by
  :func:`avo_verify.velocity_obstacle.vo_heading`, settled when headings ``0 .. k - 1`` are
  certainly inadmissible and ``k`` certainly admissible at every point (:func:`_vo_choice`);
  not enclosed: no admissible heading at all (the latest collision is chosen) and
  ``vo-single``'s kept obstacle when there are several.

``avo-ua`` and ``vo-ua`` compute exactly what ``avo`` and ``vo`` do without sensing noise
(their margin is ``kappa * sqrt(0) = 0``, bit for bit), so the same enclosure serves them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from avo_verify.fused import KIND_AVO, KIND_STRAIGHT, KIND_VO, FusedLaw

from . import float_path
from . import interval as iv
from .dynamics import (
    RoverStep,
    point_distance_upper,
    segment_distance_lower,
    unwrap_near,
    wrap_angle,
)
from .interval import EPS, Iv

__all__ = ["CAUSES", "ROVER_KEYS", "CellState", "Enclosure", "enclose", "initial_state"]

CAUSES = {
    0: "",
    1: "the goal circle may or may not hold the start",
    2: "an angle wraps or the heading law's jump limit is crossed inside the cell",
    3: "AVO may switch to avoidance (risk flag and an obstacle in the circle possible): "
    "the avoidance mode is not enclosed",
    4: "VO's grid heading is not settled (admissible at some points, not at others, or none "
    "admissible, or vo-single's kept obstacle)",
    5: "the enclosure became unbounded",
}
"""Why a cell's decision was not settled (``Enclosure.cause``)."""


@dataclass
class CellState:
    """Interval initial conditions of a batch of cells (each ``Iv`` of shape (N,), obstacle
    lists of length M)."""

    x: Iv
    y: Iv
    psi: Iv
    v: Iv
    gx: Iv
    gy: Iv
    ox: list[Iv]
    oy: list[Iv]
    ovx: list[Iv]
    ovy: list[Iv]


@dataclass
class Enclosure:
    """What :func:`enclose` proved about each cell (arrays of shape (N,)).

    Attributes
    ----------
    bound : ndarray
        A lower bound (m) on the simulator's minimum separation at every point of the cell,
        valid where ``complete``; NaN elsewhere.
    upper : ndarray
        An upper bound (m) on it: the simulator's minimum is at most its distance at the
        start of every step every point of the cell runs.
    complete : ndarray of bool
        The enclosure reached the end of every point's episode.
    unsettled : ndarray of int
        The step at which a decision could not be settled on the cell (-1: none).
    stopped : ndarray of int
        The step at which the cell's enclosure was given up because its bound fell below the
        threshold (-1: not given up).
    cause : ndarray of int
        Why a decision was not settled (:data:`CAUSES`; 0 where none).
    """

    bound: np.ndarray
    upper: np.ndarray
    complete: np.ndarray
    unsettled: np.ndarray
    stopped: np.ndarray
    cause: np.ndarray


def initial_state(spec, lo: np.ndarray, hi: np.ndarray) -> CellState:
    """The interval initial conditions of cells ``[lo, hi]`` (each (N, d), the spec's keys)."""
    sc = spec.scenario
    N = lo.shape[0]
    vals: dict[str, Iv] = {}
    for j, key in enumerate(spec.keys):
        vals[key] = Iv.of(lo[:, j], hi[:, j])

    def get(key: str, default: float) -> Iv:
        return vals[key] if key in vals else Iv.point(default, (N,))

    x = get("rover.position.0", sc.rover.position[0])
    y = get("rover.position.1", sc.rover.position[1])
    hd = get("rover.heading_deg", sc.rover.heading_deg)
    # math.radians(d) = d * (pi / 180) in float: enclosed with the product's rounding
    psi = (
        hd * (math.pi / 180.0) if "rover.heading_deg" in vals else Iv.point(sc.rover.heading, (N,))
    )
    if "rover.heading_deg" in vals:
        psi = psi.widen(psi.mag * 2.0 * EPS)
    v = get("rover.speed", sc.rover.speed)
    gx = get("goal.position.0", sc.goal.position[0])
    gy = get("goal.position.1", sc.goal.position[1])
    ox, oy, ovx, ovy = [], [], [], []
    for i, o in enumerate(sc.obstacles):
        p = f"obstacles.{i}."
        ox.append(get(p + "position.0", o.position[0]))
        oy.append(get(p + "position.1", o.position[1]))
        if p + "heading_deg" in vals or p + "speed" in vals:
            h = get(p + "heading_deg", o.heading_deg) * (math.pi / 180.0)
            h = h.widen(h.mag * 2.0 * EPS)
            sp = get(p + "speed", o.speed)
            # cos_sin_deg snaps multiples of 90 deg to the exact values, which the enclosure
            # of cos and sin over the interval contains
            ovx.append(sp * iv.cos(h))
            ovy.append(sp * iv.sin(h))
        else:
            vx, vy = o.velocity
            ovx.append(Iv.point(vx, (N,)))
            ovy.append(Iv.point(vy, (N,)))
    return CellState(x, y, psi, v, gx, gy, ox, oy, ovx, ovy)


def _membership_upper(z_lo: np.ndarray, d1: float, d2: float) -> np.ndarray:
    """Upper bound on eq. (13)'s ``F`` over ``z >= z_lo``: ``F`` is non-increasing."""
    u = (z_lo - d1) / (d2 - d1)
    f = np.where(u <= 0.5, 1.0 - 2.0 * u * u, 2.0 * (u - 1.0) ** 2)
    f = np.where(z_lo <= d1, 1.0, np.where(z_lo > d2, 0.0, f))
    return f


def _assessed(st: CellState, x: Iv, y: Iv, psi: Iv, law: FusedLaw) -> list[tuple[Iv, ...]]:
    """Per obstacle ``(dx, dy, tcpa, dcpa, distance)`` of :func:`avo_verify.adaptive_vo.
    _circle_one` with the assessed rover velocity (``assess_velocity``: along the LOS or the
    current heading), as intervals; :func:`avo_verify.geometry.cpa_xy`'s operations."""
    gx, gy = st.gx - x, st.gy - y
    if int(law.codes[6]) == 0:  # assess along the LOS: v (gx, gy) / |g|
        n = iv.sqrt(gx.sqr() + gy.sqr())
        vx, vy = st.v * (gx / n), st.v * (gy / n)
    else:
        vx, vy = st.v * iv.cos(psi), st.v * iv.sin(psi)
    out: list[tuple[Iv, ...]] = []
    for i in range(len(st.ox)):
        dx, dy = st.ox[i] - x, st.oy[i] - y
        Vx, Vy = st.ovx[i] - vx, st.ovy[i] - vy
        vv = Vx.sqr() + Vy.sqr()
        t = -(dx * Vx + dy * Vy) / vv
        t = iv.where(vv.hi <= 0.0, Iv.point(0.0, t.lo.shape), t)
        s = Iv(np.maximum(t.lo, 0.0), np.maximum(t.hi, 0.0))
        cx, cy = dx + Vx * s, dy + Vy * s
        dc = iv.sqrt(cx.sqr() + cy.sqr())
        r = iv.sqrt(dx.sqr() + dy.sqr())
        out.append((dx, dy, t, dc, r))
    return out


def _risk_upper(law: FusedLaw, cpa: list[tuple[Iv, ...]]) -> np.ndarray:
    """Upper bound on AVO's risk index (the maximum of eq. 12 over the obstacles), with room
    for the float evaluation's round-off (1e-12)."""
    p = law.risk_p
    worst = np.zeros(cpa[0][0].lo.shape) if cpa else np.zeros(0)
    for _, _, t, dc, r in cpa:
        f_d = _membership_upper(dc.lo, p[0], p[1])
        f_t = np.where(t.hi < 0.0, 0.0, _membership_upper(np.maximum(t.lo, 0.0), p[2], p[3]))
        f_r = _membership_upper(r.lo, p[4], p[5])
        worst = np.maximum(worst, (f_d + f_t + f_r) / 3.0)
    return np.where(np.isfinite(worst), worst + 1e-12, np.inf)


def _circle_empty(st: CellState, law: FusedLaw, cpa: list[tuple[Iv, ...]], ds: float):
    """Cells where no obstacle can be inside AVO's circle by rules (1), (3), (4) (rule 2
    only adds neighbours of obstacles inside): then ``Q = 0``, the LOS is not obstructed and
    the mode is target reaching whatever the risk index.

    Rule (1): distance ``>= d_safe``. Rule (3) ``dcpa``: ``DCPA >= d_safe``; ``point``: the
    obstacle's own path from now to its CPA stays ``d_safe`` away from the rover's position.
    Rule (4) ``predicted``: its distance at ``TCPA_d`` from the rover predicted there is at
    least the DCPA; ``current``: its path over ``[0, max TCPA]`` stays away from the rover.
    Each test has a margin of 1e-9 relative far above the float rules' round-off.
    """
    rule3, rule4 = int(law.codes[0]), int(law.codes[3])
    need = ds * (1.0 + 1e-9) + 1e-9
    if not cpa:
        return np.ones(0, dtype=bool)
    t_all = np.max([np.maximum(t.hi, 0.0) for _, _, t, _, _ in cpa], axis=0)
    ok = np.ones(cpa[0][0].lo.shape, dtype=bool)
    for i, (dx, dy, t, dc, r) in enumerate(cpa):
        ok &= r.lo >= need
        path_own = path_all = None
        if rule3 == 1:
            s = np.maximum(t.hi, 0.0)
            path_own = segment_distance_lower(
                dx, dy, dx + st.ovx[i] * Iv(s, s), dy + st.ovy[i] * Iv(s, s), pieces=16
            )
            ok &= path_own >= need
        else:
            ok &= dc.lo >= need
        if rule4 == 0:
            ok &= dc.lo >= need
        else:
            T = Iv(t_all, t_all)
            path_all = segment_distance_lower(
                dx, dy, dx + st.ovx[i] * T, dy + st.ovy[i] * T, pieces=16
            )
            ok &= path_all >= need
    return ok


def _vo_status(st: CellState, x: Iv, y: Iv, h: np.ndarray, law: FusedLaw, safety: float):
    """``(admissible, inadmissible)``: cells where the grid heading ``h`` (rad, a float per
    cell) is certainly admissible for :func:`avo_verify.velocity_obstacle.vo_heading` (every
    obstacle's relative path ``D - u t``, ``t`` in ``[0, horizon]``, stays outside its cone's
    radius), and cells where it certainly is not (some obstacle is certainly outside its cone
    now and certainly inside it at a time before the horizon). Both with room far above the
    round-off of :func:`avo_verify.velocity_obstacle.ttc_xy`."""
    hh = Iv.point(h)
    vx, vy = st.v * iv.cos(hh), st.v * iv.sin(hh)
    H = law.horizon
    adm = np.ones(h.shape, dtype=bool)
    inadm = np.zeros(h.shape, dtype=bool)
    if not math.isfinite(H):  # an infinite horizon: not enclosed
        return ~adm, inadm
    for i in range(len(st.ox)):
        dx, dy = st.ox[i] - x, st.oy[i] - y
        ux, uy = vx - st.ovx[i], vy - st.ovy[i]
        far = point_distance_upper(dx, dy)
        room = 1e-9 * (1.0 + far * far / safety)
        # the closest approach of the cell's centre along its centre velocity, then the
        # triangle inequality for the other points: |D - u t| is within r_B + |du| t of it
        cx, cy = 0.5 * (dx.lo + dx.hi), 0.5 * (dy.lo + dy.hi)
        wx, wy = 0.5 * (ux.lo + ux.hi), 0.5 * (uy.lo + uy.hi)
        r_b = 0.5 * np.hypot(dx.width, dy.width) * (1.0 + 1e-12)
        r_u = 0.5 * np.hypot(ux.width, uy.width) * (1.0 + 1e-12)
        ww = wx * wx + wy * wy
        t_star = np.clip(np.where(ww > 0.0, (cx * wx + cy * wy) / ww, 0.0), 0.0, H)
        slack = 1e-12 * (np.hypot(cx, cy) + np.sqrt(ww) * H) + 1e-300
        gap = np.hypot(cx - wx * t_star, cy - wy * t_star)
        Hx = H * (1.0 + 1e-6) + 1e-9
        lower = segment_distance_lower(dx, dy, dx - ux * Hx, dy - uy * Hx, pieces=8)
        lower = np.maximum(lower, gap - r_b - r_u * Hx - slack)
        adm &= lower > safety + room
        outside = iv.sqrt(dx.sqr() + dy.sqr()).lo > safety + room
        t_in = np.minimum(t_star, H * (1.0 - 1e-6))
        reach = np.hypot(cx - wx * t_in, cy - wy * t_in) + r_b + r_u * t_in + slack
        inadm |= outside & (reach < safety - room)
    return adm, inadm


def _subset(st: CellState, idx: np.ndarray) -> CellState:
    def f(a: Iv) -> Iv:
        return a[idx]

    return CellState(
        f(st.x), f(st.y), f(st.psi), f(st.v), f(st.gx), f(st.gy),
        [f(a) for a in st.ox], [f(a) for a in st.oy], [f(a) for a in st.ovx],
        [f(a) for a in st.ovy],
    )  # fmt: skip


def _vo_choice(now: CellState, px: np.ndarray, py: np.ndarray, los: np.ndarray, run, law, safety):
    """The grid index ``k`` :func:`avo_verify.velocity_obstacle.vo_heading` returns at every
    point of each cell, or -1 where it is not settled: headings ``0 .. k - 1`` certainly
    inadmissible and ``k`` certainly admissible. ``vo-single`` with several obstacles is
    settled at ``k = 0`` only (which obstacle it keeps is not enclosed); no admissible
    heading at all (the latest collision is chosen) is not enclosed."""
    choice = np.full(px.shape, -1, dtype=np.int64)
    searching = run.copy()
    offsets = np.asarray(law.offsets, dtype=float)
    for k in range(offsets.shape[0]):
        idx = np.flatnonzero(searching)
        if idx.size == 0:
            break
        if law.single and len(now.ox) > 1 and k > 0:
            break
        sub = _subset(now, idx)
        h = los[idx] + offsets[k]  # the float heading vo_heading tries
        adm, inadm = _vo_status(sub, Iv.point(px[idx]), Iv.point(py[idx]), h, law, safety)
        choice[idx[adm]] = k
        searching[idx[adm | ~inadm]] = False
    return choice


ROVER_KEYS = ("rover.", "goal.")
"""A box over a key with one of these prefixes makes the rover's path depend on the box."""


class _Flags:
    """Marks cells whose decision is not settled, with the first cause (code of
    :data:`CAUSES`) per cell; updates the two arrays in place."""

    def __init__(self, bad: np.ndarray, why: np.ndarray) -> None:
        self.bad, self.why = bad, why

    def __call__(self, mask: np.ndarray, code: int) -> None:
        self.why[:] = np.where(mask & ~self.bad, code, self.why)
        self.bad |= mask


def enclose(spec, law: FusedLaw, lo: np.ndarray, hi: np.ndarray, threshold: float) -> Enclosure:
    """Run the interval closed loop over the cells ``[lo, hi]`` (each (N, d)).

    Parameters
    ----------
    spec : CertifySpec
    law : FusedLaw
        The method's compiled law (:func:`avo_verify.fused.fused_law`).
    lo, hi : ndarray, shape (N, d)
        The cells, in the spec's key order.
    threshold : float
        A cell whose bound falls below it is given up (it cannot be certified).
    """
    sc = spec.scenario
    st = initial_state(spec, lo, hi)
    N = lo.shape[0]
    dt, c = float(sc.sim.dt), float(sc.rover.c)
    safety = float(sc.safety.min_separation)
    ox, oy = list(st.ox), list(st.oy)
    M = len(ox)
    bound = np.full(N, np.inf)
    upper = np.full(N, np.inf)
    for i in range(M):  # t = 0: the separation the simulator starts from
        dx, dy = ox[i] - st.x, oy[i] - st.y
        d = iv.sqrt(dx.sqr() + dy.sqr())
        bound = np.minimum(bound, np.maximum(d.lo * (1.0 - 8.0 * EPS), 0.0))
        upper = np.minimum(upper, point_distance_upper(dx, dy))
    point = not any(k.startswith(ROVER_KEYS) for k in spec.keys)
    if point:
        return _enclose_point(spec, law, st, ox, oy, bound, upper, threshold)
    return _enclose_boxes(spec, law, st, ox, oy, bound, upper, threshold, dt, c, safety)


def _enclose_point(spec, law, st, ox, oy, bound, upper, threshold) -> Enclosure:
    """The closed loop where the rover's start is a point: its float path per cell
    (:mod:`properties.certify.float_path`) while every decision is settled, intervals for the
    obstacles and the decisions."""
    sc = spec.scenario
    N, M = bound.shape[0], len(ox)
    dt, c, v = float(sc.sim.dt), float(sc.rover.c), float(sc.rover.speed)
    om = math.inf if sc.rover.omega_max is None else float(sc.rover.omega_max)
    gx, gy, gr = float(sc.goal.position[0]), float(sc.goal.position[1]), float(sc.goal.radius)
    safety = float(sc.safety.min_separation)
    px, py, ppsi, prev, mode_prev = float_path.new_paths(
        N, sc.rover.position[0], sc.rover.position[1], sc.rover.heading
    )
    active = np.full(N, math.hypot(gx - px[0], gy - py[0]) > gr)
    unsettled = np.full(N, -1)
    stopped = np.full(N, -1)
    cause = np.zeros(N, dtype=np.int64)
    los = np.empty(N)
    psi_des = np.empty(N)
    mode = np.zeros(N, dtype=np.int8)
    arrive = np.zeros(N, dtype=np.bool_)
    steer = (bool(law.feedforward), float(law.jump_limit), bool(law.restart_on_switch))
    rover, goal = (v, c, om, dt), (gx, gy, gr)
    for k in range(sc.sim.n_steps):
        run = active & (unsettled < 0) & (stopped < 0)
        if not run.any():
            break
        bad = np.zeros(N, dtype=bool)
        why = np.zeros(N, dtype=np.int64)
        flag = _Flags(bad, why)
        float_path.los_angles(px, py, gx, gy, los)
        x, y, psi = Iv.point(px), Iv.point(py), Iv.point(ppsi)
        now = replace(st, ox=ox, oy=oy)
        psi_des[:] = los
        mode[:] = 0
        if law.kind == KIND_AVO:
            cpa = _assessed(now, x, y, psi, law)
            target_mode = _risk_upper(law, cpa) < float(law.threshold)
            target_mode |= _circle_empty(now, law, cpa, safety)
            flag(~target_mode, 3)
        elif law.kind == KIND_VO:
            choice = _vo_choice(now, px, py, los, run, law, safety)
            flag(run & (choice < 0), 4)
            k_ok = np.maximum(choice, 0)
            psi_des[:] = los + np.asarray(law.offsets, dtype=float)[k_ok]
            mode[:] = np.where(choice == 0, 0, 1)
        else:
            assert law.kind == KIND_STRAIGHT
        unsettled = np.where(run & bad, k, unsettled)
        cause = np.where(run & bad, why, cause)
        run &= ~bad
        x0, y0 = px.copy(), py.copy()
        float_path.steer_and_step(
            px, py, ppsi, prev, mode_prev, psi_des, mode, run, steer, rover, goal, arrive
        )
        x1, y1 = Iv.point(px), Iv.point(py)
        xs, ys = Iv.point(x0), Iv.point(y0)
        for i in range(M):
            ox1 = ox[i] + st.ovx[i] * dt
            oy1 = oy[i] + st.ovy[i] * dt
            d0x, d0y = ox[i] - xs, oy[i] - ys
            low_i = segment_distance_lower(d0x, d0y, ox1 - x1, oy1 - y1)
            bound = np.where(run, np.minimum(bound, low_i), bound)
            upper = np.where(run, np.minimum(upper, point_distance_upper(d0x, d0y)), upper)
            ox[i], oy[i] = ox1, oy1
        active &= ~(run & arrive)
        stopped = np.where(run & (bound < threshold), k, stopped)
    complete = (unsettled < 0) & (stopped < 0)
    return Enclosure(np.where(complete, bound, np.nan), upper, complete, unsettled, stopped, cause)


def _enclose_boxes(spec, law, st, ox, oy, bound, upper, threshold, dt, c, safety) -> Enclosure:
    """The closed loop where the rover's start is a box too (rover or goal keys): the rover
    step, the heading law and the LOS in interval arithmetic (the obstacle-ignoring branches
    only: a cell where AVO may avoid or VO may leave the LOS is unsettled)."""
    sc = spec.scenario
    N, M = bound.shape[0], len(ox)
    step = RoverStep(c, dt)
    x, y, psi = st.x, st.y, st.psi
    gr = float(sc.goal.radius)
    g = iv.sqrt((st.gx - x).sqr() + (st.gy - y).sqr())
    active = ~(g.hi * (1.0 + 8.0 * EPS) <= gr)  # certainly at the goal: no step runs
    # a cell that may start inside the goal circle, or not: unsettled at step 0
    unsettled = np.where(active & (g.lo <= gr * (1.0 + 1e-12)), 0, -1)
    cause = np.where(unsettled == 0, 1, 0)
    maybe_done = np.zeros(N, dtype=bool)  # some point of the cell may have reached the goal
    stopped = np.full(N, -1)
    prev: Iv | None = None
    ff, jump = law.feedforward, float(law.jump_limit)
    for k in range(sc.sim.n_steps):
        run = active & (unsettled < 0) & (stopped < 0)
        if not run.any():
            break
        bad = np.zeros(N, dtype=bool)
        why = np.zeros(N, dtype=np.int64)
        flag = _Flags(bad, why)
        now = replace(st, ox=ox, oy=oy)
        psi_los, ok = iv.atan2(st.gy - y, st.gx - x)
        flag(~ok, 2)
        if law.kind == KIND_AVO:
            cpa = _assessed(now, x, y, psi, law)
            target_mode = _risk_upper(law, cpa) < float(law.threshold)
            target_mode |= _circle_empty(now, law, cpa, safety)
            flag(~target_mode, 3)
        elif law.kind == KIND_VO:
            flag(np.ones(N, dtype=bool), 4)  # the grid's float headings need a point rover
        psi_des = psi_los
        target, ok = unwrap_near(psi_des, psi)  # the heading law of _steer_rows
        flag(~ok, 2)
        if ff and prev is not None:
            change, ok = wrap_angle(psi_des - prev)
            flag(~ok, 2)
            fresh = change.abs().lo > jump  # certainly a jump: no derivative
            flag(~fresh & (change.mag > jump), 2)  # may or may not be one
            rate = iv.where(fresh, Iv.point(0.0, (N,)), change / dt)
            tau = target + rate / c
        else:
            tau = target  # the first step (prev is NaN) or no feedforward
        prev = psi_des
        x1, y1, psi1 = step(x, y, psi, tau, st.v)
        flag(~(x1.bounded() & y1.bounded() & psi1.bounded()), 5)
        unsettled = np.where(run & bad, k, unsettled)
        cause = np.where(run & bad, why, cause)
        run &= ~bad
        # the separation over the step, and the step-start distance for the upper bound
        for i in range(M):
            ox1 = ox[i] + st.ovx[i] * dt
            oy1 = oy[i] + st.ovy[i] * dt
            d0x, d0y = ox[i] - x, oy[i] - y
            low_i = segment_distance_lower(d0x, d0y, ox1 - x1, oy1 - y1)
            bound = np.where(run, np.minimum(bound, low_i), bound)
            up_i = point_distance_upper(d0x, d0y)
            upper = np.where(run & ~maybe_done, np.minimum(upper, up_i), upper)
            ox[i], oy[i] = ox1, oy1
        stopped = np.where(run & (bound < threshold), k, stopped)
        # goal entry on the chord: the episode ends at this step where dg <= r
        g0x, g0y = st.gx - x, st.gy - y
        g1x, g1y = st.gx - x1, st.gy - y1
        dg_lo = segment_distance_lower(g0x, g0y, g1x, g1y)
        dg_hi = np.minimum(point_distance_upper(g0x, g0y), point_distance_upper(g1x, g1y))
        arrived = run & (dg_hi <= gr * (1.0 - 1e-12))
        maybe_done |= run & (dg_lo <= gr * (1.0 + 1e-12))
        active &= ~arrived
        x, y, psi = x1, y1, psi1
    complete = (unsettled < 0) & (stopped < 0)
    return Enclosure(np.where(complete, bound, np.nan), upper, complete, unsettled, stopped, cause)
