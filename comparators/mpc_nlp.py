"""The MPC's nonlinear program and its solvers (CasADi): the prediction rollout, the NLP
with its parameters, the SQP and IPOPT options, the warm start and the quiet qpOASES call.

:mod:`comparators.mpc` documents the model, the problem and the solvers; this module is the
CasADi side of it, so that the controller (:class:`comparators.mpc.MPC`) reads as the
per-step logic only.
"""

from __future__ import annotations

import copy
import ctypes
import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stdout
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Plan", "rollout"]

_NP = 9  # scalar parameters: x, y, psi, gx, gy, C_s, v, c, h


def rollout(
    state: np.ndarray, tau: np.ndarray, speed: float, c: float, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """The MPC's prediction model in numpy (exact heading, Simpson/RK4 position).

    Parameters
    ----------
    state : ndarray, shape (3,)
        ``(x, y, psi)`` at the start (m, m, rad).
    tau : ndarray, shape (N,)
        Held heading commands (rad).
    speed, c, step : float
        Speed (m/s), heading rate constant (1/s), step length (s).

    Returns
    -------
    positions : ndarray, shape (N + 1, 2)
        Predicted positions (m), the start included.
    headings : ndarray, shape (N + 1,)
        Predicted headings (rad).
    """
    a, am = math.exp(-c * step), math.exp(-0.5 * c * step)
    tau = np.asarray(tau, dtype=float)
    n = len(tau)
    psi = np.empty(n + 1)
    psi[0] = state[2]
    for k in range(n):  # the exact heading step, a scalar recursion
        psi[k + 1] = tau[k] + (psi[k] - tau[k]) * a
    pm = tau + (psi[:-1] - tau) * am
    ex = (np.cos(psi[:-1]) + 4.0 * np.cos(pm) + np.cos(psi[1:])) / 6.0
    ey = (np.sin(psi[:-1]) + 4.0 * np.sin(pm) + np.sin(psi[1:])) / 6.0
    pos = np.empty((n + 1, 2))
    pos[0] = state[:2]
    pos[1:, 0] = state[0] + np.cumsum(speed * step * ex)
    pos[1:, 1] = state[1] + np.cumsum(speed * step * ey)
    return pos, psi


@dataclass(frozen=True)
class Plan:
    """The result of one successful MPC solve (for inspection and tests).

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Prediction times from the solve (s).
    positions : ndarray, shape (N + 1, 2)
        Predicted rover positions (m).
    headings : ndarray, shape (N + 1,)
        Predicted headings (rad).
    tau : ndarray, shape (N,)
        Planned commands (rad).
    slack : ndarray, shape (N,)
        Separation slacks of steps 1..N (m^2).
    obstacles : ndarray, shape (N + 1, M, 2)
        Predicted obstacle positions (m).
    visible : ndarray of bool, shape (M,)
        Obstacles the constraints covered.
    safety_distance : float
        ``C_s`` (m).
    margins : ndarray, shape (M,)
        Inter-sample margins added to ``C_s^2`` (m^2).
    omega_max : float
        Turn-rate bound (rad/s, inf for none).
    step : float
        Prediction step (s).
    status : str
        IPOPT's return status.
    """

    t: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    tau: np.ndarray
    slack: np.ndarray
    obstacles: np.ndarray
    visible: np.ndarray
    safety_distance: float
    margins: np.ndarray
    omega_max: float
    step: float
    status: str


@dataclass
class Warm:
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


def formulate(tau: Any, slack: Any, p: Any, m: int, n: int, settings: dict[str, Any]) -> Any:
    """Cost and constraint vector ``g = [heading increments (N), separations (N M)]``.

    Written once for CasADi symbols of any kind (SX for the cached solver, MX/DM for the
    ``Opti`` reference of the benchmark), so that both solve the same problem.
    """
    import casadi as ca  # slow import: casadi

    x, y, psi, gx, gy, cs, v, c, h = (p[i] for i in range(_NP))
    a, am = ca.exp(-c * h), ca.exp(-0.5 * c * h)
    eps2 = settings["goal_eps"] ** 2
    cost = 0
    dpsi, sep = [], []
    px, py, ps, prev = x, y, psi, psi
    for k in range(n):
        pm = tau[k] + (ps - tau[k]) * am
        p1 = tau[k] + (ps - tau[k]) * a
        px = px + v * h * (ca.cos(ps) + 4 * ca.cos(pm) + ca.cos(p1)) / 6
        py = py + v * h * (ca.sin(ps) + 4 * ca.sin(pm) + ca.sin(p1)) / 6
        dpsi.append(p1 - ps)
        ps = p1
        t = (k + 1) * h
        for i in range(m):
            o = _NP + 4 * i  # obstacle i: x, y, vx, vy
            act = p[_NP + 4 * m + i]
            rad = cs + p[_NP + 5 * m + k * m + i]  # C_s + t_ki (m)
            dx = px - p[o] - p[o + 2] * t
            dy = py - p[o + 1] - p[o + 3] * t
            # inter-sample margin: a relative chord of length l between two samples outside
            # the circle of radius sqrt(C_s^2 + l^2 / 4) stays outside C_s
            chord = (v + ca.sqrt(p[o + 2] ** 2 + p[o + 3] ** 2)) * h
            margin = float(settings["intersample_margin"]) * chord**2 / 4
            # invisible obstacles (act = 0) give the inactive constraint 1 + s_k >= 0
            sep.append(act * (dx * dx + dy * dy - rad * rad - margin) + (1 - act) + slack[k])
        cost += ca.sqrt((px - gx) ** 2 + (py - gy) ** 2 + eps2)
        cost += settings["rate_weight"] * (tau[k] - prev) ** 2
        prev = tau[k]
    cost += settings["slack_weight"] * ca.sum1(slack)
    return cost, ca.vertcat(*dpsi, *sep)


UNAVOIDABLE_MARGIN = 1e-2
"""m^2 beyond ``slack_tol`` by which :func:`slack_unavoidable` wants the slack forced: far
above IPOPT's constraint violation tolerance (1e-4), so that no solver's plan can report a
slack within the tolerance there."""


def slack_unavoidable(p: np.ndarray, m: int, n: int, intersample: bool, tol: float) -> bool:
    """True when every plan needs a slack above ``tol`` (m^2) at some prediction step.

    The rover's predicted position after ``k`` steps is within ``k v h`` of its start (each
    Simpson step moves it by ``v h |e0 + 4 e_m + e1| / 6 <= v h``), so the separation
    constraint of :func:`formulate` at step ``k`` for a visible obstacle ``i`` forces
    ``s_k >= rad_ki^2 + margin_i - (|p_0 - p_oi(t_k)| + k v h)^2`` for every command
    sequence. If that exceeds ``tol`` by :data:`UNAVOIDABLE_MARGIN` for some ``k`` and ``i``,
    no solve can return a slack-free plan. ``p`` is the NLP's parameter vector.
    """
    x, y, _, _, _, cs, v, _, h = (float(p[i]) for i in range(_NP))
    est = np.asarray(p[_NP : _NP + 4 * m], dtype=float).reshape(m, 4)
    act = np.asarray(p[_NP + 4 * m : _NP + 5 * m], dtype=float) > 0.5
    tight = np.asarray(p[_NP + 5 * m : _NP + 5 * m + n * m], dtype=float).reshape(n, m)
    t = (np.arange(1, n + 1) * h)[:, None]
    dx = est[None, :, 0] + est[None, :, 2] * t - x
    dy = est[None, :, 1] + est[None, :, 3] * t - y
    reach = np.hypot(dx, dy) + v * t  # farthest the rover can be, per (k, i)
    chord = (v + np.hypot(est[:, 2], est[:, 3])) * h
    margin = (chord**2 / 4 if intersample else 0.0) * np.ones(m)
    forced = (cs + tight) ** 2 + margin[None, :] - reach**2
    return bool(np.any(act[None, :] & (forced > tol + UNAVOIDABLE_MARGIN)))


def _sqp_options(settings: dict[str, Any], max_iter: int) -> dict[str, Any]:
    """Options of CasADi's ``sqpmethod`` with the dense qpOASES QP solver (see the module
    docstring): exact Hessian of the Lagrangian with its eigenvalues clipped, L1-merit line
    search, no printing."""
    qp_opts: dict[str, Any] = {"error_on_fail": False}
    if settings["qpsol"] == "qpoases":
        qp_opts["printLevel"] = "none"
    qp_opts.update(settings["qpsol_options"])
    return {
        "print_time": False,
        "calc_lam_p": False,
        "qpsol": settings["qpsol"],
        "qpsol_options": qp_opts,
        "convexify_strategy": "eigen-clip",
        "max_iter": int(max_iter),
        "tol_pr": float(settings["sqp_tol"]),
        "tol_du": float(settings["sqp_tol"]),
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "error_on_fail": False,
    }


def _ipopt_options(settings: dict[str, Any], warm: bool) -> dict[str, Any]:
    """IPOPT's options: its defaults, quiet, the instance's limits; for a warm solve, the
    primal-dual warm start with small pushes off the bounds and a small initial barrier."""
    cold = {
        "print_time": False,
        # no sensitivities w.r.t. the parameters: unused, and at a parameter where the
        # obstacle speed is 0 the sqrt in the inter-sample margin has no gradient
        "calc_lam_p": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(settings["ipopt_max_iter"]),
        "ipopt.tol": float(settings["tol"]),
    }
    if not warm:
        return cold
    return {
        **cold,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-5,
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
        "ipopt.warm_start_slack_bound_push": 1e-6,
        "ipopt.warm_start_slack_bound_frac": 1e-6,
        "ipopt.warm_start_bound_frac": 1e-6,
    }


_DEVNULL: list[Any] = []  # [libc, fd of os.devnull, text file on it], opened on first use


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence standard output around qpOASES: it prints its licence banner when it allocates
    a solver, and its error messages ("Maximum number of working set recalculations
    performed") when a QP fails, whatever ``printLevel`` says (the level is process-global in
    qpOASES and every new solver resets it). That would corrupt the CLI's output. Both ways
    out are shut: file descriptor 1 (C ``stdout``) and Python's ``sys.stdout``, where CasADi's
    Python build sends its own output. Hand-written: no library covers a C library writing to
    the process's descriptor. Costs a few system calls per use."""
    if not _DEVNULL:
        null = os.open(os.devnull, os.O_WRONLY)
        _DEVNULL.extend([ctypes.CDLL(None), null, open(os.devnull, "w")])
    libc, null, text = _DEVNULL
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(null, 1)
    try:
        with redirect_stdout(text):
            yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)


class NLP:
    """The parametric NLP for ``M`` obstacles and its two solver objects (cold and warm)."""

    def __init__(self, m: int, n: int, settings: dict[str, Any]) -> None:
        import casadi as ca  # slow import: casadi

        self.m, self.n = m, n
        tau = ca.SX.sym("tau", n)
        slack = ca.SX.sym("slack", n)
        p = ca.SX.sym("p", _NP + 5 * m + n * m)
        cost, g = formulate(tau, slack, p, m, n, settings)
        nlp = {"x": ca.vertcat(tau, slack), "p": p, "f": cost, "g": g}
        self.n_x, self.n_g = 2 * n, n + n * m
        self.sqp = settings["solver"] == "sqp"
        self._nlp, self._settings = nlp, settings
        self._rescue: Any = None
        self._master: NLP | None = None
        self._blobs: tuple[str, str] | None = None
        if self.sqp:
            with quiet_stdout():
                self.cold = ca.nlpsol(
                    f"mpc_sqp_cold_{m}",
                    "sqpmethod",
                    nlp,
                    _sqp_options(settings, settings["max_iter"]),
                )
                self.warm = (
                    self.cold
                    if not settings["warm_start"]
                    else ca.nlpsol(
                        f"mpc_sqp_warm_{m}",
                        "sqpmethod",
                        nlp,
                        _sqp_options(settings, settings["warm_max_iter"]),
                    )
                )
            return
        self.cold = ca.nlpsol(f"mpc_cold_{m}", "ipopt", nlp, _ipopt_options(settings, False))
        self.warm = (
            self.cold
            if not settings["warm_start"]
            else ca.nlpsol(f"mpc_warm_{m}", "ipopt", nlp, _ipopt_options(settings, True))
        )

    def retries(self, solver: Any) -> list[tuple[Any, bool]]:
        """The solvers of the retry after ``solver`` failed, each with True if it starts from
        the failed solve's (warm) guess, False for the cold LOS guess.

        IPOPT: its cold object, unless the failed solve was already cold. SQP: IPOPT with
        the ``mpc`` (IPOPT) settings (built on first use), warm from the same guess when the
        failed solve was warm, then cold: an interior-point solve does not depend on an
        active-set guess, and it is the reference the SQP is tested against.
        """
        if not self.sqp:
            return [] if solver is self.cold else [(self.cold, False)]
        warm, cold = self.ipopt()
        return [(cold, False)] if solver is self.cold else [(warm, True), (cold, False)]

    def for_episode(self) -> NLP:
        """This NLP with SQP solver objects of its own, for one episode.

        qpOASES hot-starts every QP from the last one its solver object solved, and CasADi
        offers no way to switch that off; with the objects shared by a batch, an episode's
        QPs started from another episode's (its numbers then depended on the batch, by up to
        4.4e-13 rad over 700 s, measured). Each episode gets copies (``Function.serialize``,
        then ``deserialize``, cheaper than building one), so that
        its numbers are the same in any batch. IPOPT keeps no state between solves (its
        numbers do not depend on the batch): its objects are shared.
        """
        if not self.sqp:
            return self
        import casadi as ca  # slow import: casadi

        if self._blobs is None:
            self._blobs = (self.cold.serialize(), self.warm.serialize())
        twin = copy.copy(self)
        twin._master = self
        with quiet_stdout():
            twin.cold = ca.Function.deserialize(self._blobs[0])
            twin.warm = (
                twin.cold if self.warm is self.cold else ca.Function.deserialize(self._blobs[1])
            )
        return twin

    def ipopt(self) -> tuple[Any, Any]:
        """IPOPT's warm and cold solver objects on this NLP (the SQP's retry and its slack
        steps; built on first use, with the ``mpc`` (IPOPT) settings)."""
        if self._master is not None:
            return self._master.ipopt()
        if self._rescue is None:
            import casadi as ca  # slow import: casadi

            mu = {"ipopt.mu_strategy": self._settings.get("rescue_mu_strategy", "monotone")}
            self._rescue = (
                ca.nlpsol(
                    f"mpc_rescue_warm_{self.m}",
                    "ipopt",
                    self._nlp,
                    {**_ipopt_options(self._settings, True), **mu},
                ),
                ca.nlpsol(
                    f"mpc_rescue_cold_{self.m}",
                    "ipopt",
                    self._nlp,
                    {**_ipopt_options(self._settings, False), **mu},
                ),
            )
        return self._rescue
