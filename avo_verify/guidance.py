"""Line-of-sight guidance (paper eqs. 6-8) and the ``straight`` baseline.

The target-reaching law of eq. (8) is ``tau = psi_d + psi_d' / c``: with the model's
``psi' = -c psi + c tau`` it makes the heading error obey ``e' = -c e``. In discrete time
``psi_d'`` is a causal difference of the desired heading over the last step
(:class:`HeadingLaw`); the difference is taken of the *wrapped* change, so a desired heading
that crosses +-pi does not produce a 2 pi / dt spike, and the desired heading itself is moved
to the branch nearest the current (unwrapped, real-valued) heading.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._jit import kernel
from .controller import MODE_TARGET, ControlOutput, Observation
from .geometry import unwrap_near, wrap_angle

__all__ = ["HeadingLaw", "StraightLine", "los_heading"]


@kernel
def los_angle(x: float, y: float, gx: float, gy: float) -> float:
    """Scalar LOS angle of eq. (6) (rad); the kernels and :func:`los_heading` share it, so
    every controller sees bit-identical LOS headings."""
    return math.atan2(gy - y, gx - x)


@kernel
def _los_flat(rover: np.ndarray, goal: np.ndarray, out: np.ndarray) -> None:
    for i in range(out.shape[0]):
        out[i] = los_angle(rover[i, 0], rover[i, 1], goal[i, 0], goal[i, 1])


def los_heading(rover: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The LOS angle of eq. (6), ``atan2(y_t - y, x_t - x)`` (rad, in [-pi, pi]).

    Parameters
    ----------
    rover : ndarray, shape (..., >=2)
        Rover positions (m) in the first two columns.
    goal : ndarray, shape (..., 2)
        Waypoints (m).
    """
    rover = np.asarray(rover, dtype=float)
    lead = rover.shape[:-1]
    r = np.ascontiguousarray(rover[..., :2].reshape(-1, 2))
    g = np.ascontiguousarray(
        np.broadcast_to(np.asarray(goal, dtype=float), (*lead, 2)).reshape(-1, 2)
    )
    out = np.empty(r.shape[0])
    _los_flat(r, g, out)
    return out.reshape(lead)


class HeadingLaw:
    """Batched heading-tracking law ``tau = psi_d + psi_d' / c`` with a causal derivative.

    Parameters
    ----------
    feedforward : bool
        Use the ``psi_d' / c`` term at all (eqs. 8 and 10). Without it, ``tau = psi_d``.
    jump_limit : float
        A change of the desired heading by more than this in one step (rad) is treated as a
        discontinuity: no derivative term on that step. ``inf`` (default) never does.
    """

    def __init__(self, feedforward: bool = True, jump_limit: float = np.inf) -> None:
        self.feedforward = feedforward
        self.jump_limit = float(jump_limit)
        self._prev: np.ndarray | None = None

    def reset(self, n_episodes: int) -> None:
        """Forget the previous desired headings (the first step has no derivative)."""
        self._prev = np.full(n_episodes, np.nan)

    def __call__(
        self,
        psi_desired: np.ndarray,
        psi: np.ndarray,
        c: np.ndarray,
        dt: float,
        restart: np.ndarray | None = None,
    ) -> np.ndarray:
        """Heading commands (rad).

        Parameters
        ----------
        psi_desired : ndarray, shape (B,)
            Desired headings (rad), any branch.
        psi : ndarray, shape (B,)
            Current headings (rad, unwrapped).
        c : ndarray, shape (B,)
            Heading rate constants (1/s).
        dt : float
            Step (s).
        restart : ndarray of bool, shape (B,), optional
            Episodes whose desired-heading history is discontinuous at this step (a mode
            switch): their derivative term is zero for this step.
        """
        if self._prev is None or self._prev.shape != psi.shape:
            self.reset(psi.shape[0])
        assert self._prev is not None
        target = unwrap_near(psi_desired, psi)
        if self.feedforward:
            change = wrap_angle(psi_desired - self._prev)
            rate = change / dt
            fresh = np.isnan(self._prev) | (np.abs(change) > self.jump_limit)
            if restart is not None:
                fresh = fresh | restart
            rate = np.where(fresh, 0.0, rate)
            tau = target + rate / c
        else:
            tau = target
        self._prev = np.asarray(psi_desired, dtype=float).copy()
        return tau


class StraightLine:
    """``straight``: the LOS law of eq. (8) alone, no avoidance. The baseline of every report.

    Parameters
    ----------
    feedforward : bool
        Include the ``psi_d' / c`` term of eq. (8) (default True).
    """

    name = "straight"

    def __init__(self, feedforward: bool = True) -> None:
        self.law = HeadingLaw(feedforward)

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.law.reset(n_episodes)

    def act(self, obs: Observation) -> ControlOutput:
        psi = obs.rover[:, 2]
        tau = self.law(los_heading(obs.rover, obs.goal), psi, obs.c, obs.dt)
        return ControlOutput(tau=tau, mode=np.full(obs.n_episodes, MODE_TARGET, dtype=np.int8))

    def describe(self) -> dict[str, Any]:
        return {
            "method": "straight",
            "feedforward": self.law.feedforward,
            "sensing": "none: ignores the obstacles",
            "description": "the LOS law to the goal, blind to every obstacle (a lower bound "
            "on time to goal and an upper bound on failures)",
        }
