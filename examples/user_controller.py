"""A user's controller for avo-verify, in the three forms the plugin loader accepts.

Run any of them with ``--method`` pointing at this module. It must be importable: the
folder that holds it goes on ``PYTHONPATH`` (the ``avo-verify`` script does not import from
the working directory, so a module there is never run unasked)::

    PYTHONPATH=examples avo-verify run crossing --method user_controller:keep_right --out /tmp/kr
    PYTHONPATH=examples avo-verify run crossing --method user_controller:KeepRight --out /tmp/krc
    PYTHONPATH=examples avo-verify run crossing --method user_controller:BatchedKeepRight \
        --out /tmp/krb

The per-episode forms receive one episode's observation ``obs`` with attributes (numpy arrays
and floats, SI units): ``t`` (s), ``dt`` (s), ``rover`` (x, y, psi), ``speed`` (m/s), ``c``
(1/s), ``rover_radius`` (m), ``goal`` (x, y), ``obstacles`` (M x 4 estimates: x, y, vx, vy),
``covariances`` (M x 4 x 4), ``obstacle_radii`` (M), ``visible`` (M bools),
``safety_distance`` (m) and ``omega_max`` (rad/s, inf for none). They return ``tau``, the
heading command in rad (held for one step). The batched form implements the Controller
protocol of ``avo_verify.controller`` and serves every episode of a batch in one call.

The policy itself is deliberately naive (a fixed 40-degree swerve to the right while any
obstacle is closer than four safety distances): it is an example of the interface, and
the fuzzer and the gate will find its failures.
"""

from __future__ import annotations

import math

import numpy as np

from avo_verify.controller import (
    MODE_AVOID,
    MODE_TARGET,
    ControlOutput,
    EpisodeObservation,
    Observation,
)

SWERVE = math.radians(40.0)


def _near(obs_xy: np.ndarray, rover_xy: np.ndarray, visible: np.ndarray, limit: float) -> bool:
    d = np.hypot(*(obs_xy - rover_xy).T)
    return bool(np.any(visible & (d < limit)))


def keep_right(obs: EpisodeObservation) -> float:
    """Per-episode function form: ``f(obs) -> tau`` (rad)."""
    x, y, psi = obs.rover
    los = math.atan2(obs.goal[1] - y, obs.goal[0] - x)
    if _near(obs.obstacles[:, :2], obs.rover[:2], obs.visible, 4.0 * obs.safety_distance):
        los -= SWERVE
    # unwrap to the branch nearest the current heading (psi is a real number, not mod 2 pi)
    return psi + (los - psi + math.pi) % (2.0 * math.pi) - math.pi


class KeepRight:
    """Per-episode class form: one instance per episode, ``act(self, obs) -> tau`` (rad)."""

    def __init__(self) -> None:
        self.steps = 0

    def act(self, obs: EpisodeObservation) -> float:
        self.steps += 1
        return keep_right(obs)


class BatchedKeepRight:
    """Batched form: the Controller protocol, one call for all ``B`` episodes."""

    name = "keep-right"

    def reset(self, n_episodes: int, seed: int | None = None) -> None:
        """Stateless."""

    def describe(self) -> dict:
        return {"method": self.name, "swerve_deg": math.degrees(SWERVE)}

    def act(self, obs: Observation) -> ControlOutput:
        x, y, psi = obs.rover.T
        los = np.arctan2(obs.goal[:, 1] - y, obs.goal[:, 0] - x)
        d = np.hypot(obs.obstacles[..., 0] - x[:, None], obs.obstacles[..., 1] - y[:, None])
        near = np.any(obs.visible & (d < 4.0 * obs.safety_distance[:, None]), axis=1)
        target = los - np.where(near, SWERVE, 0.0)
        tau = psi + np.mod(target - psi + np.pi, 2.0 * np.pi) - np.pi
        mode = np.where(near, MODE_AVOID, MODE_TARGET).astype(np.int8)
        return ControlOutput(tau=tau, mode=mode)
