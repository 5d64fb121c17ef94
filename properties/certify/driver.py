"""Branch and bound over the box: certify cells, find counterexamples, write the certificate.

The box is cut into cells (a first grid of :data:`INITIAL_SPLITS` per key, then bisection
along the key whose range is widest relative to the box). Each cell is enclosed
(:func:`properties.certify.closed_loop.enclose`):

- ``certified`` when the enclosure reaches every point's end with a lower bound on the
  minimum separation at or above the threshold;
- ``counterexample`` when a simulated point of the cell (the centre and ``samples`` points
  drawn from ``SeedSequence([seed, cell id])``) falls below the threshold, by the ordinary
  simulator (:func:`avo_verify.simulator.simulate`), or when the enclosure's *upper* bound
  is below it (then every point fails);
- otherwise it is split, breadth first, while the budget (``max_cells`` evaluated cells,
  ``time_limit_s``) lasts; what is left is ``undecided``.

Cells are evaluated in batches (one interval closed loop for the whole batch); the order of
evaluation, the draws and so the result do not depend on the batch size.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from avo_verify._version import __version__
from avo_verify.fused import fused_law
from avo_verify.registry import load_controller
from avo_verify.scenario import Scenario, dumps_scenario
from avo_verify.simulator import simulate

from .closed_loop import CAUSES, enclose
from .spec import CertifyError, CertifySpec, apply_point, batch_values, load_certify_spec

__all__ = [
    "INITIAL_SPLITS",
    "KERNEL_SOURCES",
    "CellResult",
    "CertifyOutcome",
    "certificate_valid",
    "certify",
    "code_hash",
    "run_certify",
]

INITIAL_SPLITS = 4
"""Cells per key of the first grid."""
BATCH = 1024
"""Cells per interval closed loop."""
MAX_DEPTH = 48
"""Bisections of a cell at most."""
MAX_FILES = 10
"""Counterexample files written at most (the lowest separations)."""

KERNEL_SOURCES = (
    "properties/certify/__init__.py",
    "properties/certify/interval.py",
    "properties/certify/dynamics.py",
    "properties/certify/closed_loop.py",
    "properties/certify/float_path.py",
    "properties/certify/spec.py",
    "properties/certify/driver.py",
    "avo_verify/model.py",
    "avo_verify/advance.py",
    "avo_verify/geometry.py",
    "avo_verify/guidance.py",
    "avo_verify/adaptive_vo.py",
    "avo_verify/risk.py",
    "avo_verify/velocity_obstacle.py",
    "avo_verify/fused.py",
    "avo_verify/simulator.py",
    "avo_verify/scenario.py",
)
"""The files a certificate's ``code_hash`` covers: the enclosure and the code it mirrors."""

_ROOT = Path(__file__).resolve().parents[2]


def code_hash(root: Path = _ROOT) -> str:
    """SHA-256 of :data:`KERNEL_SOURCES` (path and bytes of each, in order)."""
    h = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        h.update(rel.encode() + b"\0" + (root / rel).read_bytes() + b"\0")
    return h.hexdigest()


def certificate_valid(path: str | Path) -> bool:
    """Whether a ``certificate.json`` was made by this code (its ``code_hash`` matches)."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    return doc.get("code_hash") == code_hash()


@dataclass
class CellResult:
    """One final cell: bounds in the spec's key order, status and certified bound (m);
    for a cell not certified, why its enclosure stopped (``cause``, :data:`CAUSES`; "budget"
    for a cell never evaluated) and at which step (-1: none)."""

    lo: np.ndarray
    hi: np.ndarray
    status: str
    bound: float
    cause: str = ""
    step: int = -1


@dataclass
class CertifyOutcome:
    """What :func:`certify` did.

    Attributes
    ----------
    verdict : str
        ``certified``, ``counterexample`` or ``undecided``.
    exit_code : int
        0, 1 or 3 (module docstring of :mod:`properties.certify`).
    out : Path
        The output directory.
    document : dict
        The content of ``certificate.json``.
    cells : list of CellResult
    """

    verdict: str
    exit_code: int
    out: Path
    document: dict[str, Any]
    cells: list[CellResult] = field(repr=False, default_factory=list)

    def summary_lines(self) -> list[str]:
        d = self.document
        lines = [
            f"certify {d['method']} on {d['scenario']}: {self.verdict} "
            f"(threshold {d['threshold']:g} m, {d['cells']} cells, {d['wall_time_s']:.1f} s)",
            f"  certified {100 * d['certified_fraction']:.2f} %, counterexample "
            f"{100 * d['counterexample_fraction']:.2f} %, undecided "
            f"{100 * d['undecided_fraction']:.2f} % of the box's volume",
        ]
        if d["bound_min"] is not None:
            lines.append(f"  smallest certified bound {d['bound_min']:.6g} m")
        for cx in d["counterexamples"][:3]:
            lines.append(
                f"  counterexample {cx['file']}: min separation {cx['min_separation']:.6g} m"
            )
        lines.append(f"wrote {self.out / 'certificate.json'} and {self.out / 'cells.csv'}")
        return lines


def _initial_cells(spec: CertifySpec) -> list[tuple[np.ndarray, np.ndarray, int, int]]:
    d = len(spec.box)
    n = INITIAL_SPLITS
    edges = [np.linspace(b.low, b.high, n + 1) for b in spec.box]
    edges = [
        np.concatenate(([b.low], e[1:-1], [b.high])) for b, e in zip(spec.box, edges, strict=True)
    ]
    out = []
    for idx in np.ndindex(*(n,) * d):
        lo = np.array([edges[j][i] for j, i in enumerate(idx)])
        hi = np.array([edges[j][i + 1] for j, i in enumerate(idx)])
        cid = 1 + int(np.ravel_multi_index(idx, (n,) * d))
        out.append((lo, hi, cid, 0))
    return out


def _split(spec: CertifySpec, lo: np.ndarray, hi: np.ndarray, cid: int, depth: int):
    rel = (hi - lo) / (spec.high - spec.low)
    j = int(np.argmax(rel))
    mid = 0.5 * (lo[j] + hi[j])
    a_hi, b_lo = hi.copy(), lo.copy()
    a_hi[j] = mid
    b_lo[j] = mid
    return [(lo, a_hi, 2 * cid, depth + 1), (b_lo, hi, 2 * cid + 1, depth + 1)]


def _samples(spec: CertifySpec, lo: np.ndarray, hi: np.ndarray, cid: int) -> np.ndarray:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, cid]))
    u = rng.random((spec.samples, lo.size))
    pts = np.vstack([0.5 * (lo + hi), lo + (hi - lo) * u])
    return np.clip(pts, lo, hi)


def simulate_points(spec: CertifySpec, points: np.ndarray) -> np.ndarray:
    """The ordinary simulator's minimum separation (m) at each row of ``points`` (n, d)."""
    if points.shape[0] == 0:
        return np.zeros(0)
    res = simulate(batch_values(spec, points), load_controller(spec.method))
    return np.asarray(res.metrics["min_separation"], dtype=float)


def _law(spec: CertifySpec):
    law = fused_law(load_controller(spec.method))
    if law is None:
        raise CertifyError(spec.source, "certify.method", f"{spec.method!r} has no compiled law")
    return law


def run_certify(
    spec: CertifySpec, *, batch: int = BATCH, progress: bool = False
) -> tuple[list[CellResult], list[tuple[np.ndarray, float]], int, float]:
    """The branch and bound: ``(final cells, counterexample points with their separations,
    cells evaluated, wall time)``.

    It runs in rounds: a round evaluates the whole frontier (in chunks of ``batch`` cells)
    while the cell budget lasts, and the cells it splits form the next frontier. When the
    budget ends inside a round, the cells evaluated first are those whose bound fell below
    the threshold (subdivision tightens it), then those with an unsettled decision (a cell
    across the strip where a mode switch moves from one step to the next stays unsettled
    however small), then those that already hold a counterexample; the larger cells first.
    Which cells are evaluated and split so does not depend on ``batch`` (only
    ``time_limit_s``, checked between chunks, depends on the machine).
    """
    t0 = time.perf_counter()
    law = _law(spec)
    frontier = [(*c, 1) for c in _initial_cells(spec)]  # (lo, hi, id, depth, priority)
    final: list[CellResult] = []
    found: list[tuple[np.ndarray, float]] = []
    evaluated = 0
    out_of_time = False
    while frontier and not out_of_time and evaluated < spec.max_cells:
        frontier.sort(key=lambda c: (c[4], c[3], c[2]))
        n_take = min(len(frontier), spec.max_cells - evaluated)
        take, rest = frontier[:n_take], frontier[n_take:]
        results = []
        for k0 in range(0, len(take), batch):
            if time.perf_counter() - t0 > spec.time_limit_s:
                out_of_time = True
                rest = take[k0:] + rest
                take = take[:k0]
                break
            results.extend(_evaluate(spec, law, take[k0 : k0 + batch]))
        evaluated += len(take)
        nxt: list[Any] = []
        for (clo, chi, cid, depth, _), (status, bound, failing, why, at, prio) in zip(
            take, results, strict=True
        ):
            found.extend(failing)
            room = evaluated + len(nxt) + len(rest) + 2 <= spec.max_cells and depth < MAX_DEPTH
            if status is not None:
                final.append(CellResult(clo, chi, status, bound, why, at))
            elif room and not out_of_time:
                nxt.extend((*c, prio) for c in _split(spec, clo, chi, cid, depth))
            else:
                status = "counterexample" if failing else "undecided"
                final.append(CellResult(clo, chi, status, bound, why, at))
        for clo, chi, _, _, _ in rest:  # the budget ended first
            final.append(CellResult(clo, chi, "undecided", math.nan, "budget", -1))
        frontier = nxt
        if progress:
            print(f"  {evaluated} cells evaluated, {len(frontier)} to split, {len(final)} final")
    for clo, chi, _, _, _ in frontier:
        final.append(CellResult(clo, chi, "undecided", math.nan, "budget", -1))
    final.sort(key=lambda c: (*c.lo.tolist(), *c.hi.tolist()))
    found.sort(key=lambda t: (t[1], *t[0].tolist()))
    return final, found, evaluated, time.perf_counter() - t0


def _evaluate(spec: CertifySpec, law, cells: list) -> list[tuple]:
    """Enclose and sample a chunk of cells: per cell ``(status or None to split, bound,
    failing points, cause, step, priority of its children)``."""
    thr = spec.threshold
    lo = np.array([c[0] for c in cells])
    hi = np.array([c[1] for c in cells])
    with np.errstate(all="ignore"):
        enc = enclose(spec, law, lo, hi, thr)
    certified = enc.complete & (enc.bound >= thr)
    # simulate the centre and the drawn points of every cell not certified
    pts = {j: _samples(spec, c[0], c[1], c[2]) for j, c in enumerate(cells) if not certified[j]}
    seps = simulate_points(spec, np.vstack(list(pts.values()))) if pts else np.zeros(0)
    out: list[tuple] = []
    pos = 0
    for j in range(len(cells)):
        if certified[j]:
            out.append(("certified", float(enc.bound[j]), [], "", -1, 0))
            continue
        p = pts[j]
        s = seps[pos : pos + len(p)]
        pos += len(p)
        failing = [(p[r], float(s[r])) for r in np.flatnonzero(s < thr)]
        bound = float(enc.bound[j]) if enc.complete[j] else math.nan
        why = CAUSES[int(enc.cause[j])] if enc.unsettled[j] >= 0 else ""
        prio = 1
        if enc.stopped[j] >= 0:
            why, prio = "the lower bound fell below the threshold", 0
        if failing:
            prio = 2
        at = int(max(enc.unsettled[j], enc.stopped[j]))
        status = "counterexample" if enc.upper[j] < thr else None  # every point fails
        out.append((status, bound, failing, why, at, prio))
    return out


def _volume(spec: CertifySpec, c: CellResult) -> float:
    return float(np.prod((c.hi - c.lo) / (spec.high - spec.low)))


def _write_counterexample(spec: CertifySpec, point: np.ndarray, out: Path, n: int) -> dict:
    """Files for ``point`` that ``avo-verify replay`` (``file``) and ``run``
    (``scenario_file``, the same scenario without the ``[replay]`` table) reproduce: the
    scenario with the point's values (its ``safety.min_separation`` unchanged: the controllers
    read ``C_s``) and a ``[replay]`` table for property ``min_separation`` (robustness
    ``min separation - C_s``; the file's note gives the certified threshold when it differs)."""
    from properties.fuzz import Counterexample, dumps_counterexample  # lazy: hypothesis
    from properties.strategies import Case

    values = {k: float(v) for k, v in zip(spec.keys, point, strict=True)}
    sc: Scenario = apply_point(spec.scenario, values)
    sep = float(simulate_points(spec, point[None, :])[0])
    rob = sep - sc.safety.min_separation
    note = (
        f"avo-verify certify {spec.source}: min separation {sep!r} m "
        f"< threshold {spec.threshold!r} m"
    )
    cx = Counterexample(Case(sc), spec.method, "min_separation", rob, rob, {"note": note})
    rel = Path("counterexamples") / f"cx-{n:03d}.toml"
    plain = Path("counterexamples") / f"cx-{n:03d}.scenario.toml"
    (out / rel).parent.mkdir(parents=True, exist_ok=True)
    (out / rel).write_text(dumps_counterexample(cx), encoding="utf-8")
    (out / plain).write_text(dumps_scenario(sc), encoding="utf-8")  # for `avo-verify run`
    return {"file": str(rel), "scenario_file": str(plain), "point": values, "min_separation": sep}


def certify(
    spec_path: str | Path,
    out_dir: str | Path,
    *,
    max_cells: int | None = None,
    time_limit_s: float | None = None,
    batch: int = BATCH,
    progress: bool = False,
) -> CertifyOutcome:
    """Certify a minimum separation over a parameter box, or find a counterexample.

    Parameters
    ----------
    spec_path : path
        The certify spec (TOML, :mod:`properties.certify.spec`).
    out_dir : path
        Receives ``certificate.json``, ``cells.csv`` and ``counterexamples/``.
    max_cells, time_limit_s : optional
        Override the spec's budget (cells, s).
    batch : int
        Cells per interval closed loop (does not change the result).
    progress : bool
        Print a line per batch.

    Returns
    -------
    CertifyOutcome

    Raises
    ------
    CertifyError
        Bad spec (``FILE: KEY: REASON``).
    """
    spec = load_certify_spec(spec_path)
    if max_cells is not None:
        spec = replace(spec, max_cells=int(max_cells))
    if time_limit_s is not None:
        spec = replace(spec, time_limit_s=float(time_limit_s))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells, found, evaluated, wall = run_certify(spec, batch=batch, progress=progress)
    frac = {s: 0.0 for s in ("certified", "counterexample", "undecided")}
    for c in cells:
        frac[c.status] += _volume(spec, c)
    certified_bounds = [c.bound for c in cells if c.status == "certified"]
    causes: dict[str, float] = {}
    steps: list[int] = []
    for c in cells:
        if c.status == "undecided":
            causes[c.cause] = causes.get(c.cause, 0.0) + _volume(spec, c)
            if c.step >= 0:
                steps.append(c.step)
    cxs = [_write_counterexample(spec, p, out, i + 1) for i, (p, _) in enumerate(found[:MAX_FILES])]
    if found or frac["counterexample"] > 0.0:
        verdict, code = "counterexample", 1
    elif frac["undecided"] > 0.0 or any(c.status == "undecided" for c in cells):
        verdict, code = "undecided", 3
    else:
        verdict, code = "certified", 0
    doc: dict[str, Any] = {
        "verdict": verdict,
        "method": spec.method,
        "scenario": spec.scenario_ref,
        "box": [{"key": b.key, "low": b.low, "high": b.high} for b in spec.box],
        "threshold": spec.threshold,
        "certified_fraction": frac["certified"],
        "counterexample_fraction": frac["counterexample"],
        "undecided_fraction": frac["undecided"],
        "bound_min": min(certified_bounds) if certified_bounds else None,
        "cells": len(cells),
        "cells_evaluated": evaluated,
        "counterexamples": cxs,
        "counterexample_points_found": len(found),
        "wall_time_s": wall,
        "avo_verify_version": __version__,
        "code_hash": code_hash(),
        "code_files": list(KERNEL_SOURCES),
        "enclosed": _enclosed_text(spec.method),
        "undecided_causes": causes,
        "undecided_steps": (
            {"min": min(steps), "median": float(np.median(steps)), "max": max(steps)}
            if steps
            else None
        ),
        "budget": {"max_cells": spec.max_cells, "time_limit_s": _json_num(spec.time_limit_s)},
        "seed": spec.seed,
        "samples_per_cell": spec.samples + 1,
        "spec": str(spec.source),
    }
    (out / "certificate.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    with (out / "cells.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*(f"{k}_{e}" for k in spec.keys for e in ("low", "high")), "status", "bound"])
        for c in cells:
            row: list[Any] = []
            for j in range(len(spec.keys)):
                row += [repr(float(c.lo[j])), repr(float(c.hi[j]))]
            w.writerow([*row, c.status, "" if math.isnan(c.bound) else repr(c.bound)])
    return CertifyOutcome(verdict, code, out, doc, cells)


def _json_num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _enclosed_text(method: str) -> str:
    """What the enclosure of ``method`` covers (from :mod:`properties.certify.closed_loop`)."""
    if method == "straight":
        return "the whole closed loop (LOS law, heading law, exact rover step, separation)"
    if method.startswith("avo"):
        return (
            "target-reaching mode only: a cell where the risk flag may be raised is split, and "
            "undecided at the budget's end (the avoidance mode is not enclosed)"
        )
    return (
        "the grid heading chosen at every step, where it is the same at every point of a cell "
        "(a box over obstacle keys only); no admissible heading at all is not enclosed"
    )
