"""The partition figure of ``avo-verify certify``: the box's cells coloured by status.

Reads ``DIR/certificate.json`` and ``DIR/cells.csv`` (what :func:`properties.certify.certify`
wrote; this module imports nothing of ``properties``) and writes ``DIR/partition.png``: one
panel per pair of boxed keys (a 1-D box: the key against nothing), each cell drawn as the
rectangle of its projection, certified green, counterexample red, undecided grey; the
counterexample points are marked. The title gives the verdict and the three volume fractions
from the certificate.
"""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

__all__ = ["COLOURS", "write_partition_figure"]

COLOURS = {"certified": "#2e8b57", "counterexample": "#c0392b", "undecided": "#9e9e9e"}


def write_partition_figure(out_dir: str | Path) -> Path:
    """Draw ``out_dir/partition.png`` from the certificate and the cells; returns its path."""
    out = Path(out_dir)
    doc = json.loads((out / "certificate.json").read_text(encoding="utf-8"))
    keys = [b["key"] for b in doc["box"]]
    with (out / "cells.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    pairs: list[tuple[int, int | None]] = list(itertools.combinations(range(len(keys)), 2))
    pairs = pairs or [(0, None)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(6.4 * len(pairs), 5.2), squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        bi = doc["box"][i]
        for r in rows:
            x0, x1 = float(r[f"{keys[i]}_low"]), float(r[f"{keys[i]}_high"])
            if j is None:
                y0, y1 = 0.0, 1.0
            else:
                y0, y1 = float(r[f"{keys[j]}_low"]), float(r[f"{keys[j]}_high"])
            ax.add_patch(
                Rectangle(
                    (x0, y0), x1 - x0, y1 - y0, facecolor=COLOURS[r["status"]],
                    edgecolor="white", linewidth=0.2, alpha=0.85 if j is not None else 0.5,
                )
            )  # fmt: skip
        for cx in doc["counterexamples"]:
            py = 0.5 if j is None else cx["point"][keys[j]]
            ax.plot(cx["point"][keys[i]], py, "kx", ms=6)
        ax.set_xlim(bi["low"], bi["high"])
        if j is None:
            ax.set_ylim(0.0, 1.0)
            ax.set_yticks([])
        else:
            bj = doc["box"][j]
            ax.set_ylim(bj["low"], bj["high"])
            ax.set_ylabel(keys[j])
        ax.set_xlabel(keys[i])
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in COLOURS.values()]
    fig.legend(handles, list(COLOURS), loc="lower center", ncol=3, frameon=False)
    fig.suptitle(
        f"certify {doc['method']} on {doc['scenario']}: {doc['verdict']} "
        f"(threshold {doc['threshold']:g} m)\ncertified {100 * doc['certified_fraction']:.2f} %, "
        f"counterexample {100 * doc['counterexample_fraction']:.2f} %, "
        f"undecided {100 * doc['undecided_fraction']:.2f} % of the volume\n"
        f"{doc['cells']} cells",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path = out / "partition.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
