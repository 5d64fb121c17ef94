"""Mutants of ``avo`` for the regression gate (``examples/gate/regression.toml``).

Load them as ``mutants:SmallCircle`` or ``mutants:StaleObstacles`` with this directory on
``PYTHONPATH``. Each is the unmodified AVO controller (:class:`avo_verify.adaptive_vo.
AdaptiveVO`) fed a wrong observation, so that it violates the safety distance ``C_s`` more
often than ``avo`` on the same episodes:

- :class:`SmallCircle`: AVO told that ``C_s`` is ``SHRINK`` x its value (a smaller circle);
- :class:`StaleObstacles`: AVO acting on obstacle estimates ``DELAY_STEPS`` control steps old
  (a sensing delay).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from avo_verify.adaptive_vo import AdaptiveVO
from avo_verify.controller import ControlOutput, Observation

SHRINK = 0.8
"""``SmallCircle``: the safety distance AVO plans with, as a fraction of ``C_s``."""
DELAY_STEPS = 3
"""``StaleObstacles``: age of the obstacle estimates AVO plans with (control steps)."""


class SmallCircle:
    """AVO planning with ``SHRINK x C_s`` (the Controller protocol)."""

    name = "avo-small-circle"

    def __init__(self, shrink: float = SHRINK) -> None:
        self.shrink = float(shrink)
        self.inner = AdaptiveVO(name=self.name)

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.inner.reset(n_episodes, seed)

    def act(self, obs: Observation) -> ControlOutput:
        return self.inner.act(replace(obs, safety_distance=obs.safety_distance * self.shrink))

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "mutant": f"C_s x {self.shrink:g}"}


class StaleObstacles:
    """AVO acting on obstacle estimates ``delay`` steps old (the Controller protocol)."""

    name = "avo-stale"

    def __init__(self, delay: int = DELAY_STEPS) -> None:
        self.delay = int(delay)
        self.inner = AdaptiveVO(name=self.name)
        self._past: deque[Observation] = deque()

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.inner.reset(n_episodes, seed)
        self._past = deque()

    def act(self, obs: Observation) -> ControlOutput:
        self._past.append(obs)
        if len(self._past) > self.delay + 1:
            self._past.popleft()
        old = self._past[0]
        if old.obstacles.shape != obs.obstacles.shape:  # a new batch: no history yet
            old = obs
        seen = replace(
            obs, obstacles=old.obstacles, covariances=old.covariances, visible=old.visible
        )
        return self.inner.act(seen)

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "mutant": f"obstacles {self.delay} steps old"}
