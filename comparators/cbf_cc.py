"""``cbf-cc``: the chance-constrained HOCBF filter, a second-order-cone program (Clarabel).

The HOCBF condition of :mod:`comparators.cbf`, ``psi_2(tau; x_o) = A tau + B >= -s`` for an
obstacle state ``x_o = (x, y, vx, vy)``, is required with probability ``1 - delta`` under the
Gaussian track ``x_o ~ N(x_hat, Sigma)`` (``delta = risk_level``, per obstacle and step).
Linearised at the estimate, ``psi_2`` is Gaussian with mean ``A tau + B`` and standard
deviation ``|| L^T (g_A tau + g_B) ||`` (``Sigma = L L^T``; ``g_A``, ``g_B`` the gradients of
``A`` and ``B`` in ``x_o``), so the chance constraint is the second-order cone

    ``kappa || L^T (g_A tau + g_B) || <= A tau + B + s``,   ``kappa = Phi^-1(1 - delta)``

(the construction of Khojasteh et al., "Probabilistic safety constraints for learned high
relative degree system dynamics", L4DC 2020, for a Gaussian model error; here the error is in
the obstacle's estimate). With ``r = p - p_o``, ``w = v e(psi) - v_o``::

    dA/dp_o = -2 c v e_perp,                 dA/dv_o = 0
    dB/dp_o = 2 c v psi e_perp - 2 (a1 + a2) w - 2 a1 a2 r
    dB/dv_o = -4 w - 2 (a1 + a2) r

``psi_2`` is quadratic in ``x_o`` (``|w|^2``, ``r . w``, ``|r|^2``), so the linearisation
drops the curvature term; the quantile is that of the linearised condition. ``Sigma_r = 0``:
the rover's own state is known exactly.

Solver: the SOCP is written in cvxpy with parameters (DPP) as the specification, and solved on
the same fast path as ``cbf``: the affine map from the parameters to Clarabel's data, read off
cvxpy's canonical program once, with Clarabel's second-order cones (``solve_reference`` solves
the same instance through ``problem.solve``; a test compares the two). Where every visible
obstacle's covariance is zero the cone's left side is identically zero and the SOCP is the QP:
the filter then solves ``cbf``'s QP itself, so with perfect sensing ``cbf-cc`` is ``cbf``
bit for bit (a test: every metric equal on the built-ins). The deadlock remedy of ``cbf`` is
kept (it perturbs the nominal input, before either program).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avo_verify._jit import kernel
from avo_verify.controller import Observation
from avo_verify.risk import quantile

from .cbf import CBFQP, QPData

__all__ = ["ChanceConstrainedCBF", "cone_terms"]


def cone_terms(
    rover: np.ndarray,
    obstacles: np.ndarray,
    covariances: np.ndarray,
    speed: np.ndarray,
    c: np.ndarray,
    a1: float,
    a2: float,
    kappa: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The cone's 4-vectors ``kappa L^T g_A`` and ``kappa L^T g_B`` per obstacle.

    Parameters
    ----------
    rover : ndarray, shape (B, 3)
        Rover states (m, m, rad).
    obstacles : ndarray, shape (B, M, 4)
        Estimates ``(x, y, vx, vy)`` (m, m/s).
    covariances : ndarray, shape (B, M, 4, 4)
        Their covariances (SI units).
    speed, c : ndarray, shape (B,)
        Rover speed (m/s) and heading rate constant (1/s).
    a1, a2 : float
        Class-K gains (1/s).
    kappa : float
        ``Phi^-1(1 - delta)``.

    Returns
    -------
    LA, LB : ndarray, shape (B, M, 4)
        ``kappa L^T g_A`` (m^2/s^2 per rad) and ``kappa L^T g_B`` (m^2/s^2), with
        ``L = V diag(sqrt(max(lambda, 0)))`` from the eigendecomposition of ``Sigma`` (a
        Cholesky factor would fail on the singular covariances of a new track).
    """
    B, M = obstacles.shape[:2]
    LA, LB = np.empty((B, M, 4)), np.empty((B, M, 4))
    _cone_terms_kernel(
        np.ascontiguousarray(rover, dtype=float),
        np.ascontiguousarray(obstacles, dtype=float),
        np.ascontiguousarray(covariances, dtype=float),
        np.ascontiguousarray(speed, dtype=float),
        np.ascontiguousarray(c, dtype=float),
        float(a1),
        float(a2),
        float(kappa),
        LA,
        LB,
    )
    return LA, LB


@kernel
def _cone_terms_kernel(rover, obstacles, cov, speed, c, a1, a2, kappa, LA, LB):  # pragma: no cover
    """The loop of :func:`cone_terms`, compiled: in numpy, on the (1, 3) arrays of one episode,
    it was a large share of a ``cbf-cc`` step (``cbf_cc_median_us`` of ``avo-verify bench``);
    compiled it gives the same numbers to the last bit on drawn covariances (a test).
    The eigendecomposition is numba's ``np.linalg.eigh`` (LAPACK); the cone's left side,
    ``|| L^T (g_A tau + g_B) ||``, does not depend on the eigenvectors' signs or order."""
    sym = np.empty((4, 4))
    gA = np.zeros(4)
    gB = np.empty(4)
    for b in range(obstacles.shape[0]):
        psi = rover[b, 2]
        v = speed[b]
        cs, sn = math.cos(psi), math.sin(psi)
        k = 2.0 * c[b] * v
        gA[0], gA[1] = k * sn, -k * cs  # -2 c v e_perp, e_perp = (-sin, cos)
        for i in range(obstacles.shape[1]):
            rx = rover[b, 0] - obstacles[b, i, 0]
            ry = rover[b, 1] - obstacles[b, i, 1]
            wx = v * cs - obstacles[b, i, 2]
            wy = v * sn - obstacles[b, i, 3]
            gB[0] = -k * sn * psi - 2.0 * (a1 + a2) * wx - 2.0 * a1 * a2 * rx
            gB[1] = k * cs * psi - 2.0 * (a1 + a2) * wy - 2.0 * a1 * a2 * ry
            gB[2] = -4.0 * wx - 2.0 * (a1 + a2) * rx
            gB[3] = -4.0 * wy - 2.0 * (a1 + a2) * ry
            for p in range(4):
                for q in range(4):
                    sym[p, q] = 0.5 * (cov[b, i, p, q] + cov[b, i, q, p])
            lam, vec = np.linalg.eigh(sym)
            for j in range(4):  # L^T g = diag(sqrt(lam)) V^T g
                scale = kappa * math.sqrt(max(lam[j], 0.0))
                sa = 0.0
                sb = 0.0
                for p in range(4):
                    sa += vec[p, j] * gA[p]
                    sb += vec[p, j] * gB[p]
                LA[b, i, j] = scale * sa
                LB[b, i, j] = scale * sb


class ChanceConstrainedCBF(CBFQP):
    """``cbf-cc`` (see the module docstring).

    Parameters
    ----------
    risk_level : float
        ``delta``, the accepted probability per obstacle and step of the linearised HOCBF
        condition failing under the track's Gaussian (default 0.01).
    **kwargs
        Everything :class:`comparators.cbf.CBFQP` takes.
    """

    def __init__(self, risk_level: float = 0.01, **kwargs: Any) -> None:
        kwargs.setdefault("name", "cbf-cc")
        super().__init__(**kwargs)
        self.risk_level = float(risk_level)
        self.kappa = quantile(self.risk_level)

    def describe(self) -> dict[str, Any]:
        """Every parameter that changes behaviour (reports print it)."""
        return {
            **super().describe(),
            "sensing": "uncertainty-aware",
            "description": (
                "chance-constrained CBF: the CBF-QP's barrier condition required with "
                f"probability 1 - {self.risk_level:g} under the track's Gaussian error, "
                "linearised into a second-order cone, solved by Clarabel through cvxpy "
                f"(a1 = {self.a1:g}, a2 = {self.a2:g} 1/s, L1 slack)"
            ),
            "method": "cbf-cc",
            "risk_level": self.risk_level,
            "chance_constraint": "linearised Gaussian HOCBF condition, a second-order cone",
            "solver": "clarabel SOCP (cvxpy canonical form, parametric); the QP at zero cov",
        }

    def instances(self, obs: Observation, nominal: np.ndarray) -> list[QPData]:
        """The QP instances of :class:`CBFQP`, with the cone's vectors where the covariance
        of a visible obstacle is nonzero (the SOCP); the QP elsewhere."""
        base = super().instances(obs, nominal)
        M = obs.n_obstacles
        if not M:
            return base
        cov = np.where(obs.visible[..., None, None], obs.covariances, 0.0)
        est = np.where(obs.visible[..., None], obs.obstacles, 0.0)
        LA, LB = cone_terms(obs.rover, est, cov, obs.speed, obs.c, self.a1, self.a2, self.kappa)
        m = len(base[0].A)
        out = []
        for b, d in enumerate(base):
            if not np.any(cov[b]):
                out.append(d)
                continue
            la, lb = np.zeros((m, 4)), np.zeros((m, 4))
            la[:M], lb[:M] = LA[b], LB[b]
            out.append(QPData(d.A, d.B, d.nominal, d.lo, d.hi, LA=la, LB=lb))
        return out
