"""The Adaptive Velocity Obstacle (AVO) controller of the paper's section 3, batched.

Named ``adaptive_vo`` / :class:`AdaptiveVO` because "AVO" already means the acceleration
velocity obstacle of RVO2's authors.

Two modes. *Target reaching*: the LOS law (eqs. 6, 8). *Avoidance* (eq. 9): the desired
heading is ``psi_LOS +/- alpha`` with ``alpha`` the half-angle of the cone from the rover to the
adaptive circle :math:`C(t)` built by :func:`adaptive_circle`. The switch (section 3.3) is to
avoidance when the risk index flag (eqs. 11-13, :mod:`avo_verify.risk`) is raised *and* the
LOS is obstructed by the circle.

The circle (section 3.2). In the LOS frame (rover at the origin, waypoint on +x), an obstacle
is *inside* when

1. its distance to the rover is below ``d_safe = C_s``;
2. it is within ``2 d_safe`` of an obstacle already inside;
3. its closest approach is dangerous (``DCPA_k < d_safe`` by default; see :attr:`rule3`);
4. at ``TCPA_d``, the time of the most dangerous closest approach, it is within ``d_safe`` of
   the rover (see :attr:`rule4`).

With ``Q`` obstacles inside, ``H = max_q |y_q| + C_s``, ``W = max_q |x_q - x_mc| + C_s`` and
``R = max(W, H)``, where ``(x_mc, y_mc)`` is ``CPA_d``, the closest-approach point of the most
dangerous obstacle, and ``d_s`` is the rover's distance to it. ``H`` measures extent from the
LOS axis and ``W`` from ``x_mc`` along it, so the circle is centred on the LOS at ``x_mc``; the
LOS is *obstructed* when the segment from the rover to the waypoint meets that circle.

The paper leaves gaps; every resolution is a field of :class:`AdaptiveVOParams`, the
defaults are the readings we defend, and :meth:`AdaptiveVOParams.paper` is the literal reading
(registry name ``avo-paper``). Reports print :meth:`AdaptiveVO.describe`.

Implementation: the per-episode decision (:func:`_circle_one`, :func:`decide_one`) is
written as plain scalar code, close to the paper's rule list, and compiled with numba; the
batch loop runs over episodes inside the compiled code, so one call serves ``B`` episodes at a
fraction of a microsecond each (``avo-verify bench``). The heading law is shared with
``straight`` (:class:`avo_verify.guidance.HeadingLaw`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from ._jit import inlined_kernel, inlined_refcount_free_kernel, kernel, refcount_free_kernel
from .controller import MODE_TARGET, ControlOutput, Observation
from .geometry import cpa_xy, wrap_angle_xy
from .guidance import HeadingLaw, los_angle
from .risk import RiskParams, chance_margin, index_scalar, quantile

__all__ = [
    "AdaptiveCircle",
    "AdaptiveVO",
    "AdaptiveVOParams",
    "adaptive_circle",
    "paper_variant",
    "uncertainty_aware",
]

_CHOICES: dict[str, tuple[str, ...]] = {
    "rule3": ("dcpa", "point"),
    "danger": ("first-conflict", "dcpa", "point"),
    "rule2": ("transitive", "once"),
    "rule4": ("predicted", "current"),
    "cone_angle": ("tangent-cpa", "atan2", "tangent"),
    "side": ("safest", "least-turn", "away"),
    "assess_velocity": ("los", "current"),
}


@dataclass(frozen=True)
class AdaptiveVOParams:
    """Every choice the paper leaves open, with the default we defend.

    Attributes
    ----------
    risk : RiskParams
        ``C_t`` and the ``(d1, d2)`` bounds of eq. (13); the paper's values.
    assess_velocity : {"los", "current"}
        The rover velocity that DCPA/TCPA (eqs. 4-5, rules 3-4, the risk index) are computed
        with. ``"los"`` (default): the velocity the rover would have in target-reaching mode,
        ``v`` along the LOS, so the circle answers "is it safe to head for the waypoint now?"
        and avoidance lasts until the LOS is clear. ``"current"`` (paper, literal: eq. 5 uses
        the rover's actual velocity): once the avoidance heading makes every DCPA safe the
        circle empties, the mode returns to target reaching, the LOS heading is unsafe again,
        and the controller chatters between the modes at every step.
    rule3 : {"dcpa", "point"}
        Rule (3) "``|p_s - CPA_k| < d_safe``". ``"dcpa"`` (default) reads it as
        ``DCPA_k < d_safe``: the obstacle's closest approach to the rover is unsafe.
        ``"point"`` (paper, literal) compares the rover's *current* position with the point
        where obstacle k will be at its closest approach, which for a distant encounter is
        almost never within ``d_safe`` until it is too late.
    danger : {"first-conflict", "dcpa", "point"}
        How the most dangerous obstacle ``d`` (whose ``CPA_d``, ``TCPA_d`` build the circle) is
        chosen. ``"first-conflict"`` (default): among approaching obstacles with
        ``DCPA < d_safe``, the one with the earliest TCPA (the conflict that comes first); if
        there is none, the smallest DCPA among approaching obstacles; receding ones last.
        ``"dcpa"``: the smallest DCPA among approaching obstacles; two obstacles on collision
        courses (both DCPA ~ 0) then swap on round-off and the circle jumps between them.
        ``"point"`` (paper): argmin of ``|p_s - CPA_k|``.
    rule2 : {"transitive", "once"}
        Rule (2) applied until no obstacle is added (clusters, default) or in one pass over
        the obstacles found by rules (1), (3), (4) (paper, literal).
    rule4 : {"predicted", "current"}
        Rule (4): obstacle ``l``'s position at ``TCPA_d`` against the rover's position
        *predicted* at ``TCPA_d`` along the assessed velocity (default), or against its
        *current* position (paper, literal). Under ``rule3="dcpa"`` the predicted reading adds
        no obstacle (being within ``d_safe`` at a future time implies ``DCPA < d_safe``); it
        matters with the literal rule 3.
    cone_angle : {"tangent-cpa", "atan2", "tangent"}
        Half-angle ``alpha`` of the avoidance cone around the LOS, from ``R`` and ``d_s =
        |CPA_d| = hypot(x_mc, y_mc)``. ``"tangent-cpa"`` (default): ``asin(min(1, R / d_s))``,
        the tangent angle of a circle of radius ``R`` seen at distance ``d_s``. It is *not* the
        tangent to the circle as constructed: that circle is centred at ``(x_mc, 0)``, and
        ``d_s >= |x_mc|``, so whenever ``y_mc != 0`` this edge is narrower and passes inside
        the circle (a static obstacle at (12, 4.9) m: 49.8 deg against 55.6 deg, the edge
        0.73 m inside). ``"tangent"``: ``asin(min(1, R / |x_mc|))``, the tangent to the circle
        as constructed (``pi / 2`` when the rover is inside it). ``"atan2"``: ``atan2(R, d_s)``
        as eq. (9) writes it (the edge passes through the circle when ``d_s`` is small). The
        default stays ``"tangent-cpa"`` because it is what measures better: on the built-ins
        the exact tangent violates ``C_s`` in ``swarm`` (2.57 m: the rover sits inside a circle
        of R = 26-33 m, runs at ``alpha = pi / 2`` beside an obstacle the circle contains),
        ``"tangent-cpa"`` keeps it everywhere (``python benchmarks/ablation.py``).
    side : {"safest", "least-turn", "away"}
        The ``+/-`` of eq. (9). ``"safest"`` (default): the edge whose heading gives the larger
        smallest DCPA over the visible obstacles (ties: least turn). ``"least-turn"``: the edge
        nearest the current heading. ``"away"``: opposite to the lateral side of ``CPA_d``.
    hold_side : bool
        Keep the side chosen at the start of an avoidance encounter until it ends (default);
        the paper's reading chooses afresh at every step, which may flip the manoeuvre.
    feedforward : bool
        Include ``psi_d' / c`` in the command (eqs. 8 and 10).
    derivative_on_switch : bool
        Differentiate the desired heading across a mode switch too. Eq. (9)'s heading jumps
        by ``alpha`` at a switch, so the causal difference is a spike of ``alpha / dt``; the
        default (False) drops the derivative on that step. The paper's reading keeps it.
    feedforward_jump : float
        A change of the desired heading larger than this in one step (rad) is a discontinuity
        (an obstacle entered or left the circle, ``R`` jumped), not motion to differentiate:
        the derivative term is dropped on that step. Default 0.1 rad; a smooth ``psi_dc``
        of the paper's rover turns by less than 0.01 rad/s. The paper's reading: ``inf``.
    """

    risk: RiskParams = field(default_factory=RiskParams)
    assess_velocity: Literal["los", "current"] = "los"
    rule3: Literal["dcpa", "point"] = "dcpa"
    danger: Literal["first-conflict", "dcpa", "point"] = "first-conflict"
    rule2: Literal["transitive", "once"] = "transitive"
    rule4: Literal["predicted", "current"] = "predicted"
    cone_angle: Literal["tangent-cpa", "atan2", "tangent"] = "tangent-cpa"
    side: Literal["safest", "least-turn", "away"] = "safest"
    hold_side: bool = True
    feedforward: bool = True
    derivative_on_switch: bool = False
    feedforward_jump: float = 0.1

    def __post_init__(self) -> None:
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"AdaptiveVOParams.{name} must be one of {allowed}")

    @classmethod
    def paper(cls) -> AdaptiveVOParams:
        """The paper's literal reading (registry name ``avo-paper``)."""
        return cls(
            assess_velocity="current",
            rule3="point",
            danger="point",
            rule2="once",
            rule4="current",
            cone_angle="atan2",
            side="least-turn",
            hold_side=False,
            derivative_on_switch=True,
            feedforward_jump=float("inf"),
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of every parameter (for reports)."""
        d = asdict(self)
        d["risk"] = asdict(self.risk)
        return d


# integer codes of the string options, for the compiled kernels
_CODES: dict[str, dict[str, int]] = {
    name: {v: i for i, v in enumerate(values)} for name, values in _CHOICES.items()
}


@dataclass(frozen=True)
class AdaptiveCircle:
    """The circle ``C(t)`` of section 3.2 for a batch (shapes ``(B,)`` unless stated).

    Attributes
    ----------
    inside : ndarray of bool, shape (B, M)
        Obstacles inside the circle.
    count : ndarray of int
        ``Q``, the number inside.
    danger : ndarray of int
        Index ``d`` of the most dangerous obstacle (-1 where none is visible).
    center_x : ndarray
        ``x_mc``: along-LOS coordinate of ``CPA_d`` (m), the circle's centre ``(x_mc, 0)``.
    cpa_y : ndarray
        ``y_mc``: lateral LOS coordinate of ``CPA_d`` (m).
    radius : ndarray
        ``R = max(W, H)`` (m); 0 where ``Q = 0``.
    d_s : ndarray
        Distance from the rover to ``CPA_d`` (m).
    tcpa, dcpa, distance : ndarray, shape (B, M)
        Per-obstacle TCPA (s), DCPA (m) and current distance (m) (NaN where not visible).
    risk : ndarray
        Risk index of the encounter: the maximum of eq. (12) over the visible obstacles.
    """

    inside: np.ndarray
    count: np.ndarray
    danger: np.ndarray
    center_x: np.ndarray
    cpa_y: np.ndarray
    radius: np.ndarray
    d_s: np.ndarray
    tcpa: np.ndarray
    dcpa: np.ndarray
    distance: np.ndarray
    risk: np.ndarray

    @classmethod
    def empty(cls, B: int, M: int) -> AdaptiveCircle:
        """Output buffers for the kernels."""
        return cls(
            inside=np.zeros((B, M), dtype=np.bool_),
            count=np.zeros(B, dtype=np.int64),
            danger=np.full(B, -1, dtype=np.int64),
            center_x=np.zeros(B),
            cpa_y=np.zeros(B),
            radius=np.zeros(B),
            d_s=np.zeros(B),
            tcpa=np.full((B, M), np.nan),
            dcpa=np.full((B, M), np.nan),
            distance=np.full((B, M), np.nan),
            risk=np.zeros(B),
        )


_BIG = 1e12


@inlined_kernel
def _los_axis(gx, gy):  # pragma: no cover - compiled
    """``(distance, ex, ey)``: the distance to the waypoint ``(gx, gy)`` ahead of the rover
    (m) and the unit LOS axis (``(1, 0)`` at the waypoint). ``sqrt``, not ``hypot``: cheaper,
    and no overflow at metre scale."""
    n = math.sqrt(gx * gx + gy * gy)
    return (n, gx / n, gy / n) if n > 0.0 else (n, 1.0, 0.0)


@inlined_kernel
def _cpa_point(b, i, px, py, obs, t, scratch):  # pragma: no cover - compiled
    """Obstacle ``i``'s position at its closest approach ``max(t, 0)`` into ``scratch[0:2, i]``
    and its distance from the rover ``(px, py)`` into ``scratch[2, i]`` (m)."""
    s = max(t, 0.0)
    scratch[0, i] = obs[b, i, 0] + obs[b, i, 2] * s
    scratch[1, i] = obs[b, i, 1] + obs[b, i, 3] * s
    qx, qy = scratch[0, i] - px, scratch[1, i] - py
    scratch[2, i] = math.sqrt(qx * qx + qy * qy)


@inlined_kernel
def _circle_one(
    b, px, py, vx, vy, ex, ey, d_safe, env, circ, scratch
):  # pragma: no cover - compiled; tested through adaptive_circle and AdaptiveVO
    """Section 3.2, rules (1)-(4), for one episode.

    Episode ``b`` of the batch arrays: ``(px, py)`` rover position (m), ``(vx, vy)`` its
    assessed velocity (m/s), ``(ex, ey)`` the unit LOS axis; ``env`` is ``(obs, vis, margin,
    risk_p, codes)``: ``obs`` (B, M, 4) estimates, ``vis`` (B, M) mask, the risk bounds and
    the option codes (rules 3, danger, 2, 4 first); ``circ`` is ``(inside, tcpa, dcpa,
    dist)``. Obstacle ``i``'s safety distance is ``d_safe + margin[b, i]`` (m;
    ``margin`` is 0 for ``avo``, the chance-constraint tightening for ``avo-ua``), and its
    DCPA and distance enter the risk index reduced by ``margin[b, i]``. Fills row ``b`` of
    ``inside``, ``tcpa``, ``dcpa``, ``dist`` and returns
    ``(count, d, x_mc, y_mc, R, d_s, risk)``. ``scratch`` is a (4, M) work buffer (CPA x,
    CPA y, distance to the CPA, rule-2 seed). Rows are indexed, never sliced: a numba array
    view per episode costs more than the whole rule set.
    """
    obs, vis, margin, risk_p, codes = env
    rule3, danger, rule2, rule4 = codes[0], codes[1], codes[2], codes[3]
    inside, tcpa, dcpa, dist = circ
    M = obs.shape[1]
    risk = 0.0
    # the CPA points of all obstacles are needed by the literal rule 3 and danger order only
    every_point = rule3 == 1 or danger == 2
    # one pass: CPA, distance, risk index, and the most dangerous obstacle d so far
    d = -1
    best = np.inf
    for i in range(M):
        inside[b, i] = False
        if not vis[b, i]:
            continue
        dx, dy = obs[b, i, 0] - px, obs[b, i, 1] - py
        t, dc = cpa_xy(dx, dy, obs[b, i, 2] - vx, obs[b, i, 3] - vy)
        r = math.sqrt(dx * dx + dy * dy)
        tcpa[b, i], dcpa[b, i], dist[b, i] = t, dc, r
        if every_point:
            _cpa_point(b, i, px, py, obs, t, scratch)
        mi = margin[b, i]
        risk = max(risk, index_scalar(dc - mi, t, r - mi, risk_p))
        approaching = t > 0.0
        if danger == 0:  # first conflict
            if approaching and dc < d_safe + mi:
                key = t
            elif approaching:
                key = _BIG + dc
            else:
                key = 2.0 * _BIG + r
        elif danger == 1:  # smallest DCPA
            key = dc + (0.0 if approaching else _BIG)
        else:  # paper: |p_s - CPA_k|
            key = scratch[2, i]
        if key < best:
            best, d = key, i
    if d < 0:
        return 0, -1, 0.0, 0.0, 0.0, 0.0, risk
    if not every_point:
        _cpa_point(b, d, px, py, obs, tcpa[b, d], scratch)
    t_d = max(tcpa[b, d], 0.0)

    # rules (1), (3), (4)
    rx = px + (vx * t_d if rule4 == 0 else 0.0)
    ry = py + (vy * t_d if rule4 == 0 else 0.0)
    for i in range(M):
        if not vis[b, i]:
            continue
        ds = d_safe + margin[b, i]
        if dist[b, i] < ds or (dcpa[b, i] if rule3 == 0 else scratch[2, i]) < ds:
            inside[b, i] = True  # rule (1) or (3)
            continue
        ax = obs[b, i, 0] + obs[b, i, 2] * t_d
        ay = obs[b, i, 1] + obs[b, i, 3] * t_d
        inside[b, i] = (ax - rx) ** 2 + (ay - ry) ** 2 < ds * ds  # rule (4)
    # rule (2): neighbours within 2 d_safe of an inside obstacle; to a fixed point or once
    passes = M if rule2 == 0 else 1
    for i in range(M):
        scratch[3, i] = 1.0 if inside[b, i] else 0.0
    for _ in range(passes):
        changed = False
        for j in range(M):
            if inside[b, j] or not vis[b, j]:
                continue
            for i in range(M):
                if scratch[3, i] > 0.0 and i != j:
                    sx, sy = obs[b, i, 0] - obs[b, j, 0], obs[b, i, 1] - obs[b, j, 1]
                    # 2 d_safe with equal distances (and bit-equal to 4 d_safe^2 then)
                    reach = 2.0 * d_safe + margin[b, i] + margin[b, j]
                    if sx * sx + sy * sy <= reach * reach:
                        inside[b, j] = True
                        changed = True
                        break
        if not changed:
            break
        for i in range(M):
            scratch[3, i] = 1.0 if inside[b, i] else 0.0

    # LOS frame: x along (ex, ey), y to its left
    x_mc = (scratch[0, d] - px) * ex + (scratch[1, d] - py) * ey
    y_mc = -(scratch[0, d] - px) * ey + (scratch[1, d] - py) * ex
    count = 0
    h = -np.inf
    w = -np.inf
    for i in range(M):
        if inside[b, i]:
            count += 1
            xq = (obs[b, i, 0] - px) * ex + (obs[b, i, 1] - py) * ey
            yq = -(obs[b, i, 0] - px) * ey + (obs[b, i, 1] - py) * ex
            # max(a_q) + d equals max(a_q + d) bit for bit (rounding is monotone)
            ds = d_safe + margin[b, i]
            h = max(h, abs(yq) + ds)
            w = max(w, abs(xq - x_mc) + ds)
    radius = max(w, h) if count > 0 else 0.0
    return count, d, x_mc, y_mc, radius, scratch[2, d], risk


@kernel
def _circle_batch(
    rover_xy,
    vel,
    goal,
    obstacles,
    visible,
    d_safe,
    margin,
    risk_p,
    codes,
    out_i,
    out_f,
    inside,
    tcpa,
    dcpa,
    dist,
):  # pragma: no cover - compiled
    scratch = np.empty((4, obstacles.shape[1]))
    for b in range(rover_xy.shape[0]):
        gx, gy = goal[b, 0] - rover_xy[b, 0], goal[b, 1] - rover_xy[b, 1]
        _, ex, ey = _los_axis(gx, gy)
        env = (obstacles, visible, margin, risk_p, codes)
        res = _circle_one(b, rover_xy[b, 0], rover_xy[b, 1], vel[b, 0], vel[b, 1], ex, ey,
                          d_safe[b], env, (inside, tcpa, dcpa, dist), scratch)  # fmt: skip
        out_i[b, 0], out_i[b, 1] = res[0], res[1]
        out_f[b, 0], out_f[b, 1], out_f[b, 2], out_f[b, 3], out_f[b, 4] = res[2:]


def _kernel_codes(params: AdaptiveVOParams) -> np.ndarray:
    names = ("rule3", "danger", "rule2", "rule4", "cone_angle", "side", "assess_velocity")
    return np.array([_CODES[n][getattr(params, n)] for n in names], dtype=np.int64)


def adaptive_circle(
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    obstacles: np.ndarray,
    visible: np.ndarray,
    d_safe: np.ndarray,
    params: AdaptiveVOParams | None = None,
    margin: np.ndarray | None = None,
) -> AdaptiveCircle:
    """Build the adaptive circle of section 3.2, rules (1)-(4), for a batch.

    Parameters
    ----------
    position, velocity : ndarray, shape (B, 2)
        Rover positions (m) and the velocities (m/s) the closest approaches are computed with.
    goal : ndarray, shape (B, 2)
        Waypoints (m); they fix the LOS frame.
    obstacles : ndarray, shape (B, M, 4)
        Obstacle estimates ``(x, y, vx, vy)`` (m, m/s).
    visible : ndarray of bool, shape (B, M)
        Obstacles that have an estimate; the others are ignored.
    d_safe : ndarray, shape (B,)
        ``d_safe = C_s`` (m).
    params : AdaptiveVOParams, optional
        Gap resolutions (defaults: the defended reading).
    margin : ndarray, shape (B, M), optional
        Per-obstacle inflation of ``d_safe`` (m), e.g. :func:`avo_verify.risk.chance_margin`;
        default 0.

    Returns
    -------
    AdaptiveCircle
    """
    params = params or AdaptiveVOParams()
    obstacles = np.ascontiguousarray(obstacles, dtype=float)
    B, M = obstacles.shape[:2]
    c = AdaptiveCircle.empty(B, M)
    out_i = np.zeros((B, 2), dtype=np.int64)
    out_f = np.zeros((B, 5))
    _circle_batch(
        np.ascontiguousarray(position, dtype=float),
        np.ascontiguousarray(velocity, dtype=float),
        np.ascontiguousarray(goal, dtype=float),
        obstacles,
        np.ascontiguousarray(visible, dtype=np.bool_),
        np.ascontiguousarray(np.broadcast_to(d_safe, (B,)), dtype=float),
        np.zeros((B, M)) if margin is None else np.ascontiguousarray(margin, dtype=float),
        params.risk.bounds(),
        _kernel_codes(params),
        out_i,
        out_f,
        c.inside,
        c.tcpa,
        c.dcpa,
        c.distance,
    )
    c.count[:], c.danger[:] = out_i[:, 0], out_i[:, 1]
    c.center_x[:], c.cpa_y[:], c.radius[:], c.d_s[:], c.risk[:] = out_f.T
    return c


@refcount_free_kernel
def _worst_dcpa(b, px, py, speed, heading, obs, vis, margin):  # pragma: no cover - compiled
    """Smallest ``DCPA - margin`` over episode ``b``'s visible obstacles if the rover held
    ``heading`` (m)."""
    vx, vy = speed * math.cos(heading), speed * math.sin(heading)
    worst = np.inf
    for i in range(obs.shape[1]):
        if vis[b, i]:
            _, dc = cpa_xy(
                obs[b, i, 0] - px, obs[b, i, 1] - py, obs[b, i, 2] - vx, obs[b, i, 3] - vy
            )
            worst = min(worst, dc - margin[b, i])
    return worst


def decide_one(b, ins, outs, scratch):  # pragma: no cover - compiled; tested through AdaptiveVO
    """Section 3.3's switch and eq. (9) for episode ``b``; fills row ``b`` of the outputs.

    ``ins`` is the tuple of :data:`DECISION_INPUTS`, ``outs`` that of
    :data:`DECISION_OUTPUTS` (the arrays whose row ``b`` is filled); ``scratch`` is a (4, M)
    work buffer. The fused episode kernel (:mod:`avo_verify.fused`) calls it for its active
    rows only.

    Compiled without reference counting and inlined into its callers, the row loops
    :func:`_decide_rows` and :func:`avo_verify.fused._steer_rows`, which have no refcounts
    either: there the per-episode call costs nothing (from a refcounting loop it cost a
    quarter of the decision).
    """
    (
        rover, speed, goal, obstacles, visible, d_safe, margin, risk_p, threshold, codes,
        hold_side, prev_side, prev_mode,
    ) = ins  # fmt: skip
    psi_des, mode, side, out_i, out_f, inside, tcpa, dcpa, dist = outs
    cone_angle, side_rule, assess = codes[4], codes[5], codes[6]
    px, py, psi = rover[b, 0], rover[b, 1], rover[b, 2]
    gx, gy = goal[b, 0] - px, goal[b, 1] - py
    d_goal, ex, ey = _los_axis(gx, gy)
    psi_los = los_angle(px, py, goal[b, 0], goal[b, 1])
    # along the LOS the velocity is the unit LOS vector's (the same to an ulp as cos and sin
    # of psi_los, and cheaper)
    if assess == 0:
        vx, vy = speed[b] * ex, speed[b] * ey
    else:
        vx, vy = speed[b] * math.cos(psi), speed[b] * math.sin(psi)
    env = (obstacles, visible, margin, risk_p, codes)
    circ = (inside, tcpa, dcpa, dist)
    count, d, x_mc, y_mc, radius, d_s, risk = _circle_one(
        b, px, py, vx, vy, ex, ey, d_safe[b], env, circ, scratch
    )
    out_i[b, 0], out_i[b, 1] = count, d
    out_f[b, 0], out_f[b, 1], out_f[b, 2], out_f[b, 3], out_f[b, 4] = (
        x_mc,
        y_mc,
        radius,
        d_s,
        risk,
    )
    obstructed = count > 0 and x_mc - radius < d_goal and x_mc + radius > 0.0
    avoid = risk >= threshold and obstructed
    if not avoid:
        side[b], mode[b], psi_des[b] = 0.0, 0, psi_los
        return
    if cone_angle == 0:  # tangent angle of a circle R at distance d_s (not the circle's)
        alpha = math.asin(min(1.0, radius / d_s)) if d_s > 0.0 else 0.5 * math.pi
    elif cone_angle == 2:  # tangent to the circle as constructed, centred at (x_mc, 0)
        c_d = abs(x_mc)
        alpha = math.asin(min(1.0, radius / c_d)) if c_d > 0.0 else 0.5 * math.pi
    else:
        alpha = math.atan2(radius, d_s)
    # s = 0: a tie, broken by the least turn (computed only then)
    if hold_side and prev_mode[b] == 1 and prev_side[b] != 0.0:
        s = prev_side[b]
    elif side_rule == 1:
        s = 0.0
    elif side_rule == 2:
        s = -1.0 if y_mc > 0.0 else (1.0 if y_mc < 0.0 else 0.0)
    else:
        left = _worst_dcpa(b, px, py, speed[b], psi_los + alpha, obstacles, visible, margin)
        right = _worst_dcpa(b, px, py, speed[b], psi_los - alpha, obstacles, visible, margin)
        s = 1.0 if left > right else (-1.0 if right > left else 0.0)
    if s == 0.0:
        s = -1.0 if wrap_angle_xy(psi - psi_los) < 0.0 else 1.0
    side[b], mode[b], psi_des[b] = s, 1, psi_los + s * alpha


decide_one = inlined_refcount_free_kernel(decide_one)


DECISION_INPUTS: tuple[str, ...] = (
    "rover",
    "speed",
    "goal",
    "obstacles",
    "visible",
    "d_safe",
    "margin",
    "risk_p",
    "threshold",
    "codes",
    "hold_side",
    "prev_side",
    "prev_mode",
)
"""The ``ins`` tuple of :func:`decide_one` and :func:`decide_batch`, by position: (B, 3)
rover states, (B,) speeds, (B, 2) goals, (B, M, 4) estimates, (B, M) visibility, (B,)
``C_s``, (B, M) margins, the risk bounds, ``C_t``, the option codes, ``hold_side``, and the
last step's (B,) sides and modes."""

DECISION_OUTPUTS: tuple[str, ...] = (
    "psi_des",
    "mode",
    "side",
    "out_i",
    "out_f",
    "inside",
    "tcpa",
    "dcpa",
    "dist",
)
"""The ``outs`` tuple: (B,) desired headings, modes and sides, (B, 2) count and danger
index, (B, 5) ``x_mc, y_mc, R, d_s, risk``, and the (B, M) circle arrays."""


@kernel
def decide_batch(ins, outs):  # pragma: no cover - compiled
    """:func:`decide_one` for every episode of the batch (``ins``, ``outs``: the tuples of
    :data:`DECISION_INPUTS` and :data:`DECISION_OUTPUTS`). It allocates the scratch and runs
    the refcount-free loop :func:`_decide_rows`."""
    _decide_rows(np.empty((4, ins[3].shape[1])), ins, outs)


@refcount_free_kernel
def _decide_rows(scratch, ins, outs):  # pragma: no cover - compiled
    """The loop of :func:`decide_batch`, without refcounts (the caller allocates)."""
    for b in range(ins[0].shape[0]):
        decide_one(b, ins, outs, scratch)


class AdaptiveVO:
    """The AVO controller (registry names ``avo`` and, with the paper's reading, ``avo-paper``).

    Parameters
    ----------
    params : AdaptiveVOParams, optional
        Gap resolutions; defaults to the defended reading.
    name : str
        Name for reports.
    risk_level : float, optional
        ``delta`` (per obstacle and step) of the chance-constraint tightening: each
        obstacle's ``d_safe`` becomes ``C_s + Phi^-1(1 - delta) sqrt(n^T Sigma n)``
        (:func:`avo_verify.risk.chance_margin`, the track's position covariance along the line
        of sight), in the circle rules (1)-(4), the circle's ``W`` and ``H`` (so the cone), the
        side choice, and the risk index (DCPA and distance reduced by the margin). None
        (default, ``avo``): no tightening. With zero covariance the margin is exactly 0 and
        ``avo-ua`` computes bit for bit what ``avo`` does.
    max_margin_ratio : float, optional
        With ``risk_level``: each margin is at most ``max_margin_ratio * C_s`` (m). None
        (default): no cap, the literal chance constraint. Why ``avo-ua`` caps at 1: the sensor
        keeps coasting a track after its obstacle leaves the detection range, and its position
        covariance grows without bound (sigma of tens of metres after a thousand seconds at
        the paper's ``accel_sigma``). Uncapped, the margin of such a stale track exceeds its
        distance, rule (1) puts it inside the circle from anywhere, the circle encloses the
        rover and the goal, and the rover circles the goal in avoidance mode until ``t_max``
        (4 of 20 noisy paper episodes, ``tests/test_adaptive_vo.py``). A capped track keeps
        its tightening up to ``C_s`` (a detected track's margin at 0.5 m noise and
        ``risk_level = 0.01`` is about 1.2 m, far below the cap), but its probability
        guarantee lapses: a stale track's margin is a bounded inflation, not a chance
        constraint.

    Attributes
    ----------
    last_circle : AdaptiveCircle or None
        The circle of the last step (for inspection and figures).
    """

    def __init__(
        self,
        params: AdaptiveVOParams | None = None,
        name: str = "avo",
        risk_level: float | None = None,
        max_margin_ratio: float | None = None,
    ) -> None:
        if max_margin_ratio is not None and not max_margin_ratio >= 0.0:
            raise ValueError(f"max_margin_ratio must be >= 0 or None, got {max_margin_ratio}")
        self.params = params or AdaptiveVOParams()
        self.name = name
        self.risk_level = risk_level
        self.max_margin_ratio = max_margin_ratio
        self._kappa = None if risk_level is None else quantile(risk_level)
        self.law = HeadingLaw(self.params.feedforward, jump_limit=self.params.feedforward_jump)
        self._codes = _kernel_codes(self.params)
        self._risk = self.params.risk.bounds()
        self._side = np.zeros(0)
        self._mode = np.zeros(0, dtype=np.int8)
        self.last_circle: AdaptiveCircle | None = None

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.law.reset(n_episodes)
        self._side = np.zeros(n_episodes)
        self._mode = np.full(n_episodes, MODE_TARGET, dtype=np.int8)

    def describe(self) -> dict[str, Any]:
        d = {"method": "adaptive_vo", "variant": self.name, **self.params.as_dict()}
        p = self.params
        reading = (
            "the paper's literal reading of every gap"
            if p == AdaptiveVOParams.paper()
            else "the defended reading of the paper's gaps"
        )
        d["sensing"] = "nominal" if self.risk_level is None else "uncertainty-aware"
        d["description"] = (
            f"Adaptive VO (the paper's section 3), {reading} (rule 3 {p.rule3}, danger "
            f"{p.danger}, rule 2 {p.rule2}, rule 4 {p.rule4}, cone {p.cone_angle}, side "
            f"{p.side}); avoidance when the risk index exceeds {p.risk.threshold:g} and the "
            "adaptive circle obstructs the LOS; "
            + (
                "C_s on the estimates as if exact"
                if self.risk_level is None
                else f"C_s plus the track's chance-constraint margin at risk level "
                f"{self.risk_level:g}"
                + (
                    ""
                    if self.max_margin_ratio is None
                    else f", each margin at most {self.max_margin_ratio:g} C_s"
                )
            )
        )
        if self.risk_level is not None:
            d["risk_level"] = self.risk_level
            d["tightening"] = "C_s + Phi^-1(1 - risk_level) sqrt(n^T Sigma_pos n), per obstacle"
            d["max_margin_ratio"] = self.max_margin_ratio
            d["margin_cap"] = (
                "none: the literal chance constraint"
                if self.max_margin_ratio is None
                else f"each margin at most {self.max_margin_ratio:g} C_s (a stale track's "
                "growing covariance would otherwise enclose the rover)"
            )
        return d

    @property
    def margin_cap(self) -> float:
        """``max_margin_ratio`` as a float, ``inf`` for no cap."""
        return math.inf if self.max_margin_ratio is None else float(self.max_margin_ratio)

    def act(self, obs: Observation) -> ControlOutput:
        B, M = obs.n_episodes, obs.n_obstacles
        if self._side.shape != (B,):
            self.reset(B)
        circle = AdaptiveCircle.empty(B, M)
        psi_des = np.empty(B)
        mode = np.empty(B, dtype=np.int8)
        side = np.empty(B)
        out_i = np.empty((B, 2), dtype=np.int64)
        out_f = np.empty((B, 5))
        if self._kappa is None:
            margin = np.zeros((B, M))
        else:
            margin = chance_margin(
                obs.rover, obs.obstacles, obs.covariances, obs.visible, self._kappa
            )
            if self.max_margin_ratio is not None:
                margin = np.minimum(margin, self.margin_cap * obs.safety_distance[:, None])
        ins = (
            np.ascontiguousarray(obs.rover),
            np.ascontiguousarray(obs.speed),
            np.ascontiguousarray(obs.goal),
            np.ascontiguousarray(obs.obstacles),
            np.ascontiguousarray(obs.visible),
            np.ascontiguousarray(obs.safety_distance),
            margin,
            self._risk,
            float(self.params.risk.threshold),
            self._codes,
            self.params.hold_side,
            self._side,
            self._mode,
        )
        circ = (circle.inside, circle.tcpa, circle.dcpa, circle.distance)
        decide_batch(ins, (psi_des, mode, side, out_i, out_f, *circ))
        circle.count[:], circle.danger[:] = out_i[:, 0], out_i[:, 1]
        circle.center_x[:], circle.cpa_y[:], circle.radius[:], circle.d_s[:], circle.risk[:] = (
            out_f.T
        )
        self.last_circle = circle
        restart = None if self.params.derivative_on_switch else (mode != self._mode)
        tau = self.law(psi_des, obs.rover[:, 2], obs.c, obs.dt, restart)
        self._side, self._mode = side, mode
        return ControlOutput(
            tau=tau, mode=mode, info={"risk_index": circle.risk, "circle_count": circle.count}
        )


def paper_variant() -> AdaptiveVO:
    """AVO with the paper's literal reading of every gap (registry name ``avo-paper``)."""
    return AdaptiveVO(AdaptiveVOParams.paper(), name="avo-paper")


def uncertainty_aware(risk_level: float = 0.01, max_margin_ratio: float | None = 1.0) -> AdaptiveVO:
    """``avo-ua``: AVO with the chance-constraint tightening at ``risk_level`` (default 0.01),
    each margin at most ``max_margin_ratio * C_s`` (default 1; None: uncapped, see
    :class:`AdaptiveVO`)."""
    return AdaptiveVO(name="avo-ua", risk_level=risk_level, max_margin_ratio=max_margin_ratio)
