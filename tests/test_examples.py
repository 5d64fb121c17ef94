"""The commented example specs are the source of truth of the spec pages in ``docs/``.

Each example parses, uses every key its parser accepts (no more, no fewer), and its page in
``docs/`` names every one of them, so the parser, the example and the page cannot drift apart.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import fields
from pathlib import Path

from avo_verify.campaign import PerturbConfig, load_spec
from avo_verify.campaign.spec import _CAMPAIGN_KEYS
from avo_verify.scenario import _KEYS, _TOP_LEVEL, load_scenario
from avo_verify.sensing import NoiseConfig

ROOT = Path(__file__).resolve().parents[1]


def _doc_keys(page: str) -> set[str]:
    """Every backticked key or table of a docs page (`key`, `[table]`, `[[tables]]`)."""
    text = (ROOT / "docs" / page).read_text()
    return set(re.findall(r"`\[{0,2}([A-Za-z_][A-Za-z0-9_]*)\]{0,2}`", text))


def test_campaign_example_parses_and_uses_every_key():
    path = ROOT / "examples" / "campaign.toml"
    spec = load_spec(path)
    assert spec.methods[0] == "avo" and spec.scenario.n_obstacles == 3
    raw = tomllib.loads(path.read_text())
    schema = {
        "campaign": set(_CAMPAIGN_KEYS),
        "noise": {f.name for f in fields(NoiseConfig)},
        "perturb": {f.name for f in fields(PerturbConfig)},
    }
    assert {t: set(raw[t]) for t in raw} == schema
    documented = _doc_keys("campaign-spec.md")
    missing = {k for keys in schema.values() for k in keys} - documented
    assert missing == set()


def test_scenario_example_parses_and_uses_every_key():
    path = ROOT / "examples" / "scenario.toml"
    s = load_scenario(path)
    assert s.rover.omega_max == 0.2 and len(s.obstacles) == 1 and len(s.tracks) == 1
    raw = tomllib.loads(path.read_text())
    assert set(raw) == _TOP_LEVEL
    for table, keys in _KEYS.items():
        entries = raw[table] if isinstance(raw[table], list) else [raw[table]]
        assert all(set(e) == set(keys) for e in entries), table
    documented = _doc_keys("scenario-schema.md")
    missing = ({k for keys in _KEYS.values() for k in keys} | _TOP_LEVEL) - documented
    assert missing == set()
