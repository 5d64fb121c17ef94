"""Reactive agents: obstacles whose velocity a policy re-decides at every step boundary.

A scenario's ``[[agents]]`` (``docs/worlds.md``) become obstacle rows of the batch, after the
constant-velocity obstacles and before the recorded tracks. At the start of every step,
before the sensor looks, :meth:`AgentStepper.decide` sets each agent's velocity from the true
states (the rover included when the agent ``sees_rover``); within the step the agent then moves
in a straight line at that velocity, exactly like a constant-velocity obstacle, so the
simulator's closed-form continuous separation stays exact per step and the sensors, tracker,
controllers and metrics see agents as obstacles, unchanged.

Policies
--------
``constant-velocity``
    The preferred velocity at ``t = 0`` (``preferred_speed`` towards ``goal``), kept for the
    whole episode: the goal only gives the direction. Identical to an ``[[obstacles]]`` entry.
``social-force``
    The circular specification of the social force model (Helbing, Farkas and Vicsek, "Simulating
    dynamical features of escape panic", Nature 407, 2000, eq. 2 without the contact forces) with
    the anisotropy ``w = lambda + (1 - lambda) (1 + cos phi) / 2`` (Helbing and Johansson 2009,
    "Pedestrian, crowd and evacuation dynamics", eq. 5): ``dv/dt = (v0 - v) / tau + F``,
    ``F = sum_j A exp((r_i + r_j - d_ij) / B) n_ij w(phi_ij)``. The defaults are the constants of
    Helbing and Molnar, "Social force model for pedestrian dynamics", Phys. Rev. E 51, 4282
    (1995): strength ``A = 2.1`` (their ``V0 = 2.1 m^2/s^2``, read here as the scale of an
    acceleration, m/s^2), range ``B = 0.3 m`` (their ``sigma``), relaxation time
    ``tau = 0.5 s``, and ``lambda = 0.5`` (their weight ``c = 0.5`` of what is behind). The
    force is held over the step and the relaxation integrated exactly:
    ``v(dt) = v* + (v - v*) exp(-dt / tau)``, ``v* = v0 + tau F`` (stable for any ``dt``,
    where forward Euler with ``dt = 1 s > tau`` oscillates), then capped at ``max_speed``
    (Helbing and Molnar's ``g(v_max / |w|)``).
``orca``
    RVO2 through ``pyrvo`` (imported lazily), with ``neighbor_dist``, ``max_neighbors``,
    ``time_horizon`` and ``time_horizon_obst``. One RVO2 simulator per episode and per value of
    ``sees_rover`` holds every agent (agents react to each other), plus the rover as an RVO2
    agent (its current velocity ``v e(psi)`` as velocity and preferred velocity, its radius and
    speed) when the group sees it; RVO2 assumes every body reciprocates (each takes half of the
    avoidance), the rover included, as in CrowdNav's ORCA crowds. A body alone in its
    simulator (one blind ORCA agent) has no ORCA constraint: its velocity is the preferred
    velocity capped at ``max_speed``, the unconstrained solution of RVO2's linear program,
    computed here in float64 (RVO2 computes in float32) without calling RVO2.

Agents ignore ``[[obstacles]]`` and ``[[tracks]]``; the preferred velocity of every policy is
``preferred_speed`` towards ``goal``, slowed to reach the goal at the end of a step
(``|goal - p| / dt``) and zero there.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .tomlspec import MAX_MAGNITUDE as MAX_INPUT_MAGNITUDE
from .tomlspec import Table

__all__ = [
    "AGENT_KEYS",
    "MAX_MAGNITUDE",
    "POLICIES",
    "POLICY_PARAMS",
    "Agent",
    "AgentStepper",
    "agent_to_table",
    "parse_agent_tables",
    "preferred_velocity",
    "social_force_velocity",
]

POLICIES: tuple[str, ...] = ("orca", "social-force", "constant-velocity")
"""The values of ``agents[i].policy``."""

AGENT_KEYS: tuple[str, ...] = (
    "policy",
    "position",
    "goal",
    "preferred_speed",
    "max_speed",
    "radius",
    "sees_rover",
)
"""The keys every ``[[agents]]`` table may have (``sees_rover`` optional, default true)."""

POLICY_PARAMS: dict[str, dict[str, float]] = {
    "orca": {
        "neighbor_dist": 60.0,
        "max_neighbors": 10.0,
        "time_horizon": 240.0,
        "time_horizon_obst": 240.0,
    },
    "social-force": {"A": 2.1, "B": 0.3, "lambda": 0.5, "tau": 0.5},
    "constant-velocity": {},
}
"""Each policy's parameters and their defaults (units: m, s, m/s^2; see the module
docstring). The ORCA defaults are the ``orca`` comparator's: 60 m, 10 neighbours, 240 s."""

MAX_MAGNITUDE = MAX_INPUT_MAGNITUDE
"""The largest magnitude of any agent number (m, m/s, s, m/s^2): every input's bound
(:data:`avo_verify.tomlspec.MAX_MAGNITUDE`, checked by :class:`~avo_verify.tomlspec.Table`);
a non-zero magnitude below ``sys.float_info.min`` (a subnormal) is rejected too."""

_UNITS = {
    "neighbor_dist": " m",
    "time_horizon": " s",
    "time_horizon_obst": " s",
    "A": " m/s^2",
    "B": " m",
    "tau": " s",
    "lambda": "",
}


@dataclass(frozen=True)
class Agent:
    """One reactive agent.

    Position and goal (m), preferred and maximum speed (m/s), radius (m), whether it sees the
    rover, and its policy's parameters ``params`` (every one, defaults filled in, in
    :data:`POLICY_PARAMS` order).
    """

    policy: str
    position: tuple[float, float]
    goal: tuple[float, float]
    preferred_speed: float
    max_speed: float
    radius: float
    sees_rover: bool = True
    params: tuple[tuple[str, float], ...] = ()

    def param(self, name: str) -> float:
        """The value of policy parameter ``name``."""
        return dict(self.params)[name]

    @property
    def velocity(self) -> tuple[float, float]:
        """Velocity at ``t = 0`` (m/s): ``preferred_speed`` towards the goal."""
        dx, dy = self.goal[0] - self.position[0], self.goal[1] - self.position[1]
        d = math.hypot(dx, dy)
        if d == 0.0:
            return (0.0, 0.0)
        return (self.preferred_speed * (dx / d), self.preferred_speed * (dy / d))

    def shape(self) -> Agent:
        """This agent without its position and goal: what all episodes of one batch share."""
        return Agent(
            self.policy,
            (0.0, 0.0),
            (0.0, 0.0),
            self.preferred_speed,
            self.max_speed,
            self.radius,
            self.sees_rover,
            self.params,
        )


def _magnitude(t: Table, name: str, v: float) -> float:
    """``v`` unless it is subnormal (:meth:`Table.number` already bounds the magnitude)."""
    if v != 0.0 and abs(v) < sys.float_info.min:
        t.fail(name, f"must be 0 or of magnitude >= {sys.float_info.min:g} (no subnormals)")
    return v


def _point(t: Table, name: str) -> tuple[float, float]:
    x, y = t.point(name)
    for i, v in enumerate((x, y)):
        _magnitude(t, f"{name}[{i}]", v)
    return (x, y)


def parse_agent_tables(
    tables: Sequence[Table],
    rover_xy: tuple[float, float],
    rover_radius: float,
) -> tuple[Agent, ...]:
    """Validate ``[[agents]]`` tables (:meth:`Table.tables` of the scenario document).

    Raises
    ------
    avo_verify.errors.InputError
        The tables' error class, naming the file, the key and the reason.
    """
    out: list[Agent] = []
    for t in tables:
        policy = t.string("policy")
        if policy not in POLICIES:
            t.fail("policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
        defaults = POLICY_PARAMS[policy]
        for k in t:
            if k not in AGENT_KEYS and k not in defaults:
                allowed = ", ".join((*AGENT_KEYS, *defaults))
                t.fail(k, f"unknown key for policy {policy!r} (allowed: {allowed})")
        for k in AGENT_KEYS:
            if k != "sees_rover" and not t.has(k):
                t.fail(k, "missing required key")
        position, goal = _point(t, "position"), _point(t, "goal")
        pref = _magnitude(t, "preferred_speed", t.number("preferred_speed", lo=0.0, unit=" m/s"))
        vmax = _magnitude(t, "max_speed", t.number("max_speed", lo=0.0, lo_open=True, unit=" m/s"))
        if pref > vmax:
            t.fail("preferred_speed", f"must be <= max_speed = {vmax!r} m/s, got {pref!r}")
        radius = _magnitude(t, "radius", t.number("radius", lo=0.0, unit=" m"))
        sees = t.boolean("sees_rover", True)
        params: list[tuple[str, float]] = []
        for k, default in defaults.items():
            if k == "max_neighbors":
                params.append((k, float(t.integer(k, 1, 100_000, int(default)))))
            elif k == "lambda":
                params.append((k, _magnitude(t, k, t.number(k, lo=0.0, hi=1.0, default=default))))
            elif k == "A":
                params.append((k, _magnitude(t, k, t.number(k, lo=0.0, default=default))))
            else:
                v = t.number(k, lo=0.0, lo_open=True, default=default, unit=_UNITS[k])
                params.append((k, _magnitude(t, k, v)))
        d = math.dist(position, rover_xy)
        if d < radius + rover_radius:
            t.fail(
                "position",
                f"overlaps the rover at t = 0 (distance {d:.6g} m < radii sum "
                f"{radius + rover_radius:.6g} m)",
            )
        out.append(Agent(policy, position, goal, pref, vmax, radius, sees, tuple(params)))
    return tuple(out)


def agent_to_table(a: Agent) -> dict[str, Any]:
    """The TOML table of an agent (every parameter written: ``metrics.json`` records them)."""
    table: dict[str, Any] = {
        "policy": a.policy,
        "position": list(a.position),
        "goal": list(a.goal),
        "preferred_speed": a.preferred_speed,
        "max_speed": a.max_speed,
        "radius": a.radius,
        "sees_rover": a.sees_rover,
    }
    for k, v in a.params:
        table[k] = int(v) if k == "max_neighbors" else v
    return table


# --------------------------------------------------------------------------- policies


def preferred_velocity(
    px: float, py: float, gx: float, gy: float, speed: float, dt: float
) -> tuple[float, float]:
    """``speed`` (m/s) from ``(px, py)`` towards ``(gx, gy)`` (m), slowed to arrive at the end
    of a step of ``dt`` (s); zero at the goal."""
    dx, dy = gx - px, gy - py
    d = math.hypot(dx, dy)
    if d == 0.0:
        return (0.0, 0.0)
    s = min(speed, d / dt)
    return (s * (dx / d), s * (dy / d))


def _cap(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    n = math.hypot(vx, vy)
    if n > vmax:
        return (vx / n * vmax, vy / n * vmax)
    return (vx, vy)


def social_force_velocity(
    p: tuple[float, float],
    v: tuple[float, float],
    v_pref: tuple[float, float],
    radius: float,
    others: Sequence[tuple[float, float, float]],
    A: float,
    B: float,
    lam: float,
    tau: float,
    dt: float,
    vmax: float,
) -> tuple[float, float]:
    """The social-force agent's velocity (m/s) for the next step (see the module docstring).

    Parameters
    ----------
    p, v, v_pref : (float, float)
        Position (m), current and preferred velocity (m/s).
    radius : float
        The agent's radius (m).
    others : sequence of (x, y, r)
        Positions (m) and radii (m) of the bodies that repel it.
    A, B, lam, tau : float
        Strength (m/s^2), range (m), anisotropy (1) and relaxation time (s).
    dt, vmax : float
        Step (s) and speed cap (m/s).

    The force is summed scaled by its largest exponential (as a log-sum-exp), so that no
    accepted input overflows; where ``|tau F|`` exceeds ``e^650`` the velocity is ``vmax``
    along ``F``, its limit.
    """
    ex, ey = v if (v[0] != 0.0 or v[1] != 0.0) else v_pref
    en = math.hypot(ex, ey)
    terms: list[tuple[float, float, float, float]] = []  # (exponent, n_x, n_y, weight)
    for ox, oy, r in others:
        dx, dy = p[0] - ox, p[1] - oy
        d = math.hypot(dx, dy)
        if d == 0.0:
            continue  # no direction to push along
        nx, ny = dx / d, dy / d
        cos_phi = -(nx * ex + ny * ey) / en if en > 0.0 else 1.0
        w = lam + (1.0 - lam) * (1.0 + cos_phi) / 2.0
        terms.append(((radius + r - d) / B, nx, ny, w))
    decay = math.exp(-dt / tau)
    tfx = tfy = 0.0  # tau F (m/s)
    if terms and A > 0.0:
        # sum_j A exp(x_j) w_j n_j scaled by exp(-max x) (no overflow for any accepted input)
        top = max(t[0] for t in terms)
        sx = sy = 0.0
        for x, nx, ny, w in terms:
            scale = (1.0 if x == top else 0.0) if math.isinf(top) else math.exp(x - top)
            sx += scale * w * nx
            sy += scale * w * ny
        sn = math.hypot(sx, sy)
        if sn > 0.0:
            log_tf = math.log(tau) + math.log(A) + top + math.log(sn)  # log |tau F|
            gain = max(-math.expm1(-dt / tau), 5e-324)  # 1 - decay
            if log_tf + math.log(gain) > 650.0:  # the force swamps everything: saturate
                return (sx / sn * vmax, sy / sn * vmax)
            mag = math.exp(log_tf)
            tfx, tfy = mag * (sx / sn), mag * (sy / sn)
    sx_, sy_ = v_pref[0] + tfx, v_pref[1] + tfy
    return _cap(sx_ + (v[0] - sx_) * decay, sy_ + (v[1] - sy_) * decay, vmax)


class AgentStepper:
    """Decides the agents' velocities of a batch at every step boundary.

    Parameters
    ----------
    agents : sequence of Agent
        The batch's agents (shared by its episodes; positions come from the state rows).
    first : int
        Index of the first agent row among the obstacles.
    goals : ndarray, shape (B, A, 2), optional
        Each episode's goals of the agents (m); default: the agents' own.
    """

    def __init__(
        self, agents: Sequence[Agent], first: int, goals: np.ndarray | None = None
    ) -> None:
        self.agents = tuple(agents)
        self.first = int(first)
        self.goals = goals
        self._sims: dict[tuple[int, bool], Any] = {}

    def reset(self) -> None:
        """Drop the per-episode RVO2 simulators."""
        self._sims = {}

    def decide(
        self,
        dt: float,
        rover: np.ndarray,
        speed: np.ndarray,
        rover_radius: np.ndarray,
        rows: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Set the velocity columns of the agent rows of ``rows`` (B, M, 4) in place for every
        active episode, from the true states at the step boundary (rover ``(B, 3)``: x, y,
        psi; its speed (m/s) and radius (m))."""
        n = len(self.agents)
        lo = self.first
        if all(a.policy == "constant-velocity" for a in self.agents):
            return  # their velocities never change
        for b in np.flatnonzero(active):
            b = int(b)
            st = rows[b, lo : lo + n]
            rx, ry, psi = (float(u) for u in rover[b])
            rv = float(speed[b])
            rvel = (rv * math.cos(psi), rv * math.sin(psi))
            new = [(float(st[i, 2]), float(st[i, 3])) for i in range(n)]
            prefs = [
                preferred_velocity(
                    float(st[i, 0]), float(st[i, 1]), *self._goal(b, i), a.preferred_speed, dt
                )
                for i, a in enumerate(self.agents)
            ]
            for i, a in enumerate(self.agents):
                if a.policy != "social-force":
                    continue
                others = [
                    (float(st[j, 0]), float(st[j, 1]), self.agents[j].radius)
                    for j in range(n)
                    if j != i
                ]
                if a.sees_rover:
                    others.append((rx, ry, float(rover_radius[b])))
                new[i] = social_force_velocity(
                    (float(st[i, 0]), float(st[i, 1])),
                    (float(st[i, 2]), float(st[i, 3])),
                    prefs[i],
                    a.radius,
                    others,
                    a.param("A"),
                    a.param("B"),
                    a.param("lambda"),
                    a.param("tau"),
                    dt,
                    a.max_speed,
                )
            for sees in (True, False):
                group = [
                    i
                    for i, a in enumerate(self.agents)
                    if a.policy == "orca" and a.sees_rover == sees
                ]
                if not group:
                    continue
                if n == 1 and not sees:  # alone: ORCA's linear program has no constraint
                    new[group[0]] = _cap(*prefs[group[0]], self.agents[group[0]].max_speed)
                    continue
                vel = self._orca(b, sees, dt, st, prefs, (rx, ry), rvel, rv, rover_radius[b])
                for i in group:
                    new[i] = vel[i]
            for i in range(n):
                st[i, 2], st[i, 3] = new[i]

    def _goal(self, b: int, i: int) -> tuple[float, float]:
        """Agent ``i``'s goal in episode ``b`` (m)."""
        if self.goals is None:
            return self.agents[i].goal
        return (float(self.goals[b, i, 0]), float(self.goals[b, i, 1]))

    def _orca(
        self,
        b: int,
        sees: bool,
        dt: float,
        st: np.ndarray,
        prefs: Sequence[tuple[float, float]],
        rover_xy: tuple[float, float],
        rover_v: tuple[float, float],
        rover_speed: float,
        rover_radius: float,
    ) -> list[tuple[float, float]]:
        """One RVO2 step of every agent (and the rover when ``sees``); the new velocities."""
        sim = self._sims.get((b, sees))
        n = len(self.agents)
        if sim is None:
            sim = self._sims[(b, sees)] = _new_simulator(self.agents, dt, sees)
        for i, a in enumerate(self.agents):
            sim.set_agent_position(i, (float(st[i, 0]), float(st[i, 1])))
            sim.set_agent_velocity(i, (float(st[i, 2]), float(st[i, 3])))
            pv = prefs[i] if a.policy == "orca" else (float(st[i, 2]), float(st[i, 3]))
            sim.set_agent_pref_velocity(i, pv)
        if sees:
            sim.set_agent_position(n, rover_xy)
            sim.set_agent_velocity(n, rover_v)
            sim.set_agent_pref_velocity(n, rover_v)
            sim.set_agent_radius(n, float(rover_radius))
            sim.set_agent_max_speed(n, rover_speed)
        sim.do_step()
        out: list[tuple[float, float]] = []
        for i in range(n):
            ux, uy = sim.get_agent_velocity(i).to_tuple()
            out.append((float(ux), float(uy)))
        return out


def _new_simulator(agents: Sequence[Agent], dt: float, with_rover: bool) -> Any:
    """An RVO2 simulator with one RVO2 agent per agent (its parameters; a non-ORCA agent gets
    the first ORCA agent's) and, when ``with_rover``, the rover last."""
    import pyrvo  # lazy: only ORCA agents need RVO2

    ref = next(a for a in agents if a.policy == "orca")

    def p(a: Agent, k: str) -> float:
        return a.param(k) if a.policy == "orca" else ref.param(k)

    sim = pyrvo.RVOSimulator(
        float(dt),
        p(ref, "neighbor_dist"),
        int(p(ref, "max_neighbors")),
        p(ref, "time_horizon"),
        p(ref, "time_horizon_obst"),
        float(ref.radius),
        float(ref.max_speed),
        pyrvo.Vector2(0.0, 0.0),
    )
    setters: tuple[tuple[str, Callable[[Agent], Any]], ...] = (
        ("set_agent_neighbor_dist", lambda a: p(a, "neighbor_dist")),
        ("set_agent_max_neighbors", lambda a: int(p(a, "max_neighbors"))),
        ("set_agent_time_horizon", lambda a: p(a, "time_horizon")),
        ("set_agent_time_horizon_obst", lambda a: p(a, "time_horizon_obst")),
        ("set_agent_radius", lambda a: float(a.radius)),
        ("set_agent_max_speed", lambda a: float(a.max_speed)),
    )
    for i, a in enumerate(agents):
        sim.add_agent(a.position)
        for name, value in setters:
            getattr(sim, name)(i, value(a))
    if with_rover:
        sim.add_agent((0.0, 0.0))
    return sim
