"""A batched sampled-heading avoidance policy: the kind of controller a user brings to the gate.

At every step, for each of ``n_headings`` candidate headings around the line of sight (LOS) to
the waypoint, the policy predicts every visible obstacle's closest point of approach (CPA)
within ``horizon`` seconds, assuming the rover holds that heading at its constant speed and
the obstacle keeps its estimated velocity. It takes the candidate nearest the LOS whose
predicted clearance (smallest centre distance at the CPAs) is at least
``C_s + margin``; when none is, the candidate with the largest clearance. Relative motion
uses the convention of ``avo_verify.geometry.cpa``: ``D = p_o - p_r``, ``V = v_o - v_r``,
``TCPA = -(D . V) / |V|^2`` clipped to ``[0, horizon]``.

Units: m, s, rad, m/s. The command is moved to the branch nearest the current heading
(``psi`` is a real number, not an angle modulo 2 pi).
"""

from __future__ import annotations

import math

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation


class Policy:
    """Sampled-heading collision avoidance, batched over episodes (the Controller protocol).

    Parameters
    ----------
    n_headings : int
        Candidate headings, evenly spread over the full circle around the LOS.
    horizon : float
        Look-ahead of the CPA prediction (s).
    margin : float
        Clearance wanted beyond the safety distance ``C_s`` (m).
    """

    name = "my-controller"

    def __init__(self, n_headings: int = 72, horizon: float = 600.0, margin: float = 1.5) -> None:
        self.n_headings = int(n_headings)
        self.horizon = float(horizon)
        self.margin = float(margin)
        k = np.arange(self.n_headings)
        offsets = (k - self.n_headings // 2) * (2.0 * math.pi / self.n_headings)
        # nearest the LOS first; ties (+/- the same angle) prefer turning right (negative)
        self._offsets = offsets[np.lexsort((offsets, np.abs(offsets)))]

    def reset(self, n_episodes: int, seed: int | None = None) -> None:
        """Stateless: nothing to reset."""

    def describe(self) -> dict:
        """Parameters recorded with every run."""
        return {
            "method": self.name,
            "n_headings": self.n_headings,
            "horizon_s": self.horizon,
            "margin_m": self.margin,
        }

    def act(self, obs: Observation) -> ControlOutput:
        """Heading commands ``tau`` (rad) for every episode of the batch."""
        x, y, psi = obs.rover[:, 0], obs.rover[:, 1], obs.rover[:, 2]
        los = np.arctan2(obs.goal[:, 1] - y, obs.goal[:, 0] - x)
        cand = los[:, None] + self._offsets[None, :]  # (B, K)
        vr = obs.speed[:, None, None] * np.stack([np.cos(cand), np.sin(cand)], axis=-1)
        est = np.nan_to_num(obs.obstacles)  # (B, M, 4); invisible rows are masked below
        d = est[:, None, :, :2] - obs.rover[:, None, None, :2]  # (B, 1, M, 2)
        v = est[:, None, :, 2:] - vr[:, :, None, :]  # (B, K, M, 2)
        vv = np.einsum("bkmi,bkmi->bkm", v, v)
        dv = np.einsum("bkmi,bkmi->bkm", np.broadcast_to(d, v.shape), v)
        tcpa = np.clip(np.where(vv > 0.0, -dv / np.where(vv > 0.0, vv, 1.0), 0.0), 0.0,
                       self.horizon)  # fmt: skip
        dcpa = np.linalg.norm(d + v * tcpa[..., None], axis=-1)  # (B, K, M)
        dcpa = np.where(obs.visible[:, None, :], dcpa, np.inf)
        clearance = dcpa.min(axis=-1) if dcpa.shape[-1] else np.full(cand.shape, np.inf)
        need = (obs.safety_distance + self.margin)[:, None]
        ok = clearance >= need
        choice = np.where(ok.any(axis=1), ok.argmax(axis=1), clearance.argmax(axis=1))
        rows = np.arange(cand.shape[0])
        target = cand[rows, choice]
        tau = psi + np.mod(target - psi + np.pi, 2.0 * np.pi) - np.pi
        mode = np.where(self._offsets[choice] != 0.0, MODE_AVOID, MODE_TARGET).astype(np.int8)
        return ControlOutput(tau=tau, mode=mode)
