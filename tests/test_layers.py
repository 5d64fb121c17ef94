"""The layers point one way (DESIGN section 1) and no project module imports itself back.

Both checks parse every module of the four packages with ``ast`` (subpackages included) and
count every import, at module level or inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("avo_verify", "comparators", "properties", "reports")

FORBIDDEN = {
    "avo_verify": {"comparators", "properties", "reports"},
    "comparators": {"properties", "reports"},
    "properties": {"comparators", "reports"},
}
"""Package -> the packages none of its modules may import (``avo_verify/cli.py`` excepted)."""


def _module_files() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _module_files()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules ``name`` imports (absolute and relative, anywhere in the file)."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            # `from pkg import sub` imports the submodule pkg.sub (a package's own
            # __init__, run first by any import of a submodule, is not counted)
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES]
            targets = subs if len(subs) == len(node.names) else [mod, *subs]
        for t in targets:
            if t.split(".")[0] not in PACKAGES:
                continue
            while t and t not in MODULES:  # `import a.b.c` of an attribute: its module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_the_walk_sees_subpackages_and_function_level_imports():
    assert "avo_verify.campaign.executors" in MODULES
    assert "avo_verify.campaign.run" in GRAPH["avo_verify.campaign"]
    # the CLI imports comparators and reports only inside its subcommands
    assert {"comparators.bench", "reports.compare"} <= GRAPH["avo_verify.cli"]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_dependency_direction(package):
    offenders = sorted(
        f"{name} -> {dep}"
        for name, deps in GRAPH.items()
        if name.split(".")[0] == package and name != "avo_verify.cli"
        for dep in deps
        if dep.split(".")[0] in FORBIDDEN[package]
    )
    assert offenders == []


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_project_modules():
    assert _cycles(GRAPH) == []
