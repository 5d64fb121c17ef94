"""ORCA (van den Berg et al., RVO2) through ``pyrvo``, as a heading controller.

One ``pyrvo.RVOSimulator`` per episode, created lazily on the first step after
:meth:`ORCA.reset`. Agent 0 is the rover, agents ``1..M`` the obstacles. Every step:

- the rover agent is placed at the rover's position with its current velocity
  ``v e(psi)``, maximum speed ``v`` and preferred velocity ``v`` along the LOS;
- each visible obstacle agent is placed at its estimate, with the estimated velocity as both
  its current and its preferred velocity and its speed as maximum speed; an obstacle without
  an estimate is moved far away (``HIDDEN`` m) and stopped, so that no neighbour query finds it;
- the radii split the safety distance: the rover agent gets ``rover_share * C_s`` and every
  obstacle agent ``(1 - rover_share) * C_s``, so that RVO2's combined radius of a pair, the sum
  of the two, is ``C_s`` (centre to centre, as the metrics measure it);
- ``do_step`` computes the new velocities; the rover's new velocity ``u`` is read back and its
  direction ``atan2(u_y, u_x)`` (:func:`velocity_to_heading`, unwrapped to the branch nearest
  the current heading) is the heading command, held over the step (no ``psi_d' / c``
  feed-forward). If ``|u|`` is below ``zero_speed * v`` the direction is undefined: the LOS
  heading is commanded instead and the step flagged ``fallback``.

What this reference does and does not do
----------------------------------------
RVO2 assumes reciprocal agents: each of two agents takes half of the velocity change needed to
avoid the other (ORCA's ``u / 2``: the half-plane of admissible velocities of agent A passes
through ``v_A + u / 2``, where ``u`` is the smallest change of the relative velocity that leaves
the truncated velocity obstacle). Our obstacles do not react, so ``orca`` (the library used as
documented) takes only its half and may under-avoid, passing closer than ``C_s``.

``orca-full`` (``full_responsibility=True``) makes the rover take the whole avoidance: the
ORCA step is iterated with the rover's current velocity replaced by the previous iterate's new
velocity (obstacles reset to their estimates every time), ``v_{j+1} = ORCA(v_cur = v_j)``. For
a locally flat velocity-obstacle boundary each iteration halves the remaining ``u``, and the
fixed point lies on the boundary of the obstacle's own (non-reciprocal) velocity obstacle: the
full change ``u`` instead of ``u / 2``. ``full_iterations`` (default 8, at most ``u / 256``
left) bounds the loop; it stops early when an iterate moves by less than 1e-9 m/s.

ORCA also chooses a velocity inside the speed disc, often slower than ``v``; the constant-speed
rover can only take its direction, so the realised velocity differs from ORCA's whenever ORCA
slows down, and the heading dynamics lag the commanded direction by the time constant
``1 / c``. This is the ORCA that users already have, used as documented, not a straw man.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.geometry import unwrap_near, wrap_angle
from avo_verify.guidance import los_heading

__all__ = ["HIDDEN", "ORCA", "velocity_to_heading"]

HIDDEN = 1.0e7
"""Where obstacle agents without an estimate are parked (m, both coordinates)."""


def velocity_to_heading(
    vx: np.ndarray | float, vy: np.ndarray | float, psi: np.ndarray | float
) -> np.ndarray:
    """The heading of a velocity, on the branch nearest the current heading.

    Parameters
    ----------
    vx, vy : ndarray or float
        Velocity components (m/s), e.g. RVO2's new velocity of the rover.
    psi : ndarray or float
        Current (unwrapped, real-valued) heading (rad).

    Returns
    -------
    ndarray
        ``atan2(vy, vx) + 2 pi k`` nearest ``psi`` (rad). A zero velocity has no direction:
        the result is then ``atan2(0, 0) = 0`` moved near ``psi``; callers check the speed.
    """
    return unwrap_near(np.arctan2(vy, vx), psi)


class ORCA:
    """ORCA / RVO2 comparator (see the module docstring).

    Parameters
    ----------
    time_horizon : float
        RVO2's ``timeHorizon`` for other agents (s); default 240 s, the paper's upper TCPA bound
        and the ``vo`` comparator's truncation.
    neighbor_dist : float
        RVO2's ``neighborDist`` (m); default 60 m (beyond any approach within the horizon at
        these speeds).
    max_neighbors : int, optional
        RVO2's ``maxNeighbors``; default: all obstacles.
    rover_share : float
        Fraction of ``C_s`` given to the rover agent's radius (default 0.5: split evenly).
    zero_speed : float
        A new velocity slower than this fraction of the rover's speed counts as zero.
    mode_tol : float
        ``|tau - psi_LOS|`` above this (rad) counts as a deviation from the LOS (mode 1).
    full_responsibility : bool
        The rover takes the whole avoidance (``orca-full``, see the module docstring).
    full_iterations : int
        Iterations of the ORCA step for ``full_responsibility`` (default 8).
    name : str
        Name for reports.
    """

    def __init__(
        self,
        time_horizon: float = 240.0,
        neighbor_dist: float = 60.0,
        max_neighbors: int | None = None,
        rover_share: float = 0.5,
        zero_speed: float = 1e-6,
        mode_tol: float = 1e-6,
        full_responsibility: bool = False,
        full_iterations: int = 8,
        name: str = "orca",
    ) -> None:
        if time_horizon <= 0 or neighbor_dist <= 0:
            raise ValueError("time_horizon (s) and neighbor_dist (m) must be > 0")
        if not 0.0 < rover_share < 1.0:
            raise ValueError("rover_share must be in (0, 1)")
        self.time_horizon = float(time_horizon)
        self.neighbor_dist = float(neighbor_dist)
        self.max_neighbors = max_neighbors
        self.rover_share = float(rover_share)
        self.zero_speed = float(zero_speed)
        self.mode_tol = float(mode_tol)
        if full_iterations < 1:
            raise ValueError("full_iterations must be >= 1")
        self.full_responsibility = bool(full_responsibility)
        self.full_iterations = int(full_iterations)
        self.name = name
        self._sims: list[Any] = []

    def describe(self) -> dict[str, Any]:
        """Every parameter that changes behaviour (reports print it)."""
        share = (
            "the rover takes the whole avoidance (the ORCA step iterated "
            f"{self.full_iterations} times toward its fixed point), as against obstacles "
            "that do not react"
            if self.full_responsibility
            else "RVO2 as documented: each agent takes half of the avoidance, which the "
            "non-reacting obstacles never take"
        )
        return {
            "sensing": "nominal",
            "description": (
                f"ORCA through RVO2 (pyrvo), horizon {self.time_horizon:g} s, combined radius "
                f"C_s, on the estimates as if exact; {share}; the command is the direction "
                "of RVO2's new velocity"
            ),
            "method": "orca",
            "library": "RVO2 via pyrvo",
            "time_horizon_s": self.time_horizon,
            "time_horizon_obst_s": self.time_horizon,
            "neighbor_dist_m": self.neighbor_dist,
            "max_neighbors": "M" if self.max_neighbors is None else self.max_neighbors,
            "radii": f"rover {self.rover_share:g} C_s, obstacles {1 - self.rover_share:g} C_s",
            "reciprocal": (
                "rover takes the whole avoidance (ORCA step iterated to its fixed point)"
                if self.full_responsibility
                else "assumed by RVO2 (each takes half); obstacles do not react"
            ),
            "full_iterations": self.full_iterations if self.full_responsibility else 0,
            "command": "direction of RVO2's new velocity",
            "zero_speed_fraction": self.zero_speed,
            "mode_tol_rad": self.mode_tol,
        }

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        """Drop the per-episode RVO2 simulators; new ones are built on the next step."""
        self._sims = [None] * n_episodes

    def _simulator(self, obs: Observation, b: int) -> Any:
        import pyrvo  # isolated: only ORCA needs RVO2

        m = obs.n_obstacles
        sim = pyrvo.RVOSimulator(
            float(obs.dt),
            self.neighbor_dist,
            int(max(1, m if self.max_neighbors is None else self.max_neighbors)),
            self.time_horizon,
            self.time_horizon,
            float(self.rover_share * obs.safety_distance[b]),
            float(obs.speed[b]),
            pyrvo.Vector2(0.0, 0.0),
        )
        sim.add_agent((float(obs.rover[b, 0]), float(obs.rover[b, 1])))
        for i in range(m):
            sim.add_agent((HIDDEN + 100.0 * i, HIDDEN))
        return sim

    def act(self, obs: Observation) -> ControlOutput:
        """Heading commands (rad) for every active episode; see the class docstring."""
        B = obs.n_episodes
        if len(self._sims) != B:
            self.reset(B)
        psi = obs.rover[:, 2]
        los = unwrap_near(los_heading(obs.rover, obs.goal), psi)
        tau = los.copy()
        fallback = np.zeros(B, dtype=bool)
        solve_us = np.zeros(B)
        for b in np.flatnonzero(obs.active):
            b = int(b)
            sim = self._sims[b]
            if sim is None:
                sim = self._sims[b] = self._simulator(obs, b)
            t0 = time.perf_counter()
            v = float(obs.speed[b])
            heading = float(obs.rover[b, 2])
            ux, uy = self._orca_step(
                sim, obs, b, (v * math.cos(heading), v * math.sin(heading)), los[b]
            )
            if self.full_responsibility:
                for _ in range(self.full_iterations):
                    nx, ny = self._orca_step(sim, obs, b, (ux, uy), los[b])
                    moved = math.hypot(nx - ux, ny - uy)
                    ux, uy = nx, ny
                    if not moved > 1e-9:
                        break
            solve_us[b] = (time.perf_counter() - t0) * 1e6
            if math.hypot(ux, uy) > self.zero_speed * v and math.isfinite(ux + uy):
                tau[b] = float(velocity_to_heading(ux, uy, psi[b]))
            else:
                fallback[b] = True  # no direction: keep the LOS heading
        tau = unwrap_near(tau, psi)
        mode = np.where(np.abs(wrap_angle(tau - los)) > self.mode_tol, MODE_AVOID, MODE_TARGET)
        return ControlOutput(
            tau=tau,
            mode=mode.astype(np.int8),
            info={"fallback": fallback, "solve_us": solve_us},
        )

    def _orca_step(
        self, sim: Any, obs: Observation, b: int, velocity: tuple[float, float], los: float
    ) -> tuple[float, float]:
        """Place every agent (the rover with current ``velocity``, m/s), run one RVO2 step and
        return the rover's new velocity (m/s)."""
        M = obs.n_obstacles
        v = float(obs.speed[b])
        cs = float(obs.safety_distance[b])
        x, y = float(obs.rover[b, 0]), float(obs.rover[b, 1])
        sim.set_agent_position(0, (x, y))
        sim.set_agent_velocity(0, velocity)
        sim.set_agent_pref_velocity(0, (v * math.cos(los), v * math.sin(los)))
        sim.set_agent_radius(0, self.rover_share * cs)
        sim.set_agent_max_speed(0, v)
        for i in range(M):
            if obs.visible[b, i]:
                ox, oy, ovx, ovy = (float(u) for u in obs.obstacles[b, i])
                sim.set_agent_position(i + 1, (ox, oy))
                sim.set_agent_velocity(i + 1, (ovx, ovy))
                sim.set_agent_pref_velocity(i + 1, (ovx, ovy))
                sim.set_agent_max_speed(i + 1, math.hypot(ovx, ovy))
                sim.set_agent_radius(i + 1, (1.0 - self.rover_share) * cs)
            else:
                sim.set_agent_position(i + 1, (HIDDEN + 100.0 * i, HIDDEN))
                sim.set_agent_velocity(i + 1, (0.0, 0.0))
                sim.set_agent_pref_velocity(i + 1, (0.0, 0.0))
                sim.set_agent_max_speed(i + 1, 0.0)
        sim.do_step()
        ux, uy = sim.get_agent_velocity(0).to_tuple()
        return float(ux), float(uy)


def full_responsibility() -> ORCA:
    """``orca-full``: the rover takes the whole avoidance against non-reactive obstacles."""
    return ORCA(full_responsibility=True, name="orca-full")
