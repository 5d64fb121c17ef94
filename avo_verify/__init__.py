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
        certify,
        compare,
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
        run_campaign,
        run_estimate,
        run_study,
        scenarios,
        simulate,
    )
    from .conformance import check_controller
    from .controller import Controller, Observation
    from .errors import InputError
    from .scenario import Scenario
    from .sensing import NoiseConfig

__all__ = [
    "Controller",
    "InputError",
    "NoiseConfig",
    "Observation",
    "Scenario",
    "__version__",
    "certify",
    "check_controller",
    "compare",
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
    "run_campaign",
    "run_estimate",
    "run_study",
    "scenarios",
    "simulate",
]

_ELSEWHERE: dict[str, str] = {
    "Controller": ".controller",
    "Observation": ".controller",
    "check_controller": ".conformance",
    "InputError": ".errors",
    "NoiseConfig": ".sensing",
    "Scenario": ".scenario",
}
_LAZY: dict[str, str] = {n: _ELSEWHERE.get(n, ".api") for n in __all__ if n != "__version__"}
"""Public name -> the module that defines it (the functions: :mod:`avo_verify.api`)."""


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'avo_verify' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
