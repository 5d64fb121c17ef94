"""``study_overhead_ratio``: a study's wall time over the sum of its equivalent campaigns'.

A small grid (the paper scenario, AVO, ``noise.position_sigma`` in {0, 0.5, 1}, the noise and
perturbation of the campaign benchmark) runs once as a study and once as the three plain
campaigns of its grid points, on the same executor and worker count, each timed from the call
to its written outputs (the study's CSV files and ``summary.json``; the campaigns' likewise).
The target is ``<= 1.05``; below 1 means the one store and the one worker pool of the study
save the start-up the campaigns pay once each.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from ..campaign import default_workers, run_campaign
from ..study.run import run_study
from .campaign import BENCH_SPEC

__all__ = ["SIGMAS", "measure_study_overhead"]

SIGMAS = (0.0, 0.5, 1.0)


def measure_study_overhead(
    episodes: int = 300, *, workers: int | None = None, executor: str = "local", seed: int = 1
) -> dict[str, Any]:
    """Time the small study and its equivalent campaigns once each (see the module docstring).

    Returns
    -------
    dict
        ``episodes`` (per grid point), ``points``, ``workers``, ``executor``, ``study_wall_s``,
        ``campaigns_wall_s`` (the sum), ``campaign_wall_s`` (each) and ``ratio``
        (``study_wall_s / campaigns_wall_s``).
    """
    n_workers = workers or default_workers()
    base = BENCH_SPEC.format(seed=seed, episodes=episodes)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cspecs = []
        for i, s in enumerate(SIGMAS):
            p = root / f"campaign{i}.toml"
            p.write_text(base.replace("position_sigma = 0.5", f"position_sigma = {s!r}"))
            cspecs.append(p)
        study = root / "study.toml"
        head, noise = base.split("[noise]")
        study.write_text(
            head.replace("[campaign]", "[study]")
            + "[noise]"
            + noise
            + f'\n[[sweep]]\nkey = "noise.position_sigma"\nvalues = {list(SIGMAS)!r}\n'
        )
        t0 = time.perf_counter()
        run_study(study, root / "study", executor=executor, workers=n_workers, progress=False)
        study_wall = time.perf_counter() - t0
        walls = []
        for i, p in enumerate(cspecs):
            t0 = time.perf_counter()
            run_campaign(p, root / f"c{i}", executor=executor, workers=n_workers, progress=False)
            walls.append(time.perf_counter() - t0)
    return {
        "episodes": episodes,
        "points": len(SIGMAS),
        "workers": n_workers,
        "executor": executor,
        "study_wall_s": study_wall,
        "campaign_wall_s": walls,
        "campaigns_wall_s": sum(walls),
        "ratio": study_wall / sum(walls),
    }
