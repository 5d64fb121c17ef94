"""Statements a study's report makes, computed from its numbers, each naming its test.

Two kinds, along every swept key (one *line* per combination of the other axes: the scenario
and the other keys' values), the key's values in increasing order:

- **paired comparison with the reference** (the study's first method): at each point of the
  line, the exact McNemar test on the violations of the same episodes (common random numbers),
  its p-value Holm-adjusted over the methods of that point (the campaign summary's
  ``pvalue_holm``). ``M`` is *worse* than the reference at a point when the reference held
  ``C_s`` on more of the discordant episodes (``b01 > b10``) and the adjusted p-value is below
  ``alpha = 1 - confidence``; *better* the other way. The statement gives the smallest value
  from which ``M`` is worse (better) at every larger value of the line ("from ... on"), or the
  values where it is, if they are not a tail;
- **threshold**: the first value at which a method's violation rate exceeds the study's
  ``threshold`` (point estimate), and the first from which the lower end of its two-sided
  Clopper-Pearson interval is above it at every larger value (a statement at the study's
  confidence); a method whose estimate never exceeds it gets the largest upper end of its
  intervals along the line (zero violations stay a bound, never "safe").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["compute_statements", "lines_along"]


def _fmt(v: float) -> str:
    return f"{v:g}"


def _pct(x: float) -> str:
    return f"{100.0 * x:.3g} %"


def lines_along(
    points: Sequence[Mapping[str, Any]], key: str, axes: Sequence[str]
) -> list[tuple[dict[str, Any], list[Mapping[str, Any]]]]:
    """Group grid points into lines along ``key``.

    Parameters
    ----------
    points : sequence of mapping
        Each with a ``"grid"`` mapping ``{axis: value}`` (every axis in ``axes``).
    key : str
        The axis to run along.
    axes : sequence of str
        Every grid axis (swept keys and ``scenario``).

    Returns
    -------
    list
        ``(context, points sorted by the key's value)``; ``context`` holds the other axes.
    """
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    others = [a for a in axes if a != key]
    for p in points:
        groups.setdefault(tuple(p["grid"][a] for a in others), []).append(p)
    return [
        (dict(zip(others, ctx, strict=True)), sorted(ps, key=lambda p: p["grid"][key]))
        for ctx, ps in groups.items()
    ]


def _context_text(ctx: Mapping[str, Any]) -> str:
    if not ctx:
        return ""
    parts = [f"{k} = {v}" if k == "scenario" else f"{k} = {_fmt(v)}" for k, v in ctx.items()]
    return " (" + ", ".join(parts) + ")"


def _tail(flags: Sequence[bool], values: Sequence[float]) -> tuple[float | None, list[float]]:
    """``(first value of the all-true tail or None, every value that is true)``."""
    hits = [v for f, v in zip(flags, values, strict=True) if f]
    start = None
    for i in range(len(flags) - 1, -1, -1):
        if not flags[i]:
            break
        start = values[i]
    return start, hits


def compute_statements(
    points: Sequence[Mapping[str, Any]],
    keys: Sequence[str],
    axes: Sequence[str],
    methods: Sequence[str],
    confidence: float,
    threshold: float,
) -> list[dict[str, Any]]:
    """Every statement of the study (see the module docstring).

    Parameters
    ----------
    points : sequence of mapping
        Per grid point: ``"grid"`` (``{axis: value}``), ``"rows"`` (``method -> study.csv
        row``) and ``"pairs"`` (the campaign summary's ``pairs``).
    keys : sequence of str
        The swept keys (statements run along each).
    axes : sequence of str
        Every grid axis.
    methods : sequence of str
        The methods, the reference first.
    confidence : float
        The study's confidence; ``alpha = 1 - confidence``.
    threshold : float
        The violation rate of the threshold statements.

    Returns
    -------
    list of dict
        ``{"kind", "key", "method", "context", "value", "text"}``; ``kind`` is ``worse``,
        ``better``, ``exceeds``, ``bounded`` (never exceeds); ``value`` the key's value the
        statement starts from (``None`` when none).
    """
    alpha = 1.0 - confidence
    ref = methods[0]
    out: list[dict[str, Any]] = []
    for key in keys:
        for ctx, line in lines_along(points, key, axes):
            values = [float(p["grid"][key]) for p in line]
            where = _context_text(ctx)
            for m in methods[1:]:
                pairs = [next(q for q in p["pairs"] if q["method"] == m) for p in line]
                tests = [q.get("mcnemar_violations") or {} for q in pairs]
                for kind, sign in (("worse", 1), ("better", -1)):
                    flags = [
                        sign * (t.get("b01", 0) - t.get("b10", 0)) > 0
                        and t.get("pvalue_holm", 1.0) < alpha
                        for t in tests
                    ]
                    start, hits = _tail(flags, values)
                    if not hits:
                        continue
                    test = f"McNemar on violations, Holm-adjusted p < {alpha:g}"
                    if start is not None:
                        span = f"from `{key} = {_fmt(start)}` on"
                    else:
                        span = "at " + ", ".join(f"`{key} = {_fmt(v)}`" for v in hits)
                    out.append(
                        {
                            "kind": kind,
                            "key": key,
                            "method": m,
                            "context": dict(ctx),
                            "value": start if start is not None else hits[0],
                            "text": f"`{m}` is {kind} than `{ref}` {span}{where} ({test}).",
                        }
                    )
            for m in methods:
                rows = [p["rows"][m] for p in line]
                over = [r["violation_rate"] > threshold for r in rows]
                if not any(over):
                    hi = max(r["violation_ci_high"] for r in rows)
                    out.append(
                        {
                            "kind": "bounded",
                            "key": key,
                            "method": m,
                            "context": dict(ctx),
                            "value": None,
                            "text": f"`{m}`'s violation rate stays at or below {_pct(threshold)} "
                            f"for `{key}` from {_fmt(values[0])} to {_fmt(values[-1])}{where}; "
                            f"its {_pct(confidence)} Clopper-Pearson upper ends reach "
                            f"{_pct(hi)} (a bound, not a proof of safety).",
                        }
                    )
                    continue
                i = over.index(True)
                r = rows[i]
                sure, _ = _tail([x["violation_ci_low"] > threshold for x in rows], values)
                tail = (
                    f"; its interval lies above {_pct(threshold)} from `{key} = {_fmt(sure)}` on"
                    if sure is not None
                    else f"; no interval along the line lies wholly above {_pct(threshold)}"
                )
                out.append(
                    {
                        "kind": "exceeds",
                        "key": key,
                        "method": m,
                        "context": dict(ctx),
                        "value": values[i],
                        "text": f"`{m}`'s violation rate first exceeds {_pct(threshold)} at "
                        f"`{key} = {_fmt(values[i])}`{where}: {r['violations']}/"
                        f"{r['episodes']} = {_pct(r['violation_rate'])}, "
                        f"{_pct(confidence)} Clopper-Pearson [{_pct(r['violation_ci_low'])}, "
                        f"{_pct(r['violation_ci_high'])}]{tail}.",
                    }
                )
    return out
