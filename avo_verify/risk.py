"""Risk assessment of the paper's section 3.3 (eqs. 11-13).

``F`` (eq. 13) maps a DCPA, a TCPA or a distance to [0, 1]: 1 up to ``d1``, a smooth
(piecewise quadratic, C1) fall to 0 at ``d2``. The risk index (eq. 12) is the mean of
``F(DCPA)``, ``F(TCPA)`` and ``F(|D|)``; its flag (eq. 11) is raised at ``RI >= C_t``.

:func:`chance_margin` is the chance-constraint tightening the uncertainty-aware variants
(``avo-ua``, ``vo-ua``, ``mpc-cc``) add to ``C_s``.

Gap resolutions (the paper leaves these open): a negative TCPA (the obstacle is receding) gives
``F(TCPA) = 0``, since eq. (13) is defined on ``[0, inf)`` only and a past closest approach is no
threat; the risk index of an encounter is the maximum over the obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ._jit import kernel

__all__ = [
    "RiskParams",
    "chance_margin",
    "index_scalar",
    "membership_scalar",
    "quantile",
    "risk_flag",
    "risk_index",
    "risk_membership",
]


@kernel
def membership_scalar(z: float, d1: float, d2: float) -> float:
    """Scalar ``F(z)`` of eq. (13), the core of :func:`risk_membership` and of the kernels."""
    if z <= d1:
        return 1.0
    if z > d2:
        return 0.0
    u = (z - d1) / (d2 - d1)
    if u <= 0.5:
        return 1.0 - 2.0 * u * u
    return 2.0 * (u - 1.0) * (u - 1.0)


@kernel
def index_scalar(
    dcpa: float, tcpa: float, distance: float, p: tuple[float, float, float, float, float, float]
) -> float:
    """Scalar risk index of eq. (12); ``p`` is :meth:`RiskParams.bounds`."""
    ft = 0.0 if tcpa < 0.0 else membership_scalar(tcpa, p[2], p[3])
    return (
        membership_scalar(dcpa, p[0], p[1]) + ft + membership_scalar(distance, p[4], p[5])
    ) / 3.0


@kernel
def _membership_flat(z: np.ndarray, d1: float, d2: float, out: np.ndarray) -> None:
    for i in range(z.size):
        out[i] = membership_scalar(z[i], d1, d2)


def risk_membership(zeta: np.ndarray, d1: float, d2: float) -> np.ndarray:
    """The membership function ``F`` of paper eq. (13).

    Parameters
    ----------
    zeta : ndarray
        DCPA (m), TCPA (s) or distance (m); values below 0 are treated as 0.
    d1, d2 : float
        Tuning bounds, same unit as ``zeta``, ``0 <= d1 < d2``.

    Returns
    -------
    ndarray
        ``F(zeta)`` in [0, 1], same shape as ``zeta``.
    """
    z = np.ascontiguousarray(zeta, dtype=float)
    out = np.empty(z.size)
    _membership_flat(z.ravel(), float(d1), float(d2), out)
    return out.reshape(z.shape)


@dataclass(frozen=True)
class RiskParams:
    """Tuning of the risk index; the paper's values (section 4) are the defaults.

    Attributes
    ----------
    threshold : float
        ``C_t``, the risk-index threshold of eq. (11).
    dcpa : tuple of float
        ``(d1, d2)`` for DCPA (m): paper [10, 25] m.
    tcpa : tuple of float
        ``(d1, d2)`` for TCPA (s): paper [2, 4] min = [120, 240] s.
    distance : tuple of float
        ``(d1, d2)`` for the current distance ``|D|`` (m): paper [10, 25] m.
    """

    threshold: float = 0.35
    dcpa: tuple[float, float] = (10.0, 25.0)
    tcpa: tuple[float, float] = (120.0, 240.0)
    distance: tuple[float, float] = (10.0, 25.0)

    def bounds(self) -> tuple[float, float, float, float, float, float]:
        """``(dcpa d1, d2, tcpa d1, d2, distance d1, d2)`` for the compiled kernels."""
        (d1, d2), (t1, t2), (r1, r2) = self.dcpa, self.tcpa, self.distance
        return float(d1), float(d2), float(t1), float(t2), float(r1), float(r2)


def risk_index(
    dcpa: np.ndarray, tcpa: np.ndarray, distance: np.ndarray, params: RiskParams = RiskParams()
) -> np.ndarray:
    """Risk index of eq. (12) per obstacle: ``(F(DCPA) + F(TCPA) + F(|D|)) / 3``.

    A receding obstacle (``tcpa < 0``) contributes ``F(TCPA) = 0``.
    """
    f_t = np.where(np.asarray(tcpa) < 0.0, 0.0, risk_membership(tcpa, *params.tcpa))
    return (
        risk_membership(dcpa, *params.dcpa) + f_t + risk_membership(distance, *params.distance)
    ) / 3.0


def risk_flag(ri: np.ndarray, threshold: float = RiskParams.threshold) -> np.ndarray:
    """``RI_Flag`` of eq. (11): True where ``RI >= C_t``."""
    return np.asarray(ri) >= threshold


def quantile(risk_level: float) -> float:
    """``Phi^-1(1 - delta)``, the standard-normal quantile of a chance constraint.

    Parameters
    ----------
    risk_level : float
        ``delta`` in (0, 1): the accepted probability of the constraint failing.

    Returns
    -------
    float
        ``kappa`` (dimensionless); 2.326 for ``delta = 0.01``. ``statistics.NormalDist`` (the
        standard library, exact to ~1e-15) rather than ``scipy.stats``, whose import costs
        0.3 s for one number.
    """
    if not 0.0 < risk_level < 1.0:
        raise ValueError(f"risk_level must be in (0, 1), got {risk_level!r}")
    return NormalDist().inv_cdf(1.0 - risk_level)


def chance_margin(
    rover_xy: np.ndarray,
    obstacles: np.ndarray,
    covariances: np.ndarray,
    visible: np.ndarray,
    kappa: float,
) -> np.ndarray:
    """Chance-constraint tightening of the safety distance along the line of sight.

    ``kappa * sqrt(n^T (Sigma_r + Sigma_o) n)`` with ``n`` the unit vector from the rover to
    the obstacle's estimated position and ``Sigma_o`` the position block (x, y) of the track
    covariance (Zhu & Alonso-Mora, RA-L 2019, for a Gaussian position error). ``Sigma_r = 0``:
    the observation carries the rover's own state exactly (the Controller protocol). With ``kappa =
    Phi^-1(1 - delta)`` the true separation along ``n`` is at least the estimated one minus the
    margin with probability ``1 - delta`` (linearised at the estimate), per obstacle and step.

    Parameters
    ----------
    rover_xy : ndarray, shape (B, >=2)
        Rover positions (m) in the first two columns.
    obstacles : ndarray, shape (B, M, 4)
        Estimates ``(x, y, vx, vy)`` (m, m/s).
    covariances : ndarray, shape (B, M, 4, 4)
        Their covariances (m^2 in the position block).
    visible : ndarray of bool, shape (B, M)
        Obstacles with an estimate; the others get 0.
    kappa : float
        ``Phi^-1(1 - delta)``, see :func:`quantile`.

    Returns
    -------
    ndarray, shape (B, M)
        The margin (m), exactly 0 where the covariance is zero.
    """
    out = np.empty(np.shape(visible))
    margin_batch(
        np.ascontiguousarray(rover_xy, dtype=float),
        np.ascontiguousarray(obstacles, dtype=float),
        np.ascontiguousarray(covariances, dtype=float),
        np.ascontiguousarray(visible, dtype=np.bool_),
        float(kappa),
        out,
    )
    return out


@kernel
def margin_batch(rover_xy, obstacles, cov, visible, kappa, out):  # pragma: no cover - compiled
    """The loop of :func:`chance_margin`, compiled: a numpy ``einsum`` over ``(B, M)`` cost more
    than AVO's whole step (``avo-verify bench``)."""
    for b in range(out.shape[0]):
        for i in range(out.shape[1]):
            if not visible[b, i]:
                out[b, i] = 0.0
                continue
            dx = obstacles[b, i, 0] - rover_xy[b, 0]
            dy = obstacles[b, i, 1] - rover_xy[b, 1]
            r = math.sqrt(dx * dx + dy * dy)
            nx, ny = (dx / r, dy / r) if r > 0.0 else (1.0, 0.0)
            var = (
                nx * nx * cov[b, i, 0, 0]
                + nx * ny * (cov[b, i, 0, 1] + cov[b, i, 1, 0])
                + ny * ny * cov[b, i, 1, 1]
            )
            out[b, i] = kappa * math.sqrt(max(var, 0.0))
