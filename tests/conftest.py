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
from browser import REQUIRE_ENV, browser_or_reason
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
    """The path of a headless Chromium. Without one the test skips with the command that
    installs it, or fails when ``AVO_VERIFY_REQUIRE_BROWSER=1`` (``.ci/run``). Nothing is
    installed from inside the tests (``tests/browser.py``)."""
    found, required, reason = browser_or_reason()
    if found:
        return found
    if required:
        pytest.fail(f"{REQUIRE_ENV}=1: {reason}", pytrace=False)
    pytest.skip(reason)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test that uses the ``chromium`` fixture carries the ``browser`` marker, so that
    ``-m "not browser"`` leaves them out."""
    for item in items:
        if "chromium" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.browser)
