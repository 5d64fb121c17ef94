"""Shared test configuration: Hypothesis profiles and small helpers.

Profiles (select with ``HYPOTHESIS_PROFILE``):

- ``ci`` (default): bounded example counts, derandomized (the same examples on every run, so
  CI is deterministic), no deadline (simulations have no business being timed in unit tests).
- ``fuzz``: many more examples, random, for local bug hunting:
  ``HYPOTHESIS_PROFILE=fuzz python -m pytest tests``.
"""

from __future__ import annotations

import os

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
