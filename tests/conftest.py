"""Shared test configuration: Hypothesis profiles, the browser the report tests need.

Profiles (select with ``HYPOTHESIS_PROFILE``):

- ``ci`` (default): bounded example counts, derandomized (the same examples on every run, so
  CI is deterministic), no deadline (simulations have no business being timed in unit tests).
- ``fuzz``: many more examples, random, for local bug hunting:
  ``HYPOTHESIS_PROFILE=fuzz python -m pytest tests``.
"""

from __future__ import annotations

import os

import pytest
from browser import BrowserUnavailable, ensure_command
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    max_examples=40,
    derandomize=True,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "fuzz",
    max_examples=2000,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def chromium() -> str:
    """The path of a headless Chromium, installed with apt-get on first use when missing and
    root (see ``tests/browser.py``); a clear failure otherwise, never a skip."""
    try:
        return ensure_command()
    except BrowserUnavailable as exc:
        pytest.fail(f"the browser tests need Debian's chromium: {exc}", pytrace=False)
