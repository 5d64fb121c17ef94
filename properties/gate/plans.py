"""Family plans: episode ``i`` of a family scenario and the chunk function that runs them.

A file or built-in scenario's episodes are those of a campaign
(:class:`avo_verify.campaign.CampaignPlan`); a family's are drawn here, from the same seed
sequences, so that both go through the one chunk simulator
(:func:`avo_verify.campaign.simulate_chunk`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from avo_verify.campaign import (
    CampaignPlan,
    ChunkResult,
    PerturbConfig,
    episode_scenario,
    perturb_scenario,
    simulate_chunk,
)
from avo_verify.scenario import Scenario
from avo_verify.sensing import NoiseConfig, perturb_seed_sequence
from properties.families import get_family

from .spec import GateSpec, ScenarioEntry

__all__ = [
    "FamilyPlan",
    "entry_episode",
    "entry_plan",
    "family_episode_scenario",
    "run_family_chunk",
]


@dataclass(frozen=True)
class FamilyPlan:
    """What a worker needs to run episodes of a family scenario (small and picklable)."""

    source: str
    seed: int
    family: str
    noise: NoiseConfig
    perturb: PerturbConfig


def family_episode_scenario(plan: FamilyPlan, episode: int) -> tuple[Scenario, tuple[float, ...]]:
    """Episode ``episode`` of a family: its scenario and its family parameter vector.

    The parameters are uniform on the family's box, drawn from the perturbation stream of
    ``SeedSequence([seed, episode])`` (:func:`avo_verify.sensing.perturb_seed_sequence`);
    ``[perturb]`` is then applied from the same stream (:func:`~avo_verify.campaign.
    perturb_scenario`).
    """
    fam = get_family(plan.family)
    rng = np.random.Generator(np.random.PCG64(perturb_seed_sequence(plan.seed, episode)))
    x = fam.from_unit(rng.random(fam.dim))
    sc = fam.scenario(x)
    if not plan.perturb.is_zero:
        sc = perturb_scenario(sc, plan.perturb, rng, plan.source)
    return sc, tuple(float(v) for v in x)


def run_family_chunk(
    plan: FamilyPlan, episodes: Sequence[int], methods: Sequence[str]
) -> ChunkResult:
    """:func:`avo_verify.campaign.run_chunk` for a family: the same metric columns, the same
    sensor streams (``NoisySensor(noise, seed)`` with the episode indices)."""
    eps = np.asarray(episodes, dtype=np.int64)
    scenarios = [family_episode_scenario(plan, int(e))[0] for e in eps]
    return simulate_chunk(scenarios, eps, methods, plan.noise, plan.seed)


def entry_plan(spec: GateSpec, entry: ScenarioEntry) -> CampaignPlan | FamilyPlan:
    """What a worker needs to run episodes of one ``[[gate.scenario]]``."""
    if entry.kind == "family":
        return FamilyPlan(spec.source, spec.seed, entry.ref, spec.noise, spec.perturb)
    assert entry.scenario is not None
    return CampaignPlan(spec.source, spec.seed, entry.scenario, spec.noise, spec.perturb)


def entry_episode(
    spec: GateSpec, entry: ScenarioEntry, episode: int
) -> tuple[Scenario, tuple[float, ...]]:
    """Episode ``episode``'s scenario and family parameters (``()`` for a scenario)."""
    plan = entry_plan(spec, entry)
    if isinstance(plan, FamilyPlan):
        return family_episode_scenario(plan, episode)
    return episode_scenario(plan, episode), ()
