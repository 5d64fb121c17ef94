"""Safety properties of collision-avoidance runs, written in Signal Temporal Logic (STL).

:mod:`properties.stl` is the native numpy robustness engine the named properties build on.
"""

#: The public names of :mod:`properties.stl` that ``properties`` re-exports; the engine's own
#: ``__all__`` is built from this tuple, so the two lists are one.
STL_NAMES = (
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
)
# Everything is imported on first use (PEP 562), so that importing ``properties`` (for
# instance ``properties.cli`` from ``avo-verify --help``) imports neither scipy, the
# simulator, Hypothesis nor the comparators.
_LAZY = {
    **dict.fromkeys(STL_NAMES, "properties.stl"),
    "Property": "properties.properties",
    "STLProperty": "properties.properties",
    "FunctionProperty": "properties.properties",
    "get_property": "properties.properties",
    "register_property": "properties.properties",
    "trajectory_signals": "properties.properties",
    "Family": "properties.families",
    "FAMILIES": "properties.families",
    "get_family": "properties.families",
    "Case": "properties.strategies",
    "cases": "properties.strategies",
    "family_cases": "properties.strategies",
    "scenarios": "properties.strategies",
    "simulate_case": "properties.strategies",
    "fuzz": "properties.fuzz",
    "replay": "properties.fuzz",
    "cem_search": "properties.falsify",
    "uniform_search": "properties.falsify",
}
__all__ = list(_LAZY)


def __getattr__(name: str):
    """Lazy re-exports of :data:`_LAZY`."""
    if name in _LAZY:
        import importlib  # lazy: this file stays import-free

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'properties' has no attribute {name!r}")
