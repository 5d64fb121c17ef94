"""Failures grouped into causes: clustering of counterexamples and safe envelopes.

A search that finds one failure region usually finds it many times. :func:`group_failures`
groups the failing cases of a search by where they lie in the family's **normalised box**
(every parameter scaled to ``[0, 1]``, :meth:`properties.families.Family.to_unit`, so the
grouping does not depend on the parameters' units):

Algorithm: single-linkage agglomerative clustering (``scipy.cluster.hierarchy.linkage``,
``method="single"``, Euclidean distance in the unit cube) cut at the distance ``radius``
(``fcluster(..., criterion="distance")``): two failures are in one group when a chain of
failures, each within ``radius`` of the next, joins them. Why this one: the number of causes
is not known beforehand (k-means needs it), failure regions are slabs and needles rather than
balls (single linkage follows a chain along them, where average or complete linkage would cut
a long slab into pieces), and the cut is one number in the box's own scale. It is DBSCAN with
``min_samples = 1``; a search that samples a region sparsely may split it into several
groups (a smaller ``radius`` splits more), which the report shows rather than hides.

Per group: its size, its most severe member (lowest robustness) and a representative (the
most severe member, whose robustness is recomputed by the replay path,
:meth:`properties.falsify.Evaluator.single`, so it is a counterexample that replays). Per
parameter, the **safe envelope** through the representative (:func:`safe_envelope`): moving
that one parameter from the representative towards each end of its range, the value where
the property flips from failing to holding, bracketed by bisection to ``tol`` of the range;
``None`` when the case still fails at the end of the range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from properties.falsify import Evaluator
from properties.families import Family
from properties.strategies import Case

__all__ = [
    "CLUSTER_ALGORITHM",
    "DEFAULT_RADIUS",
    "Envelope",
    "FailureGroup",
    "group_failures",
    "plot_groups",
    "safe_envelope",
]

DEFAULT_RADIUS = 0.1
"""Distance cut of the single-linkage clustering (unit-cube units: a tenth of every range)."""

CLUSTER_ALGORITHM = (
    "single-linkage agglomerative clustering (scipy.cluster.hierarchy.linkage, method "
    "'single', Euclidean) in the family's normalised box, cut at distance radius"
)
"""What :func:`group_failures` does, for the JSON."""


@dataclass
class Envelope:
    """The safe envelope of one parameter through a representative.

    Attributes
    ----------
    name, unit : str
    value : float
        The representative's value.
    low, high : float
        The parameter's range.
    flip_below, flip_above : float or None
        Where the property flips to holding going down (up) from ``value``: the holding end
        of the final bisection bracket; None when it still fails at ``low`` (``high``).
    fails_below, fails_above : float
        The failing end of that bracket (``low`` / ``high`` when it fails to the end).
    """

    name: str
    unit: str
    value: float
    low: float
    high: float
    flip_below: float | None
    flip_above: float | None
    fails_below: float
    fails_above: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return dict(self.__dict__)


@dataclass
class FailureGroup:
    """One group of failures (a cause).

    Attributes
    ----------
    size : int
        Distinct failing points in the group.
    worst_robustness : float
        Its most severe member's robustness (m for ``min_separation``).
    worst_params : list of float
        That member's parameters (family units).
    representative : Case
        The most severe member.
    centre, spread : list of float
        Mean and (max - min) of the members in the unit cube.
    replay_robustness : float or None
        The representative's robustness by the replay path (None until verified).
    envelope : list of Envelope
    file : str or None
        Its counterexample file (set by :func:`properties.fuzz.fuzz`).
    """

    size: int
    worst_robustness: float
    worst_params: list[float]
    representative: Case
    centre: list[float]
    spread: list[float]
    members_unit: np.ndarray
    replay_robustness: float | None = None
    envelope: list[Envelope] | None = None
    envelope_simulations: int = 0
    file: str | None = None

    def to_dict(self, names: Sequence[str]) -> dict[str, Any]:
        """JSON-ready (``names``: the family's parameter names)."""
        return {
            "size": self.size,
            "worst_robustness": self.worst_robustness,
            "worst_params": dict(zip(names, self.worst_params, strict=True)),
            "centre_unit": dict(zip(names, self.centre, strict=True)),
            "spread_unit": dict(zip(names, self.spread, strict=True)),
            "representative_replay_robustness": self.replay_robustness,
            "representative_replays": self.replay_robustness is not None
            and self.replay_robustness < 0.0,
            "file": self.file,
            "envelope": None if self.envelope is None else [e.to_dict() for e in self.envelope],
            "envelope_simulations": self.envelope_simulations,
        }


def group_failures(
    family: Family,
    failures: Sequence[tuple[Case, float]],
    radius: float = DEFAULT_RADIUS,
) -> list[FailureGroup]:
    """Group failing cases by single linkage in the normalised box (module docstring).

    Parameters
    ----------
    family : Family
        The family the cases' ``params`` belong to.
    failures : sequence of (Case, robustness)
        Failing cases (robustness < 0); repeated points count once.
    radius : float
        Distance cut (unit-cube units, > 0).

    Returns
    -------
    list of FailureGroup
        Largest first (ties: the more severe first).
    """
    if not radius > 0.0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    seen: dict[tuple[float, ...], tuple[Case, float]] = {}
    for case, rob in failures:
        key = tuple(float(p) for p in case.params)
        if len(key) != family.dim:
            continue  # not a point of this family's box (a corpus file from elsewhere)
        if key not in seen or rob < seen[key][1]:
            seen[key] = (case, float(rob))
    if not seen:
        return []
    keys = list(seen)
    u = np.clip(family.to_unit(np.array(keys, dtype=float)), 0.0, 1.0)
    if len(keys) == 1:
        labels = np.array([1])
    else:
        from scipy.cluster.hierarchy import (  # slow: scipy
            fcluster,
            linkage,
        )

        labels = fcluster(linkage(u, method="single", metric="euclidean"), radius, "distance")
    groups = []
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        robs = np.array([seen[keys[i]][1] for i in idx])
        w = int(idx[int(np.argmin(robs))])
        mem = u[idx]
        groups.append(
            FailureGroup(
                size=len(idx),
                worst_robustness=float(robs.min()),
                worst_params=[float(v) for v in keys[w]],
                representative=seen[keys[w]][0],
                centre=[float(v) for v in mem.mean(axis=0)],
                spread=[float(v) for v in mem.max(axis=0) - mem.min(axis=0)],
                members_unit=mem,
            )
        )
    groups.sort(key=lambda g: (-g.size, g.worst_robustness))
    return groups


@dataclass
class _Bracket:
    """One bisection: parameter ``i`` from the representative towards ``end``."""

    i: int
    end: float
    fail: float
    ok: float | None = None


def _kept(family: Family, case: Case) -> tuple[int, ...] | None:
    """Which of the family's obstacles ``case`` kept (Hypothesis may drop some)."""
    full = family.scenario(np.array(case.params))
    if len(full.obstacles) == len(case.scenario.obstacles):
        return None
    kept = tuple(i for i, o in enumerate(full.obstacles) if o in case.scenario.obstacles)
    return kept


def _case_at(family: Family, like: Case, x: np.ndarray, kept: tuple[int, ...] | None) -> Case:
    sc = family.scenario(x)
    if kept is not None:
        sc = sc.with_obstacles(tuple(sc.obstacles[i] for i in kept))
    return replace(like.with_scenario(sc), params=tuple(float(v) for v in x))


def safe_envelope(
    family: Family,
    evaluator: Evaluator,
    representative: Case,
    tol: float = 1e-3,
    max_sims: int | None = None,
) -> list[Envelope]:
    """Per parameter, where the property flips along that axis through a failing case.

    All ``2 dim`` bisections advance together: each round is one batched evaluation of
    their midpoints (and the first round evaluates the range ends).

    Parameters
    ----------
    family : Family
    evaluator : Evaluator
        Method and property (its counter advances).
    representative : Case
        A failing case of ``family`` (its ``params`` in family units).
    tol : float
        Bracket width, as a fraction of each range.
    max_sims : int, optional
        Stop bisecting (brackets stay wider) once this many simulations are spent.

    Returns
    -------
    list of Envelope
        One per parameter, in the family's order; a degenerate range (``low == high``)
        gives ``flip_below = flip_above = None``.
    """
    x0 = np.array(representative.params, dtype=float)
    kept = _kept(family, representative)
    lows, highs = family.lows, family.highs
    start = evaluator.simulations
    # brackets: [fail, ok] per (parameter, side); ok None = fails at the end of the range
    jobs = [
        _Bracket(i, float(end), float(x0[i]))
        for i in range(family.dim)
        for end in (lows[i], highs[i])
        if end != x0[i]
    ]

    def evaluate(points: list[tuple[int, float]]) -> np.ndarray:
        cases = []
        for i, v in points:
            x = x0.copy()
            x[i] = v
            cases.append(_case_at(family, representative, x, kept))
        return evaluator.robustness(cases) if cases else np.zeros(0)

    rob = evaluate([(j.i, j.end) for j in jobs])
    for j, r in zip(jobs, rob, strict=True):
        if r < 0.0:
            j.fail = j.end
        else:
            j.ok = j.end
    while True:
        open_jobs = [
            j
            for j in jobs
            if j.ok is not None and abs(j.ok - j.fail) > tol * (highs[j.i] - lows[j.i])
        ]
        spent = evaluator.simulations - start
        if not open_jobs or (max_sims is not None and spent + len(open_jobs) > max_sims):
            break
        mids = [(j.i, 0.5 * (j.fail + j.ok)) for j in open_jobs if j.ok is not None]
        rob = evaluate(mids)
        for j, (_, m), r in zip(open_jobs, mids, rob, strict=True):
            if r < 0.0:
                j.fail = m
            else:
                j.ok = m
    out = []
    for i, p in enumerate(family.params):
        below = next((j for j in jobs if j.i == i and j.end < x0[i]), None)
        above = next((j for j in jobs if j.i == i and j.end > x0[i]), None)
        out.append(
            Envelope(
                name=p.name,
                unit=p.unit,
                value=float(x0[i]),
                low=p.low,
                high=p.high,
                flip_below=None if below is None else below.ok,
                flip_above=None if above is None else above.ok,
                fails_below=float(x0[i]) if below is None else below.fail,
                fails_above=float(x0[i]) if above is None else above.fail,
            )
        )
    return out


def plot_groups(
    family: Family, groups: Sequence[FailureGroup], path: str | Path, title: str = ""
) -> Path:
    """Two panels as a PNG: the groups' members in the unit cube (parameter of largest spread
    against the next), and each group's safe envelope per parameter (the failing interval
    through its representative, on the parameter's range scaled to [0, 1])."""
    import matplotlib  # slow import: only a run with failures draws

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # slow import: as above

    path = Path(path)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.8))
    allu = np.concatenate([g.members_unit for g in groups]) if groups else np.zeros((0, 2))
    if family.dim >= 2 and len(allu):
        order = np.argsort(-(allu.max(axis=0) - allu.min(axis=0)), kind="stable")
        a, b = int(order[0]), int(order[1])
    else:
        a, b = 0, 0
    for k, g in enumerate(groups):
        ax0.scatter(g.members_unit[:, a], g.members_unit[:, b], s=10, label=f"group {k + 1} "
                    f"(n={g.size}, worst {g.worst_robustness:+.3g})")  # fmt: skip
    ax0.set_xlim(0, 1)
    ax0.set_ylim(0, 1)
    ax0.set_xlabel(f"{family.names[a]} (normalised)")
    ax0.set_ylabel(f"{family.names[b]} (normalised)")
    ax0.set_title("failures by group, normalised box")
    if groups:
        ax0.legend(fontsize=7)
    ys = np.arange(family.dim)
    for k, g in enumerate(groups):
        if not g.envelope:
            continue
        off = (k - (len(groups) - 1) / 2) * 0.8 / max(len(groups), 1)
        for i, e in enumerate(g.envelope):
            span = (e.high - e.low) or 1.0
            lo = (e.fails_below - e.low) / span
            hi = (e.fails_above - e.low) / span
            ax1.plot([lo, hi], [i + off, i + off], lw=4, color=f"C{k}",
                     label=f"group {k + 1}" if i == 0 else None)  # fmt: skip
            ax1.plot([(e.value - e.low) / span], [i + off], "k|")
    ax1.set_yticks(ys, family.names)
    ax1.set_xlim(0, 1)
    ax1.set_xlabel("fraction of the parameter's range")
    ax1.set_title("failing interval through each representative (safe outside)")
    if groups:
        ax1.legend(fontsize=7)
    fig.suptitle(title or f"{family.name}: {len(groups)} groups of failures")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
