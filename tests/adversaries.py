"""Test controllers shared by several test modules (importable: pytest puts tests/ on the path)."""

from __future__ import annotations

import numpy as np

from avo_verify.controller import MODE_AVOID, ControlOutput, Observation


class Chaser:
    """An adversary: always heads for the nearest obstacle (it wants to collide)."""

    name = "chaser"

    def reset(self, n_episodes: int, seed: int | None = None) -> None:
        pass

    def act(self, obs: Observation) -> ControlOutput:
        d = obs.obstacles[..., :2] - obs.rover[:, None, :2]
        nearest = np.argmin(np.hypot(d[..., 0], d[..., 1]), axis=1)
        tgt = d[np.arange(obs.n_episodes), nearest]
        psi = obs.rover[:, 2]
        heading = np.arctan2(tgt[:, 1], tgt[:, 0])
        tau = psi + np.mod(heading - psi + np.pi, 2 * np.pi) - np.pi
        return ControlOutput(tau=tau, mode=np.full(obs.n_episodes, MODE_AVOID, dtype=np.int8))

    def describe(self) -> dict:
        return {"method": "chaser"}


CHASER = f"{__name__}:Chaser"
"""The adversary as the controller registry finds it (``module:attribute``)."""
