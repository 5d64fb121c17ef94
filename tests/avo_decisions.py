"""Test helper: AVO's per-step decisions in closed loop, and the inputs that produced them.

:func:`record` runs ``simulate`` with an :class:`~avo_verify.adaptive_vo.AdaptiveVO` whose
every call of the compiled decision ``decide_batch`` is recorded: its inputs (so that another
build of the kernel can be fed the very same states, :func:`replay`) and its outputs (mode,
side, desired heading, the circle), plus the command ``tau`` of each step. The variants are
the registered ones and every non-default option of :class:`AdaptiveVOParams`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from avo_verify import adaptive_vo, risk
from avo_verify.adaptive_vo import AdaptiveVO, AdaptiveVOParams, paper_variant, uncertainty_aware
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import Batch, simulate

_DEFAULT = AdaptiveVOParams()


def variants() -> dict[str, Callable[[], AdaptiveVO]]:
    """``avo``, ``avo-paper``, ``avo-ua`` and ``avo`` with each non-default option."""
    out: dict[str, Callable[[], AdaptiveVO]] = {
        "avo": AdaptiveVO,
        "avo-paper": paper_variant,
        "avo-ua": uncertainty_aware,
    }
    for name, allowed in adaptive_vo._CHOICES.items():
        for value in allowed:
            if value != getattr(_DEFAULT, name):
                params = replace(_DEFAULT, **{name: value})
                out[f"{name}={value}"] = lambda p=params: AdaptiveVO(p)
    out["hold_side=False"] = lambda: AdaptiveVO(replace(_DEFAULT, hold_side=False))
    return out


INPUTS, OUTPUTS = adaptive_vo.DECISION_INPUTS, adaptive_vo.DECISION_OUTPUTS

NOISE = NoiseConfig(position_sigma=0.5, detection_probability=0.9, accel_sigma=0.01)


def record(batch: Batch, factory: Callable[[], AdaptiveVO], noisy: bool = False) -> dict[str, Any]:
    """Run ``batch`` closed loop and return ``{"calls": [(inputs, outputs)], "tau": (B, T)}``.

    ``noisy``: through :data:`NOISE` (seed 7), so that ``avo-ua``'s margins are non-zero.
    """
    calls: list[tuple[tuple[Any, ...], dict[str, np.ndarray]]] = []
    kernel = adaptive_vo.decide_batch

    def spy(ins: tuple[Any, ...], outs: tuple[np.ndarray, ...]) -> None:
        kernel(ins, outs)
        kept = tuple(np.copy(a) if isinstance(a, np.ndarray) else a for a in ins)
        calls.append((kept, {k: np.copy(a) for k, a in zip(OUTPUTS, outs, strict=True)}))

    adaptive_vo.decide_batch = spy
    try:
        sensor = NoisySensor(NOISE, seed=7) if noisy else None
        res = simulate(batch, factory(), sensor=sensor, record=True)
    finally:
        adaptive_vo.decide_batch = kernel
    assert res.trajectory is not None
    return {"calls": calls, "tau": res.trajectory.tau, "mode": res.trajectory.mode}


def _unset(a: np.ndarray) -> np.ndarray:
    """A buffer like ``a`` as :meth:`AdaptiveVO.act` hands it over (NaN, False; -7 for the
    integers, which the kernel always writes)."""
    if a.dtype == np.bool_:
        return np.zeros_like(a)
    return np.full_like(a, np.nan if a.dtype.kind == "f" else -7)


def replay(
    calls: list[tuple[tuple[Any, ...], dict[str, np.ndarray]]], decide: Callable[..., None]
) -> list[dict[str, np.ndarray]]:
    """The outputs of ``decide`` (a build of ``decide_batch``) on each recorded input."""
    out = []
    for ins, outs in calls:
        fresh = {k: _unset(a) for k, a in outs.items()}
        decide(ins, tuple(fresh[k] for k in OUTPUTS))
        out.append(fresh)
    return out


def first_difference(a: list[dict[str, np.ndarray]], b: list[dict[str, np.ndarray]]) -> str | None:
    """Where two lists of outputs first differ (NaN equals NaN), or None."""
    if len(a) != len(b):
        return f"{len(a)} calls vs {len(b)}"
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        for name in OUTPUTS:
            if not np.array_equal(x[name], y[name], equal_nan=True):
                return f"call {k}, {name}: {x[name]!r} vs {y[name]!r}"
    return None


# every compiled function the decision reaches, by the module whose globals name it
_COMPILED = {
    adaptive_vo: (
        "_circle_one",
        "_los_axis",
        "_cpa_point",
        "_worst_dcpa",
        "wrap_angle_xy",
        "cpa_xy",
        "index_scalar",
        "los_angle",
    ),
    risk: ("membership_scalar",),
}


def decide_interpreted(ins: tuple[Any, ...], outs: tuple[np.ndarray, ...]) -> None:
    """``decide_batch`` run by the Python interpreter: ``decide_one``'s source and that of
    every compiled function it reaches (their ``py_func``), row by row; the reference build
    the compiled ones are held bit-equal to."""
    saved = {(m, n): getattr(m, n) for m, names in _COMPILED.items() for n in names}
    for (m, n), f in saved.items():
        setattr(m, n, f.py_func)
    try:
        scratch = np.empty((4, ins[3].shape[1]))
        with np.errstate(all="ignore"):  # the kernels' error model: inf and NaN, no warning
            for b in range(ins[0].shape[0]):
                adaptive_vo.decide_one.py_func(b, ins, outs, scratch)
    finally:
        for (m, n), f in saved.items():
            setattr(m, n, f)
