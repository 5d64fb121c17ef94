"""avo-verify: put reactive collision-avoidance controllers under test and compare them.

The public Python API, one function per verb of the ``avo-verify`` command line::

    import avo_verify as av
    av.scenarios()                     # the built-in scenarios
    av.methods()                       # the registered controllers
    run = av.simulate("paper", "avo")  # one episode in memory: .metrics, .trajectory
    cmp = av.compare("paper", methods=["avo", "vo-ua"], episodes=30, noise_sigma=0.5)
    cmp.table                          # one row a method, intervals included

Names are loaded on first use, so ``import avo_verify`` is cheap: the solvers are imported only
by the functions that need them. See :mod:`avo_verify.api` for every function and
:mod:`avo_verify.results` for what they return.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__

if TYPE_CHECKING:  # the names as the type checker sees them; loaded lazily at run time
    from .api import (
        campaign,
        compare,
        estimate,
        families,
        fuzz,
        gate,
        gate_characteristic,
        import_tracks,
        load_scenario,
        methods,
        replay,
        report,
        run,
        scenarios,
        simulate,
        study,
    )
    from .conformance import check_controller
    from .controller import Controller, Observation
    from .errors import InputError
    from .scenario import Scenario
    from .sensing import NoiseConfig

_LAZY: dict[str, str] = {
    **{
        name: ".api"
        for name in (
            "campaign",
            "compare",
            "estimate",
            "families",
            "fuzz",
            "gate",
            "gate_characteristic",
            "import_tracks",
            "load_scenario",
            "methods",
            "replay",
            "report",
            "run",
            "scenarios",
            "simulate",
            "study",
        )
    },
    "Controller": ".controller",
    "Observation": ".controller",
    "check_controller": ".conformance",
    "InputError": ".errors",
    "NoiseConfig": ".sensing",
    "Scenario": ".scenario",
}
"""Public name -> the module that defines it."""

__all__ = [
    "Controller",
    "InputError",
    "NoiseConfig",
    "Observation",
    "Scenario",
    "__version__",
    "campaign",
    "check_controller",
    "compare",
    "estimate",
    "families",
    "fuzz",
    "gate",
    "gate_characteristic",
    "import_tracks",
    "load_scenario",
    "methods",
    "replay",
    "report",
    "run",
    "scenarios",
    "simulate",
    "study",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'avo_verify' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
