"""Testing your own controller with avo-verify's Hypothesis strategies, from your pytest suite.

Run it from the repository root (it is not collected by a bare ``pytest``, whose test path is
``tests/``)::

    python -m pytest examples/test_my_controller.py

What it shows:

1. a controller of your own (:class:`SwerveRight`, the batched Controller protocol of
   ``avo_verify.controller``; see ``examples/user_controller.py`` for per-episode forms);
2. ``properties.strategies.cases()``: scenarios from scratch with the corner cases weighted in
   (zero relative velocity, obstacles faster than the rover, a closest approach between two
   samples, the goal exactly behind, coincident obstacles, sensor dropouts), each a ``Case``
   with its noise model and noise seed, so a failure Hypothesis reports replays exactly;
3. ``properties.strategies.family_cases(name)``: points of a named scenario family
   (``avo-verify families`` lists them);
4. the named properties of ``properties.properties`` (signed robustness: positive holds),
   and how to turn a Hypothesis failure into a counterexample file that
   ``avo-verify replay`` reruns.

Your suite sets its own Hypothesis settings (this file does not use the repository's
``tests/conftest.py`` profiles): simulations are slow for Hypothesis' default 200 ms deadline,
so switch the deadline off, and derandomize in CI so that every run draws the same cases.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.errors import Flaky

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.geometry import cpa, unwrap_near
from avo_verify.guidance import los_heading
from properties.properties import get_property
from properties.strategies import Case, cases, family_cases, simulate_case

CI = settings(max_examples=12, deadline=None, derandomize=True, database=None)


class SwerveRight:
    """A naive controller: the LOS heading, plus a fixed 60-degree swerve to the right while an
    obstacle is within 4 safety distances and its closest approach is closer than ``C_s``."""

    name = "swerve-right"

    def reset(self, n_episodes: int, seed: int | None = None) -> None:
        pass

    def act(self, obs: Observation) -> ControlOutput:
        psi = obs.rover[:, 2]
        los = los_heading(obs.rover, obs.goal)
        v = obs.speed[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        rel = np.where(obs.visible[..., None], obs.obstacles[..., :2] - obs.rover[:, None, :2], 1e9)
        rel_v = np.where(obs.visible[..., None], obs.obstacles[..., 2:] - v[:, None, :], 0.0)
        tcpa, dcpa = cpa(rel, rel_v)
        near = np.hypot(rel[..., 0], rel[..., 1]) < 4.0 * obs.safety_distance[:, None]
        danger = (near & (tcpa > 0) & (dcpa < obs.safety_distance[:, None])).any(axis=1)
        heading = np.where(danger, los - math.radians(60.0), los)
        return ControlOutput(
            tau=unwrap_near(heading, psi),
            mode=np.where(danger, MODE_AVOID, MODE_TARGET).astype(np.int8),
        )

    def describe(self) -> dict[str, Any]:
        return {"method": self.name, "swerve_deg": 60.0}


MIN_SEPARATION = get_property("min_separation")


@CI
@given(family_cases("receding"))
def test_receding_traffic_is_always_safe(case: Case) -> None:
    """On the negative-control family no controller can violate C_s (a proof in
    ``properties.families``): a failure here is a bug in the harness, not in the method."""
    result = simulate_case(case, SwerveRight())
    assert MIN_SEPARATION.robustness(result)[0] >= 1.0 - 1e-9


@CI
@given(cases())
def test_my_controller_is_deterministic(case: Case) -> None:
    """The same case (scenario, noise, noise seed) gives the same run twice: what makes a
    counterexample replay. A controller that draws unseeded random numbers fails this."""
    first = simulate_case(case, SwerveRight())
    again = simulate_case(case, SwerveRight())
    for key in ("min_separation", "path_length", "mode_switches", "goal_distance_min"):
        assert first.metrics[key][0] == again.metrics[key][0] or (
            math.isnan(first.metrics[key][0]) and math.isnan(again.metrics[key][0])
        )


@CI
@given(cases())
def test_commands_are_finite_and_modes_are_known(case: Case) -> None:
    result = simulate_case(case, SwerveRight(), record=True)
    traj = result.trajectory
    ran = traj.active[0] & np.isfinite(traj.tau[0])
    assert np.isfinite(traj.tau[0][ran]).all()
    assert set(np.unique(traj.mode[0][traj.active[0]])) <= {-1, MODE_TARGET, MODE_AVOID}


def test_hypothesis_finds_where_the_naive_swerve_breaks_the_safety_distance(
    tmp_path, monkeypatch
) -> None:
    """The other use: let Hypothesis look for a counterexample, then write it as a file that
    ``avo-verify replay FILE --out DIR`` reruns to the same numbers (``avo-verify fuzz`` does
    all of this for a registered method; here the controller is a class of your suite, named
    ``module:attribute`` as for ``--method``)."""
    failing: list[tuple[Case, float]] = []

    @CI
    @given(family_cases("head-on-fast"))
    def keeps_the_safety_distance(case: Case) -> None:
        rob = float(MIN_SEPARATION.robustness(simulate_case(case, SwerveRight()))[0])
        if rob < 0:
            failing.append((case, rob))
        assert rob >= 0.0, f"min_separation violated by {-rob:.3f} m"

    with pytest.raises((AssertionError, Flaky)):
        keeps_the_safety_distance()
    case, rob = failing[-1]  # Hypothesis' shrunk example is the last failure it ran
    assert rob < 0.0

    from properties.fuzz import Counterexample, dumps_counterexample, replay

    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # `test_my_controller` importable
    path = tmp_path / "swerve-right-head-on-fast.toml"
    worst = min(r for _, r in failing)  # shrinking hides how bad the failure was
    cx = Counterexample(case, "test_my_controller:SwerveRight", "min_separation", rob, worst)
    path.write_text(dumps_counterexample(cx), encoding="utf-8")
    result = replay(path, tmp_path / "replay")  # what `avo-verify replay` runs
    assert result.robustness == rob  # bit for bit
    assert (tmp_path / "replay" / "metrics.json").exists()
