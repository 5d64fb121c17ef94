"""Test helper: the comparators' common closed-loop check on the ``crossing`` scenario."""

from __future__ import annotations

from avo_verify.controller import Controller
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
