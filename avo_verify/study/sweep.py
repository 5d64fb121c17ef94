"""Sweep keys: what a ``[[sweep]]`` entry may vary, applied as pure functions on a campaign.

A grid point of a study is a plain campaign (:class:`~avo_verify.campaign.CampaignSpec`) with
some values replaced. :func:`apply_sweep` makes that replacement for one key and value and
returns a new, validated spec; it never mutates its input.

Keys
----
``noise.NAME``
    any field of :class:`~avo_verify.sensing.NoiseConfig` (``position_sigma``,
    ``detection_probability``, ``detection_range``, ...), validated by ``NoiseConfig`` itself;
``perturb.NAME``
    any field of :class:`~avo_verify.campaign.PerturbConfig`;
``rover.heading_deg``, ``rover.speed``, ``rover.c``, ``rover.radius``, ``rover.omega_max``,
``goal.radius``, ``safety.min_separation``, ``sim.dt``, ``sim.t_max``
    the scenario's own numeric keys (units as in the scenario file);
``obstacles.heading_deg``, ``obstacles.speed``, ``obstacles.radius``
    that key of every obstacle at once; ``obstacles[I].NAME`` sets obstacle ``I`` only;
``scale.obstacle_speed``
    multiplies every obstacle's speed (dimensionless, >= 0).

A scenario key is applied by editing the scenario's TOML document
(:func:`~avo_verify.scenario.scenario_to_dict`) and validating it again with
:func:`~avo_verify.scenario.parse_scenario`, so a value that makes an invalid scenario fails
with the scenario schema's own reason (an obstacle overlapping the rover, ``dt <= 0``, ...).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, fields, replace
from typing import Any

from ..campaign import CampaignSpec, PerturbConfig
from ..scenario import ScenarioError, parse_scenario, scenario_to_dict
from ..sensing import NoiseConfig

__all__ = [
    "NOISE_KEYS",
    "PERTURB_KEYS",
    "SCALE_KEYS",
    "SCENARIO_KEYS",
    "SweepValueError",
    "apply_sweep",
    "is_scenario_key",
    "known_keys",
    "unknown_key_reason",
]

NOISE_KEYS: tuple[str, ...] = tuple(f"noise.{f.name}" for f in fields(NoiseConfig))
PERTURB_KEYS: tuple[str, ...] = tuple(f"perturb.{f.name}" for f in fields(PerturbConfig))
SCENARIO_KEYS: tuple[str, ...] = (
    "rover.heading_deg",
    "rover.speed",
    "rover.c",
    "rover.radius",
    "rover.omega_max",
    "goal.radius",
    "safety.min_separation",
    "sim.dt",
    "sim.t_max",
    "obstacles.heading_deg",
    "obstacles.speed",
    "obstacles.radius",
)
SCALE_KEYS: tuple[str, ...] = ("scale.obstacle_speed",)
_ONE_OBSTACLE = re.compile(r"^obstacles\[(\d+)\]\.(heading_deg|speed|radius)$")


class SweepValueError(ValueError):
    """A sweep value that the campaign's own validation refuses (the reason is the message)."""


def known_keys() -> tuple[str, ...]:
    """Every sweep key (``obstacles[I].NAME`` aside), in documentation order."""
    return (*NOISE_KEYS, *PERTURB_KEYS, *SCENARIO_KEYS, *SCALE_KEYS)


def is_scenario_key(key: str) -> bool:
    """Whether ``key`` edits the scenario (rather than ``[noise]`` or ``[perturb]``)."""
    return key in SCENARIO_KEYS or key in SCALE_KEYS or bool(_ONE_OBSTACLE.match(key))


def unknown_key_reason(key: Any) -> str | None:
    """``None`` for a sweep key this module knows, else the reason it is refused."""
    if isinstance(key, str) and (key in known_keys() or _ONE_OBSTACLE.match(key)):
        return None
    return (
        f"unknown sweep key {key!r} (allowed: {', '.join(known_keys())}, "
        "or obstacles[I].heading_deg|speed|radius)"
    )


def apply_sweep(spec: CampaignSpec, key: str, value: float) -> CampaignSpec:
    """``spec`` with ``key`` set to ``value`` (see the module docstring for the keys).

    Parameters
    ----------
    spec : CampaignSpec
        The grid point so far.
    key : str
        A sweep key (:func:`unknown_key_reason` is ``None`` for it).
    value : float
        The value, in the key's unit.

    Returns
    -------
    CampaignSpec
        A new spec; ``spec`` is unchanged.

    Raises
    ------
    SweepValueError
        The value makes an invalid noise model, perturbation or scenario; the message is the
        reason given by that validation.
    KeyError
        ``key`` is not a sweep key.
    """
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        raise SweepValueError(f"expected a number, got {value!r}")
    group, _, name = key.partition(".")
    if key in NOISE_KEYS:
        try:
            return replace(spec, noise=NoiseConfig(**{**asdict(spec.noise), name: value}))
        except ValueError as exc:
            raise SweepValueError(str(exc)) from None
    if key in PERTURB_KEYS:
        try:
            return replace(spec, perturb=PerturbConfig(**{**asdict(spec.perturb), name: value}))
        except ValueError as exc:
            raise SweepValueError(str(exc)) from None
    if not is_scenario_key(key):
        raise KeyError(key)
    if not math.isfinite(value):
        raise SweepValueError(f"must be finite, got {value!r}")
    doc = scenario_to_dict(spec.scenario)
    one = _ONE_OBSTACLE.match(key)
    obstacles = doc.get("obstacles", [])
    if one:
        i, name = int(one.group(1)), one.group(2)
        if i >= len(obstacles):
            raise SweepValueError(f"the scenario has {len(obstacles)} obstacles, no obstacle {i}")
        obstacles[i][name] = float(value)
    elif group == "obstacles":
        for o in obstacles:
            o[name] = float(value)
    elif key == "scale.obstacle_speed":
        if value < 0.0:
            raise SweepValueError(f"a speed factor must be >= 0, got {value!r}")
        for o in obstacles:
            o["speed"] = o["speed"] * float(value)
    else:
        doc[group][name] = float(value)
    try:
        scenario = parse_scenario(doc, spec.scenario.source)
    except ScenarioError as exc:
        raise SweepValueError(f"{exc.key}: {exc.reason}" if exc.key else exc.reason) from None
    return replace(spec, scenario=scenario)
