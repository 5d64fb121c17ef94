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
closed-form inverse of the 2x2 innovation covariance; about 0.2 us per track and step,
ten times less than the equivalent stacked numpy ``matmul`` calls it replaced).  filterpy
remains the reference: the test-suite checks that :func:`filter_tracks` equals a loop
over ``filterpy`` filters to round-off, including the Joseph-form covariance update that
``KalmanFilter.update`` uses.

:func:`filter_tracks` (offline, whole sequences) and :class:`TrackBank` (online, one step
at a time) share that one implementation (:func:`_step`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._jit import inlined_kernel, kernel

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
def kf_track(n, x, P, z, F, Q, R, update, w):  # pragma: no cover - compiled
    """Predict track ``n``, then update it with ``z[n]`` if ``update`` (Joseph form), in place.

    ``x`` (N, 4), ``P`` (N, 4, 4), ``z`` (N, 2); ``F`` (4, 4) must be
    :func:`transition_matrix` ``(dt)``; ``Q`` (N or 1, 4, 4) and ``R`` (N or 1, 2, 2); ``w``
    is :func:`kf_workspace`'s tuple of buffers. Every read of ``x[n]`` and ``P[n]`` comes
    before the first write, so the result can overwrite them.

    The equations and the order of operations are those of ``filterpy.kalman.KalmanFilter``:
    ``P = (F P) F^T + Q``, ``S = H P H^T + R``, ``K = P H^T S^-1`` (closed-form 2x2 inverse),
    ``x += K y``, ``P = (I - K H) P (I - K H)^T + K R K^T``, each product summed over its
    inner index in order. The products skip the terms in which ``F``, ``H`` or ``I - K H``
    has an exact 0 (and the multiplications by an exact 1): with finite numbers those terms
    add exactly zero, so the result is bit for bit that of the dense 4x4 products, at about
    half their cost (a test compares with filterpy to 1e-9).
    """
    xp, FP, Pp, K, A, AP, KR = w
    iq = 0 if Q.shape[0] == 1 else n
    ir = 0 if R.shape[0] == 1 else n
    dt = F[0, 2]
    xp[0] = x[n, 0] + dt * x[n, 2]
    xp[1] = x[n, 1] + dt * x[n, 3]
    xp[2] = x[n, 2]
    xp[3] = x[n, 3]
    for j in range(4):  # F P
        FP[0, j] = P[n, 0, j] + dt * P[n, 2, j]
        FP[1, j] = P[n, 1, j] + dt * P[n, 3, j]
        FP[2, j] = P[n, 2, j]
        FP[3, j] = P[n, 3, j]
    for i in range(4):  # (F P) F^T + Q
        Pp[i, 0] = (FP[i, 0] + FP[i, 2] * dt) + Q[iq, i, 0]
        Pp[i, 1] = (FP[i, 1] + FP[i, 3] * dt) + Q[iq, i, 1]
        Pp[i, 2] = FP[i, 2] + Q[iq, i, 2]
        Pp[i, 3] = FP[i, 3] + Q[iq, i, 3]
    if not update:
        for i in range(4):
            x[n, i] = xp[i]
            for j in range(4):
                P[n, i, j] = Pp[i, j]
        return
    y0 = z[n, 0] - xp[0]
    y1 = z[n, 1] - xp[1]
    a = Pp[0, 0] + R[ir, 0, 0]
    b = Pp[0, 1] + R[ir, 0, 1]
    c = Pp[1, 0] + R[ir, 1, 0]
    d = Pp[1, 1] + R[ir, 1, 1]
    det = a * d - b * c
    s00, s01, s10, s11 = d / det, -b / det, -c / det, a / det
    for i in range(4):
        K[i, 0] = Pp[i, 0] * s00 + Pp[i, 1] * s10
        K[i, 1] = Pp[i, 0] * s01 + Pp[i, 1] * s11
        x[n, i] = xp[i] + (K[i, 0] * y0 + K[i, 1] * y1)
        # A = I - K H: columns 0 and 1 carry -K, columns 2 and 3 are the identity's
        A[i, 0] = (1.0 if i == 0 else 0.0) - K[i, 0]
        A[i, 1] = (1.0 if i == 1 else 0.0) - K[i, 1]
        KR[i, 0] = K[i, 0] * R[ir, 0, 0] + K[i, 1] * R[ir, 1, 0]
        KR[i, 1] = K[i, 0] * R[ir, 0, 1] + K[i, 1] * R[ir, 1, 1]
    for i in range(4):  # A Pp
        for j in range(4):
            acc = A[i, 0] * Pp[0, j] + A[i, 1] * Pp[1, j]
            if i >= 2:
                acc += Pp[i, j]
            AP[i, j] = acc
    for i in range(4):  # (A Pp) A^T + K R K^T
        for j in range(4):
            acc = AP[i, 0] * A[j, 0] + AP[i, 1] * A[j, 1]
            if j >= 2:
                acc += AP[i, j]
            P[n, i, j] = acc + (KR[i, 0] * K[j, 0] + KR[i, 1] * K[j, 1])


@kernel
def kf_workspace():  # pragma: no cover - compiled
    """The work buffers of :func:`kf_track`: ``(xp, FP, Pp, K, A, AP, KR)``."""
    return (
        np.empty(4),
        np.empty((4, 4)),
        np.empty((4, 4)),
        np.empty((4, 2)),
        np.empty((4, 4)),
        np.empty((4, 4)),
        np.empty((4, 2)),
    )


@kernel
def _kf_step_kernel(x, P, z, F, Q, R, update, active):  # pragma: no cover - compiled
    """:func:`kf_track` for every active track (in place); inactive tracks are left alone.

    ``update`` and ``active`` are (N,) bools.
    """
    w = kf_workspace()
    for n in range(x.shape[0]):
        if active[n]:
            kf_track(n, x, P, z, F, Q, R, update[n], w)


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
