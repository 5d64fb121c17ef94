"""Names from files made safe for a terminal and for Markdown.

A scenario name, a file name or a description comes from a file someone else may have
written: before it reaches a terminal its control characters (ESC of a terminal escape
sequence, carriage return, backspace, the C1 controls) are written as escapes
(:func:`for_terminal`), and before it goes into a Markdown table cell its newlines and pipes
are escaped (:func:`for_markdown_cell`). Hand-written: the two rules are a few lines and no
library states exactly these.
"""

from __future__ import annotations

import re

__all__ = ["for_markdown_cell", "for_terminal"]

_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f\u2028\u2029]")


def _escape(m: re.Match[str]) -> str:
    c = ord(m.group(0))
    return f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}"


def for_terminal(text: object, *, newlines: bool = True) -> str:
    """``str(text)`` with every control character except newline and tab written as
    ``\\xNN`` (``\\uNNNN`` for the Unicode line separators); with ``newlines=False``
    newlines and tabs are escaped too (for one-line output)."""
    s = _CONTROL.sub(_escape, str(text))
    if not newlines:
        s = s.replace("\n", "\\n").replace("\t", "\\t")
    return s


def for_markdown_cell(text: object) -> str:
    """``str(text)`` fit for one cell of a Markdown table: control characters escaped as by
    :func:`for_terminal`, a newline becomes ``<br>`` and ``|`` becomes ``\\|``."""
    s = for_terminal(text)
    return s.replace("\\", "\\\\").replace("|", "\\|").replace("\n", "<br>")
