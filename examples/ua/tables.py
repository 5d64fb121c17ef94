"""Tables of the uncertainty study (docs/uncertainty-study.md) from the campaign output directories.

    python examples/ua/tables.py OUT_ROOT

``OUT_ROOT`` holds one directory per spec of this folder (``avo-verify campaign SPEC --out
OUT_ROOT/<spec stem>``). For every cell and method: violation and collision rates with exact
two-sided 95 % Clopper-Pearson intervals, median time to goal, mean path efficiency, the
per-encounter violation rate (an encounter: one obstacle of one episode; violated when that
obstacle's minimum separation is below C_s) with its interval, the worst minimum separation,
and for each nominal/variant
pair the paired discordant counts (episodes where only one of the two violated) with the exact
McNemar p-value (two-sided binomial test on the discordant pairs).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from scipy.stats import binomtest

from avo_verify.stats import clopper_pearson

PAIRS = {"avo": "avo-ua", "vo": "vo-ua", "cbf": "cbf-cc", "mpc": "mpc-cc"}


def _ci(k: int, n: int) -> str:
    lo, hi = clopper_pearson(k, n, 0.95)
    return f"{k / n:.3f} [{lo:.3f}, {hi:.3f}]"


def cell_rows(out: Path) -> list[str]:
    summary = json.loads((out / "summary.json").read_text())
    cs = None
    rows: dict[str, list[dict[str, str]]] = {}
    with open(out / "episodes.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(r["method"], []).append(r)
    spec = summary["campaign"]
    scen = spec["scenario"]
    from avo_verify.scenario import resolve_scenario

    cs = resolve_scenario(scen).safety.min_separation
    sigma = spec["noise"]["position_sigma"]
    lines = []
    for method, eps in rows.items():
        n = len(eps)
        viol = sum(int(e["violated"]) for e in eps)
        coll = sum(int(e["collided"]) for e in eps)
        ttg = sorted(float(e["time_to_goal"]) for e in eps if e["reached_goal"] == "1")
        med = f"{ttg[len(ttg) // 2]:.0f}" if ttg else "-"
        eff = sum(float(e["path_efficiency"]) for e in eps) / n
        worst = min(float(e["min_separation"]) for e in eps)
        keys = [k for k in eps[0] if k.startswith("obs") and k.endswith("_min_separation")]
        enc = [float(e[k]) for e in eps for k in keys if e[k] not in ("", "nan")]
        enc_v = sum(d < cs for d in enc)
        paired = ""
        if method in PAIRS.values():
            nominal = next(k for k, v in PAIRS.items() if v == method)
            if nominal in rows:
                a = {e["episode"]: int(e["violated"]) for e in rows[nominal]}
                b = {e["episode"]: int(e["violated"]) for e in eps}
                only_nom = sum(a[k] and not b[k] for k in b if k in a)
                only_var = sum(b[k] and not a[k] for k in b if k in a)
                p = binomtest(only_nom, only_nom + only_var).pvalue if only_nom + only_var else 1.0
                paired = f"{only_nom} / {only_var}, p = {p:.2g}"
        lines.append(
            f"| {scen} | {sigma:g} | {method} | {n} | {_ci(viol, n)} | {_ci(coll, n)} | "
            f"{_ci(enc_v, len(enc)) if enc else '-'} | {worst:.2f} | {med} | {eff:.3f} | "
            f"{paired} |"
        )
    return lines


def main(root: str) -> None:
    print(
        "| scenario | sigma (m) | method | episodes | violation rate [95 % CI] "
        "| collision rate [95 % CI] | per-encounter violation rate [95 % CI] "
        "| worst min separation (m) "
        "| median time to goal (s) | mean path efficiency "
        "| paired: only nominal / only variant violated, McNemar p |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for out in sorted(Path(root).iterdir()):
        if (out / "summary.json").exists():
            for line in cell_rows(out):
                print(line)


if __name__ == "__main__":
    main(sys.argv[1])
