"""Rare-event estimation: how rare a failure is when crude Monte Carlo sees none.

An episode is a deterministic, batched function ``g(u)`` of one standard-normal vector
(:mod:`.inputs`); :mod:`.ce_is` (cross-entropy importance sampling), :mod:`.subset` (subset
simulation with adaptive conditional sampling) and :mod:`.crude` estimate
``P(g(u) < 0)`` with a stated relative error and interval (:mod:`.result`); :mod:`.spec`
reads the ``avo-verify estimate`` spec and :mod:`.run` runs it and writes the outputs;
:mod:`.analytic` holds the closed-form validation cases; :mod:`.compare` the estimate a
comparison or a study adds for methods with too few failures.
"""

from .ce_is import ce_is
from .crude import crude
from .inputs import InputModel, acceptance_probability, basic_robustness
from .result import EstimateResult, FailureSet, Problem, crude_equivalent, lognormal_interval
from .run import ESTIMATE_JSON, EstimateOutcome, estimate, run_estimate, write_outputs
from .spec import ALGORITHMS, EstimateSpec, load_estimate_spec, parse_estimate_spec
from .subset import chain_gamma, subset

__all__ = [
    "ALGORITHMS",
    "ESTIMATE_JSON",
    "EstimateOutcome",
    "EstimateResult",
    "EstimateSpec",
    "FailureSet",
    "InputModel",
    "Problem",
    "acceptance_probability",
    "basic_robustness",
    "ce_is",
    "chain_gamma",
    "crude",
    "crude_equivalent",
    "estimate",
    "load_estimate_spec",
    "lognormal_interval",
    "parse_estimate_spec",
    "run_estimate",
    "subset",
    "write_outputs",
]
