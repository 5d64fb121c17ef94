"""Tables generated at build time from ``benchmarks/results/*.json``.

The results pages never copy a measured figure by hand: a ``bench-json`` directive reads one
JSON file written by a benchmark and renders it as tables, so a re-run benchmark changes the
page at the next build. Usage in a MyST page::

    ```{bench-json} benchmarks/results/bench-quick.json
    :rows: rows
    :columns: mutant, family, search_found, search_median_sims
    ```

Without ``:rows:`` the directive renders every scalar of the file (nested objects flattened
to dotted keys) as a two-column table; with ``:rows:`` it renders the list of objects under
that key, one row each, with the given ``:columns:`` (all keys of the first row when none are
given; a dotted column such as ``cmaes.found`` reaches into nested objects). ``:keys:``
restricts the scalar table to keys starting with one of the given prefixes.
A path is relative to the repository root. A missing file or key is a build error.

Hand-written rather than a plugin such as sphinx-jsonschema: those render schemas, not
result files, and this is fifty lines of docutils.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, ClassVar

from docutils import nodes
from docutils.parsers.rst import Directive, directives
from sphinx.application import Sphinx
from sphinx.errors import ExtensionError

ROOT = Path(__file__).resolve().parents[2]


def load_result(path: str) -> dict[str, Any]:
    """The JSON object of one results file, ``path`` relative to the repository root."""
    file = ROOT / path
    if not file.is_file():
        raise ExtensionError(f"bench-json: {path}: no such file")
    data = json.loads(file.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ExtensionError(f"bench-json: {path}: the top level is not a JSON object")
    return data


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Scalars of nested objects under dotted keys; lists of scalars joined by commas."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list):
            if all(not isinstance(v, (dict, list)) for v in value):
                out[name] = ", ".join(fmt(v) for v in value)
        else:
            out[name] = value
    return out


def lookup(item: dict[str, Any], column: str) -> Any:
    """``item[column]``, a dotted column reaching into nested objects (``cmaes.found``)."""
    value: Any = item
    for part in column.split("."):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value


def fmt(value: Any) -> str:
    """A cell: floats to four significant digits, None as a dash, the rest as text."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.4g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value)
    return str(value)


def table(header: list[str], rows: list[list[str]]) -> nodes.table:
    """A docutils table node with one header row."""
    tbl = nodes.table()
    group = nodes.tgroup(cols=len(header))
    tbl += group
    for _ in header:
        group += nodes.colspec(colwidth=1)

    def row(cells: list[str]) -> nodes.row:
        r = nodes.row()
        for text in cells:
            entry = nodes.entry()
            para = nodes.paragraph()
            for i, piece in enumerate(text.split("`")):  # `code` in a cell renders as code
                if piece:
                    para += nodes.literal(text=piece) if i % 2 else nodes.Text(piece)
            entry += para
            r += entry
        return r

    thead = nodes.thead()
    thead += row(header)
    group += thead
    tbody = nodes.tbody()
    for cells in rows:
        tbody += row(cells)
    group += tbody
    return tbl


def _list(arg: str | None) -> list[str]:
    return [s.strip() for s in (arg or "").split(",") if s.strip()]


class BenchJson(Directive):
    """Render one results file (or one list in it) as a table."""

    required_arguments = 1
    has_content = False
    option_spec: ClassVar[dict[str, Any]] = {
        "rows": directives.unchanged,
        "columns": directives.unchanged,
        "keys": directives.unchanged,
    }

    def run(self) -> list[nodes.Node]:
        path = self.arguments[0]
        env = self.state.document.settings.env
        env.note_dependency(str(ROOT / path))
        data = load_result(path)
        rows_key = self.options.get("rows")
        if rows_key:
            items = data.get(rows_key)
            if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
                raise ExtensionError(f"bench-json: {path}: {rows_key}: not a list of objects")
            columns = _list(self.options.get("columns")) or (list(items[0]) if items else [])
            body = [[fmt(lookup(item, c)) for c in columns] for item in items]
            return [table(columns, body)]
        flat = flatten(data)
        prefixes = _list(self.options.get("keys"))
        if prefixes:
            flat = {k: v for k, v in flat.items() if any(k.startswith(p) for p in prefixes)}
            if not flat:
                raise ExtensionError(f"bench-json: {path}: no key starts with {prefixes}")
        return [table(["key", "value"], [[k, fmt(v)] for k, v in flat.items()])]


def setup(app: Sphinx) -> dict[str, Any]:
    """Register the ``bench-json`` directive."""
    app.add_directive("bench-json", BenchJson)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
