"""Figures of the regression gate (``no_worse_than_baseline``), written to
``benchmarks/results/gate-paired.json``.

    PYTHONPATH=.:examples/gate python benchmarks/gate_paired.py

Exact figures (no simulation): for each pair count ``n`` and margin ``m`` at 95 %, the worst
P(PASS) at the margin over the nuisance grid (fixed count; and the sequential rule for
``n <= 300``), the least and worst P(PASS) of a candidate equal to the baseline, the bound of a
candidate with no discordant pair and the fewest pairs with which such a candidate passes; the
worst P(PASS) at the margin of the plug-in conditional test (``pi0 = 1/2 + m / (2 s / n)``),
which is not exact. Measured: the gate of ``examples/gate/regression.toml`` (``crossing``, 200
paired episodes) for ``mutants:StaleObstacles`` and for ``avo`` against ``avo`` (the
discordant counts, the verdict and the wall time).
"""

from __future__ import annotations

import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from properties.gate import run_gate
from properties.gate.paired import noninferiority_curve, nuisance_grid

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "gate-paired.json"
CONF = 0.95


def _plug_in_worst(n: int, m: float) -> float:
    s = np.arange(n + 1)
    table = np.full(n + 1, -1)
    for k in s[1:]:
        pi0 = min(1.0, 0.5 + m / (2 * k / n))
        ok = np.flatnonzero(stats.binom.cdf(np.arange(k + 1), k, pi0) <= 1 - CONF)
        table[k] = ok[-1] if ok.size else -1
    worst = 0.0
    for p01 in nuisance_grid(m, 33):
        d = m + 2 * p01
        cond = np.where(table >= 0, stats.binom.cdf(table, s, (p01 + m) / d), 0.0)
        worst = max(worst, float(np.sum(stats.binom.pmf(s, n, d) * cond)))
    return worst


def main() -> None:
    exact = []
    for n in (100, 200, 500, 1000):
        for m in (0.01, 0.02, 0.05):
            w, lst = noninferiority_curve(n, m, CONF, [m, 0.0])
            g = 0.1 * (1 - CONF)
            row = {
                "pairs": n,
                "margin": m,
                "pass_probability_at_margin_worst": float(w[0]),
                "pass_probability_equal_least": float(lst[1]),
                "pass_probability_equal_worst": float(w[1]),
                "bound_with_no_discordant_pair": 1 - g ** (1 / n),
                "fewest_pairs_to_pass_with_none": math.ceil(math.log(g) / math.log(1 - m)),
            }
            if n <= 300:
                ws, ls = noninferiority_curve(n, m, CONF, [m, 0.0], sequential=True)
                row["sequential_pass_probability_at_margin_worst"] = float(ws[0])
                row["sequential_pass_probability_equal_least"] = float(ls[1])
            exact.append(row)
    measured = []
    spec = ROOT / "examples" / "gate" / "regression.toml"
    for controller in ("mutants:StaleObstacles", "avo"):
        t0 = time.perf_counter()
        out = run_gate(spec, controller=controller, stream=io.StringIO())
        wall = time.perf_counter() - t0
        (c,) = [c for c in out.checks if c.kind == "no_worse_than_baseline"]
        measured.append(
            {
                "controller": controller,
                "baseline": out.spec.baseline,
                "status": c.status,
                "upper_bound": c.measured,
                "paired": c.paired,
                "gate_passed": out.passed,
                "wall_s": wall,
            }
        )
    doc = {
        "command": "PYTHONPATH=.:examples/gate python benchmarks/gate_paired.py",
        "confidence": CONF,
        "nuisance_share": 0.1,
        "exact": exact,
        "plug_in_conditional_worst_at_margin": {
            "pairs": 200,
            "margin": 0.05,
            "value": _plug_in_worst(200, 0.05),
        },
        "measured": measured,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
