"""CBF-QP: a high-order control barrier function safety filter over the LOS law, batched.

Barrier and its derivatives
---------------------------
For each visible obstacle ``i`` with estimate ``(p_o, v_o)`` (constant velocity), the barrier is
``h = |r|^2 - C_s^2`` with ``r = p - p_o`` (m^2). With the rover model ``p' = v e(psi)``,
``psi' = c (tau - psi)``, ``e = (cos psi, sin psi)``, ``e_perp = (-sin psi, cos psi)`` and
``w = v e(psi) - v_o`` (m/s)::

    h'  = 2 r . w                                              (m^2/s)
    h'' = 2 |w|^2 + 2 v (r . e_perp) c (tau - psi)             (m^2/s^2)

``h`` has relative degree 2 in ``tau``, so the filter enforces the exponential (high-order)
CBF condition ``psi_2 = h'' + (a1 + a2) h' + a1 a2 h >= -s_i`` with class-K gains ``a1``,
``a2`` (1/s) and a slack ``s_i >= 0`` (m^2/s^2) per obstacle. The condition is affine in
``tau``: ``A_i tau + B_i + s_i >= 0`` with ``A_i = 2 c v (r . e_perp)`` and
``B_i = 2 |w|^2 - A_i psi + (a1 + a2) h' + a1 a2 h``. It keeps ``h >= 0`` forward invariant
when ``psi_1 = h' + a1 h >= 0`` holds at the start and no slack is used (continuous time; the
command is held over a step of ``dt``, which is short against ``1 / a1`` and ``1 / a2``).

The QP (one per episode and step)::

    minimise    (tau - tau_nom)^2 + slack_weight * sum_i s_i
    subject to  A_i tau + B_i + s_i >= 0,   s_i >= 0          (visible obstacles)
                psi - d_max <= tau <= psi + d_max

The slack enters linearly (an exact L1 penalty): it stays zero whenever the constraints can be
met at a marginal cost below ``slack_weight``, i.e. whenever meeting them needs a change of
``tau`` smaller than ``slack_weight |A_i| / 2`` (rad). ``d_max = min(tau_range, omega_max / c)``
(rad) bounds the command to headings within ``tau_range`` of the current one and keeps the
heading rate ``c |tau - psi|`` inside the turn-rate bound, where the CBF's model of ``psi'``
holds (the plant saturates beyond it).

Nominal input: the LOS law of eq. (8), :class:`avo_verify.guidance.HeadingLaw` with the
``psi_d' / c`` feed-forward (the ``straight`` baseline's command), unwrapped near the heading.

Where the filter loses authority, and the remedy
------------------------------------------------
The ``tau`` coefficient ``A_i = 2 c v (p - p_o) . e_perp(psi)`` is zero when the heading points
along the line to the obstacle (head-on, overtaking, or straight away from it). There the
condition does not depend on ``tau`` at all: the filter cannot steer, only the slack can satisfy
it, and the rover holds its nominal course into the obstacle. This is the CBF-QP's known
undesirable equilibrium (Reis, Aguiar, Silvestre, "Control barrier function-based quadratic
programs introduce undesirable asymptotically stable equilibria", IEEE L-CSS 2021) and the
deadlock of Grover, Liu, Sycara ("Deadlock analysis and resolution for multi-robot systems",
WAFR 2020), whose remedy is a perturbation of the nominal input when the deadlock is detected.

``cbf-naive`` (``deadlock_bias=0``) is the filter without remedy. In both exactly aligned
built-ins it holds its course on slack until contact and collides: ``head-on`` (minimum
separation 7e-18 m, 150 slack steps; the obstacle's lateral velocity of 3.4e-18 m/s from
``sin(pi)`` in floating point does not break the deadlock) and ``overtaking``. Members of the
``head-on`` family start 1e-15 m off the line (trigonometric round-off of their start point),
and there the naive filter does escape after about 5 slack steps: whether it deadlocks depends
on round-off, which is why the remedy is the default.

``cbf`` (default) perturbs the nominal heading before the QP, braking-free (the speed is
constant anyway): when a visible obstacle is ahead (``(p_o - p) . e(psi) > 0``), within
``deadlock_angle`` of the heading (``|sin| < sin(deadlock_angle)``, default 0.1 rad), and the
HOCBF condition is violated at ``tau = psi`` (the filter would have to act), the nominal is
rotated by ``deadlock_bias`` (default 0.3 rad) away from the obstacle's side, to the right on an
exact tie (starboard, COLREG rule 14). Once the heading is off the line, ``A_i`` is no longer
zero and the filter steers. Off the line nothing changes, so the filter is the same QP
whenever no obstacle is nearly aligned. Measured: it keeps ``C_s`` in ``head-on`` and
``overtaking`` (docs/uncertainty-study.md). Near the line ``|A_i|`` is small and the filter
needs large heading changes, which the box ``d_max`` and the slack weight cap.

Solver
------
The QP is written once in cvxpy with ``cp.Parameter`` s (DPP; checked at construction) and
canonicalised once for Clarabel (``problem.get_problem_data(cp.CLARABEL, enforce_dpp=True)``).
cvxpy's per-solve overhead (~1 ms) exceeds the whole budget of a step, so the parametric map
from the parameter vector to Clarabel's data ``(P, q, A, b)``, which is affine, is read off
cvxpy's canonical program once, by applying unit parameter vectors with
``ParamConeProg.apply_parameters``, and stored as dense matrices on a fixed sparsity pattern.
Each step multiplies that map by the new parameter vector and hands the values to a Clarabel
solver kept per episode (``DefaultSolver.update``, no re-allocation). The result is the
solution of the cvxpy problem: :meth:`CBFQP.solve_reference` solves the same instance with
``problem.solve(solver=cp.CLARABEL)`` and the tests compare the two. A status other than
``Solved`` / ``AlmostSolved`` is a solver failure: counted (``solver_failed``) and the nominal
input applied instead (``fallback``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.geometry import unwrap_near, wrap_angle
from avo_verify.guidance import HeadingLaw, los_heading

__all__ = [
    "CBFQP",
    "QPData",
    "brake_first",
    "braking_acceleration",
    "deadlock_perturbation",
    "hocbf_terms",
    "naive",
    "no_brake",
]

_OK_STATUS = ("Solved", "AlmostSolved")


def hocbf_terms(
    rover: np.ndarray,
    obstacles: np.ndarray,
    speed: np.ndarray | float,
    c: np.ndarray | float,
    safety_distance: np.ndarray | float,
    a1: float,
    a2: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of the HOCBF condition ``A tau + B >= 0`` (without slack).

    Parameters
    ----------
    rover : ndarray, shape (..., 3)
        Rover states ``(x, y, psi)`` (m, m, rad).
    obstacles : ndarray, shape (..., M, 4)
        Obstacle estimates ``(x, y, vx, vy)`` (m, m/s).
    speed, c, safety_distance : ndarray, shape (...), or float
        Rover speed (m/s), heading rate constant (1/s), safety distance ``C_s`` (m).
    a1, a2 : float
        Class-K gains (1/s).

    Returns
    -------
    A : ndarray, shape (..., M)
        ``2 c v (p - p_o) . e_perp(psi)`` (m^2/s^2 per rad).
    B : ndarray, shape (..., M)
        ``2 |w|^2 - A psi + (a1 + a2) h' + a1 a2 h`` (m^2/s^2).
    """
    rover = np.asarray(rover, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float)
    v = np.asarray(speed, dtype=float)[..., None]
    cc = np.asarray(c, dtype=float)[..., None]
    cs = np.asarray(safety_distance, dtype=float)[..., None]
    psi = rover[..., 2][..., None]
    cos, sin = np.cos(psi), np.sin(psi)
    rx = rover[..., 0][..., None] - obstacles[..., 0]
    ry = rover[..., 1][..., None] - obstacles[..., 1]
    wx = v * cos - obstacles[..., 2]
    wy = v * sin - obstacles[..., 3]
    h = rx * rx + ry * ry - cs * cs
    hd = 2.0 * (rx * wx + ry * wy)
    A = 2.0 * cc * v * (-rx * sin + ry * cos)
    B = 2.0 * (wx * wx + wy * wy) - A * psi + (a1 + a2) * hd + a1 * a2 * h
    return A, B


def braking_acceleration(
    rover: np.ndarray,
    obstacles: np.ndarray,
    visible: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    tau: np.ndarray,
    speed: np.ndarray,
    cruise: np.ndarray,
    accel_max: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The braking rover's acceleration from the HOCBF, before the heading QP.

    With ``v' = a`` the barrier's second derivative gains ``2 (r . e) a``, so the condition at
    the nominal heading is ``D_i a + A_i tau + B_i >= 0`` with ``D_i = 2 (p - p_o) . e(psi)``
    (m^2/s^2 per m/s^2), affine in ``a``. An obstacle ahead (``D_i < 0``) bounds ``a`` from
    above; the result is the nominal acceleration towards the cruise speed,
    ``clip((cruise - v) / dt, -accel_max, accel_max)``, lowered to the tightest of those bounds
    and clipped to ``[-accel_max, accel_max]``. Lower bounds (an obstacle behind, which
    would ask the rover to speed up) are not enforced: the heading QP handles them.

    Parameters
    ----------
    rover, obstacles, visible : ndarray
        As in :func:`hocbf_terms`; ``visible`` (B, M).
    A, B : ndarray, shape (B, M)
        :func:`hocbf_terms`' coefficients.
    tau : ndarray, shape (B,)
        The nominal heading command (rad).
    speed, cruise, accel_max : ndarray, shape (B,)
        Current and cruise speed (m/s), acceleration bound (m/s^2).
    dt : float
        Step (s).

    Returns
    -------
    a : ndarray, shape (B,)
        Acceleration (m/s^2).
    D : ndarray, shape (B, M)
        ``2 (p - p_o) . e(psi)`` (0 for obstacles not visible).
    """
    psi = rover[:, 2][:, None]
    rx = rover[:, 0][:, None] - obstacles[..., 0]
    ry = rover[:, 1][:, None] - obstacles[..., 1]
    D = np.where(visible, 2.0 * (rx * np.cos(psi) + ry * np.sin(psi)), 0.0)
    slack = np.where(visible, A * tau[:, None] + B, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        upper = np.where(D < 0.0, slack / -D, np.inf)
    a = np.clip((cruise - speed) / dt, -accel_max, accel_max)
    a = np.minimum(a, upper.min(axis=1, initial=np.inf))
    return np.clip(a, -accel_max, accel_max), D


def deadlock_perturbation(
    rover: np.ndarray,
    obstacles: np.ndarray,
    visible: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    angle: float,
    bias: float,
) -> np.ndarray:
    """The heading perturbation of the nominal input that breaks the aligned deadlock.

    Parameters
    ----------
    rover : ndarray, shape (B, 3)
        Rover states (m, m, rad).
    obstacles : ndarray, shape (B, M, 4)
        Obstacle estimates (m, m/s).
    visible : ndarray of bool, shape (B, M)
        Obstacles with an estimate.
    A, B : ndarray, shape (B, M)
        HOCBF coefficients (:func:`hocbf_terms`).
    angle : float
        An obstacle ahead within this angle of the heading is aligned (rad).
    bias : float
        Size of the perturbation (rad).

    Returns
    -------
    ndarray, shape (B,)
        The offset to add to the nominal heading (rad): ``-bias`` (right) when the nearest
        triggering obstacle is on the left or exactly ahead, ``+bias`` when it is on the right,
        0 where no obstacle triggers (see the module docstring).
    """
    psi = rover[:, 2][:, None]
    rx = obstacles[..., 0] - rover[:, 0][:, None]
    ry = obstacles[..., 1] - rover[:, 1][:, None]
    along = rx * np.cos(psi) + ry * np.sin(psi)
    lateral = -rx * np.sin(psi) + ry * np.cos(psi)
    dist = np.hypot(rx, ry)
    trig = (
        visible & (along > 0.0) & (np.abs(lateral) < math.sin(angle) * dist) & (A * psi + B < 0.0)
    )
    key = np.where(trig, dist, np.inf)
    nearest = np.argmin(key, axis=1) if key.shape[1] else np.zeros(len(key), dtype=int)
    rows = np.arange(len(key))
    any_trig = trig.any(axis=1)
    lat = lateral[rows, nearest] if key.shape[1] else np.zeros(len(key))
    side = np.where(lat < 0.0, 1.0, -1.0)
    return np.where(any_trig, side * bias, 0.0)


@dataclass(frozen=True)
class QPData:
    """One QP instance in the parameters of the cvxpy problem (units as in the module text).

    Attributes
    ----------
    A, B : ndarray, shape (M,)
        HOCBF coefficients; an inactive (invisible) obstacle has ``A = 0``, ``B = 1``.
    nominal : float
        Nominal command ``tau_nom`` (rad).
    lo, hi : float
        Bounds of ``tau`` (rad).
    """

    A: np.ndarray
    B: np.ndarray
    nominal: float
    lo: float
    hi: float
    LA: np.ndarray | None = None
    LB: np.ndarray | None = None


class _ParametricQP:
    """The cvxpy QP for ``M`` obstacles and its affine map to Clarabel's data.

    With ``cc=True`` it is the chance-constrained SOCP of ``cbf-cc``
    (:mod:`comparators.cbf_cc`): each linear HOCBF row becomes
    ``||LA_i tau + LB_i|| <= A_i tau + B_i + s_i`` with the 4-vectors ``LA_i``, ``LB_i``
    (parameters, ``kappa L^T`` times the gradient of the condition in the obstacle's state).
    """

    def __init__(self, m: int, slack_weight: float, cc: bool = False) -> None:
        import cvxpy as cp  # slow import: cvxpy

        self.m = m
        self.cc = cc
        self.tau = cp.Variable(name="tau")
        self.slack = cp.Variable(m, name="slack")
        self.A = cp.Parameter(m, name="A")
        self.B = cp.Parameter(m, name="B")
        self.nominal = cp.Parameter(name="tau_nom")
        self.lo = cp.Parameter(name="tau_lo")
        self.hi = cp.Parameter(name="tau_hi")
        objective = cp.square(self.tau - self.nominal) + slack_weight * cp.sum(self.slack)
        constraints = [
            self.slack >= 0,
            self.tau >= self.lo,
            self.tau <= self.hi,
        ]
        self._params: tuple[Any, ...] = (self.A, self.B, self.nominal, self.lo, self.hi)
        if cc:
            self.LA = cp.Parameter((m, 4), name="LA")
            self.LB = cp.Parameter((m, 4), name="LB")
            constraints += [
                cp.norm(self.LA[i] * self.tau + self.LB[i])
                <= self.A[i] * self.tau + self.B[i] + self.slack[i]
                for i in range(m)
            ]
            self._params += (self.LA, self.LB)
        else:
            constraints.insert(0, cp.multiply(self.A, self.tau) + self.B + self.slack >= 0)
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        # not DPP is a formulation bug; cvxpy types is_dcp (decorated) without its documented dpp
        if not self.problem.is_dcp(dpp=True):  # type: ignore[call-arg]  # pragma: no cover
            raise RuntimeError("the CBF-QP is not DPP: it would be re-canonicalised every step")
        self.set(QPData(np.zeros(m), np.ones(m), 0.0, -1.0, 1.0))
        data, _, _ = self.problem.get_problem_data(cp.CLARABEL, enforce_dpp=True)
        prog = data["param_prob"]
        dims = data["dims"]
        if dims.exp or dims.psd or dims.p3d or dims.pnd or (dims.soc and not cc):
            raise RuntimeError(  # pragma: no cover - cvxpy changed its canonical form
                f"unexpected cones in the CBF-QP canonical form: {dims}"
            )
        self.n_zero, self.n_nonneg = int(dims.zero), int(dims.nonneg)
        self.soc = [int(k) for k in dims.soc]
        self._cols = {p.id: prog.param_id_to_col[p.id] for p in self._params}
        self._size = prog.total_param_size
        self.tau_col = prog.var_id_to_col[self.tau.id]
        self.slack_col = prog.var_id_to_col[self.slack.id]
        self.n_var = prog.x.size

        def dense(pv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            values = {
                p.id: pv[self._cols[p.id] : self._cols[p.id] + p.size].reshape(p.shape)
                for p in self._params
            }
            P, q, _, Am, b = prog.apply_parameters(values, quad_obj=True)
            Pd = np.triu(np.asarray(P.toarray(), dtype=float))
            return Pd, np.asarray(q, dtype=float), -np.asarray(Am.toarray()), np.asarray(b)

        # the data are affine in the parameter vector: read the map off unit vectors
        base = dense(np.zeros(self._size))
        probes = []
        for j in range(self._size):
            e = np.zeros(self._size)
            e[j] = 1.0
            probes.append(dense(e))
        maps = []
        for k in range(4):
            cols = [probes[j][k] - base[k] for j in range(self._size)]
            maps.append(np.stack([*(c.ravel(order="F") for c in cols), base[k].ravel("F")], 1))
        P_map, self.q_map, A_map, self.b_map = maps
        n = self.n_var
        self.P_shape, self.A_shape = (n, n), base[2].shape
        self.P_mask = np.any(P_map != 0.0, axis=1)
        self.A_mask = np.any(A_map != 0.0, axis=1)
        self.P_map, self.A_map = P_map[self.P_mask], A_map[self.A_mask]
        # CSC structure of the fixed pattern (column-major flattening above)
        self.P_idx = self._csc_structure(self.P_mask, self.P_shape)
        self.A_idx = self._csc_structure(self.A_mask, self.A_shape)
        # self-check against cvxpy's own application at a generic point
        rng = np.random.default_rng(0)
        pv = rng.normal(size=self._size)
        ref = dense(pv)
        got = self.data(np.append(pv, 1.0))
        if not (
            np.allclose(got[1], ref[1], atol=1e-12)
            and np.allclose(got[3], ref[3], atol=1e-12)
            and np.allclose(self._to_dense(got[2], self.A_idx, self.A_shape), ref[2], atol=1e-12)
            and np.allclose(self._to_dense(got[0], self.P_idx, self.P_shape), ref[0], atol=1e-12)
        ):  # pragma: no cover - cvxpy changed its canonical form under us
            raise RuntimeError("the CBF-QP parametric map is not affine as expected")

    @staticmethod
    def _csc_structure(mask: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = shape
        m2 = mask.reshape((rows, cols), order="F")
        indices = np.concatenate([np.flatnonzero(m2[:, j]) for j in range(cols)])
        indptr = np.concatenate([[0], np.cumsum(m2.sum(axis=0))])
        return indices.astype(np.int64), indptr.astype(np.int64)

    @staticmethod
    def _to_dense(
        values: np.ndarray, idx: tuple[np.ndarray, np.ndarray], shape: tuple[int, int]
    ) -> np.ndarray:
        out = np.zeros(shape)
        indices, indptr = idx
        for j in range(shape[1]):
            out[indices[indptr[j] : indptr[j + 1]], j] = values[indptr[j] : indptr[j + 1]]
        return out

    def vector(self, d: QPData) -> np.ndarray:
        """The canonical parameter vector (with the trailing constant 1)."""
        pv = np.empty(self._size + 1)
        pv[-1] = 1.0
        m = self.m
        pv[self._cols[self.A.id] : self._cols[self.A.id] + m] = d.A
        pv[self._cols[self.B.id] : self._cols[self.B.id] + m] = d.B
        pv[self._cols[self.nominal.id]] = d.nominal
        pv[self._cols[self.lo.id]] = d.lo
        pv[self._cols[self.hi.id]] = d.hi
        if self.cc:
            for par, val in ((self.LA, d.LA), (self.LB, d.LB)):
                v = np.zeros((m, 4)) if val is None else np.asarray(val, dtype=float)
                c0 = self._cols[par.id]
                pv[c0 : c0 + 4 * m] = v.ravel()  # the order dense() reshapes with
        return pv

    def data(self, pv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Clarabel data ``(P values, q, A values, b)`` on the fixed pattern."""
        return self.P_map @ pv, self.q_map @ pv, self.A_map @ pv, self.b_map @ pv

    def new_solver(self, pv: np.ndarray, settings: Any) -> Any:
        import clarabel  # slow import: clarabel
        import scipy.sparse as sp  # slow import: scipy

        Pv, q, Av, b = self.data(pv)
        P = sp.csc_matrix((Pv, *self.P_idx), shape=self.P_shape)
        A = sp.csc_matrix((Av, *self.A_idx), shape=self.A_shape)
        cones = []
        if self.n_zero:
            cones.append(clarabel.ZeroConeT(self.n_zero))
        if self.n_nonneg:
            cones.append(clarabel.NonnegativeConeT(self.n_nonneg))
        cones.extend(clarabel.SecondOrderConeT(k) for k in self.soc)
        return clarabel.DefaultSolver(P, q, A, b, cones, settings)

    def set(self, d: QPData) -> None:
        """Write an instance into the cvxpy parameters."""
        self.A.value = np.asarray(d.A, dtype=float)
        self.B.value = np.asarray(d.B, dtype=float)
        self.nominal.value = float(d.nominal)
        self.lo.value = float(d.lo)
        self.hi.value = float(d.hi)
        if self.cc:
            self.LA.value = np.zeros((self.m, 4)) if d.LA is None else np.asarray(d.LA, float)
            self.LB.value = np.zeros((self.m, 4)) if d.LB is None else np.asarray(d.LB, float)


class CBFQP:
    """High-order CBF safety filter over the LOS law (see the module docstring).

    Parameters
    ----------
    a1, a2 : float
        Class-K gains of the exponential HOCBF (1/s). Defaults 0.05 1/s: time constants of
        20 s, against the rover's 0.044 m/s and a 5 m safety distance.
    slack_weight : float
        L1 penalty on each slack (per m^2/s^2); default 1e4.
    tau_range : float
        Largest ``|tau - psi|`` the filter may command (rad); default pi.
    max_iter : int
        Clarabel's iteration limit (default 200, Clarabel's own); ``max_iter=1`` forces
        failures, for tests.
    slack_tol : float
        A slack above this (m^2/s^2) counts as used (default 1e-6).
    mode_tol : float
        ``|tau - tau_nom|`` above this (rad) counts as a deviation from the LOS law (mode 1).
    feedforward : bool
        Nominal LOS law with the ``psi_d' / c`` term of eq. (8) (default True).
    deadlock_angle : float
        An obstacle ahead within this angle of the heading counts as aligned (rad; 0.1).
    deadlock_bias : float
        Perturbation of the nominal heading when an aligned obstacle makes the condition bind
        (rad; default 0.3; 0 disables the remedy: ``cbf-naive``).
    brake : str
        On a rover that can brake (``rover.model = "unicycle"``: the observation carries
        ``max_speed`` and ``accel_max``; otherwise this changes nothing), the acceleration
        ``a`` from :func:`braking_acceleration` (speed command ``v + a dt``; cruise speed: the
        rover's speed at its first step). ``"after"`` (default): the heading QP as on the
        paper's rover, then ``a`` from the conditions at its command, so the rover brakes only
        for what steering left unmet (its slack) and otherwise returns to its cruise speed;
        a rover that never needs slack moves exactly as at constant speed. ``"first"``: ``a``
        at the nominal heading, then the heading QP with ``D_i a`` in its conditions, so it
        steers only for what braking leaves: braking satisfies the local condition against an
        obstacle coming head-on, the rover slows, and its steering authority (``A_i``, which
        is proportional to ``v``) vanishes with its speed (measured in ``docs/worlds.md``).
        ``"none"``: constant speed.
    name : str
        Name for reports.

    Attributes
    ----------
    last_qp : list of QPData or None
        The QP instance of each episode at the last step (None where not solved).
    """

    def __init__(
        self,
        a1: float = 0.05,
        a2: float = 0.05,
        slack_weight: float = 1e4,
        tau_range: float = np.pi,
        max_iter: int = 200,
        slack_tol: float = 1e-6,
        mode_tol: float = 1e-6,
        feedforward: bool = True,
        deadlock_angle: float = 0.1,
        deadlock_bias: float = 0.3,
        name: str = "cbf",
        brake: str = "after",
    ) -> None:
        if a1 <= 0 or a2 <= 0:
            raise ValueError("the class-K gains a1, a2 must be > 0 (1/s)")
        if slack_weight <= 0 or tau_range <= 0 or max_iter < 1:
            raise ValueError("slack_weight and tau_range must be > 0 and max_iter >= 1")
        self.a1, self.a2 = float(a1), float(a2)
        self.slack_weight = float(slack_weight)
        self.tau_range = float(tau_range)
        self.max_iter = int(max_iter)
        self.slack_tol = float(slack_tol)
        self.mode_tol = float(mode_tol)
        if deadlock_angle < 0 or deadlock_bias < 0:
            raise ValueError("deadlock_angle and deadlock_bias must be >= 0 (rad)")
        self.deadlock_angle = float(deadlock_angle)
        self.deadlock_bias = float(deadlock_bias)
        if brake not in ("after", "first", "none"):
            raise ValueError(f"brake must be 'after', 'first' or 'none', got {brake!r}")
        self.brake = brake
        self._cruise: np.ndarray | None = None
        self.name = name
        self.law = HeadingLaw(feedforward)
        self._qps: dict[tuple[int, bool], _ParametricQP] = {}
        self._solvers: list[Any] = []
        self.last_qp: list[QPData | None] = []

    def describe(self) -> dict[str, Any]:
        """Every parameter that changes behaviour (reports print it)."""
        return {
            "sensing": "nominal",
            "description": (
                "CBF-QP: the LOS law's command filtered by a second-order exponential control "
                f"barrier on |p - p_o|^2 - C_s^2 (a1 = {self.a1:g}, a2 = {self.a2:g} 1/s) on "
                "the estimates as if exact, an L1 slack, solved by Clarabel through cvxpy; "
                "the barrier loses authority when the heading points along the line to an "
                "obstacle (head-on), where only the slack holds"
            ),
            "method": "cbf-qp",
            "barrier": "h = |p - p_o|^2 - C_s^2 (m^2), exponential HOCBF",
            "a1_per_s": self.a1,
            "a2_per_s": self.a2,
            "slack_weight": self.slack_weight,
            "slack_penalty": "L1 (linear)",
            "tau_range_rad": self.tau_range,
            "nominal": "LOS law (HeadingLaw)",
            "feedforward": self.law.feedforward,
            "solver": "clarabel (cvxpy canonical form, parametric)",
            "max_iter": self.max_iter,
            "slack_tol": self.slack_tol,
            "mode_tol_rad": self.mode_tol,
            "fallback": "nominal input",
            "deadlock_remedy": (
                "nominal heading perturbation (Grover et al. 2020)"
                if self.deadlock_bias > 0
                else "none (naive)"
            ),
            "deadlock_angle_rad": self.deadlock_angle,
            "deadlock_bias_rad": self.deadlock_bias,
            "braking": {
                "after": "on a rover that can brake: heading QP, then the acceleration from the "
                "HOCBF at its command (brakes for the slack); cruise speed = first speed",
                "first": "on a rover that can brake: acceleration from the HOCBF at the nominal "
                "heading, then the heading QP; cruise speed = first speed",
                "none": "none (constant speed)",
            }[self.brake],
        }

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        """Forget all per-episode state (warm starts, solvers) for ``n_episodes`` episodes."""
        self.law.reset(n_episodes)
        self._solvers = [{} for _ in range(n_episodes)]
        self.last_qp = [None] * n_episodes
        self._cruise = None

    def _settings(self) -> Any:
        import clarabel  # slow import: clarabel

        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False  # keeps DefaultSolver.update allowed
        s.max_iter = self.max_iter
        return s

    def qp(self, m: int, cc: bool = False) -> _ParametricQP:
        """The parametric QP (``cc``: the chance-constrained SOCP) for ``m`` obstacles (built
        once, cached)."""
        key = (max(m, 1), bool(cc))
        if key not in self._qps:
            self._qps[key] = _ParametricQP(key[0], self.slack_weight, cc=key[1])
        return self._qps[key]

    def instances(self, obs: Observation, nominal: np.ndarray) -> list[QPData]:
        """The QP instance of every episode (inactive ones included) for an observation.

        ``nominal`` is the LOS law's command (rad); the deadlock perturbation is added here.
        """
        B, M = obs.n_episodes, obs.n_obstacles
        m = max(M, 1)
        psi = obs.rover[:, 2]
        A = np.zeros((B, m))
        Bc = np.ones((B, m))
        nominal = np.asarray(nominal, dtype=float)
        if M:
            est = np.where(obs.visible[..., None], obs.obstacles, 0.0)
            a, b = hocbf_terms(
                obs.rover, est, obs.speed, obs.c, obs.safety_distance, self.a1, self.a2
            )
            A[:, :M] = np.where(obs.visible, a, 0.0)
            Bc[:, :M] = np.where(obs.visible, b, 1.0)
            if self.deadlock_bias > 0:
                nominal = nominal + deadlock_perturbation(
                    obs.rover, est, obs.visible, a, b, self.deadlock_angle, self.deadlock_bias
                )
        with np.errstate(divide="ignore"):
            d = np.minimum(self.tau_range, obs.omega_max / obs.c)
        return [
            QPData(A[i], Bc[i], float(nominal[i]), float(psi[i] - d[i]), float(psi[i] + d[i]))
            for i in range(B)
        ]

    def solve_reference(self, d: QPData) -> tuple[float, np.ndarray, str]:
        """Solve one instance through cvxpy itself (``problem.solve``, Clarabel).

        Returns
        -------
        tau : float
            Command (rad).
        slack : ndarray, shape (M,)
            Slacks (m^2/s^2).
        status : str
            cvxpy's status.
        """
        import cvxpy as cp  # slow import: cvxpy

        qp = self.qp(len(d.A), cc=d.LA is not None)
        qp.set(d)
        qp.problem.solve(solver=cp.CLARABEL)
        tau = float("nan") if qp.tau.value is None else float(qp.tau.value)
        slack = np.full(qp.m, np.nan) if qp.slack.value is None else np.array(qp.slack.value)
        return tau, slack, str(qp.problem.status)

    def solve_fast(self, d: QPData, b: int | None = None) -> tuple[float, np.ndarray, str]:
        """Solve one instance on the fast path (Clarabel called directly).

        Parameters
        ----------
        d : QPData
            The instance.
        b : int, optional
            Episode whose cached solver to reuse (a fresh solver when None).

        Returns
        -------
        tau : float
            Command (rad) (NaN when Clarabel returned no usable point).
        slack : ndarray, shape (M,)
            Slacks (m^2/s^2).
        status : str
            Clarabel's status.
        """
        qp = self.qp(len(d.A), cc=d.LA is not None)
        pv = qp.vector(d)
        solver = None if b is None else self._solvers[b].get(qp.cc)
        if solver is None:
            solver = qp.new_solver(pv, self._settings())
            if b is not None:
                self._solvers[b][qp.cc] = solver
        else:
            Pv, q, Av, bv = qp.data(pv)
            solver.update(P=Pv, q=q, A=Av, b=bv)
        sol = solver.solve()
        x = np.asarray(sol.x, dtype=float)
        tau = float(x[qp.tau_col]) if x.size else float("nan")
        slack = x[qp.slack_col : qp.slack_col + qp.m] if x.size else np.full(qp.m, np.nan)
        return tau, slack, str(sol.status)

    def act(self, obs: Observation) -> ControlOutput:
        """Heading commands (rad) for every active episode; see the class docstring."""
        B = obs.n_episodes
        if len(self._solvers) != B:
            self.reset(B)
        psi = obs.rover[:, 2]
        nominal = self.law(los_heading(obs.rover, obs.goal), psi, obs.c, obs.dt)
        tau = np.array(nominal, dtype=float, copy=True)
        failed = np.zeros(B, dtype=bool)
        slack_used = np.zeros(B, dtype=bool)
        solve_us = np.zeros(B)
        max_slack = np.zeros(B)
        instances = self.instances(obs, nominal)
        speed_cmd = None
        braking = self.brake != "none" and obs.max_speed is not None
        if braking and self.brake == "first":
            instances, speed_cmd = self._brake(obs, instances, None)
        for b in np.flatnonzero(obs.active):
            d = instances[b]
            t0 = time.perf_counter()
            tb, slack, status = self.solve_fast(d, int(b))
            solve_us[b] = (time.perf_counter() - t0) * 1e6
            self.last_qp[b] = d
            if status not in _OK_STATUS or not np.isfinite(tb) or not np.all(np.isfinite(slack)):
                failed[b] = True  # counted; the nominal input is applied instead
                continue
            tau[b] = tb
            max_slack[b] = float(slack.max(initial=0.0))
            slack_used[b] = max_slack[b] > self.slack_tol
        if braking and self.brake == "after":
            _, speed_cmd = self._brake(obs, instances, tau)
        tau = unwrap_near(tau, psi)
        deviates = (np.abs(wrap_angle(tau - nominal)) > self.mode_tol) | slack_used
        mode = np.where(deviates & ~failed, MODE_AVOID, MODE_TARGET).astype(np.int8)
        return ControlOutput(
            tau=tau,
            mode=mode,
            info={
                "solver_failed": failed,
                "fallback": failed.copy(),
                "slack_used": slack_used,
                "max_slack": max_slack,
                "solve_us": solve_us,
            },
            speed=speed_cmd,
        )

    def _brake(
        self, obs: Observation, instances: list[QPData], tau: np.ndarray | None
    ) -> tuple[list[QPData], Any]:
        """The braking rover's acceleration at heading ``tau`` (rad; None: the nominal) and the
        QP instances with ``D_i a`` in their conditions; returns them and the speed commands
        (m/s)."""
        assert obs.accel_max is not None
        if self._cruise is None:
            self._cruise = np.array(obs.speed, dtype=float, copy=True)
        M = obs.n_obstacles
        if not M:
            return instances, np.array(self._cruise, copy=True)
        A = np.array([d.A[:M] for d in instances])
        Bc = np.array([d.B[:M] for d in instances])
        if tau is None:
            tau = np.array([d.nominal for d in instances])
        est = np.where(obs.visible[..., None], obs.obstacles, 0.0)
        a, D = braking_acceleration(
            obs.rover, est, obs.visible, A, Bc, tau, obs.speed, self._cruise,
            obs.accel_max, obs.dt,
        )  # fmt: skip
        out = []
        for i, d in enumerate(instances):
            b_new = d.B.copy()
            b_new[:M] += D[i] * a[i]
            out.append(replace(d, B=b_new))
        return out, obs.speed + a * obs.dt


def naive() -> CBFQP:
    """``cbf-naive``: the filter without the deadlock remedy (collides when aligned)."""
    return CBFQP(deadlock_bias=0.0, name="cbf-naive")


def brake_first() -> CBFQP:
    """``cbf-brake-first``: on a rover that can brake, the acceleration before the heading QP
    (see :class:`CBFQP`'s ``brake``); on the paper's rover, ``cbf``."""
    return CBFQP(brake="first", name="cbf-brake-first")


def no_brake() -> CBFQP:
    """``cbf-no-brake``: ``cbf`` at constant speed even on a rover that can brake."""
    return CBFQP(brake="none", name="cbf-no-brake")
