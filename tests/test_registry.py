"""The controller registry and the plugin loader."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from avo_verify.controller import PerEpisode
from avo_verify.registry import UnknownController, available, load_controller
from avo_verify.scenario import resolve_scenario
from avo_verify.simulator import simulate

BUILTIN = {"avo", "avo-paper", "vo", "vo-single", "straight", "mpc", "cbf", "orca"}


def test_builtin_names_are_registered():
    assert BUILTIN <= set(available())


def test_unknown_name_lists_the_registered_ones():
    with pytest.raises(UnknownController, match=r"registered: .*avo"):
        load_controller("nope")


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "myplugin.py").write_text(
        textwrap.dedent(
            """
            import math
            import numpy as np
            from avo_verify.controller import ControlOutput

            def toward_goal(obs):
                return math.atan2(obs.goal[1] - obs.rover[1], obs.goal[0] - obs.rover[0])

            class Stateful:
                def __init__(self):
                    self.calls = 0
                def act(self, obs):
                    self.calls += 1
                    return toward_goal(obs)

            class Batched:
                name = "batched"
                def reset(self, n, seed=None):
                    pass
                def act(self, obs):
                    g = obs.goal - obs.rover[:, :2]
                    return ControlOutput(np.arctan2(g[:, 1], g[:, 0]),
                                         np.zeros(obs.n_episodes, dtype=np.int8))

            NOT_A_CONTROLLER = 3
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("myplugin", None)


@pytest.mark.parametrize("attr", ["toward_goal", "Stateful", "Batched"])
def test_plugin_forms_reach_the_goal(plugin, attr):
    c = load_controller(f"myplugin:{attr}")
    if attr != "Batched":
        assert isinstance(c, PerEpisode)
    s = resolve_scenario("crossing").with_obstacles(())
    m = simulate(s, c).metrics
    assert m["reached_goal"][0]


def test_plugin_errors(plugin):
    with pytest.raises(UnknownController, match="cannot import"):
        load_controller("no_such_module_xyz:f")
    with pytest.raises(UnknownController, match="no attribute"):
        load_controller("myplugin:missing")
    with pytest.raises(UnknownController, match="not a controller"):
        load_controller("myplugin:NOT_A_CONTROLLER")


def test_stateful_plugin_gets_one_instance_per_episode(plugin):
    from avo_verify.simulator import Batch

    c = load_controller("myplugin:Stateful")
    s = resolve_scenario("crossing").with_obstacles(())
    simulate(Batch.repeat(s, 2), c)
    assert len({id(p.__self__) for p in c._policies}) == 2
    assert np.all([p.__self__.calls > 0 for p in c._policies])


def test_parameters_reach_the_registered_factory():
    vo = load_controller("vo", time_horizon=10.0, name="vo-short")
    assert (vo.name, vo.time_horizon) == ("vo-short", 10.0)
    assert load_controller("vo").time_horizon == 240.0  # the defaults stay the defaults
    with pytest.raises(UnknownController, match="bad parameters"):
        load_controller("vo", horizon_s=10.0)


def test_parameters_are_refused_where_nothing_takes_them(plugin):
    with pytest.raises(UnknownController, match="takes no parameters"):
        load_controller("myplugin:toward_goal", gain=2.0)
