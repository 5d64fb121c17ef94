"""Batched constant-velocity Kalman tracking of obstacles.

The state of every track is ``(x, y, vx, vy)`` in metres and metres per second; the
measurement is the position ``(x, y)`` in metres.  The motion model is the discrete
white-noise-acceleration constant-velocity model (Bar-Shalom, *Estimation with
Applications to Tracking and Navigation*, 2001, sec. 6.3.2)::

    F = [[1, 0, dt, 0 ],        H = [[1, 0, 0, 0],
         [0, 1, 0,  dt],             [0, 1, 0, 0]]
         [0, 0, 1,  0 ],
         [0, 0, 0,  1 ]]

with, per axis, ``q = accel_sigma**2 * [[dt**4/4, dt**3/2], [dt**3/2, dt**2]]`` (the
same matrix as ``filterpy.common.Q_discrete_white_noise(dim=2, dt=dt, var=accel_sigma**2)``)
and ``R = meas_sigma**2 * I2``.

Why this is hand-written instead of using filterpy
-------------------------------------------------
``filterpy.kalman.KalmanFilter`` is one Python object per filter, stepped by Python
calls.  The simulator runs a bank of ``B x M`` trackers (episodes x obstacles, e.g.
4096 x 3) once per control step, which through filterpy would be ~12 000 Python-level
predict/update calls per step.  Here the same equations are written once, as a loop over
the tracks compiled with numba (:func:`_kf_step_kernel`: explicit 4x4 products and the
closed-form inverse of the 2x2 innovation covariance; far cheaper than the stacked numpy
``matmul`` calls it replaced, ``avo-verify bench``).  filterpy
remains the reference: the test-suite checks that :func:`filter_tracks` equals a loop
over ``filterpy`` filters to round-off, including the Joseph-form covariance update that
``KalmanFilter.update`` uses.

:func:`filter_tracks` (offline, whole sequences) and :class:`TrackBank` (online, one step
at a time) share that one implementation (:func:`_step`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._jit import inlined_kernel, refcount_free_kernel

__all__ = [
    "TrackBank",
    "filter_tracks",
    "measurement_noise",
    "process_noise",
    "transition_matrix",
]

# ---------------------------------------------------------------------------------------
# Model matrices
# ---------------------------------------------------------------------------------------


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a finite positive number of seconds, got {dt!r}")
    return dt


def _check_sigma(name: str, sigma: ArrayLike) -> np.ndarray:
    s = np.asarray(sigma, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0.0):
        raise ValueError(f"{name} must be finite and non-negative")
    return s


def transition_matrix(dt: float) -> np.ndarray:
    """Constant-velocity state transition matrix for the ``(x, y, vx, vy)`` state.

    Parameters
    ----------
    dt : float
        Time step (s), > 0.

    Returns
    -------
    numpy.ndarray, shape (4, 4)
        ``F`` such that ``x[k+1] = F @ x[k]`` (positions in m, velocities in m/s).
    """
    dt = _check_dt(dt)
    F = np.eye(4)
    F[0, 2] = dt
    F[1, 3] = dt
    return F


def process_noise(dt: float, accel_sigma: ArrayLike) -> np.ndarray:
    """Discrete white-noise-acceleration process noise for the ``(x, y, vx, vy)`` state.

    Per axis this is ``accel_sigma**2 * [[dt**4/4, dt**3/2], [dt**3/2, dt**2]]``, i.e.
    ``filterpy.common.Q_discrete_white_noise(dim=2, dt=dt, var=accel_sigma**2)``, with
    the two axes' (position, velocity) blocks interleaved for the state order
    ``(x, y, vx, vy)``; the two axes are uncorrelated.

    Parameters
    ----------
    dt : float
        Time step (s), > 0.
    accel_sigma : float or array_like
        Standard deviation of the white acceleration noise (m/s^2), >= 0.  An array
        gives one matrix per element.

    Returns
    -------
    numpy.ndarray, shape ``np.shape(accel_sigma) + (4, 4)``
        Process noise covariance ``Q`` (units m^2, m^2/s, m^2/s^2 by block).
    """
    dt = _check_dt(dt)
    var = _check_sigma("accel_sigma", accel_sigma) ** 2
    q_pp = 0.25 * dt**4 * var
    q_pv = 0.5 * dt**3 * var
    q_vv = dt**2 * var
    Q = np.zeros((*var.shape, 4, 4))
    for p, v in ((0, 2), (1, 3)):
        Q[..., p, p] = q_pp
        Q[..., p, v] = q_pv
        Q[..., v, p] = q_pv
        Q[..., v, v] = q_vv
    return Q


def measurement_noise(meas_sigma: ArrayLike) -> np.ndarray:
    """Isotropic position measurement noise covariance.

    Parameters
    ----------
    meas_sigma : float or array_like
        Standard deviation of each position coordinate's measurement error (m), >= 0.

    Returns
    -------
    numpy.ndarray, shape ``np.shape(meas_sigma) + (2, 2)``
        ``R = meas_sigma**2 * I2`` (m^2).
    """
    var = _check_sigma("meas_sigma", meas_sigma) ** 2
    return var[..., None, None] * np.eye(2)


# ---------------------------------------------------------------------------------------
# The one implementation of the Kalman equations (leading dimensions are batch dims)
# ---------------------------------------------------------------------------------------


@inlined_kernel
def kf_track(n, x, P, z, F, Q, R, update):  # pragma: no cover - compiled
    """Predict track ``n``, then update it with ``z[n]`` if ``update`` (Joseph form), in place.

    ``x`` (N, 4), ``P`` (N, 4, 4), ``z`` (N, 2); ``F`` (4, 4) must be
    :func:`transition_matrix` ``(dt)``; ``Q`` (N or 1, 4, 4) and ``R`` (N or 1, 2, 2). Every
    read of ``x[n]`` and ``P[n]`` comes before the first write.

    The equations and the order of operations are those of ``filterpy.kalman.KalmanFilter``:
    ``P = (F P) F^T + Q``, ``S = H P H^T + R``, ``K = P H^T S^-1`` (closed-form 2x2 inverse),
    ``x += K y``, ``P = (I - K H) P (I - K H)^T + K R K^T``, each product summed over its
    inner index in order. The products skip the terms in which ``F``, ``H`` or ``I - K H``
    has an exact 0 (and the multiplications by an exact 1): with finite numbers those terms
    add exactly zero, so the result is bit for bit that of the dense 4x4 products, but for the
    sign of an exact zero, where a dense sum adds +0.0 to a -0.0 (tests: against the dense
    products, and against filterpy to 1e-9). Every entry is a local scalar, written out, so that the
    compiler keeps them in registers, which is cheaper than the same products looped over work
    arrays.
    """
    iq = 0 if Q.shape[0] == 1 else n
    ir = 0 if R.shape[0] == 1 else n
    dt = F[0, 2]
    xp0 = x[n, 0] + dt * x[n, 2]
    xp1 = x[n, 1] + dt * x[n, 3]
    xp2 = x[n, 2]
    xp3 = x[n, 3]
    # F P (rows 0, 1 mix in rows 2, 3)
    f00 = P[n, 0, 0] + dt * P[n, 2, 0]
    f01 = P[n, 0, 1] + dt * P[n, 2, 1]
    f02 = P[n, 0, 2] + dt * P[n, 2, 2]
    f03 = P[n, 0, 3] + dt * P[n, 2, 3]
    f10 = P[n, 1, 0] + dt * P[n, 3, 0]
    f11 = P[n, 1, 1] + dt * P[n, 3, 1]
    f12 = P[n, 1, 2] + dt * P[n, 3, 2]
    f13 = P[n, 1, 3] + dt * P[n, 3, 3]
    f20, f21, f22, f23 = P[n, 2, 0], P[n, 2, 1], P[n, 2, 2], P[n, 2, 3]
    f30, f31, f32, f33 = P[n, 3, 0], P[n, 3, 1], P[n, 3, 2], P[n, 3, 3]
    # (F P) F^T + Q
    p00 = (f00 + f02 * dt) + Q[iq, 0, 0]
    p01 = (f01 + f03 * dt) + Q[iq, 0, 1]
    p02 = f02 + Q[iq, 0, 2]
    p03 = f03 + Q[iq, 0, 3]
    p10 = (f10 + f12 * dt) + Q[iq, 1, 0]
    p11 = (f11 + f13 * dt) + Q[iq, 1, 1]
    p12 = f12 + Q[iq, 1, 2]
    p13 = f13 + Q[iq, 1, 3]
    p20 = (f20 + f22 * dt) + Q[iq, 2, 0]
    p21 = (f21 + f23 * dt) + Q[iq, 2, 1]
    p22 = f22 + Q[iq, 2, 2]
    p23 = f23 + Q[iq, 2, 3]
    p30 = (f30 + f32 * dt) + Q[iq, 3, 0]
    p31 = (f31 + f33 * dt) + Q[iq, 3, 1]
    p32 = f32 + Q[iq, 3, 2]
    p33 = f33 + Q[iq, 3, 3]
    if not update:
        x[n, 0], x[n, 1], x[n, 2], x[n, 3] = xp0, xp1, xp2, xp3
        P[n, 0, 0], P[n, 0, 1], P[n, 0, 2], P[n, 0, 3] = p00, p01, p02, p03
        P[n, 1, 0], P[n, 1, 1], P[n, 1, 2], P[n, 1, 3] = p10, p11, p12, p13
        P[n, 2, 0], P[n, 2, 1], P[n, 2, 2], P[n, 2, 3] = p20, p21, p22, p23
        P[n, 3, 0], P[n, 3, 1], P[n, 3, 2], P[n, 3, 3] = p30, p31, p32, p33
        return
    y0 = z[n, 0] - xp0
    y1 = z[n, 1] - xp1
    r00, r01, r10, r11 = R[ir, 0, 0], R[ir, 0, 1], R[ir, 1, 0], R[ir, 1, 1]
    a = p00 + r00
    b = p01 + r01
    c = p10 + r10
    d = p11 + r11
    det = a * d - b * c
    s00, s01, s10, s11 = d / det, -b / det, -c / det, a / det
    k00 = p00 * s00 + p01 * s10
    k01 = p00 * s01 + p01 * s11
    k10 = p10 * s00 + p11 * s10
    k11 = p10 * s01 + p11 * s11
    k20 = p20 * s00 + p21 * s10
    k21 = p20 * s01 + p21 * s11
    k30 = p30 * s00 + p31 * s10
    k31 = p30 * s01 + p31 * s11
    x[n, 0] = xp0 + (k00 * y0 + k01 * y1)
    x[n, 1] = xp1 + (k10 * y0 + k11 * y1)
    x[n, 2] = xp2 + (k20 * y0 + k21 * y1)
    x[n, 3] = xp3 + (k30 * y0 + k31 * y1)
    # A = I - K H: columns 0 and 1
    a00, a01 = 1.0 - k00, 0.0 - k01
    a10, a11 = 0.0 - k10, 1.0 - k11
    a20, a21 = 0.0 - k20, 0.0 - k21
    a30, a31 = 0.0 - k30, 0.0 - k31
    kr00 = k00 * r00 + k01 * r10
    kr01 = k00 * r01 + k01 * r11
    kr10 = k10 * r00 + k11 * r10
    kr11 = k10 * r01 + k11 * r11
    kr20 = k20 * r00 + k21 * r10
    kr21 = k20 * r01 + k21 * r11
    kr30 = k30 * r00 + k31 * r10
    kr31 = k30 * r01 + k31 * r11
    # A Pp: AP[i, j] = A[i,0] Pp[0,j] + A[i,1] Pp[1,j] (+ Pp[i,j] for i >= 2)
    q00 = a00 * p00 + a01 * p10
    q01 = a00 * p01 + a01 * p11
    q02 = a00 * p02 + a01 * p12
    q03 = a00 * p03 + a01 * p13
    q10 = a10 * p00 + a11 * p10
    q11 = a10 * p01 + a11 * p11
    q12 = a10 * p02 + a11 * p12
    q13 = a10 * p03 + a11 * p13
    q20 = (a20 * p00 + a21 * p10) + p20
    q21 = (a20 * p01 + a21 * p11) + p21
    q22 = (a20 * p02 + a21 * p12) + p22
    q23 = (a20 * p03 + a21 * p13) + p23
    q30 = (a30 * p00 + a31 * p10) + p30
    q31 = (a30 * p01 + a31 * p11) + p31
    q32 = (a30 * p02 + a31 * p12) + p32
    q33 = (a30 * p03 + a31 * p13) + p33
    # (A Pp) A^T + K R K^T
    P[n, 0, 0] = (q00 * a00 + q01 * a01) + (kr00 * k00 + kr01 * k01)
    P[n, 0, 1] = (q00 * a10 + q01 * a11) + (kr00 * k10 + kr01 * k11)
    P[n, 0, 2] = ((q00 * a20 + q01 * a21) + q02) + (kr00 * k20 + kr01 * k21)
    P[n, 0, 3] = ((q00 * a30 + q01 * a31) + q03) + (kr00 * k30 + kr01 * k31)
    P[n, 1, 0] = (q10 * a00 + q11 * a01) + (kr10 * k00 + kr11 * k01)
    P[n, 1, 1] = (q10 * a10 + q11 * a11) + (kr10 * k10 + kr11 * k11)
    P[n, 1, 2] = ((q10 * a20 + q11 * a21) + q12) + (kr10 * k20 + kr11 * k21)
    P[n, 1, 3] = ((q10 * a30 + q11 * a31) + q13) + (kr10 * k30 + kr11 * k31)
    P[n, 2, 0] = (q20 * a00 + q21 * a01) + (kr20 * k00 + kr21 * k01)
    P[n, 2, 1] = (q20 * a10 + q21 * a11) + (kr20 * k10 + kr21 * k11)
    P[n, 2, 2] = ((q20 * a20 + q21 * a21) + q22) + (kr20 * k20 + kr21 * k21)
    P[n, 2, 3] = ((q20 * a30 + q21 * a31) + q23) + (kr20 * k30 + kr21 * k31)
    P[n, 3, 0] = (q30 * a00 + q31 * a01) + (kr30 * k00 + kr31 * k01)
    P[n, 3, 1] = (q30 * a10 + q31 * a11) + (kr30 * k10 + kr31 * k11)
    P[n, 3, 2] = ((q30 * a20 + q31 * a21) + q32) + (kr30 * k20 + kr31 * k21)
    P[n, 3, 3] = ((q30 * a30 + q31 * a31) + q33) + (kr30 * k30 + kr31 * k31)


@refcount_free_kernel
def _kf_step_kernel(x, P, z, F, Q, R, update, active):  # pragma: no cover - compiled
    """:func:`kf_track` for every active track (in place); inactive tracks are left alone.

    ``update`` and ``active`` are (N,) bools. Compiled without refcounts, which cost the inlined
    step more than half its time.
    """
    for n in range(x.shape[0]):
        if active[n]:
            kf_track(n, x, P, z, F, Q, R, update[n])


def _flat_noise(M: np.ndarray, batch: tuple[int, ...], n: int) -> np.ndarray:
    """Noise matrices (..., k, k) as a contiguous (1 or N, k, k) stack for the kernel."""
    k = M.shape[-1]
    if M.ndim == 2:
        return np.ascontiguousarray(M.reshape(1, k, k))
    return np.ascontiguousarray(np.broadcast_to(M, (*batch, k, k)).reshape(n, k, k))


def _step(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    mask: np.ndarray,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One filter step: predict every active track, then update where ``mask`` is true.

    The one implementation of the Kalman equations (a compiled loop over the tracks, see
    :func:`_kf_step_kernel`); ``x`` is ``(..., 4)``, ``P`` ``(..., 4, 4)``, ``z``
    ``(..., 2)``, ``Q`` and ``R`` broadcastable; ``active`` (default: all) selects the tracks
    that move at all.
    """
    batch = x.shape[:-1]
    n = int(np.prod(batch, dtype=np.int64))
    xf = np.ascontiguousarray(x, dtype=float).reshape(n, 4)
    Pf = np.ascontiguousarray(P, dtype=float).reshape(n, 4, 4)
    zf = np.ascontiguousarray(np.broadcast_to(z, (*batch, 2)), dtype=float).reshape(n, 2)
    upd = np.ascontiguousarray(np.broadcast_to(mask, batch), dtype=np.bool_).reshape(n)
    act = (
        np.ones(n, dtype=np.bool_)
        if active is None
        else np.ascontiguousarray(np.broadcast_to(active, batch), dtype=np.bool_).reshape(n)
    )
    x_out, P_out = xf.copy(), Pf.copy()
    _kf_step_kernel(
        x_out, P_out, zf, np.ascontiguousarray(F, dtype=float), _flat_noise(Q, batch, n),
        _flat_noise(R, batch, n), upd, act,
    )  # fmt: skip
    return x_out.reshape(*batch, 4), P_out.reshape(*batch, 4, 4)


def _detected(z: np.ndarray) -> np.ndarray:
    """A measurement is used only when both of its coordinates are finite."""
    return np.isfinite(z).all(axis=-1)


# ---------------------------------------------------------------------------------------
# Offline filtering
# ---------------------------------------------------------------------------------------


def filter_tracks(
    z: ArrayLike,
    dt: float,
    *,
    meas_sigma: ArrayLike,
    accel_sigma: ArrayLike,
    x0: ArrayLike,
    P0: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """Run constant-velocity Kalman filters over whole measurement sequences.

    Every step ``k`` first predicts (``x = F x``, ``P = F P F^T + Q``) and then, if
    ``z[..., k, :]`` is finite, updates with that position measurement (Joseph form, as
    ``filterpy.kalman.KalmanFilter.update``); otherwise it coasts on the prediction.
    The result equals stepping one ``filterpy.kalman.KalmanFilter`` per track with the
    same ``F, H, Q, R, x, P`` and calling ``predict()`` then ``update(z)`` /
    ``update(None)``, to floating-point round-off.

    Parameters
    ----------
    z : array_like, shape (..., T, 2)
        Measured positions (m); NaN (in either coordinate) where nothing was detected.
    dt : float
        Time step between measurements (s), > 0.
    meas_sigma : float or array_like
        Standard deviation of each position coordinate's measurement error (m), >= 0.
        An array must broadcast against the leading (track) dimensions ``...``.
    accel_sigma : float or array_like
        Standard deviation of the white acceleration noise (m/s^2), >= 0; scalar or
        broadcastable to the leading dimensions.
    x0 : array_like, shape (..., 4) or (4,)
        Prior mean ``(x, y, vx, vy)`` (m, m/s) *before* the first step.
    P0 : array_like, shape (..., 4, 4) or (4, 4)
        Prior covariance before the first step (SI units squared).

    Returns
    -------
    means : numpy.ndarray, shape (..., T, 4)
        Posterior means after each step (m, m/s).
    covs : numpy.ndarray, shape (..., T, 4, 4)
        Posterior covariances after each step.

    Raises
    ------
    ValueError
        On malformed shapes or invalid ``dt`` / noise levels.
    """
    z = np.asarray(z, dtype=float)
    if z.ndim < 2 or z.shape[-1] != 2:
        raise ValueError(f"z must have shape (..., T, 2), got {z.shape}")
    x0 = np.asarray(x0, dtype=float)
    P0 = np.asarray(P0, dtype=float)
    if x0.ndim < 1 or x0.shape[-1] != 4:
        raise ValueError(f"x0 must have shape (..., 4), got {x0.shape}")
    if P0.ndim < 2 or P0.shape[-2:] != (4, 4):
        raise ValueError(f"P0 must have shape (..., 4, 4), got {P0.shape}")
    F = transition_matrix(dt)
    Q = process_noise(dt, accel_sigma)
    R = measurement_noise(meas_sigma)
    T = z.shape[-2]
    batch = np.broadcast_shapes(
        z.shape[:-2], x0.shape[:-1], P0.shape[:-2], Q.shape[:-2], R.shape[:-2]
    )
    x = np.broadcast_to(x0, (*batch, 4)).copy()
    P = np.broadcast_to(P0, (*batch, 4, 4)).copy()
    mask = _detected(z)
    means = np.empty((*batch, T, 4))
    covs = np.empty((*batch, T, 4, 4))
    for k in range(T):
        x, P = _step(x, P, z[..., k, :], F, Q, R, mask[..., k])
        means[..., k, :] = x
        covs[..., k, :, :] = P
    return means, covs


# ---------------------------------------------------------------------------------------
# Online bank of trackers
# ---------------------------------------------------------------------------------------


class TrackBank:
    """Batched online CV Kalman trackers, one per (episode, obstacle) — shape (B, M).

    A track is uninitialised until its first detection.  At that detection it is set to
    ``x = (zx, zy, 0, 0)`` and
    ``P = diag(meas_sigma**2, meas_sigma**2, init_vel_sigma**2, init_vel_sigma**2)``
    without a predict or update on that step.  On every later step it predicts, and
    updates where detected (coasting on the prediction through dropouts).  The predict
    and update equations are the ones :func:`filter_tracks` uses, so after its first
    detection at step ``k0`` a track equals ``filter_tracks`` run on the measurements
    from ``k0 + 1`` on, with the initial state above as the prior.

    Parameters
    ----------
    shape : tuple of int
        Shape of the bank, e.g. ``(B, M)`` for B episodes with M obstacles each.
    dt : float
        Time between calls to :meth:`step` (s), > 0.
    meas_sigma : float or array_like
        Position measurement noise standard deviation (m), >= 0; a scalar or an array
        broadcastable to ``shape`` in the numpy sense (e.g. ``(B, 1)`` for per-episode
        noise).
    accel_sigma : float or array_like
        White acceleration noise standard deviation (m/s^2), >= 0; scalar or
        broadcastable to ``shape``.
    init_vel_sigma : float
        Prior standard deviation of each velocity component at initiation (m/s), >= 0.

    Notes
    -----
    One :meth:`step` is one compiled pass over the tracks (uninitialised ones are skipped)
    plus a few numpy calls for initiation.
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        dt: float,
        *,
        meas_sigma: ArrayLike,
        accel_sigma: ArrayLike,
        init_vel_sigma: float,
    ) -> None:
        self._shape = tuple(int(s) for s in shape)
        if any(s < 0 for s in self._shape):
            raise ValueError(f"shape must be non-negative, got {shape!r}")
        self._dt = _check_dt(dt)
        ms = np.broadcast_to(_check_sigma("meas_sigma", meas_sigma), self._shape)
        # Raises ValueError unless accel_sigma broadcasts to the bank's shape.
        np.broadcast_to(_check_sigma("accel_sigma", accel_sigma), self._shape)
        ivs = float(_check_sigma("init_vel_sigma", init_vel_sigma))
        self._F = transition_matrix(self._dt)
        # Keep Q and R at their natural (broadcastable) shape: scalars stay (4, 4).
        self._Q = process_noise(self._dt, np.asarray(accel_sigma, dtype=float))
        self._R = measurement_noise(np.asarray(meas_sigma, dtype=float))
        P_init = np.zeros((*self._shape, 4, 4))
        P_init[..., 0, 0] = ms**2
        P_init[..., 1, 1] = ms**2
        P_init[..., 2, 2] = ivs**2
        P_init[..., 3, 3] = ivs**2
        self._P_init = P_init
        self.reset()

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the bank (number of tracks along each dimension)."""
        return self._shape

    @property
    def dt(self) -> float:
        """Time step between calls to :meth:`step` (s)."""
        return self._dt

    @property
    def initialized(self) -> np.ndarray:
        """Boolean array of ``shape``: which tracks have had their first detection."""
        return self._init.copy()

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(F, Q, R, P_init)`` as the compiled step takes them: ``F`` (4, 4), ``Q`` (1 or N,
        4, 4), ``R`` (1 or N, 2, 2), ``P_init`` (N, 4, 4), with ``N`` the tracks in C order."""
        n = int(np.prod(self._shape, dtype=np.int64))
        return (
            self._F,
            _flat_noise(self._Q, self._shape, n),
            _flat_noise(self._R, self._shape, n),
            np.ascontiguousarray(self._P_init.reshape(n, 4, 4)),
        )

    def reset(self) -> None:
        """Forget all tracks (every track becomes uninitialised)."""
        self._x = np.zeros((*self._shape, 4))
        self._P = np.zeros((*self._shape, 4, 4))
        self._init = np.zeros(self._shape, dtype=bool)

    def drop(self, mask: ArrayLike) -> None:
        """Forget the tracks where ``mask`` is True (they become uninitialised): an obstacle
        that has left; if its slot is detected again, a new track starts there."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != self._shape:
            raise ValueError(f"mask must have shape {self._shape}, got {m.shape}")
        self._init = self._init & ~m
        self._x = np.where(m[..., None], 0.0, self._x)
        self._P = np.where(m[..., None, None], 0.0, self._P)

    def step(self, z: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every track by one time step with this step's detections.

        Parameters
        ----------
        z : array_like, shape (*shape, 2)
            Measured obstacle positions (m); NaN (in either coordinate) where the
            obstacle was not detected this step.

        Returns
        -------
        mean : numpy.ndarray, shape (*shape, 4)
            Posterior means ``(x, y, vx, vy)`` (m, m/s); NaN for uninitialised tracks.
        cov : numpy.ndarray, shape (*shape, 4, 4)
            Posterior covariances; NaN for uninitialised tracks.
        initialized : numpy.ndarray of bool, shape (*shape,)
            Which tracks have been initialised (by this or an earlier detection).
        """
        z = np.asarray(z, dtype=float)
        if z.shape != (*self._shape, 2):
            raise ValueError(f"z must have shape {(*self._shape, 2)}, got {z.shape}")
        detected = _detected(z)
        x, P = _step(
            self._x, self._P, z, self._F, self._Q, self._R, detected & self._init, self._init
        )
        new = detected & ~self._init
        if np.any(new):
            x_born = np.zeros((*self._shape, 4))
            x_born[..., :2] = np.where(new[..., None], z, 0.0)
            x = np.where(new[..., None], x_born, x)
            P = np.where(new[..., None, None], self._P_init, P)
        self._init = self._init | new
        # Uninitialised tracks keep an all-zero state so that nothing is propagated.
        live = self._init
        self._x = np.where(live[..., None], x, 0.0)
        self._P = np.where(live[..., None, None], P, 0.0)
        mean = np.where(live[..., None], self._x, np.nan)
        cov = np.where(live[..., None, None], self._P, np.nan)
        return mean, cov, live.copy()
