"""A toctree whose entries are included only when their page exists at build time.

Pages that other branches add (``certify``, ``estimate-ams``, ``limits-and-safety``) get a
place in the table of contents without breaking the build, with warnings as errors, before
they exist::

    ```{optional-toctree}
    :caption: Features
    certify
    estimate-ams
    ```

A plain ``:glob:`` toctree would do the same but warns when a pattern matches nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from docutils.nodes import Node
from sphinx.application import Sphinx
from sphinx.directives.other import TocTree


class OptionalTocTree(TocTree):
    """``toctree`` without the entries whose source file is missing."""

    def run(self) -> list[Node]:
        env = self.state.document.settings.env
        here = Path(env.doc2path(env.docname)).parent
        suffixes = list(env.config.source_suffix)
        kept = [
            line
            for line in self.content
            if not line.strip()
            or any((here / f"{line.strip()}{suffix}").is_file() for suffix in suffixes)
        ]
        self.content = type(self.content)(kept, items=[("", i) for i in range(len(kept))])
        if not any(line.strip() for line in kept):
            return []
        return super().run()


def setup(app: Sphinx) -> dict[str, Any]:
    """Register the ``optional-toctree`` directive."""
    app.add_directive("optional-toctree", OptionalTocTree)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
