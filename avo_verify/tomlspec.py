"""Reading and validating the toolkit's TOML input files.

:func:`read_toml` is the one reader (scenarios, campaign and gate specs, counterexamples);
:class:`Table` is a validated view of one TOML table that knows its source file and its dotted
key path, checks for unknown and missing keys when it is made, and hands out typed values
(:meth:`Table.integer`, :meth:`Table.number`, :meth:`Table.string`, :meth:`Table.boolean`,
:meth:`Table.point`, :meth:`Table.string_list`, :meth:`Table.table`, :meth:`Table.tables`).
Every problem raises the table's error class (an :class:`~avo_verify.errors.InputError`)
naming the file, the key and the reason.

Hand-written because the schemas are small and the messages are the product: a schema
library (pydantic, jsonschema) would add a dependency and word its own messages.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NoReturn, TypeVar

from .errors import InputError

__all__ = ["MAX_MAGNITUDE", "MISSING", "SpecDocument", "Table", "load_spec_file", "read_toml"]

_Spec = TypeVar("_Spec")


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Final = _Missing()
"""The default of a getter whose key is required."""


def read_toml(path: str | Path, error: type[InputError] = InputError) -> tuple[dict[str, Any], str]:
    """Read a TOML file: ``(document, text)``.

    An unreadable file, bytes that are not UTF-8 and text that is not TOML each raise
    ``error(path, "", reason)``.
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise error(source, "", f"cannot read file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text), text
    except UnicodeDecodeError as exc:
        raise error(source, "", f"not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(source, "", f"not valid TOML ({exc})") from None


@dataclass(frozen=True)
class SpecDocument:
    """A decoded spec, as the parser of every spec format takes it (``parse_spec``,
    ``parse_study``, ``parse_gate_spec``, ``parse_estimate_spec``).

    Attributes
    ----------
    data : mapping
        The decoded TOML.
    source : str
        Named in every message (the file as given).
    base_dir : str or Path
        The folder relative paths in the spec are resolved against.
    text : str
        The file's text (stored with the results).
    """

    data: Mapping[str, Any]
    source: str = "<memory>"
    base_dir: str | Path = "."
    text: str = ""


def load_spec_file(
    path: str | Path,
    error: type[InputError],
    parse: Callable[..., _Spec],
    *args: Any,
) -> _Spec:
    """Read a spec file with :func:`read_toml` and validate it: ``parse(document, *args)``
    with the :class:`SpecDocument` of the file (``source`` the path as given, ``base_dir``
    its folder).

    Raises
    ------
    InputError
        (``error``) if the file is missing or is not TOML; whatever ``parse`` raises if it
        breaks the schema.
    """
    path = Path(path)
    data, text = read_toml(path, error)
    return parse(SpecDocument(data, str(path), path.parent, text), *args)


MAX_MAGNITUDE: Final = 1e12
"""The largest magnitude any number of an input file may have, whatever its key (SI units:
1e12 m is beyond the solar system; squares of it stay far from overflow). Keys with a
physical range check a tighter one (``sim.dt >= 1e-6`` s, headings, bearing noise). Tiny
numbers, subnormal ones included, are accepted where the key's range allows them: values
computed from a family's parameters are subnormal at times, and harmless."""


def _short(v: Any, n: int = 24) -> str:
    """``repr(v)`` cut to ``n`` characters (a 300-digit integer is not echoed whole)."""
    r = repr(v)
    return r if len(r) <= n else f"{r[:n]}... ({len(r)} characters)"


def _type(v: Any) -> str:
    return type(v).__name__


@dataclass(frozen=True)
class _Range:
    """The values :meth:`Table.number` accepts: ``lo`` / ``hi`` (None: unbounded),
    ``lo_open`` / ``hi_open`` excluding them, ``allow_inf``; ``unit`` and ``what`` word the
    message of a value outside."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    allow_inf: bool = False
    unit: str = ""
    what: str = ""

    def contains(self, v: float) -> bool:
        lo, hi = self.lo, self.hi
        if lo is not None and (v <= lo if self.lo_open else v < lo):
            return False
        return not (hi is not None and (v >= hi if self.hi_open else v > hi))

    def text(self) -> str:
        lo, hi, unit = self.lo, self.hi, self.unit
        if lo is not None and hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"must be in {left}{lo:g}, {hi:g}{right}{unit}"
        if lo is not None:
            return f"must be {'>' if self.lo_open else '>='} {lo:g}{unit}"
        return f"must be {'<' if self.hi_open else '<='} {hi:g}{unit}"


_ANY_NUMBER: Final = _Range()


class Table(Mapping[str, Any]):
    """A validated view of one TOML table.

    Parameters
    ----------
    data : mapping
        The decoded table.
    source : str
        The file it came from (for messages).
    path : str
        Dotted key path of the table (``""`` for the document itself).
    allowed : sequence of str, optional
        The keys the table may have (default: any); another key raises ``unknown key``.
    required : sequence of str
        The keys it must have; checked in this order after the unknown keys.
    error : type
        The :class:`InputError` subclass raised.
    allowed_label : str
        How the unknown-key message introduces the allowed keys (``"allowed"``).

    Raises
    ------
    InputError
        (``error``) for an unknown or a missing key.
    """

    def __init__(
        self,
        data: Mapping[str, Any],
        source: str,
        path: str = "",
        *,
        allowed: Sequence[str] | None = None,
        required: Sequence[str] = (),
        error: type[InputError] = InputError,
        allowed_label: str = "allowed",
    ) -> None:
        self.data, self.source, self.path, self.error = data, source, path, error
        if allowed is not None:
            for k in data:
                if k not in allowed:
                    self.fail(k, f"unknown key ({allowed_label}: {', '.join(allowed)})")
        for k in required:
            if k not in data:
                self.fail(k, "missing required key")

    # ------------------------------------------------------------------ mapping

    def __getitem__(self, name: str) -> Any:
        return self.data[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def has(self, name: str) -> bool:
        """Whether the table has key ``name``."""
        return name in self.data

    def key(self, name: str) -> str:
        """The dotted key path of ``name`` in this table (``"campaign.seed"``)."""
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, reason: str) -> NoReturn:
        """Raise the table's error for key ``name`` (``""``: the table itself)."""
        key = self.key(name) if name else (f"[{self.path}]" if self.path else "")
        raise self.error(self.source, key, reason)

    def _lookup(self, name: str, default: Any) -> tuple[bool, Any]:
        """``(True, value)`` when the key is present, ``(False, default)`` when it is absent
        and has a default; a missing required key fails."""
        if name in self.data:
            return True, self.data[name]
        if default is MISSING:
            self.fail(name, "missing required key")
        return False, default

    # ------------------------------------------------------------------ typed getters

    def integer(self, name: str, lo: int, hi: int, default: int | _Missing = MISSING) -> int:
        """An integer in ``[lo, hi]`` (a boolean is not an integer)."""
        found, v = self._lookup(name, default)
        if not found:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(name, f"expected an integer, got {_type(v)} {v!r}")
        if not lo <= v <= hi:
            self.fail(name, f"must be in [{lo}, {hi}], got {_short(v)}")
        return int(v)

    def number(
        self,
        name: str,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        allow_inf: bool = False,
        default: float | _Missing | None = MISSING,
        unit: str = "",
        what: str = "",
    ) -> float:
        """A finite float (an int is accepted) within the given bounds.

        Parameters
        ----------
        lo, hi : float, optional
            Bounds; ``lo_open`` / ``hi_open`` exclude them.
        allow_inf : bool
            Accept ``inf`` (also spelled as the string ``"inf"``, as JSON-ready dicts write
            it); NaN is never accepted.
        default : float, optional
            Returned when the key is absent (default: the key is required).
        unit, what : str
            Words of the bounds message: ``f"{what} must be > {lo}{unit}, got {v!r}"``.
        """
        found, v = self._lookup(name, default)
        if not found:
            return v
        accepted = _Range(lo, hi, lo_open, hi_open, allow_inf, unit, what)
        return self._number(v, self.key(name), accepted)

    def _number(self, v: Any, key: str, accepted: _Range = _ANY_NUMBER) -> float:
        if accepted.allow_inf and isinstance(v, str) and v in ("inf", "+inf"):
            v = math.inf
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(self.source, key, f"expected a number, got {_type(v)} {v!r}")
        try:
            f = float(v)
        except OverflowError:  # a TOML integer of hundreds of digits
            raise self.error(self.source, key, f"must be finite, got {_short(v)}") from None
        if math.isnan(f) or (math.isinf(f) and not accepted.allow_inf):
            raise self.error(self.source, key, f"must be finite, got {v!r}")
        if math.isfinite(f) and abs(f) > MAX_MAGNITUDE:
            raise self.error(
                self.source,
                key,
                f"magnitude above {MAX_MAGNITUDE:g}, the largest number any key takes, got "
                f"{_short(v)}",
            )
        if not accepted.contains(f):
            reason = f"{accepted.what} {accepted.text()}, got {v!r}".lstrip()
            raise self.error(self.source, key, reason)
        return f

    def string(
        self,
        name: str,
        default: str | _Missing | None = MISSING,
        *,
        nonempty: bool = False,
        what: str = "a string",
    ) -> str:
        """A string (``nonempty``: not ``""``); ``what`` names it in the message."""
        found, v = self._lookup(name, default)
        if not found:
            return v
        if not isinstance(v, str) or (nonempty and not v):
            self.fail(
                name,
                f"expected {what}, got {v!r}" if nonempty else f"expected {what}, got {_type(v)}",
            )
        return v

    def boolean(self, name: str, default: bool | _Missing = MISSING) -> bool:
        """``true`` or ``false``."""
        found, v = self._lookup(name, default)
        if not found:
            return v
        if not isinstance(v, bool):
            self.fail(name, f"expected true or false, got {v!r}")
        return v

    def point(self, name: str, default: Any = MISSING) -> tuple[float, float]:
        """``[x, y]``: two finite numbers (m)."""
        found, v = self._lookup(name, default)
        if not found:
            return v
        if not isinstance(v, list | tuple) or len(v) != 2:
            self.fail(name, f"expected [x, y] (two numbers, m), got {v!r}")
        key = self.key(name)
        return (self._number(v[0], f"{key}[0]"), self._number(v[1], f"{key}[1]"))

    def number_list(self, name: str, default: Any = MISSING) -> tuple[float, ...]:
        """An array of finite numbers (each checked as :meth:`number` checks one)."""
        found, v = self._lookup(name, default)
        if not found:
            return v
        if not isinstance(v, list | tuple):
            self.fail(name, f"expected an array of numbers, got {_type(v)}")
        key = self.key(name)
        return tuple(self._number(x, f"{key}[{i}]") for i, x in enumerate(v))

    def string_list(
        self,
        name: str,
        default: Sequence[str] | _Missing = MISSING,
        *,
        nonempty: bool = True,
        unique: bool = True,
        what: str = "names",
    ) -> tuple[str, ...]:
        """A (non-empty) array of distinct non-empty strings.

        The messages: ``expected a non-empty array of {what}, got ...`` for the array,
        ``expected a {singular}, got ...`` and ``{item!r} listed twice`` at ``name[i]``.
        """
        found, v = self._lookup(name, default)
        if not found:
            return tuple(v)
        article = "a non-empty array" if nonempty else "an array"
        if not isinstance(v, list) or (nonempty and not v):
            self.fail(name, f"expected {article} of {what}, got {v!r}")
        singular = what[:-1] if what.endswith("s") else what
        out: list[str] = []
        for i, item in enumerate(v):
            if not isinstance(item, str) or not item:
                self.fail(f"{name}[{i}]", f"expected a {singular}, got {item!r}")
            if unique and item in out:
                self.fail(f"{name}[{i}]", f"{singular.split()[0]} {item!r} listed twice")
            out.append(item)
        return tuple(out)

    def table(
        self,
        name: str,
        *,
        allowed: Sequence[str] | None = None,
        required: Sequence[str] = (),
        optional: bool = False,
    ) -> Table:
        """The sub-table ``name``, checked for unknown and missing keys.

        A missing table is ``missing required table`` at ``[path.name]``, unless
        ``optional`` (then it is an empty table).
        """
        key = self.key(name)
        if name not in self.data:
            if not optional:
                raise self.error(self.source, f"[{key}]", "missing required table")
            raw: Any = {}
        else:
            raw = self.data[name]
        if not isinstance(raw, Mapping):
            raise self.error(self.source, f"[{key}]", f"expected a table, got {_type(raw)}")
        return Table(raw, self.source, key, allowed=allowed, required=required, error=self.error)

    def tables(
        self,
        name: str,
        *,
        allowed: Sequence[str] | None = None,
        required: Sequence[str] = (),
    ) -> list[Table]:
        """The array of tables ``[[name]]`` (absent: empty), each checked like :meth:`table`."""
        raw = self.data.get(name, [])
        header = f"[[{name}]]"
        if isinstance(raw, Mapping):
            self.fail(name, f"expected an array of tables ({header}), got one table")
        if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
            self.fail(name, f"expected an array of tables ({header})")
        key = self.key(name)
        return [
            Table(
                t, self.source, f"{key}[{i}]", allowed=allowed, required=required, error=self.error
            )
            for i, t in enumerate(raw)
        ]
