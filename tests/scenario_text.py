"""Test helper: the text of a small scenario file, written the way the tests' string edits
expect (one key a line, in the schema's order)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


def scenario_toml(
    name: str,
    *,
    goal: tuple[float, float],
    t_max: float,
    speed: float = 0.5,
    goal_radius: float = 1.0,
    min_separation: float = 4.0,
    obstacles: Sequence[tuple[float, float, float, float]],
) -> str:
    """A scenario with the rover at the origin heading east (``c = 0.5``, radius 1 m,
    ``dt = 1`` s) and obstacles of radius 1 m given as ``(x, y, heading_deg, speed)``."""
    lines = [
        f'name = "{name}"',
        "[rover]",
        "position = [0.0, 0.0]",
        "heading_deg = 0.0",
        f"speed = {speed!r}",
        "c = 0.5",
        "radius = 1.0",
        "[goal]",
        f"position = [{goal[0]!r}, {goal[1]!r}]",
        f"radius = {goal_radius!r}",
        "[safety]",
        f"min_separation = {min_separation!r}",
        "[sim]",
        "dt = 1.0",
        f"t_max = {t_max!r}",
    ]
    for x, y, heading, v in obstacles:
        lines += ["[[obstacles]]", f"position = [{x!r}, {y!r}]", f"heading_deg = {heading!r}",
                  f"speed = {v!r}", "radius = 1.0"]  # fmt: skip
    return "\n".join(lines) + "\n"


def write_spec_dir(d: Path, scenario_name: str, scenario: str, spec_name: str, spec: str) -> Path:
    """Write the scenario file ``scenario_name`` and the spec ``spec_name`` beside it into
    ``d`` (created if missing); return the spec's path."""
    d.mkdir(parents=True, exist_ok=True)
    (d / scenario_name).write_text(scenario)
    p = d / spec_name
    p.write_text(spec)
    return p


@dataclass(frozen=True)
class Edit:
    """A change to a spec or scenario text, for the tables of bad-input cases: each ``(old,
    new)`` pair replaced in turn (every occurrence). Applying it fails if an ``old`` is not
    in the text, so that a case cannot silently test the unedited file."""

    pairs: tuple[tuple[str, str], ...]

    def then(self, old: str, new: str) -> Edit:
        """This edit followed by replacing ``old`` with ``new``."""
        return Edit((*self.pairs, (old, new)))

    def __call__(self, text: str) -> str:
        for old, new in self.pairs:
            assert old in text, f"the edit's {old!r} is not in the text"
            text = text.replace(old, new)
        return text


def edit(old: str, new: str) -> Edit:
    """The :class:`Edit` replacing ``old`` with ``new``."""
    return Edit(((old, new),))
