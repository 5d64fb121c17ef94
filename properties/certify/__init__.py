"""``avo-verify certify``: a proof of a minimum separation over a parameter box, or a
counterexample.

For every point of a box of scenario parameters (obstacle start positions, headings, speeds,
the rover's start), noiseless sensing, the closed loop of a compiled law is run in interval
arithmetic with outward rounding (:mod:`.interval`, :mod:`.dynamics`, :mod:`.closed_loop`);
a cell whose lower bound on the continuous-time minimum separation reaches the threshold is
certified, a cell with a simulated point below it holds a counterexample (written as a
scenario file ``avo-verify replay`` and ``run`` reproduce), the rest is split while the
budget lasts (:mod:`.driver`). Exit codes of the verb: 0 the whole box is certified, 1 a
counterexample exists, 3 cells remain undecided and none failed, 2 bad input.
"""

from __future__ import annotations

from .driver import CertifyOutcome, certificate_valid, certify, code_hash
from .spec import CERTIFIABLE, CertifyError, CertifySpec, load_certify_spec

__all__ = [
    "CERTIFIABLE",
    "CertifyError",
    "CertifyOutcome",
    "CertifySpec",
    "certificate_valid",
    "certify",
    "code_hash",
    "load_certify_spec",
]
