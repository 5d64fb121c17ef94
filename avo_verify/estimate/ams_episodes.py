"""Episodes of the simulator as a splitting system (:mod:`.ams`), in the fused loop.

A replica is one episode of a fused controller (AVO and its variants, VO, straight) behind
a :class:`~avo_verify.sensing.NoisySensor`. Its complete state (rover, true obstacles, the
track bank's means and covariances, the controller's memory, the metrics) is a row of an
:class:`avo_verify.fused.FusedState`; its sensor noise is drawn by its own generator, in
blocks of :data:`STRIDE` steps. At every block start the row and the generator are saved
(a snapshot); a copy at step ``s`` restores the last snapshot at or before ``s`` and replays
the parent's own draws up to ``s`` (at most ``STRIDE - 1`` steps, counted in the cost), then
continues with a fresh generator. The replay reproduces the parent's score path bit for bit
(a test).

Scores (failure: ``xi > 0``; ``r`` the property's robustness so far, the running minimum
over obstacles of separation minus the threshold, ``C_s`` for ``min_separation``, the radii
for ``no_collision``):

- ``separation``: ``xi = -r`` (already a running maximum);
- ``predicted``: ``xi = -r`` once ``r < 0``, else ``-r / (1 + exp(-r_cpa / L))`` with
  ``r_cpa`` the closest approach of the straight-line extrapolation of the true rover
  (heading, speed) and obstacles over the rest of the episode minus the threshold, and
  ``L`` = :data:`PREDICT_SCALE`; its running maximum. For ``r > 0`` it lies in ``(-r, 0)``:
  near 0 when the extrapolation collides, near ``-r`` when it passes wide; the failure set
  is still exactly ``xi > 0``. (A first form, ``-(r + max(min(r, r_cpa), 0)) / 2``, was a
  monotone function of ``r`` whenever the extrapolation collided, as on a head-on course,
  and gave the same levels as ``separation`` there.)

The other controllers run step by step in Python (:func:`avo_verify.simulator.simulate`);
their copies are not implemented here (``auto`` does not pick ``ams`` for them).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..advance import LoopArrays, new_metrics, rover_params
from ..campaign import MAX_PERTURB_ATTEMPTS, PerturbConfig, perturbed_by
from ..controller import ControllerError
from ..fused import FusedState, fused_law, fused_state, fused_steps
from ..registry import load_controller
from ..scenario import Scenario
from ..sensing import DRAWS_PER_OBSTACLE, NoiseConfig, NoisySensor
from ..simulator import Batch
from .ams import Replica

__all__ = ["SCORES", "STRIDE", "EpisodeSystem", "fused_applies"]

STRIDE = 32
"""Steps per block of draws and between snapshots."""
SCORES = ("separation", "predicted")
PREDICT_SCALE = 0.5
"""``L`` of the ``predicted`` score (m): how fast its weight moves with ``r_cpa``."""
AMS_PROPERTIES = ("min_separation", "no_collision")


def fused_applies(method: str) -> bool:
    """Whether ``method``'s episodes run in the fused loop (so AMS can copy them)."""
    return fused_law(load_controller(method)) is not None


@dataclass
class _Snap:
    step: int
    fs: FusedState
    row: int
    gen: np.random.Generator


@dataclass
class _Handle:
    snaps: list[_Snap]
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass
class EpisodeSystem:
    """The episodes of one method, scenario, noise and perturbation (module docstring).

    Parameters
    ----------
    scenario : Scenario
    method : str
    noise : NoiseConfig
        Must not be perfect.
    perturb : PerturbConfig
        Drawn for every fresh replica as a campaign does (rejected draws are drawn again:
        the probability is that of the campaign's accepted perturbations).
    property : str
        ``min_separation`` or ``no_collision``.
    score : str
        One of :data:`SCORES`.
    """

    scenario: Scenario
    method: str
    noise: NoiseConfig
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    property: str = "min_separation"
    score: str = "predicted"
    simulated_steps: int = 0
    fresh_steps: int = 0
    fresh_runs: int = 0

    def __post_init__(self) -> None:
        if self.property not in AMS_PROPERTIES:
            raise ValueError(f"ams estimates {', '.join(AMS_PROPERTIES)}, not {self.property!r}")
        if self.score not in SCORES:
            raise ValueError(f"score must be one of {', '.join(SCORES)}, got {self.score!r}")
        self._law = fused_law(load_controller(self.method))
        if self._law is None:
            raise ValueError(f"{self.method!r} does not run in the fused loop")
        self._m = self.scenario.n_obstacles

    # --- building ------------------------------------------------------------------------
    def _scenario(self, key: tuple[int, ...]) -> Scenario:
        if self.perturb.is_zero:
            return self.scenario
        rng = np.random.default_rng(np.random.SeedSequence([*key, 1]))
        for _ in range(MAX_PERTURB_ATTEMPTS):
            s = perturbed_by(self.scenario, self.perturb, rng.standard_normal(5 + 4 * self._m))
            if s is not None:
                return s
        raise ValueError(f"{MAX_PERTURB_ATTEMPTS} perturbations in a row rejected")

    def _start(self, scenarios: list[Scenario]) -> FusedState:
        batch = Batch.from_scenarios(scenarios)
        b, m = batch.size, batch.n_obstacles
        sensor = NoisySensor(self.noise, inputs=np.zeros((b, 1, m, DRAWS_PER_OBSTACLE)))
        sensor.reset(batch, None)
        feed = sensor.fused_feed()
        assert feed is not None
        state = batch.rover0.astype(float).copy()
        obstacles = batch.obstacles0.astype(float).copy()
        dist_goal0 = np.hypot(*(batch.goal - state[:, :2]).T)
        metrics, active = new_metrics(state, obstacles, dist_goal0, batch.goal_radius)
        run = LoopArrays(state, obstacles, active, ~active, rover_params(batch), metrics)
        fs = fused_state(batch, feed, run)
        radius = batch.rover_radius[:, None] + batch.obstacle_radii
        thr = np.broadcast_to(batch.safety_distance[:, None], radius.shape)
        fs.arrays["threshold"] = np.ascontiguousarray(
            thr if self.property == "min_separation" else radius
        )
        fs.arrays["n_steps_true"] = fs.arrays["n_steps"].copy()
        fs.arrays["step"] = np.zeros(b, dtype=np.int64)
        return fs

    # --- the score -----------------------------------------------------------------------
    def _xi(self, fs: FusedState) -> np.ndarray:
        a = fs.arrays
        thr = a["threshold"]
        if self._m == 0:
            return np.full(fs.size, -np.inf)
        r = (a["m_0"] - thr).min(axis=1)
        if self.score == "separation":
            return -r
        st, ob = a["state"], a["obstacles"]
        vx, vy = a["speed"] * np.cos(st[:, 2]), a["speed"] * np.sin(st[:, 2])
        dx, dy = ob[..., 0] - st[:, None, 0], ob[..., 1] - st[:, None, 1]
        wx, wy = ob[..., 2] - vx[:, None], ob[..., 3] - vy[:, None]
        w2 = wx * wx + wy * wy
        horizon = ((a["n_steps_true"] - a["step"]) * fs.dt)[:, None]
        t = np.where(w2 > 0, -(dx * wx + dy * wy) / np.where(w2 > 0, w2, 1.0), 0.0)
        t = np.clip(t, 0.0, horizon)
        r_cpa = np.min(np.hypot(dx + wx * t, dy + wy * t) - thr, axis=1)
        g = 0.5 * (1.0 + np.tanh(r_cpa / (2.0 * PREDICT_SCALE)))  # the logistic, no overflow
        return np.where(r < 0.0, -r, -r * g)

    # --- running -------------------------------------------------------------------------
    def _run(
        self,
        fs: FusedState,
        paths: list[np.ndarray],
        gens: list[np.random.Generator],
        limit: np.ndarray | None,
        snap: bool,
    ) -> list[list[_Snap]]:
        """Advance every row of ``fs`` (rows at their own steps ``fs.arrays["step"]``) until
        its end, a failure, or ``limit`` steps more; ``paths[b]`` is extended in place (a new
        array is stored). Returns each row's snapshots when ``snap``."""
        a = fs.arrays
        b_n, m = fs.size, self._m
        start = a["step"].copy()
        kk0 = 0 if not start.any() else 1
        if kk0 == 1 and (start == 0).any():
            raise ValueError("rows at step 0 run apart from resumed rows")
        remaining = a["n_steps_true"] - start
        if limit is not None:
            remaining = np.minimum(remaining, limit)
        a["n_steps"][:] = remaining + kk0
        a["active"] &= remaining > 0
        sep0, ttg_nan = a["m_1"].copy(), np.isnan(a["m_10"])
        steps0 = a["m_9"].copy()
        n_max = int(remaining.max(initial=0))
        cols = np.full((b_n, n_max), np.nan)
        last = np.array([p[-1] for p in paths])
        snaps: list[list[_Snap]] = [[] for _ in range(b_n)]
        buf = np.zeros((b_n, STRIDE, m, DRAWS_PER_OBSTACLE))
        if snap:  # every row at its start, ended or not (a copy may be taken there)
            keep = fs.rows(np.arange(b_n))
            for b in range(b_n):
                snaps[b].append(_Snap(int(start[b]), keep, b, copy.deepcopy(gens[b])))
        for j in range(n_max):
            act = a["active"].copy()
            if not act.any():
                break
            if j % STRIDE == 0:
                rows = np.flatnonzero(act)
                if snap and rows.size and j > 0:
                    keep = fs.rows(rows)
                    for r_i, b in enumerate(rows):
                        snaps[b].append(_Snap(int(start[b] + j), keep, r_i, copy.deepcopy(gens[b])))
                for b in rows:
                    buf[b] = gens[b].standard_normal((STRIDE, m, DRAWS_PER_OBSTACLE))
            assert self._law is not None  # replicas exist only for fused controllers
            _, status, bad = fused_steps(
                fs, self._law, kk0 + j, kk0 + j + 1, buf[:, j % STRIDE : j % STRIDE + 1]
            )
            if status == 2:
                raise ControllerError(
                    f"controller {self.method!r} returned a non-finite tau for episode {bad}"
                )
            a["step"][act] += 1
            last = np.where(act, np.maximum(last, self._xi(fs)), last)
            cols[:, j] = np.where(act, last, np.nan)
            a["active"] &= last <= 0.0  # a failure ends the replica
        # real times, the true end and the active flag (see fused_steps)
        shift = (start - kk0) * fs.dt
        moved = a["m_1"] < sep0
        a["m_2"][moved] += shift[moved]
        done = ttg_nan & ~np.isnan(a["m_10"])
        a["m_10"][done] += shift[done]
        a["n_steps"][:] = a["n_steps_true"]
        a["active"][:] = ~a["reached"] & (a["step"] < a["n_steps_true"]) & (last <= 0.0)
        ran = a["m_9"] - steps0
        self.simulated_steps += int(ran.sum())
        for b in range(b_n):
            paths[b] = np.concatenate([paths[b], cols[b, : int(ran[b])]])
        return snaps

    def fresh(self, keys: list[tuple[int, ...]]) -> list[Replica]:
        fs = self._start([self._scenario(k) for k in keys])
        paths = [np.array([v]) for v in self._xi(fs)]
        gens = [np.random.default_rng(np.random.SeedSequence(list(k))) for k in keys]
        snaps = self._run(fs, paths, gens, None, snap=True)
        self.fresh_runs += len(keys)
        self.fresh_steps += sum(len(p) - 1 for p in paths)
        return [
            Replica(p, _Handle(s, {"min_separation": float(fs.arrays["m_1"][b])}))
            for b, (p, s) in enumerate(zip(paths, snaps, strict=True))
        ]

    def clone(
        self, parents: list[Replica], steps: list[int], keys: list[tuple[int, ...]]
    ) -> list[Replica]:
        # restore each parent's last snapshot at or before its step, replay to the step
        chosen = []
        for par, s in zip(parents, steps, strict=True):
            snaps = par.handle.snaps
            i = max(j for j, sn in enumerate(snaps) if sn.step <= s)
            chosen.append(snaps[i])
        fs = FusedState.concat([sn.fs.rows(np.array([sn.row])) for sn in chosen])
        paths = [par.path[: sn.step + 1] for par, sn in zip(parents, chosen, strict=True)]
        gens = [copy.deepcopy(sn.gen) for sn in chosen]
        need = np.array([s - sn.step for s, sn in zip(steps, chosen, strict=True)])
        fs, _ = self._split_run(fs, paths, gens, need, snap=False)
        # fresh noise from the copy's step on
        new_gens = [np.random.default_rng(np.random.SeedSequence(list(k))) for k in keys]
        fs, snaps = self._split_run(fs, paths, new_gens, None, snap=True)
        return [
            Replica(paths[b], _Handle(snaps[b], {"min_separation": float(fs.arrays["m_1"][b])}))
            for b in range(len(parents))
        ]

    def _split_run(
        self,
        fs: FusedState,
        paths: list[np.ndarray],
        gens: list[np.random.Generator],
        limit: np.ndarray | None,
        snap: bool,
    ) -> tuple[FusedState, list[list[_Snap]]]:
        """:meth:`_run` on the rows at step 0 and the resumed rows apart (their first kernel
        step differs); the rows come back in their order, ``paths`` is updated in place."""
        at0 = fs.arrays["step"] == 0
        parts, where = [], []
        snaps: list[list[_Snap]] = [[] for _ in range(fs.size)]
        for mask in (~at0, at0):
            idx = np.flatnonzero(mask)
            if not idx.size:
                continue
            sub = fs.rows(idx)
            p = [paths[i] for i in idx]
            lim = None if limit is None else limit[idx]
            got = self._run(sub, p, [gens[i] for i in idx], lim, snap)
            for pos, i in enumerate(idx):
                paths[i], snaps[i] = p[pos], got[pos]
            parts.append(sub)
            where.append(idx)
        merged = FusedState.concat(parts)
        inverse = np.argsort(np.concatenate(where), kind="stable")
        return merged.rows(inverse), snaps
