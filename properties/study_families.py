"""The family support of ``avo-verify study`` (:class:`avo_verify.study.FamilySupport`).

Families live here in ``properties`` and ``avo_verify`` does not import it; the command line
hands this object to :func:`avo_verify.study.run_study`. A family entry of a study runs its
episodes exactly as a gate's family scenario does (:func:`properties.gate.run_family_chunk`:
episode ``i``'s family parameters and ``[perturb]`` from the perturbation stream of
``SeedSequence([seed, i])``, its sensor noise from the sensor stream).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from avo_verify.campaign import CampaignSpec
from avo_verify.scenario import Scenario

from .families import get_family
from .gate import FamilyPlan, run_family_chunk

__all__ = ["StudyFamilies", "study_families"]


class StudyFamilies:
    """Check, describe and plan the family entries of a study."""

    chunk = staticmethod(run_family_chunk)

    def check(self, name: str) -> None:
        """Raise ``FamilyError`` (a ``ValueError``) for an unknown family."""
        get_family(name)

    def example(self, name: str) -> Scenario:
        """The family's scenario at the centre of its box (fixes the obstacle count)."""
        fam = get_family(name)
        return fam.scenario(fam.from_unit(np.full(fam.dim, 0.5)))

    def plan(self, name: str, spec: CampaignSpec) -> Any:
        """The worker plan of the family's episodes with the point's noise and perturbation."""
        return FamilyPlan(spec.source, spec.seed, name, spec.noise, spec.perturb)


def study_families() -> StudyFamilies:
    """The family support the command line passes to the study runner."""
    return StudyFamilies()
