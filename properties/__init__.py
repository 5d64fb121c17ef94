"""Safety properties of collision-avoidance runs, written in Signal Temporal Logic (STL).

:mod:`properties.stl` is the native numpy robustness engine the named properties build on.
"""

from properties.stl import (
    Always,
    And,
    Eventually,
    Formula,
    Implies,
    Not,
    Or,
    Predicate,
    Signal,
    Until,
    always,
    eventually,
    until,
)

__all__ = [
    "Always",
    "And",
    "Eventually",
    "Formula",
    "Implies",
    "Not",
    "Or",
    "Predicate",
    "Signal",
    "Until",
    "always",
    "eventually",
    "until",
]
