"""Tests for avo_verify.tracking: the batched CV Kalman filter against filterpy."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from avo_verify.tracking import (
    TrackBank,
    filter_tracks,
    measurement_noise,
    process_noise,
    transition_matrix,
)

LEADING_SHAPES = [(), (1,), (3,), (2, 3)]

# Parameter ranges for the filterpy comparison.  They span two orders of magnitude in
# every noise level; the lower bound on accel_sigma keeps the covariance from collapsing
# towards singularity over 30 steps, where two correct implementations would differ by
# more than round-off (zero process noise is covered separately below).
dts = st.floats(0.01, 1.0)
meas_sigmas = st.floats(0.05, 5.0)
accel_sigmas = st.floats(0.05, 5.0)
prior_scales = st.floats(0.1, 10.0)
seeds = st.integers(0, 2**32 - 1)


def _assert_close_scaled(actual: np.ndarray, desired: np.ndarray, *, ndim: int, floor: float):
    """``assert_allclose(rtol=1e-9)`` with ``atol = 1e-9 * scale`` of each vector/matrix.

    ``scale`` is the largest magnitude in each trailing ``ndim``-dimensional block of
    ``desired`` (each mean vector or covariance matrix at one step), at least ``floor``.
    """
    axes = tuple(range(-ndim, 0))
    scale = np.maximum(np.max(np.abs(desired), axis=axes, keepdims=True), floor)
    assert actual.shape == desired.shape
    np.testing.assert_allclose(actual / scale, desired / scale, rtol=1e-9, atol=1e-9)


def _filterpy_reference(z, dt, meas_sigma, accel_sigma, x0, P0):
    """Loop over filterpy KalmanFilters, one per track; z is (N, T, 2)."""
    n, T, _ = z.shape
    means = np.empty((n, T, 4))
    covs = np.empty((n, T, 4, 4))
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    q = Q_discrete_white_noise(dim=2, dt=dt, var=accel_sigma**2)
    Q = np.zeros((4, 4))
    Q[np.ix_([0, 2], [0, 2])] = q
    Q[np.ix_([1, 3], [1, 3])] = q
    for i in range(n):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = F
        kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        kf.Q = Q
        kf.R = meas_sigma**2 * np.eye(2)
        kf.x = x0[i].reshape(4, 1).copy()
        kf.P = P0[i].copy()
        for k in range(T):
            kf.predict()
            zk = z[i, k]
            kf.update(zk.copy() if np.all(np.isfinite(zk)) else None)
            means[i, k] = kf.x[:, 0]
            covs[i, k] = kf.P
    return means, covs


def _random_spd(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> np.ndarray:
    A = rng.normal(0.0, scale, (*shape, 4, 4))
    return A @ np.swapaxes(A, -1, -2) + (0.05 * scale) ** 2 * np.eye(4)


def _random_measurements(rng, shape, T, p_drop):
    z = rng.normal(0.0, 30.0, (*shape, T, 2))
    z[rng.random((*shape, T)) < p_drop] = np.nan
    return z


# ---------------------------------------------------------------------------------------
# Model matrices
# ---------------------------------------------------------------------------------------


@given(dt=st.floats(1e-3, 10.0), accel_sigma=st.floats(0.0, 100.0))
def test_process_noise_equals_filterpy_blocks(dt, accel_sigma):
    Q = process_noise(dt, accel_sigma)
    q = Q_discrete_white_noise(dim=2, dt=dt, var=accel_sigma**2)
    np.testing.assert_allclose(Q[np.ix_([0, 2], [0, 2])], q, rtol=1e-14, atol=0)
    np.testing.assert_allclose(Q[np.ix_([1, 3], [1, 3])], q, rtol=1e-14, atol=0)
    cross = np.ones((4, 4), dtype=bool)
    cross[np.ix_([0, 2], [0, 2])] = False
    cross[np.ix_([1, 3], [1, 3])] = False
    assert np.all(Q[cross] == 0.0)
    # filterpy's own interleaving for the (x, y, vx, vy) order gives the same matrix.
    q_by_derivative = Q_discrete_white_noise(
        dim=2, dt=dt, var=accel_sigma**2, block_size=2, order_by_dim=False
    )
    np.testing.assert_allclose(Q, q_by_derivative, rtol=1e-14, atol=0)


def test_process_noise_closed_form_and_arrays():
    Q = process_noise(0.5, np.array([[1.0], [2.0]]))
    assert Q.shape == (2, 1, 4, 4)
    # var * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] with dt = 0.5, var = 4.
    np.testing.assert_allclose(Q[1, 0, 0, 0], 4 * 0.5**4 / 4)
    np.testing.assert_allclose(Q[1, 0, 1, 3], 4 * 0.5**3 / 2)
    np.testing.assert_allclose(Q[1, 0, 3, 3], 4 * 0.5**2)
    np.testing.assert_allclose(Q[1, 0], 4 * Q[0, 0])


def test_transition_and_measurement_matrices():
    F = transition_matrix(0.2)
    np.testing.assert_array_equal(F, [[1, 0, 0.2, 0], [0, 1, 0, 0.2], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_array_equal(F @ np.array([1.0, 2.0, 3.0, -4.0]), [1.6, 1.2, 3.0, -4.0])
    R = measurement_noise(np.array([0.5, 2.0]))
    np.testing.assert_array_equal(R, [[[0.25, 0], [0, 0.25]], [[4.0, 0], [0, 4.0]]])


@pytest.mark.parametrize("bad", [0.0, -0.1, np.inf, np.nan])
def test_invalid_dt_rejected(bad):
    with pytest.raises(ValueError):
        transition_matrix(bad)
    with pytest.raises(ValueError):
        filter_tracks(
            np.zeros((3, 2)), bad, meas_sigma=1, accel_sigma=1, x0=np.zeros(4), P0=np.eye(4)
        )


# ---------------------------------------------------------------------------------------
# filter_tracks against filterpy (the central test)
# ---------------------------------------------------------------------------------------


@settings(deadline=None)
@given(
    shape=st.sampled_from(LEADING_SHAPES),
    T=st.integers(1, 30),
    dt=dts,
    meas_sigma=meas_sigmas,
    accel_sigma=accel_sigmas,
    prior_scale=prior_scales,
    p_drop=st.sampled_from([0.0, 0.2, 0.5, 0.9, 1.0]),
    shared_prior=st.booleans(),
    seed=seeds,
)
@pytest.mark.slow
def test_filter_tracks_equals_filterpy(
    shape, T, dt, meas_sigma, accel_sigma, prior_scale, p_drop, shared_prior, seed
):
    rng = np.random.default_rng(seed)
    z = _random_measurements(rng, shape, T, p_drop)
    prior_shape = () if shared_prior else shape
    x0 = rng.normal(0.0, 30.0, (*prior_shape, 4))
    P0 = _random_spd(rng, prior_shape, prior_scale)

    means, covs = filter_tracks(z, dt, meas_sigma=meas_sigma, accel_sigma=accel_sigma, x0=x0, P0=P0)
    assert means.shape == (*shape, T, 4)
    assert covs.shape == (*shape, T, 4, 4)

    n = int(np.prod(shape, dtype=int))
    ref_m, ref_c = _filterpy_reference(
        z.reshape(n, T, 2),
        dt,
        meas_sigma,
        accel_sigma,
        np.broadcast_to(x0, (*shape, 4)).reshape(n, 4),
        np.broadcast_to(P0, (*shape, 4, 4)).reshape(n, 4, 4),
    )
    _assert_close_scaled(means.reshape(n, T, 4), ref_m, ndim=1, floor=1.0)
    _assert_close_scaled(covs.reshape(n, T, 4, 4), ref_c, ndim=2, floor=1e-300)


def test_filter_tracks_zero_process_noise_equals_filterpy():
    rng = np.random.default_rng(7)
    z = _random_measurements(rng, (4,), 25, 0.3)
    x0 = rng.normal(0.0, 10.0, (4, 4))
    P0 = _random_spd(rng, (4,), 2.0)
    means, covs = filter_tracks(z, 0.1, meas_sigma=0.5, accel_sigma=0.0, x0=x0, P0=P0)
    ref_m, ref_c = _filterpy_reference(z, 0.1, 0.5, 0.0, x0, P0)
    _assert_close_scaled(means, ref_m, ndim=1, floor=1.0)
    _assert_close_scaled(covs, ref_c, ndim=2, floor=1e-300)


def test_filter_tracks_update_reduces_and_dropout_keeps_prediction():
    """A detection shrinks the position variance; a dropout step is the pure prediction."""
    x0 = np.array([0.0, 0.0, 1.0, -2.0])
    P0 = np.diag([4.0, 4.0, 1.0, 1.0])
    z = np.array([[0.5, -0.5], [np.nan, np.nan]])
    dt = 0.5
    means, covs = filter_tracks(z, dt, meas_sigma=1.0, accel_sigma=0.3, x0=x0, P0=P0)
    F, Q = transition_matrix(dt), process_noise(dt, 0.3)
    P_pred = F @ P0 @ F.T + Q
    assert covs[0, 0, 0] < P_pred[0, 0]
    # Scalar check of the x-axis update: gain = Pxx / (Pxx + r).
    gain = P_pred[0, 0] / (P_pred[0, 0] + 1.0)
    np.testing.assert_allclose(means[0, 0], 0.5 + gain * (0.5 - 0.5), rtol=1e-12)
    np.testing.assert_allclose(means[0, 1], -1.0 + gain * (-0.5 + 1.0), rtol=1e-12)
    np.testing.assert_allclose(means[1], F @ means[0], rtol=1e-12)
    np.testing.assert_allclose(covs[1], F @ covs[0] @ F.T + Q, rtol=1e-12)


def test_filter_tracks_partial_nan_is_a_dropout():
    z_both = np.array([[1.0, 2.0], [np.nan, np.nan], [3.0, 1.0]])
    z_one = z_both.copy()
    z_one[1] = [5.0, np.nan]
    kw = dict(meas_sigma=0.4, accel_sigma=1.0, x0=np.zeros(4), P0=np.eye(4))
    m1, c1 = filter_tracks(z_both, 0.1, **kw)
    m2, c2 = filter_tracks(z_one, 0.1, **kw)
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(c1, c2)
    assert np.all(np.isfinite(m2))


def test_filter_tracks_array_noise_matches_per_track_scalars():
    rng = np.random.default_rng(3)
    z = _random_measurements(rng, (3, 2), 12, 0.3)
    meas = np.array([[0.1], [1.0], [3.0]])
    accel = np.array([0.2, 2.0])
    x0 = rng.normal(0.0, 5.0, (3, 2, 4))
    P0 = _random_spd(rng, (3, 2), 1.0)
    means, covs = filter_tracks(z, 0.2, meas_sigma=meas, accel_sigma=accel, x0=x0, P0=P0)
    for i in range(3):
        for j in range(2):
            m, c = filter_tracks(
                z[i, j],
                0.2,
                meas_sigma=float(meas[i, 0]),
                accel_sigma=float(accel[j]),
                x0=x0[i, j],
                P0=P0[i, j],
            )
            np.testing.assert_allclose(means[i, j], m, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(covs[i, j], c, rtol=1e-12, atol=1e-12)


def test_filter_tracks_shape_errors():
    kw = dict(meas_sigma=1.0, accel_sigma=1.0)
    with pytest.raises(ValueError):
        filter_tracks(np.zeros((5, 3)), 0.1, x0=np.zeros(4), P0=np.eye(4), **kw)
    with pytest.raises(ValueError):
        filter_tracks(np.zeros((5, 2)), 0.1, x0=np.zeros(3), P0=np.eye(4), **kw)
    with pytest.raises(ValueError):
        filter_tracks(np.zeros((5, 2)), 0.1, x0=np.zeros(4), P0=np.eye(3), **kw)
    with pytest.raises(ValueError):
        filter_tracks(
            np.zeros((5, 2)), 0.1, x0=np.zeros(4), P0=np.eye(4), meas_sigma=-1.0, accel_sigma=1.0
        )


# ---------------------------------------------------------------------------------------
# TrackBank
# ---------------------------------------------------------------------------------------


def _init_cov(meas_sigma: float, init_vel_sigma: float) -> np.ndarray:
    return np.diag([meas_sigma**2, meas_sigma**2, init_vel_sigma**2, init_vel_sigma**2])


@settings(deadline=None)
@given(
    shape=st.sampled_from([(1,), (4,), (2, 3)]),
    T=st.integers(1, 25),
    dt=dts,
    meas_sigma=meas_sigmas,
    accel_sigma=accel_sigmas,
    init_vel_sigma=st.floats(0.1, 10.0),
    p_drop=st.sampled_from([0.0, 0.3, 0.7]),
    seed=seeds,
)
@pytest.mark.slow
def test_trackbank_equals_filter_tracks_after_initiation(
    shape, T, dt, meas_sigma, accel_sigma, init_vel_sigma, p_drop, seed
):
    """A track first detected at step k0 is initialised there (no predict/update), and
    from k0 + 1 on it equals filter_tracks(z[k0+1:]) started from that initial state."""
    rng = np.random.default_rng(seed)
    z = _random_measurements(rng, shape, T, p_drop)
    first = rng.integers(0, T + 1, shape)  # T means "never detected"
    steps = np.arange(T)
    z[steps < first[..., None]] = np.nan
    has_first = first < T
    idx = np.nonzero(has_first)
    z[(*idx, first[idx])] = rng.normal(0.0, 30.0, (len(idx[0]), 2))  # detected at k0

    bank = TrackBank(
        shape, dt, meas_sigma=meas_sigma, accel_sigma=accel_sigma, init_vel_sigma=init_vel_sigma
    )
    out = [bank.step(z[..., k, :]) for k in range(T)]
    means = np.stack([o[0] for o in out], axis=-2)
    covs = np.stack([o[1] for o in out], axis=-3)
    inits = np.stack([o[2] for o in out], axis=-1)

    np.testing.assert_array_equal(inits, steps >= first[..., None])
    P_init = _init_cov(meas_sigma, init_vel_sigma)
    for track in np.ndindex(*shape):
        k0 = int(first[track])
        assert np.all(np.isnan(means[track][:k0])) and np.all(np.isnan(covs[track][:k0]))
        if k0 == T:
            continue
        x_init = np.array([*z[track][k0], 0.0, 0.0])
        np.testing.assert_array_equal(means[track][k0], x_init)
        np.testing.assert_array_equal(covs[track][k0], P_init)
        if k0 + 1 < T:
            m_ref, c_ref = filter_tracks(
                z[track][k0 + 1 :],
                dt,
                meas_sigma=meas_sigma,
                accel_sigma=accel_sigma,
                x0=x_init,
                P0=P_init,
            )
            _assert_close_scaled(means[track][k0 + 1 :], m_ref, ndim=1, floor=1.0)
            _assert_close_scaled(covs[track][k0 + 1 :], c_ref, ndim=2, floor=1e-300)


def test_trackbank_first_detection_at_step_zero_equals_filter_tracks_on_the_rest():
    rng = np.random.default_rng(11)
    z = _random_measurements(rng, (5, 3), 20, 0.25)
    z[..., 0, :] = rng.normal(0.0, 10.0, (5, 3, 2))
    kw = dict(meas_sigma=0.3, accel_sigma=1.5)
    bank = TrackBank((5, 3), 0.1, init_vel_sigma=4.0, **kw)
    out = [bank.step(z[..., k, :]) for k in range(20)]
    means = np.stack([o[0] for o in out], axis=-2)
    covs = np.stack([o[1] for o in out], axis=-3)
    x0 = np.concatenate([z[..., 0, :], np.zeros((5, 3, 2))], axis=-1)
    m_ref, c_ref = filter_tracks(z[..., 1:, :], 0.1, x0=x0, P0=_init_cov(0.3, 4.0), **kw)
    np.testing.assert_array_equal(means[..., 0, :], x0)
    _assert_close_scaled(means[..., 1:, :], m_ref, ndim=1, floor=1.0)
    _assert_close_scaled(covs[..., 1:, :, :], c_ref, ndim=2, floor=1e-300)


@given(
    dt=dts,
    meas_sigma=meas_sigmas,
    accel_sigma=st.floats(0.0, 5.0),
    init_vel_sigma=st.floats(0.01, 10.0),
    n_detect=st.integers(1, 6),
    n_coast=st.integers(2, 30),
    seed=seeds,
)
def test_trackbank_coasting_grows_position_variance(
    dt, meas_sigma, accel_sigma, init_vel_sigma, n_detect, n_coast, seed
):
    rng = np.random.default_rng(seed)
    shape = (3, 2)
    bank = TrackBank(
        shape, dt, meas_sigma=meas_sigma, accel_sigma=accel_sigma, init_vel_sigma=init_vel_sigma
    )
    for _ in range(n_detect):
        mean, cov, init = bank.step(rng.normal(0.0, 10.0, (*shape, 2)))
    assert init.all()
    missing = np.full((*shape, 2), np.nan)
    F = transition_matrix(dt)
    prev_mean, prev_var = mean, cov[..., [0, 1], [0, 1]]
    for _ in range(n_coast):
        mean, cov, init = bank.step(missing)
        var = cov[..., [0, 1], [0, 1]]
        assert init.all()
        assert np.all(var > prev_var)
        # Coasting is the pure constant-velocity prediction of the mean.
        np.testing.assert_allclose(mean, prev_mean @ F.T, rtol=1e-12, atol=1e-9)
        prev_mean, prev_var = mean, var


@given(
    shape=st.sampled_from([(1,), (3,), (2, 2)]),
    dt=st.floats(0.01, 1.0),
    gap=st.integers(1, 5),
    lead=st.integers(0, 3),
    init_vel_sigma=st.floats(0.1, 20.0),
    seed=seeds,
)
def test_trackbank_noiseless_recovers_velocity_after_two_detections(
    shape, dt, gap, lead, init_vel_sigma, seed
):
    """Zero measurement and process noise on an exactly constant-velocity trajectory:
    the second detection (``gap`` steps after the first) gives the true velocity."""
    rng = np.random.default_rng(seed)
    p0 = rng.uniform(-50.0, 50.0, (*shape, 2))
    v = rng.uniform(-10.0, 10.0, (*shape, 2))
    bank = TrackBank(shape, dt, meas_sigma=0.0, accel_sigma=0.0, init_vel_sigma=init_vel_sigma)
    missing = np.full((*shape, 2), np.nan)
    for _ in range(lead):
        bank.step(missing)
    bank.step(p0)
    for _ in range(gap - 1):
        bank.step(missing)
    mean, cov, init = bank.step(p0 + gap * dt * v)
    assert init.all()
    tol = 1e-9 * (1.0 + np.abs(p0).max() + np.abs(v).max()) / dt
    np.testing.assert_allclose(mean[..., 2:], v, rtol=0, atol=tol)
    np.testing.assert_allclose(mean[..., :2], p0 + gap * dt * v, rtol=0, atol=tol)
    # A noiseless position fix leaves no position uncertainty.
    prior_pos_var = (gap * dt * init_vel_sigma) ** 2
    np.testing.assert_allclose(cov[..., :2, :2], 0.0, atol=1e-9 * prior_pos_var)


def test_trackbank_per_episode_noise_matches_separate_banks():
    rng = np.random.default_rng(5)
    B, M, T = 3, 2, 15
    meas = np.array([[0.1], [0.5], [2.0]])  # (B, 1): one level per episode
    accel = np.array([[0.3], [1.0], [3.0]])
    z = _random_measurements(rng, (B, M), T, 0.3)
    bank = TrackBank((B, M), 0.2, meas_sigma=meas, accel_sigma=accel, init_vel_sigma=2.0)
    singles = [
        TrackBank(
            (M,),
            0.2,
            meas_sigma=float(meas[b, 0]),
            accel_sigma=float(accel[b, 0]),
            init_vel_sigma=2.0,
        )
        for b in range(B)
    ]
    for k in range(T):
        mean, cov, init = bank.step(z[:, :, k])
        for b in range(B):
            m_b, c_b, i_b = singles[b].step(z[b, :, k])
            np.testing.assert_array_equal(init[b], i_b)
            np.testing.assert_allclose(mean[b], m_b, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(cov[b], c_b, rtol=1e-12, atol=1e-12)
    assert bank.initialized.any()
    # The noise levels actually differ between episodes.
    assert not np.allclose(cov[0], cov[2], equal_nan=True)


def test_trackbank_uninitialised_reset_and_no_aliasing():
    bank = TrackBank((2, 3), 0.1, meas_sigma=0.5, accel_sigma=1.0, init_vel_sigma=3.0)
    assert bank.shape == (2, 3) and bank.dt == 0.1
    missing = np.full((2, 3, 2), np.nan)
    mean, cov, init = bank.step(missing)
    assert mean.shape == (2, 3, 4) and cov.shape == (2, 3, 4, 4) and init.shape == (2, 3)
    assert not init.any() and np.isnan(mean).all() and np.isnan(cov).all()

    z = missing.copy()
    z[0, 1] = [1.0, 2.0]
    z[1, 2] = [3.0, np.nan]  # one coordinate missing: not a detection
    mean, cov, init = bank.step(z)
    np.testing.assert_array_equal(init, [[False, True, False], [False, False, False]])
    np.testing.assert_array_equal(mean[0, 1], [1.0, 2.0, 0.0, 0.0])
    np.testing.assert_array_equal(cov[0, 1], _init_cov(0.5, 3.0))

    first_run = [bank.step(z) for _ in range(3)]
    first_run[-1][0][...] = 123.0  # mutating a returned array must not affect the bank
    nxt = bank.step(z)
    bank.reset()
    assert not bank.initialized.any()
    mean, _, init = bank.step(missing)
    assert not init.any() and np.isnan(mean).all()
    bank.reset()
    rerun = [bank.step(z) for _ in range(5)]
    np.testing.assert_array_equal(rerun[1][0], first_run[0][0])
    np.testing.assert_array_equal(rerun[4][0], nxt[0])
    np.testing.assert_array_equal(rerun[4][1], nxt[1])


def test_trackbank_rejects_bad_input():
    bank = TrackBank((4, 3), 0.1, meas_sigma=0.5, accel_sigma=1.0, init_vel_sigma=1.0)
    with pytest.raises(ValueError):
        bank.step(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        TrackBank((4, 3), 0.1, meas_sigma=np.ones(4), accel_sigma=1.0, init_vel_sigma=1.0)
    with pytest.raises(ValueError):
        TrackBank((4, 3), -0.1, meas_sigma=0.5, accel_sigma=1.0, init_vel_sigma=1.0)


def _dense_step(x, P, z, F, Q, R, update):
    """One filter step with every 4x4 product dense (zeros and ones of F, H and I - K H
    included), each sum over its inner index in order, in Python floats: what the compiled
    step's skipped terms must not change."""

    def mm(A, B):
        return [[sum_in_order(A[i][k] * B[k][j] for k in range(len(B))) for j in range(len(B[0]))]
                for i in range(len(A))]  # fmt: skip

    def sum_in_order(terms):
        acc = None
        for t in terms:
            acc = t if acc is None else acc + t
        return acc

    def T(A):
        return [list(r) for r in zip(*A, strict=True)]

    H = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    xp = [sum_in_order(F[i][k] * x[k] for k in range(4)) for i in range(4)]
    FP = mm(F, P)
    Pp = [
        [a + q for a, q in zip(r, rq, strict=True)] for r, rq in zip(mm(FP, T(F)), Q, strict=True)
    ]
    if not update:
        return xp, Pp
    y = [z[i] - sum_in_order(H[i][k] * xp[k] for k in range(4)) for i in range(2)]
    S = [
        [a + r for a, r in zip(ra, rr, strict=True)]
        for ra, rr in zip(mm(mm(H, Pp), T(H)), R, strict=True)
    ]
    a, b, c, d = S[0][0], S[0][1], S[1][0], S[1][1]
    det = a * d - b * c
    Si = [[d / det, -b / det], [-c / det, a / det]]
    K = mm(mm(Pp, T(H)), Si)
    xn = [xp[i] + sum_in_order(K[i][k] * y[k] for k in range(2)) for i in range(4)]
    KH = mm(K, H)
    A = [[(1.0 if i == j else 0.0) - KH[i][j] for j in range(4)] for i in range(4)]
    KRK = mm(mm(K, R), T(K))
    APA = mm(mm(A, Pp), T(A))
    return xn, [[APA[i][j] + KRK[i][j] for j in range(4)] for i in range(4)]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-100, 100), min_size=4, max_size=4),
    st.lists(st.floats(-3, 3), min_size=16, max_size=16),
    st.lists(st.floats(-50, 50), min_size=2, max_size=2),
    st.floats(0.1, 2.0),
    st.floats(0.0, 1e-2),
    st.floats(1e-3, 4.0),
    st.booleans(),
)
def test_the_compiled_step_gives_the_dense_products_bits(x, a, z, dt, q, r, update):
    # the compiled step skips the exact zeros and ones of F, H and I - K H; it must give
    # the bits of the dense products in filterpy's order
    from avo_verify.tracking import _kf_step_kernel

    A = np.array(a).reshape(4, 4)
    P = A @ A.T + np.eye(4) * 0.1
    F = transition_matrix(dt)
    Q = process_noise(dt, q) if q > 0 else np.zeros((4, 4))
    R = np.eye(2) * r
    want_x, want_P = _dense_step(x, P.tolist(), z, F.tolist(), Q.tolist(), R.tolist(), update)
    xs, Ps = np.array([x], dtype=float), P[None].copy()
    _kf_step_kernel(xs, Ps, np.array([z], dtype=float), F, Q[None], R[None],
                    np.array([update]), np.array([True]))  # fmt: skip

    # bit for bit, but for the sign of an exact zero: the dense sum adds the skipped terms'
    # +0.0 to a -0.0 (x = -0.0 gives +0.0 there), equal as numbers
    def bits(values):
        return [float(v).hex() if v != 0.0 else "zero" for v in values]

    assert bits(xs[0].tolist()) == bits(want_x)
    assert bits(Ps[0].ravel().tolist()) == bits(v for r_ in want_P for v in r_)
