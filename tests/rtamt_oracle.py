"""Test helper: RTAMT 0.4.10's discrete-time offline monitor as the oracle of the STL engine
(``tests/test_stl.py``) and of the STL properties over trajectories (``tests/test_properties.py``).
"""

from __future__ import annotations

import logging

import numpy as np
import rtamt

from properties.stl import Formula

logging.getLogger("rtamt").setLevel(logging.ERROR)


def rtamt_robustness(
    formula: Formula, sig: dict[str, np.ndarray], t: np.ndarray, dt: float | None = None
) -> np.ndarray:
    """Robustness signal of one trace (``sig`` name to samples, ``t`` in s, step ``dt`` s, by
    default ``t[1] - t[0]``), by RTAMT from the text of :meth:`Formula.to_rtamt`."""
    dt = float(t[1] - t[0]) if dt is None else dt
    spec = rtamt.StlDiscreteTimeOfflineSpecification()
    for name in sorted(formula.signals()):
        spec.declare_var(name, "float")
    spec.set_sampling_period(dt, "s", 0.1)
    spec.spec = formula.to_rtamt()
    spec.parse()
    data = {"time": [float(v) for v in t]}
    data.update({n: [float(v) for v in sig[n]] for n in formula.signals()})
    out = spec.evaluate(data)
    assert [row[0] for row in out] == data["time"]
    return np.array([row[1] for row in out], dtype=float)
