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
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from .controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from .geometry import cpa, los_frame, wrap_angle
from .guidance import HeadingLaw, los_heading
from .risk import RiskParams, risk_index

__all__ = [
    "AdaptiveCircle",
    "AdaptiveVO",
    "AdaptiveVOParams",
    "adaptive_circle",
    "paper_variant",
]

_BIG = 1e12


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
        *predicted* at ``TCPA_d`` along its current velocity (default), or against its
        *current* position (paper, literal).
    cone_angle : {"tangent", "atan2"}
        Half-angle of the avoidance cone: ``asin(min(1, R / d_s))``, the tangent to the circle
        (default: the edge actually clears the circle), or ``atan2(R, d_s)`` as eq. (9) writes
        it (the edge passes through the circle when ``d_s`` is small).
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
    cone_angle: Literal["tangent", "atan2"] = "tangent"
    side: Literal["safest", "least-turn", "away"] = "safest"
    hold_side: bool = True
    feedforward: bool = True
    derivative_on_switch: bool = False
    feedforward_jump: float = 0.1

    _CHOICES = {
        "assess_velocity": ("los", "current"),
        "rule3": ("dcpa", "point"),
        "danger": ("first-conflict", "dcpa", "point"),
        "rule2": ("transitive", "once"),
        "rule4": ("predicted", "current"),
        "cone_angle": ("tangent", "atan2"),
        "side": ("safest", "least-turn", "away"),
    }

    def __post_init__(self) -> None:
        for name, allowed in self._CHOICES.items():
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
        Per-obstacle TCPA (s), DCPA (m) and current distance (m).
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


def adaptive_circle(
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    obstacles: np.ndarray,
    visible: np.ndarray,
    d_safe: np.ndarray,
    params: AdaptiveVOParams = AdaptiveVOParams(),
) -> AdaptiveCircle:
    """Build the adaptive circle of section 3.2, rules (1)-(4), for a batch.

    Parameters
    ----------
    position, velocity : ndarray, shape (B, 2)
        Rover positions (m) and velocities (m/s).
    goal : ndarray, shape (B, 2)
        Waypoints (m); they fix the LOS frame.
    obstacles : ndarray, shape (B, M, 4)
        Obstacle estimates ``(x, y, vx, vy)`` (m, m/s).
    visible : ndarray of bool, shape (B, M)
        Obstacles that have an estimate; the others are ignored.
    d_safe : ndarray, shape (B,)
        ``d_safe = C_s`` (m).
    params : AdaptiveVOParams
        Gap resolutions.

    Returns
    -------
    AdaptiveCircle
    """
    B, M = obstacles.shape[:2]
    rows = np.arange(B)
    obs_p = np.where(visible[..., None], obstacles[..., :2], 0.0)
    obs_v = np.where(visible[..., None], obstacles[..., 2:4], 0.0)
    D = obs_p - position[:, None, :]
    tcpa, dcpa = cpa(D, obs_v - velocity[:, None, :])
    dist = np.hypot(D[..., 0], D[..., 1])
    cpa_pt = obs_p + obs_v * np.maximum(tcpa, 0.0)[..., None]
    rover_to_cpa = np.hypot(*(cpa_pt - position[:, None, :]).transpose(2, 0, 1))
    ds2 = d_safe[:, None]

    approaching = tcpa > 0.0
    if params.danger == "first-conflict":
        conflict = approaching & (dcpa < ds2)
        key = np.where(conflict, tcpa, _BIG + np.where(approaching, dcpa, _BIG + dist))
    elif params.danger == "dcpa":
        key = dcpa + np.where(approaching, 0.0, _BIG)
    else:
        key = rover_to_cpa
    key = np.where(visible, key, np.inf)
    d = np.argmin(key, axis=1) if M else np.zeros(B, dtype=np.int64)
    any_visible = visible.any(axis=1)
    tcpa_d = np.maximum(tcpa[rows, d], 0.0) if M else np.zeros(B)

    r1 = dist < ds2
    r3 = (dcpa if params.rule3 == "dcpa" else rover_to_cpa) < ds2
    obs_at = obs_p + obs_v * tcpa_d[:, None, None]
    ref = position + (velocity * tcpa_d[:, None] if params.rule4 == "predicted" else 0.0)
    r4 = np.hypot(*(obs_at - ref[:, None, :]).transpose(2, 0, 1)) < ds2
    inside = visible & (r1 | r3 | r4)

    if M > 1:
        sep = np.hypot(*(obs_p[:, :, None, :] - obs_p[:, None, :, :]).transpose(3, 0, 1, 2))
        near = (sep <= 2.0 * d_safe[:, None, None]) & visible[:, :, None] & visible[:, None, :]
        near &= ~np.eye(M, dtype=bool)
        for _ in range(M if params.rule2 == "transitive" else 1):
            grown = inside | (near & inside[:, None, :]).any(axis=2)
            if np.array_equal(grown, inside):
                break
            inside = grown

    pts = np.concatenate([obs_p, cpa_pt[rows, d][:, None, :]], axis=1) if M else obs_p
    local, _ = los_frame(pts, position, goal)
    if M:
        x_q, y_q = local[:, :M, 0], local[:, :M, 1]
        x_mc, y_mc = local[:, M, 0], local[:, M, 1]
        count = inside.sum(axis=1)
        h = np.where(inside, np.abs(y_q), -np.inf).max(axis=1) + d_safe
        w = np.where(inside, np.abs(x_q - x_mc[:, None]), -np.inf).max(axis=1) + d_safe
        radius = np.where(count > 0, np.maximum(w, h), 0.0)
        d_s = rover_to_cpa[rows, d]
    else:
        count = np.zeros(B, dtype=np.int64)
        x_mc = y_mc = radius = d_s = np.zeros(B)
    return AdaptiveCircle(
        inside=inside,
        count=count,
        danger=np.where(any_visible, d, -1),
        center_x=x_mc,
        cpa_y=y_mc,
        radius=radius,
        d_s=d_s,
        tcpa=tcpa,
        dcpa=dcpa,
        distance=dist,
    )


class AdaptiveVO:
    """The AVO controller (registry names ``avo`` and, with the paper's reading, ``avo-paper``).

    Parameters
    ----------
    params : AdaptiveVOParams, optional
        Gap resolutions; defaults to the defended reading.
    name : str
        Name for reports.
    """

    def __init__(self, params: AdaptiveVOParams | None = None, name: str = "avo") -> None:
        self.params = params or AdaptiveVOParams()
        self.name = name
        self.law = HeadingLaw(self.params.feedforward, jump_limit=self.params.feedforward_jump)
        self._side = np.zeros(0)
        self._mode = np.zeros(0, dtype=np.int8)
        self.last_circle: AdaptiveCircle | None = None

    def reset(self, n_episodes: int, seed: int | None = None) -> None:
        self.law.reset(n_episodes)
        self._side = np.zeros(n_episodes)
        self._mode = np.full(n_episodes, MODE_TARGET, dtype=np.int8)

    def describe(self) -> dict[str, Any]:
        return {"method": "adaptive_vo", "variant": self.name, **self.params.as_dict()}

    def act(self, obs: Observation) -> ControlOutput:
        p = self.params
        B = obs.n_episodes
        if self._side.shape != (B,):
            self.reset(B)
        pos = obs.rover[:, :2]
        psi = obs.rover[:, 2]
        psi_los = los_heading(obs.rover, obs.goal)
        h = psi_los if p.assess_velocity == "los" else psi
        vel = obs.speed[:, None] * np.stack([np.cos(h), np.sin(h)], axis=-1)
        d_goal = np.hypot(*(obs.goal - pos).T)
        circle = adaptive_circle(pos, vel, obs.goal, obs.obstacles, obs.visible, obs.safety_distance, p)
        self.last_circle = circle

        ri = risk_index(circle.dcpa, circle.tcpa, circle.distance, p.risk)
        ri = np.where(obs.visible, ri, 0.0).max(axis=1, initial=0.0)
        obstructed = (
            (circle.count > 0)
            & (circle.center_x - circle.radius < d_goal)
            & (circle.center_x + circle.radius > 0.0)
        )
        avoid = (ri >= p.risk.threshold) & obstructed

        with np.errstate(divide="ignore", invalid="ignore"):
            if p.cone_angle == "tangent":
                ratio = np.where(circle.d_s > 0, circle.radius / circle.d_s, np.inf)
                alpha = np.arcsin(np.minimum(1.0, ratio))
            else:
                alpha = np.arctan2(circle.radius, circle.d_s)

        side = self._choose_side(obs, psi, psi_los, alpha, circle)
        if p.hold_side:
            keep = avoid & (self._mode == MODE_AVOID) & (self._side != 0)
            side = np.where(keep, self._side, side)
        side = np.where(avoid, side, 0.0)

        psi_des = psi_los + side * alpha
        mode = np.where(avoid, MODE_AVOID, MODE_TARGET).astype(np.int8)
        restart = None if p.derivative_on_switch else (mode != self._mode)
        tau = self.law(psi_des, psi, obs.c, obs.dt, restart)
        self._side, self._mode = side, mode
        return ControlOutput(tau=tau, mode=mode, info={"risk_index": ri, "circle_count": circle.count})

    def _choose_side(
        self,
        obs: Observation,
        psi: np.ndarray,
        psi_los: np.ndarray,
        alpha: np.ndarray,
        circle: AdaptiveCircle,
    ) -> np.ndarray:
        """The sign of eq. (9) for every episode (+1: to the left of the LOS)."""
        least_turn = np.where(wrap_angle(psi - psi_los) < 0.0, -1.0, 1.0)
        rule = self.params.side
        if rule == "least-turn":
            return least_turn
        if rule == "away":
            return np.where(circle.cpa_y > 0, -1.0, np.where(circle.cpa_y < 0, 1.0, least_turn))
        # "safest": the edge whose heading leaves the larger smallest DCPA
        pos = obs.rover[:, None, :2]
        worst = []
        for s in (1.0, -1.0):
            h = psi_los + s * alpha
            v = obs.speed[:, None] * np.stack([np.cos(h), np.sin(h)], axis=-1)
            _, dc = cpa(obs.obstacles[..., :2] - pos, obs.obstacles[..., 2:4] - v[:, None, :])
            worst.append(np.where(obs.visible, dc, np.inf).min(axis=1, initial=np.inf))
        left, right = worst
        return np.where(left > right, 1.0, np.where(right > left, -1.0, least_turn))


def paper_variant() -> AdaptiveVO:
    """AVO with the paper's literal reading of every gap (registry name ``avo-paper``)."""
    return AdaptiveVO(AdaptiveVOParams.paper(), name="avo-paper")


def with_params(**changes: Any) -> AdaptiveVO:
    """AVO with some parameters changed from the defended defaults (for experiments)."""
    return AdaptiveVO(replace(AdaptiveVOParams(), **changes), name="avo-custom")
