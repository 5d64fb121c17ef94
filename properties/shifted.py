"""Shifted boxes: the same scenarios with an axis moved, so that no simple value is an
encounter (:func:`properties.families.shifted`; the falsification benchmark's ``*-shifted``
rows)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["TIMING_SHIFT", "ShiftedBuilder"]


@dataclass(frozen=True)
class ShiftedBuilder:
    """Builder of a shifted family: subtracts ``shifts`` from the named values, then builds
    with the base family's builder."""

    base: Any  # the base family's builder
    shifts: tuple[tuple[str, str, float], ...]  # (new name, base name, shift)

    def __call__(self, fam: Any, v: Mapping[str, float]) -> Any:
        vals = dict(v)
        for new, old, s in self.shifts:
            vals[old] = vals.pop(new) - s
        return self.base(fam, vals)


TIMING_SHIFT = 2718.2818
"""s: the shift of the ``timing`` axis of the benchmark's ``*-shifted`` families. Hypothesis
prefers simple values (0, the bounds, small integers); in the unshifted families ``timing = 0``
is an exact collision course, so a search that tries 0 first finds the encounter by the
parametrisation, not by searching. The shifted families are the same scenarios with the axis
``timing_shifted = timing + TIMING_SHIFT``: 0 and the bounds are then ``timing`` values of
-2718 s, -1500 s and +1500 s (or the wider families' bounds), all far from an encounter (whose
window is 100-500 s wide around ``timing`` 0)."""
