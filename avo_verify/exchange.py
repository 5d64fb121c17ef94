"""Files the toolkit writes and people exchange are data, not programs.

A counterexample or replay file, a ``fuzz.json`` or a counterexample list may come from
someone else (attached to a bug report, say). Three rules hold for every such file:

- a controller or property named ``package.module:attribute`` inside it is imported only
  when the command line says ``--allow-plugins`` (:func:`check_plugin`): importing a module
  runs its code. Specs the user writes (campaign, study, gate, estimate) may name plugins
  without the flag: opening such a spec runs that code (``docs/limits-and-safety.md``);
- a path inside it names a file in the same folder or below, never outside
  (:func:`inside_folder`);
- a file that does not parse is reported with a short, escaped excerpt at most
  (:func:`read_json`), never its content.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = ["ALLOW_PLUGINS_HINT", "check_plugin", "inside_folder", "is_plugin", "read_json"]

ALLOW_PLUGINS_HINT = (
    "importing it would run that code; rerun with --allow-plugins if you trust this file"
)


def is_plugin(name: str) -> bool:
    """Whether ``name`` is a ``package.module:attribute`` reference (not a registered name)."""
    return ":" in name


def check_plugin(name: str, source: str, key: str, allow_plugins: bool) -> str:
    """``name`` if it may be loaded: a registered name always, a ``module:attr`` only with
    ``allow_plugins``.

    Raises
    ------
    InputError
        ``SOURCE: KEY: names plugin code ...`` when the file names a plugin and the flag is off.
    """
    if is_plugin(name) and not allow_plugins:
        raise InputError(source, key, f"names plugin code {name[:80]!r}: {ALLOW_PLUGINS_HINT}")
    return name


def inside_folder(folder: Path, name: Any, source: str, key: str) -> Path:
    """``folder / name`` when it stays inside ``folder`` (symlinks resolved).

    Raises
    ------
    InputError
        ``name`` is not a non-empty string, is absolute, or leads outside ``folder``.
    """
    if not isinstance(name, str) or not name:
        raise InputError(source, key, f"expected a file name, got {type(name).__name__}")
    rel = Path(name)
    path = folder / rel
    if rel.is_absolute() or not path.resolve().is_relative_to(folder.resolve()):
        raise InputError(
            source, key, f"{name[:80]!r} leads outside {folder} (paths stay in the file's folder)"
        )
    return path


def read_json(path: Path, what: str) -> Any:
    """The JSON document in ``path`` (``what`` names the kind of file in errors).

    Raises
    ------
    InputError
        Unreadable, not UTF-8 or not JSON; the message quotes no more than the parser's
        position.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read {what} ({exc.strerror})") from None
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(str(path), "", f"not UTF-8 text (not a {what})") from None
    except json.JSONDecodeError as exc:
        raise InputError(
            str(path), "", f"not JSON (not a {what}): {exc.msg} at line {exc.lineno}"
        ) from None
