"""check_controller: every registered controller conforms; broken ones are caught by name."""

from __future__ import annotations

import numpy as np
import pytest

from avo_verify.conformance import ConformanceError, check_controller, default_scenario
from avo_verify.controller import ControlOutput, PerEpisode
from avo_verify.geometry import unwrap_near
from avo_verify.guidance import StraightLine, los_heading
from avo_verify.registry import available, load_controller


@pytest.mark.slow
@pytest.mark.parametrize("name", available())
def test_every_registered_controller_conforms(name):
    check_controller(lambda: load_controller(name))


def test_an_instance_is_checked_too_and_a_per_episode_policy_conforms():
    check_controller(StraightLine())
    check_controller(
        PerEpisode(lambda o: float(np.arctan2(o.goal[1] - o.rover[1], o.goal[0] - o.rover[0])))
    )
    check_controller(load_controller("cbf"), "crossing", n_episodes=2, steps=5, identical=True)


def test_the_default_scenario_makes_avoiding_controllers_act():
    """Otherwise the checks would only ever see the LOS law."""
    from dataclasses import replace

    from avo_verify.simulator import simulate

    scen = default_scenario()
    scen = replace(scen, sim=replace(scen.sim, t_max=5.0))
    for name in ("mpc", "cbf", "orca", "vo", "avo"):
        res = simulate(scen, load_controller(name), record=True)
        assert (res.trajectory.mode[0, :5] == 1).all(), name


class _Base:
    """A correct controller (LOS heading) that the broken ones below spoil one way each."""

    name = "base"

    def reset(self, n_episodes, seed=None):
        self.n = n_episodes

    def describe(self):
        return {}

    def tau(self, obs):
        return unwrap_near(los_heading(obs.rover, obs.goal), obs.rover[:, 2])

    def act(self, obs):
        b = obs.n_episodes
        return ControlOutput(tau=self.tau(obs), mode=np.zeros(b, dtype=np.int8), info={})


def test_the_base_controller_conforms():
    check_controller(_Base)


class _NaN(_Base):
    def tau(self, obs):
        t = super().tau(obs)
        t[-1] = np.nan
        return t


class _WrongShape(_Base):
    def tau(self, obs):
        return np.append(super().tau(obs), 0.0)


class _Strings(_Base):
    def tau(self, obs):
        return np.array(["north"] * obs.n_episodes)


class _Mutates(_Base):
    def tau(self, obs):
        obs.obstacles[~obs.visible] = 0.0  # "cleans" the NaN rows in place
        return super().tau(obs)


class _GlobalRandom(_Base):
    def tau(self, obs):
        return super().tau(obs) + 1e-3 * np.random.standard_normal(obs.n_episodes)  # noqa: NPY002


class _NotReset(_Base):
    """Keeps a step counter that reset() forgets to clear."""

    k = 0

    def tau(self, obs):
        self.k += 1
        return super().tau(obs) + 1e-4 * self.k


class _BatchMean(_Base):
    """Uses the batch's mean position: episodes influence each other."""

    def tau(self, obs):
        mean = obs.rover[:, :2].mean(axis=0)
        return np.arctan2(obs.goal[:, 1] - mean[1], obs.goal[:, 0] - mean[0])


class _UsesHiddenRows(_Base):
    """Reads estimates without looking at the visibility mask (NaN rows)."""

    def tau(self, obs):
        return super().tau(obs) + 1e-3 * obs.obstacles[:, :, 0].sum(axis=1)


class _ModeShape(_Base):
    def act(self, obs):
        out = super().act(obs)
        return ControlOutput(tau=out.tau, mode=np.zeros((obs.n_episodes, 1)), info={})


class _InfoList(_Base):
    def act(self, obs):
        out = super().act(obs)
        return ControlOutput(tau=out.tau, mode=out.mode, info={"slack_used": [False]})


class _InfoShape(_Base):
    def act(self, obs):
        out = super().act(obs)
        return ControlOutput(tau=out.tau, mode=out.mode, info={"fallback": np.zeros(1, bool)})


class _Tuple(_Base):
    def act(self, obs):
        return self.tau(obs), np.zeros(obs.n_episodes)


class _Raises(_Base):
    def tau(self, obs):
        if obs.t >= 3.0:
            raise ZeroDivisionError("oops")
        return super().tau(obs)


class _NoName:
    def reset(self, n, seed=None):
        pass

    def act(self, obs):
        return None

    def describe(self):
        return {}


class _NoAct:
    name = "no-act"

    def reset(self, n, seed=None):
        pass

    def describe(self):
        return {}


class _BadDescribe(_Base):
    def describe(self):
        return ["a1", 0.05]


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (_NaN, "non-finite tau"),
        (_WrongShape, "tau has shape (4,), expected (3,)"),
        (_Strings, "not convertible to float"),
        (_Mutates, "mutated the observation: obs.obstacles changed in act at step 2"),
        (_GlobalRandom, "non-deterministic"),
        (_BatchMean, "not batch-consistent"),
        (_UsesHiddenRows, "non-finite tau"),
        (_ModeShape, "mode has shape (3, 1)"),
        (_InfoList, "info['slack_used'] must be an ndarray of shape (3,), got list"),
        (_InfoShape, "info['fallback'] must be an ndarray of shape (3,)"),
        (_Tuple, "not ControlOutput"),
        (_Raises, "raised in act at step 3"),
        (_NoName, "no attribute 'name'"),
        (_NoAct, "no callable 'act'"),
        (_BadDescribe, "describe() must return a dict"),
    ],
)
def test_broken_controllers_are_caught_with_the_right_message(broken, message):
    with pytest.raises(ConformanceError) as err:
        check_controller(broken)
    assert message in str(err.value)


def test_state_that_survives_reset_is_caught_on_a_reused_instance():
    check_controller(_NotReset)  # fresh instances each run: fine
    with pytest.raises(ConformanceError, match="non-deterministic"):
        check_controller(_NotReset())


def test_conformance_error_is_an_assertion_error():
    assert issubclass(ConformanceError, AssertionError)
    with pytest.raises(ValueError):
        check_controller(_Base, n_episodes=0)
