"""The gate's exact operating characteristic: P(PASS | true rate) of each rate requirement.

For a rate requirement on a scenario of ``N`` episodes, the probability that its check passes
when each episode independently fails with probability ``p`` is computed exactly, from the
rule the gate runs:

- fixed episode count: the check passes with ``k`` failures exactly when the gate's own
  statistic (:func:`~properties.gate.checks.fixed_rate_statistic`, a one-sided
  Clopper-Pearson bound) meets the bound; that set is ``k <= k_max``, so
  ``P(PASS | p) = BinomCDF(k_max; N, p)`` (:func:`scipy.stats.binom.cdf`);
- ``sequential = true``: the truncated SPRT with its terminal boundary, by the dynamic
  programme of :func:`~properties.gate.sequential.sprt_paths` (exact to 1e-15).

The rate axis is the requirement's own: the violation (or solver failure) rate for a
``max_*_rate``, the success rate (``p = 1 - rate``) for ``min_success_rate``. With other
requirements on the same scenario a sequential check can also end UNDECIDED when another one
fails first, so its figure is then an upper bound on its probability of PASS. Both rules
give ``P(PASS | rate = limit) <= 1 - confidence``: the fixed rule because the bound is exact,
the sequential one by construction (:mod:`properties.gate.sequential`). For
``max_violation_rate = 0.05`` at 95 % with 300 episodes: 0.0341 with a fixed count (a
controller passes with 90 % probability at a violation rate up to 0.0182), 0.0431 sequential
(up to 0.0185); with 200 episodes and a limit of 0.02 the fixed rule passes only on zero
failures, so a controller needs a rate of at most 0.00053 to pass with 90 % probability.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as _st

from avo_verify.stats import clopper_pearson_upper

from .comparisons import comparison_curve
from .sequential import sequential_rule
from .spec import BASELINE_KINDS, PROPERTY_KINDS, QUANTILE_KINDS, GateSpec, Requirement

__all__ = [
    "GRID_POINTS",
    "PASS_PROBABILITY",
    "Characteristic",
    "characteristic_lines",
    "characteristics",
    "fixed_rate_passes",
    "fixed_rate_statistic",
    "pass_probability",
    "plot_characteristics",
    "rate_at_pass_probability",
    "summary_figures",
]

GRID_POINTS = 61
"""Points of a characteristic's rate grid (plus the limit itself)."""
PASS_PROBABILITY = 0.9
"""The pass probability whose rate is reported beside P(PASS | limit)."""


def fixed_rate_statistic(kind: str, failures: Any, n: int, confidence: float) -> Any:
    """The fixed-sample rule's statistic of ``failures`` of ``n`` (vectorised over counts).

    ``min_success_rate``: the one-sided Clopper-Pearson lower bound of the success rate,
    ``1 - upper(failures)``; the other rate kinds: the upper bound of the failure rate. The
    check passes when it is ``>= bound`` (success) or ``<= bound`` (the others): see
    :func:`fixed_rate_passes`. The check and its characteristic both call these two.
    """
    upper = clopper_pearson_upper(failures, n, confidence)
    return 1.0 - np.asarray(upper) if kind == "min_success_rate" else np.asarray(upper)


def fixed_rate_passes(kind: str, statistic: Any, bound: float) -> Any:
    """Whether the fixed-sample statistic meets the bound (vectorised)."""
    s = np.asarray(statistic)
    return s >= bound if kind == "min_success_rate" else s <= bound


def _fixed_kmax(kind: str, bound: float, n: int, confidence: float) -> int:
    """Most failures with which the fixed-sample rule passes (-1: none).

    Evaluates the rule at every count up to 10,000 episodes (and checks that the passing
    counts are ``0 .. k_max``); beyond, bisects on the count (the bound rises with it).
    """

    def ok_at(k: int) -> bool:
        return bool(fixed_rate_passes(kind, fixed_rate_statistic(kind, k, n, confidence), bound))

    if n > 10_000:
        if not ok_at(0):
            return -1
        lo, hi = 0, n  # ok_at(lo) holds; find the last count that passes
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if ok_at(mid) else (lo, mid - 1)
        return lo
    k = np.arange(n + 1)
    ok = np.asarray(fixed_rate_passes(kind, fixed_rate_statistic(kind, k, n, confidence), bound))
    if not ok.any():
        return -1
    kmax = int(np.flatnonzero(ok)[-1])
    if not ok[: kmax + 1].all():  # pragma: no cover - a Clopper-Pearson bound rises with k
        raise AssertionError("the fixed-sample pass set is not k <= k_max")
    return kmax


@lru_cache(maxsize=512)
def _rule(
    kind: str,
    bound: float,
    limit: float,
    confidence: float,
    sequential: bool,
    indifference: float,
    n: int,
) -> tuple[str, Any]:
    if sequential:
        rule = sequential_rule(limit, confidence, indifference, n)
        if rule is not None:
            return "sequential", rule
    return "fixed", _fixed_kmax(kind, bound, n, confidence)


def _key(spec: GateSpec, r: Requirement, n: int) -> tuple:
    return (
        r.kind,
        r.bound,
        r.failure_limit,
        spec.confidence,
        spec.sequential,
        spec.indifference,
        int(n),
    )


def pass_probability(
    spec: GateSpec, r: Requirement, n: int, rates: Sequence[float] | np.ndarray
) -> np.ndarray:
    """Exact P(PASS) of requirement ``r`` on a scenario of ``n`` episodes (the cap when
    sequential) at each true rate of ``rates`` (the requirement's own rate axis)."""
    return _pass_probability(_key(spec, r, n), rates)


def _pass_probability(key: tuple, rates: Sequence[float] | np.ndarray) -> np.ndarray:
    rates = np.asarray(rates, dtype=float)
    p_fail = 1.0 - rates if key[0] == "min_success_rate" else rates
    p_fail = np.clip(p_fail, 0.0, 1.0)
    n = key[-1]
    how, rule = _rule(*key)
    if how == "sequential":
        return np.clip(rule.pass_probability(p_fail), 0.0, 1.0)
    if rule < 0:
        return np.zeros_like(p_fail)
    return _st.binom.cdf(rule, n, p_fail)


def rate_at_pass_probability(
    spec: GateSpec, r: Requirement, n: int, probability: float = PASS_PROBABILITY
) -> float:
    """The rate at which a controller passes with ``probability``: the largest violation
    rate (the smallest success rate) with ``P(PASS) >= probability``, to 1e-6 of the limit.

    Found by four rounds of a 64-point grid search on the monotone characteristic.
    """
    return _rate_at(_key(spec, r, n), probability)


def _rate_at(key: tuple, probability: float) -> float:
    kind, bound = key[0], key[1]
    success = kind == "min_success_rate"
    lo, hi = (bound, 1.0) if success else (0.0, bound)
    for _ in range(4):
        x = np.linspace(lo, hi, 64)
        ok = _pass_probability(key, x) >= probability
        if success:  # P rises with the success rate: the first x that passes
            i = int(np.argmax(ok)) if ok.any() else x.size - 1
            lo, hi = x[max(i - 1, 0)], x[i]
        else:  # P falls with the violation rate: the last x that passes
            i = int(np.flatnonzero(ok)[-1]) if ok.any() else 0
            lo, hi = x[i], x[min(i + 1, x.size - 1)]
    return float(hi if success else lo)


@lru_cache(maxsize=512)
def _figures(key: tuple) -> dict[str, Any]:
    kind, bound, limit, indifference = key[0], key[1], key[2], key[5]
    p0 = indifference * limit  # the SPRT's p0 (failure rate), on the requirement's axis:
    at_p0 = 1.0 - p0 if kind == "min_success_rate" else p0
    at, power = _pass_probability(key, [bound, at_p0])
    return {
        "pass_probability_at_limit": float(at),
        "rate_at_90_percent_pass": _rate_at(key, PASS_PROBABILITY),
        "indifference_rate": at_p0,
        "pass_probability_at_indifference": float(power),
        "episodes": key[-1],
        "sequential": _rule(*key)[0] == "sequential",
        "confidence": key[3],
    }


def summary_figures(spec: GateSpec, r: Requirement, n: int) -> dict[str, Any]:
    """The figures of a rate requirement on a scenario of ``n`` episodes:
    ``pass_probability_at_limit``, ``rate_at_90_percent_pass`` (the rate at which a
    controller passes with 90 % probability), ``indifference_rate`` (the SPRT's ``p0``
    on the requirement's axis: ``indifference x limit`` as a failure rate) and
    ``pass_probability_at_indifference`` (the power there), ``episodes``, ``sequential``,
    ``confidence``."""
    return dict(_figures(_key(spec, r, n)))


def _grid(r: Requirement) -> np.ndarray:
    if r.kind == "min_success_rate":
        g = np.linspace(0.5 * r.bound, 1.0, GRID_POINTS)
    else:
        g = np.linspace(0.0, min(1.0, 3.0 * r.bound), GRID_POINTS)
    return np.union1d(g, [r.bound])


@dataclass(frozen=True)
class Characteristic:
    """The operating characteristic of one rate requirement on one scenario.

    Attributes
    ----------
    requirement, scenario, kind : str
    limit : float
        The requirement's bound (a rate).
    confidence : float
    episodes : int
        The scenario's episodes (the cap when sequential).
    sequential : bool
    pass_probability_at_limit : float
        ``P(PASS | rate = limit)``, at most ``1 - confidence``.
    rate_at_90_percent_pass : float
        The rate at which a controller passes with 90 % probability.
    indifference_rate, pass_probability_at_indifference : float
        The SPRT's ``p0`` on the requirement's axis, and P(PASS) there (the power).
    points : tuple of (rate, p_pass)
        The curve on the grid (0 to 3x the limit, or 0.5x to 1 for a success rate).
    axis : str
        What the x values are ("" for the rate kinds: their own rate).
    exact : bool
        False when ``points`` are an upper bound of P(PASS) (the order-statistics median).
    points_least : tuple of (x, p_pass)
        ``no_worse_than_baseline``: the least P(PASS) over the nuisance parameter (``points``
        is the worst); empty otherwise.
    """

    requirement: str
    scenario: str
    kind: str
    limit: float
    confidence: float
    episodes: int
    sequential: bool
    pass_probability_at_limit: float
    rate_at_90_percent_pass: float
    indifference_rate: float
    pass_probability_at_indifference: float
    points: tuple[tuple[float, float], ...]
    axis: str = ""
    exact: bool = True
    points_least: tuple[tuple[float, float], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The entry of the ``--characteristic --json`` document (exactly its keys)."""
        return {
            "requirement": self.requirement,
            "scenario": self.scenario,
            "kind": self.kind,
            "limit": self.limit,
            "confidence": self.confidence,
            "episodes": self.episodes,
            "sequential": self.sequential,
            "pass_probability_at_limit": self.pass_probability_at_limit,
            "points": [[x, y] for x, y in self.points],
            **(
                {
                    "axis": self.axis,
                    "exact": self.exact,
                    "points_least": [[x, y] for x, y in self.points_least],
                }
                if self.axis
                else {}
            ),
        }


def characteristics(spec: GateSpec) -> list[Characteristic]:
    """Every ``max_violation_rate``, ``min_success_rate``, comparison with the baseline and
    quantile requirement on every scenario, in spec order (requirements outer); the last
    three from :func:`~properties.gate.comparisons.comparison_curve`."""
    out = []
    for r in spec.requirements:
        if r.kind in (*BASELINE_KINDS, *QUANTILE_KINDS):
            out.extend(_comparison_characteristics(spec, r))
            continue
        if r.kind not in PROPERTY_KINDS:
            continue
        grid = _grid(r)
        for e in spec.scenarios:
            fig = summary_figures(spec, r, e.episodes)
            curve = pass_probability(spec, r, e.episodes, grid)
            out.append(
                Characteristic(
                    requirement=r.name,
                    scenario=e.label,
                    kind=r.kind,
                    limit=r.bound,
                    confidence=spec.confidence,
                    episodes=e.episodes,
                    sequential=bool(fig["sequential"]),
                    pass_probability_at_limit=float(fig["pass_probability_at_limit"]),
                    rate_at_90_percent_pass=float(fig["rate_at_90_percent_pass"]),
                    indifference_rate=float(fig["indifference_rate"]),
                    pass_probability_at_indifference=float(fig["pass_probability_at_indifference"]),
                    points=tuple((float(x), float(y)) for x, y in zip(grid, curve, strict=True)),
                )
            )
    return out


def _comparison_characteristics(spec: GateSpec, r: Requirement) -> list[Characteristic]:
    out = []
    for e in spec.scenarios:
        c = comparison_curve(spec, r, e.episodes)
        out.append(
            Characteristic(
                requirement=r.name,
                scenario=e.label,
                kind=r.kind,
                limit=float(c["limit"]),
                confidence=spec.confidence,
                episodes=e.episodes,
                sequential=spec.sequential and r.kind == "no_worse_than_baseline",
                pass_probability_at_limit=float(c["pass_probability_at_limit"]),
                rate_at_90_percent_pass=math.nan,
                indifference_rate=math.nan,
                pass_probability_at_indifference=math.nan,
                points=tuple((x, y) for x, y in c["points"]),
                axis=c["axis"],
                exact=bool(c["exact"]),
                points_least=tuple((x, y) for x, y in c["points_least"]),
            )
        )
    return out


def characteristic_lines(spec: GateSpec, chars: Sequence[Characteristic]) -> list[str]:
    """Plain text: one line per characteristic, then its curve at a few rates."""
    mode = "sequential (truncated SPRT)" if spec.sequential else "fixed episode count"
    lines = [
        f"avo-verify gate {spec.source} --characteristic",
        f"  exact P(PASS | true rate), {mode}, confidence {100 * spec.confidence:g} %",
        "",
    ]
    for c in chars:
        if c.axis:
            what = "P(PASS)" if c.exact else "upper bound of P(PASS)"
            lines.append(
                f"  {c.requirement} [{c.scenario}] N={c.episodes}: {what} at the limit "
                f"{c.limit:g} = {c.pass_probability_at_limit:.4f} (<= {1 - c.confidence:.4g}); "
                f"x = {c.axis}"
            )
            pts = c.points[:: max(1, len(c.points) // 6)]
            lines.append("    " + "  ".join(f"{x:.4g}: {y:.3f}" for x, y in pts))
            if c.points_least:
                least = c.points_least[:: max(1, len(c.points_least) // 6)]
                lines.append("    least: " + "  ".join(f"{x:.4g}: {y:.3f}" for x, y in least))
            continue
        axis = "success rate" if c.kind == "min_success_rate" else "violation rate"
        rel = ">=" if c.kind == "min_success_rate" else "<="
        lines.append(
            f"  {c.requirement} [{c.scenario}] N={c.episodes}: P(PASS | {axis} = limit "
            f"{c.limit:g}) = {c.pass_probability_at_limit:.4f} (<= {1 - c.confidence:.4g}); "
            f"90 % pass at {rel} {c.rate_at_90_percent_pass:.4g}; "
            f"{c.pass_probability_at_indifference:.3f} at {c.indifference_rate:.4g}"
        )
        pts = c.points[:: max(1, len(c.points) // 6)]
        lines.append("    " + "  ".join(f"{x:.4g}: {y:.3f}" for x, y in pts))
    if not chars:
        lines.append("  (no rate, comparison or quantile requirement)")
    return lines


def plot_characteristics(chars: Sequence[Characteristic], path: str | Path) -> Path:
    """A PNG of every curve, one panel per requirement, one line per scenario, with the
    limit and ``1 - confidence`` marked. Returns the path."""
    import matplotlib  # slow import: matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # slow import: matplotlib

    names = list(dict.fromkeys(c.requirement for c in chars))
    fig, axes = plt.subplots(
        1, max(len(names), 1), figsize=(4.2 * max(len(names), 1), 3.4), squeeze=False
    )
    for ax, name in zip(axes[0], names, strict=False):
        group = [c for c in chars if c.requirement == name]
        for c in group:
            x, y = np.asarray(c.points).T
            ax.plot(x, y, label=f"{c.scenario} (N={c.episodes})")
        c0 = group[0]
        ax.axvline(c0.limit, color="0.4", ls="--", lw=1, label="limit")
        ax.axhline(1 - c0.confidence, color="tab:red", ls=":", lw=1, label="1 - confidence")
        axis = "success rate" if c0.kind == "min_success_rate" else "violation rate"
        xlabel = c0.axis if c0.axis else f"true {axis}"
        ax.set(title=name, xlabel=xlabel, ylabel="P(PASS)", ylim=(-0.02, 1.02))
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
