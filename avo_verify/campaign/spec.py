"""Campaign specs: the TOML file of ``avo-verify campaign``, validated into a :class:`CampaignSpec`.

The schema, key by key, is ``docs/campaign-spec.md``; ``examples/campaign.toml`` is a
commented example that the test-suite parses. Every error names the file, the key and the
reason (:class:`~avo_verify.campaign.errors.SpecError`, an
:class:`~avo_verify.errors.InputError`, so the CLI exits 2 without a traceback).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..registry import UnknownController, load_controller
from ..scenario import BUILTIN_SCENARIOS, Scenario, dumps_scenario, resolve_scenario
from ..sensing import NoiseConfig
from ..tomlspec import SpecDocument, Table, load_spec_file
from .episodes import CampaignPlan, PerturbConfig
from .errors import SpecError

__all__ = ["CampaignSpec", "load_spec", "parse_spec", "resolve_scenario_ref"]


def canonical_head(spec: Any) -> dict[str, Any]:
    """The first keys of a campaign's or a study's resume check: ``seed``, ``episodes``,
    ``methods`` (a list), ``confidence``."""
    return {
        "seed": spec.seed,
        "episodes": spec.episodes,
        "methods": list(spec.methods),
        "confidence": spec.confidence,
    }


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec.

    Attributes
    ----------
    source : str
        The spec file (for messages).
    text : str
        The spec file's text, stored with the results.
    seed, episodes : int
        Campaign seed and number of episodes (per method).
    methods : tuple of str
        Controller names; ``methods[0]`` is the reference.
    scenario_ref : str
        The ``scenario`` value as written.
    scenario : Scenario
        The resolved base scenario.
    confidence : float
        Confidence level of the summary's intervals.
    noise : NoiseConfig
    perturb : PerturbConfig
    """

    source: str
    text: str
    seed: int
    episodes: int
    methods: tuple[str, ...]
    scenario_ref: str
    scenario: Scenario
    confidence: float = 0.95
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)

    def plan(self) -> CampaignPlan:
        """The worker-side part of the spec."""
        return CampaignPlan(self.source, self.seed, self.scenario, self.noise, self.perturb)

    def canonical(self) -> dict[str, Any]:
        """Everything that determines the results, as JSON-ready data (the resume check)."""
        return {
            **canonical_head(self),
            "scenario": dumps_scenario(self.scenario),
            "noise": self.noise.to_dict(),
            "perturb": asdict(self.perturb),
        }


_TABLES = ("campaign", "noise", "perturb")
_CAMPAIGN_KEYS = ("seed", "episodes", "methods", "scenario", "confidence")
_CAMPAIGN_REQUIRED = ("seed", "episodes", "methods", "scenario")


def _parse_methods(c: Table) -> tuple[str, ...]:

    names = c.string_list("methods", what="method names")
    for i, name in enumerate(names):
        try:
            load_controller(name)
        except UnknownController as exc:
            c.fail(f"methods[{i}]", str(exc))
    return names


def resolve_scenario_ref(
    ref: str,
    base_dir: Path,
    source: str,
    key: str = "campaign.scenario",
    error: type[InputError] = SpecError,
) -> Scenario:
    """The scenario a spec names: a file (relative to ``base_dir``) or else a built-in name;
    an ``error`` (default :class:`SpecError`) at ``key`` of ``source`` for neither (campaign,
    gate and estimate specs)."""
    p = Path(ref)
    candidate = p if p.is_absolute() else base_dir / p
    if candidate.is_file():
        return resolve_scenario(candidate)
    if ref in BUILTIN_SCENARIOS:
        return resolve_scenario(ref)
    raise error(
        source,
        key,
        f"{ref!r} is neither a file (looked for {candidate}) nor a built-in scenario "
        f"({', '.join(BUILTIN_SCENARIOS)})",
    )


def parse_spec(document: SpecDocument) -> CampaignSpec:
    """Validate a decoded campaign TOML document.

    Parameters
    ----------
    document : SpecDocument
        The decoded TOML; its ``base_dir`` resolves a relative ``campaign.scenario`` path,
        its ``text`` is kept in :attr:`CampaignSpec.text`.

    Raises
    ------
    SpecError
        Naming ``source``, the key and the reason. A scenario file's own errors are raised
        as the :class:`ScenarioError` of that file.
    """
    source, text = document.source, document.text
    doc = Table(
        document.data,
        source,
        allowed=_TABLES,
        required=(),
        error=SpecError,
        allowed_label="allowed tables",
    )
    c = doc.table("campaign", allowed=_CAMPAIGN_KEYS, required=_CAMPAIGN_REQUIRED)
    noise_table = doc.table("noise")
    seed = c.integer("seed", 0, 2**63 - 1)
    episodes = c.integer("episodes", 1, 10**9)
    confidence = c.number("confidence", lo=0.0, hi=1.0, lo_open=True, hi_open=True, default=0.95)
    ref = c.string("scenario", nonempty=True, what="a file or built-in name")
    noise = NoiseConfig.from_table(noise_table)
    perturb = PerturbConfig.from_table(doc.table("perturb", optional=True))
    methods = _parse_methods(c)
    scenario = resolve_scenario_ref(ref, Path(document.base_dir), source)
    return CampaignSpec(
        source=source,
        text=text,
        seed=seed,
        episodes=episodes,
        methods=methods,
        scenario_ref=ref,
        scenario=scenario,
        confidence=confidence,
        noise=noise,
        perturb=perturb,
    )


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file (``docs/campaign-spec.md``).

    Raises
    ------
    SpecError
        If the file is missing, is not TOML or breaks the schema.
    """
    return load_spec_file(path, SpecError, parse_spec)
