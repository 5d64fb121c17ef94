"""Test helpers: the comparators' common closed-loop check on the ``crossing`` scenario, and
a controller wrapper that watches every step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from avo_verify.controller import Controller, ControlOutput, Observation
from avo_verify.scenario import resolve_scenario
from avo_verify.simulator import SimResult, simulate


def crossing_run(
    controller: Controller, tol: float, *, record: bool = False
) -> tuple[SimResult, dict]:
    """Run ``controller`` on the built-in ``crossing`` scenario and check what every avoiding
    comparator must do there: keep the safety distance (within ``tol`` m, the test file's
    bound) and reach the goal. Returns the result and the metrics of its one episode."""
    scen = resolve_scenario("crossing")
    res = simulate(scen, controller, record=record)
    m = res.episode_metrics(0)
    assert m["min_separation"] >= scen.safety.min_separation - tol
    assert m["reached_goal"]
    return res, m


class Spy:
    """Runs ``inner`` and hands every observation and its output to ``see(obs, out)``; with
    ``see=None`` it keeps them, as copies, in :attr:`steps` (the simulator's observation
    arrays are views of its live state)."""

    def __init__(
        self, inner: Any, see: Callable[[Observation, ControlOutput], None] | None = None
    ) -> None:
        self.inner, self.see = inner, see
        self.name = getattr(inner, "name", "spy")
        self.steps: list[tuple[Observation, ControlOutput]] = []

    def reset(self, n: int, seed: Any = None) -> None:
        self.inner.reset(n, seed)

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()

    def act(self, obs: Observation) -> ControlOutput:
        out = self.inner.act(obs)
        if self.see is not None:
            self.see(obs, out)
        else:
            snap = {k: np.array(v, copy=True) for k, v in vars(obs).items() if hasattr(v, "shape")}
            self.steps.append((replace(obs, **snap), out))
        return out
