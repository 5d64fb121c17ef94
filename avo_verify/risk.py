"""Risk assessment of the paper's section 3.3 (eqs. 11-13).

``F`` (eq. 13) maps a DCPA, a TCPA or a distance to [0, 1]: 1 up to ``d1``, a smooth
(piecewise quadratic, C1) fall to 0 at ``d2``. The risk index (eq. 12) is the mean of
``F(DCPA)``, ``F(TCPA)`` and ``F(|D|)``; its flag (eq. 11) is raised at ``RI >= C_t``.

Gap resolutions (DESIGN section 4): a negative TCPA (the obstacle is receding) gives
``F(TCPA) = 0``, since eq. (13) is defined on ``[0, inf)`` only and a past closest approach is no
threat; the risk index of an encounter is the maximum over the obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RiskParams", "risk_flag", "risk_index", "risk_membership"]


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
    z = np.asarray(zeta, dtype=float)
    u = (z - d1) / (d2 - d1)
    lower = 1.0 - 2.0 * u * u
    upper = 2.0 * (u - 1.0) ** 2
    return np.where(z <= d1, 1.0, np.where(u <= 0.5, lower, np.where(z <= d2, upper, 0.0)))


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


def risk_index(
    dcpa: np.ndarray, tcpa: np.ndarray, distance: np.ndarray, params: RiskParams = RiskParams()
) -> np.ndarray:
    """Risk index of eq. (12) per obstacle: ``(F(DCPA) + F(TCPA) + F(|D|)) / 3``.

    A receding obstacle (``tcpa < 0``) contributes ``F(TCPA) = 0``.
    """
    f_t = np.where(np.asarray(tcpa) < 0.0, 0.0, risk_membership(tcpa, *params.tcpa))
    return (risk_membership(dcpa, *params.dcpa) + f_t + risk_membership(distance, *params.distance)) / 3.0


def risk_flag(ri: np.ndarray, threshold: float = RiskParams.threshold) -> np.ndarray:
    """``RI_Flag`` of eq. (11): True where ``RI >= C_t``."""
    return np.asarray(ri) >= threshold
