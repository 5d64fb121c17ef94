"""The layers point one way and no project module imports itself back.

``avo_verify`` (the core) imports none of ``comparators``, ``properties``, ``reports``;
``comparators`` import neither ``properties`` nor ``reports``; ``properties`` import neither
``comparators`` nor ``reports``. The face (the CLI and the public Python API) is the top: it may
import every package, and no project module imports it.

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
"""Package -> the packages none of its modules may import (the face excepted)."""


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

FACE = {"avo_verify.cli", "avo_verify.api", "avo_verify.results"} | {
    name for name in MODULES if name == "avo_verify.bench" or name.startswith("avo_verify.bench.")
}
"""The top layer: the command line, the public Python API and the benchmarks (which measure
every package)."""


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
    assert "avo_verify.bench.comparators" in GRAPH["avo_verify.cli"]
    assert {"reports.compare", "properties.fuzz"} <= GRAPH["avo_verify.api"]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_dependency_direction(package):
    offenders = sorted(
        f"{name} -> {dep}"
        for name, deps in GRAPH.items()
        if name.split(".")[0] == package and name not in FACE
        for dep in deps
        if dep.split(".")[0] in FORBIDDEN[package]
    )
    assert offenders == []


def test_nothing_imports_the_face():
    offenders = sorted(
        f"{name} -> {dep}"
        for name, deps in GRAPH.items()
        if name not in FACE and name != "avo_verify"  # __init__ loads the API lazily
        for dep in deps
        if dep in FACE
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


UNCOMMENTED_EXEMPT: set[str] = set()
"""Files exempt from the check (none)."""


def _deferred_without_reason(path: Path) -> list[int]:
    """Lines of function-level imports with no ``#`` comment, unless they directly follow a
    function-level import that has one (a commented group)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    bad: list[int] = []
    for fn in ast.walk(ast.parse("\n".join(lines))):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(fn):
            for field in ("body", "orelse", "finalbody", "handlers"):
                stmts = getattr(node, field, None)
                if not isinstance(stmts, list):
                    continue
                ok_prev = False
                for st in stmts:
                    if not isinstance(st, ast.Import | ast.ImportFrom):
                        ok_prev = False
                        continue
                    text = " ".join(lines[st.lineno - 1 : st.end_lineno])
                    ok = "#" in text or ok_prev
                    if not ok:
                        bad.append(st.lineno)
                    ok_prev = ok
    return sorted(set(bad))


def test_every_deferred_import_says_why():
    offenders = []
    for path in MODULES.values():
        rel = path.relative_to(ROOT).as_posix()
        if rel in UNCOMMENTED_EXEMPT or rel.split("/")[0] in UNCOMMENTED_EXEMPT:
            continue
        offenders += [f"{rel}:{n}" for n in _deferred_without_reason(path)]
    assert offenders == []


OVERSIZE_EXEMPT: set[str] = set()
"""None: properties/gate.py is the package properties/gate/."""


def test_no_module_is_over_900_lines():
    long = {
        path.relative_to(ROOT).as_posix(): n
        for path in MODULES.values()
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > 900
    }
    assert {k: v for k, v in long.items() if k not in OVERSIZE_EXEMPT} == {}


def _private_imports(name: str, path: Path) -> list[str]:
    """``from M import _x`` where ``M`` is another project module and ``_x`` is not a
    submodule: a private name crossing a module boundary."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package.split(".")
            base = base[: len(base) - (node.level - 1)]
            mod = ".".join([*base, node.module] if node.module else base)
        else:
            mod = node.module or ""
        if mod.split(".")[0] not in PACKAGES or mod == name:
            continue
        for a in node.names:
            private = a.name.startswith("_") and not a.name.startswith("__")
            if private and f"{mod}.{a.name}" not in MODULES:
                found.append(f"{name}:{node.lineno}: from {mod} import {a.name}")
    return found


def test_no_module_imports_another_modules_private_names():
    """A kernel two modules share gets a public name (or a private module of its own)."""
    offenders = [x for name, path in MODULES.items() for x in _private_imports(name, path)]
    assert offenders == []


def test_the_private_import_check_sees_one(tmp_path):
    mod = tmp_path / "m.py"
    mod.write_text("from avo_verify.adaptive_vo import _hidden\nfrom .sibling import _x\n")
    assert _private_imports("avo_verify.m", mod) == [
        "avo_verify.m:1: from avo_verify.adaptive_vo import _hidden",
        "avo_verify.m:2: from avo_verify.sibling import _x",
    ]
