"""Sphinx configuration of the avo-verify documentation.

Build (warnings are errors)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Sphinx rather than mkdocs: the docstrings carry Sphinx roles (``:func:``, ``:class:``) and
numpydoc sections, which numpydoc and autodoc render; the Markdown pages are read by
myst-parser. Nothing here needs the network: furo ships its assets, and no extension loads
JavaScript from a CDN.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))

from avo_verify._version import __version__  # noqa: E402

project = "avo-verify"
author = "the avo-verify authors"
copyright = "the avo-verify authors"
release = __version__
version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "numpydoc",
    "sphinxarg.ext",
    "benchtables",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3


html_theme = "furo"
html_title = f"avo-verify {release}"

# numpydoc: render the sections, do not list every member of a class a second time, and do
# not validate (the docstrings are short numpydoc by the project's standard, not complete).
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"members": True, "undoc-members": False}
