"""Measurement models and the noisy, tracked sensor.

The physics and the metrics use the true obstacle states; a controller sees only what a
sensor gives it. :class:`NoisySensor` implements the simulator's ``Sensor`` protocol:

1. **Measurement** (:func:`measure`), per step, episode and obstacle, in this order:

   - *detection range*: an obstacle whose true centre is farther than
     ``detection_range`` (m) from the rover's centre is not detected;
   - *detection probability*: a detectable obstacle is detected with probability
     ``detection_probability`` (independent per step and obstacle: dropouts);
   - *range-bearing noise*: the measured position is
     ``p_r + (r + range_sigma n_r) (cos(b + bearing_sigma n_b), sin(b + bearing_sigma n_b))``
     with ``r, b`` the true range (m) and bearing (rad) of the obstacle seen from the rover
     (only when one of the two sigmas is positive; otherwise the true position is used, so
     no round-off is added);
   - *Cartesian noise*: ``+ position_sigma (n_x, n_y)`` (m, per axis).

   Missed detections are NaN measurements.

2. **Tracking**: the measurements feed an :class:`avo_verify.tracking.TrackBank` (one
   constant-velocity Kalman filter per episode and obstacle): a track starts at its first
   detection and coasts on its prediction through dropouts and out of range. The controller
   receives the track means ``(x, y, vx, vy)``, their covariances, and ``visible`` = "the
   track has been initialised"; uninitialised rows are NaN.

3. **Absent obstacles** (a recorded track before its first or after its last sample; its true
   state is NaN): not measured (a NaN measurement; the noise draws are consumed all the same)
   and its Kalman track is dropped (:meth:`~avo_verify.tracking.TrackBank.drop`), so it is
   not ``visible``; an obstacle that appears starts a new track at its first detection.

Random numbers and batch independence
-------------------------------------
Every episode has its own ``numpy.random.Generator`` (PCG64) seeded with
:func:`sensor_seed_sequence` ``(seed, episode)``, the sensor child of
``SeedSequence([seed, episode])`` (:data:`SENSOR_STREAM`). Its draws are consumed in a fixed
layout, five standard normals per step and obstacle (:data:`DRAWS_PER_OBSTACLE`: detection,
range, bearing, x, y; detection uses ``n < Phi^-1(p)``, which has probability ``p``), drawn for
every step whether or not the obstacle is detectable, so episode ``i``'s noise at step ``k`` is
the same whether it runs in a batch of 1 or of 1000, and the same for every method (common
random numbers). The draws are made in blocks of up to :data:`BLOCK_STEPS` steps per episode
(one generator call per episode per block, :func:`block_steps`), which keeps the Python loop
over episodes out of the per-step path; the block size does not change the numbers.

Tracker measurement noise
-------------------------
:class:`~avo_verify.tracking.TrackBank` takes one isotropic measurement sigma per track
(``R = sigma^2 I``). For Cartesian noise alone that is exact. Range-bearing noise is
anisotropic and grows with range (``range_sigma`` radially, ``r bearing_sigma``
tangentially); the filter is given the bounding isotropic sigma at a reference range
:func:`tracker_sigma` ``= sqrt(position_sigma^2 + max(range_sigma, r_ref bearing_sigma)^2)``
with ``r_ref`` the smaller of the detection range and the episode's largest initial
rover-obstacle distance: conservative (overstated) at shorter ranges. The sigma is floored at
:data:`MIN_TRACKER_SIGMA`: a filter with ``R = 0`` and ``Q = 0`` becomes singular
(``S = H P H^T + R = 0``) once two exact positions have fixed the velocity.

Zero noise
----------
With no noise at all (:attr:`NoiseConfig.is_perfect`: both sigmas and the bearing sigma 0,
detection probability 1, infinite range) the sensor returns the true states, zero
covariances and everything visible, exactly as :class:`avo_verify.simulator.PerfectSensor`,
without the filter: a Kalman filter cannot reproduce the truth there, since a track
initialised at its first (exact) position must start from an unknown velocity (its prior is
``init_velocity_sigma``; with ``R = 0`` and a zero prior it is singular), so the first
estimates would be wrong by the obstacle's velocity. The bypass is what makes "zero noise
reproduces the noiseless run" exact (a test compares every metric).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from statistics import NormalDist
from typing import Any

import numpy as np

from ._jit import kernel
from .fused import SensorFeed
from .measurement import measure_batch
from .simulator import Batch
from .tomlspec import Table
from .tracking import TrackBank

__all__ = [
    "BLOCK_BUFFER_DOUBLES",
    "BLOCK_STEPS",
    "DRAWS_PER_OBSTACLE",
    "MIN_TRACKER_SIGMA",
    "PERTURB_STREAM",
    "SENSOR_STREAM",
    "NoiseConfig",
    "NoisySensor",
    "block_steps",
    "episode_seed_sequence",
    "measure",
    "noise_numbers",
    "perturb_seed_sequence",
    "sensor_normals",
    "sensor_seed_sequence",
    "tracker_sigma",
]

PERTURB_STREAM = 0
"""Index of the scenario-perturbation child of ``SeedSequence([seed, episode])``."""
SENSOR_STREAM = 1
"""Index of the sensor-noise child of ``SeedSequence([seed, episode])``."""
_N_STREAMS = 2

DRAWS_PER_OBSTACLE = 5
"""Standard normals per step and obstacle: detection, range, bearing, x, y."""
BLOCK_STEPS = 2048
"""Most steps of noise drawn per episode per generator call (fewer when the batch is large, so
that the buffer stays under :data:`BLOCK_BUFFER_DOUBLES`). A speed knob only: a Generator's
sequence of normals is the same however it is cut into calls. Each call has a fixed cost
besides its normals (numba unboxes the Generator through ctypes), so long blocks keep it a
small share of a campaign episode's CPU."""
BLOCK_BUFFER_DOUBLES = 2**21
"""Largest noise buffer of one sensor (doubles; 16 MiB)."""


def block_steps(n_episodes: int, n_obstacles: int) -> int:
    """Steps drawn per generator call for a batch of this shape (8 to :data:`BLOCK_STEPS`)."""
    per_step = max(n_episodes * n_obstacles * DRAWS_PER_OBSTACLE, 1)
    return int(min(BLOCK_STEPS, max(8, BLOCK_BUFFER_DOUBLES // per_step)))


MIN_TRACKER_SIGMA = 1e-6
"""Floor of the tracker's measurement sigma (m); see the module docstring."""


def episode_seed_sequence(seed: int, episode: int) -> np.random.SeedSequence:
    """``SeedSequence([seed, episode])``: the root of everything random in one episode.

    Parameters
    ----------
    seed : int
        Campaign seed (non-negative).
    episode : int
        Episode index (non-negative).
    """
    return np.random.SeedSequence([int(seed), int(episode)])


def _child(seed: int, episode: int, stream: int) -> np.random.SeedSequence:
    # spawn() on a fresh root is deterministic: child j has spawn_key (j,)
    return episode_seed_sequence(seed, episode).spawn(_N_STREAMS)[stream]


def perturb_seed_sequence(seed: int, episode: int) -> np.random.SeedSequence:
    """The scenario-perturbation stream of episode ``episode`` (child :data:`PERTURB_STREAM`)."""
    return _child(seed, episode, PERTURB_STREAM)


def sensor_seed_sequence(seed: int, episode: int) -> np.random.SeedSequence:
    """The sensor-noise stream of episode ``episode`` (child :data:`SENSOR_STREAM`)."""
    return _child(seed, episode, SENSOR_STREAM)


def sensor_normals(seed: int, episode: int, n_steps: int, n_obstacles: int) -> np.ndarray:
    """The standard normals :class:`NoisySensor` consumes in episode ``episode``.

    Returns
    -------
    ndarray, shape (n_steps, n_obstacles, 5)
        The first ``n_steps * n_obstacles * 5`` normals of :func:`sensor_seed_sequence`
        ``(seed, episode)``, in the sensor's layout (step, obstacle, draw). Passing them as
        ``NoisySensor(config, inputs=...)`` gives the numbers of the seeded sensor exactly.
    """
    gen = np.random.Generator(np.random.PCG64(sensor_seed_sequence(seed, episode)))
    return gen.standard_normal((int(n_steps), int(n_obstacles), DRAWS_PER_OBSTACLE))


def float_fields(obj: Any, nonnegative: Sequence[str] = ()) -> None:
    """Coerce every field of the frozen dataclass ``obj`` to float, refusing non-numbers
    (booleans included), and check that the fields ``nonnegative`` are finite and >= 0.

    Raises
    ------
    ValueError
        ``"NAME: expected a number, got ..."`` or ``"NAME: must be finite and >= 0, got ..."``.
    """
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"{f.name}: expected a number, got {v!r}")
        object.__setattr__(obj, f.name, float(v))
    for name in nonnegative:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement and tracker parameters (the ``[noise]`` table of a campaign spec).

    Attributes
    ----------
    position_sigma : float
        Cartesian position noise, standard deviation per axis (m), >= 0.
    range_sigma : float
        Range noise standard deviation (m), >= 0.
    bearing_sigma_deg : float
        Bearing noise standard deviation (deg), >= 0.
    detection_range : float
        Largest centre-to-centre distance at which an obstacle is detected (m), > 0;
        ``inf`` for no limit.
    detection_probability : float
        Probability of detecting a detectable obstacle at one step, in [0, 1].
    accel_sigma : float
        Tracker process noise: white acceleration standard deviation (m/s^2), >= 0.
    init_velocity_sigma : float
        Tracker prior standard deviation of each velocity component at track initiation
        (m/s), > 0.
    """

    position_sigma: float = 0.0
    range_sigma: float = 0.0
    bearing_sigma_deg: float = 0.0
    detection_range: float = math.inf
    detection_probability: float = 1.0
    accel_sigma: float = 0.0
    init_velocity_sigma: float = 0.1

    def __post_init__(self) -> None:
        float_fields(self, ("position_sigma", "range_sigma", "bearing_sigma_deg", "accel_sigma"))
        if not (math.isfinite(self.init_velocity_sigma) and self.init_velocity_sigma > 0.0):
            raise ValueError(
                f"init_velocity_sigma: must be finite and > 0 m/s, got {self.init_velocity_sigma!r}"
            )
        if not (self.detection_range > 0.0):  # inf allowed, NaN refused
            raise ValueError(f"detection_range: must be > 0 m, got {self.detection_range!r}")
        if not (0.0 <= self.detection_probability <= 1.0):
            raise ValueError(
                f"detection_probability: must be in [0, 1], got {self.detection_probability!r}"
            )

    @property
    def bearing_sigma(self) -> float:
        """Bearing noise standard deviation (rad)."""
        return math.radians(self.bearing_sigma_deg)

    @property
    def is_perfect(self) -> bool:
        """No noise, no dropouts, no range limit: the sensor returns the truth."""
        return (
            self.position_sigma == 0.0
            and self.range_sigma == 0.0
            and self.bearing_sigma_deg == 0.0
            and self.detection_probability == 1.0
            and math.isinf(self.detection_range)
        )

    @classmethod
    def from_table(cls, table: Table) -> NoiseConfig:
        """The one parser of a ``[noise]`` table (campaign and gate specs, counterexamples).

        Every key is optional (defaults: no noise); ``detection_range`` may be ``inf`` (also
        the string ``"inf"`` that :meth:`to_dict` writes).

        Raises
        ------
        InputError
            (the table's error class) naming the file, ``noise.KEY`` and the reason.
        """
        t = Table(table.data, table.source, table.path, allowed=_NOISE_KEYS, error=table.error)
        kw: dict[str, float] = {}
        for k in t:
            if k == "detection_probability":
                kw[k] = t.number(k, lo=0.0, hi=1.0, what="a probability")
            elif k == "detection_range":
                kw[k] = t.number(k, lo=0.0, lo_open=True, allow_inf=True, unit=" m (or inf)")
            elif k == "init_velocity_sigma":
                kw[k] = t.number(k, lo=0.0, lo_open=True, unit=" m/s")
            elif k == "bearing_sigma_deg":  # beyond half a turn a bearing noise wraps around
                kw[k] = t.number(k, lo=0.0, hi=180.0, unit=" deg", what="a standard deviation")
            else:
                kw[k] = t.number(k, lo=0.0, what="a standard deviation")
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (``inf`` as the string ``"inf"``): the one
        serialised form, read back by :meth:`from_table`."""
        return {k: ("inf" if math.isinf(v) else v) for k, v in asdict(self).items()}


_NOISE_KEYS = tuple(f.name for f in fields(NoiseConfig))


@kernel
def _fill_normals(gen, out):  # pragma: no cover - compiled
    """``gen.standard_normal(out=out)`` for a C-contiguous ``out``, compiled: numba's
    ``Generator`` draws the same numbers as numpy's (same ziggurat, same bit generator; a test
    compares them), at less cost per normal than numpy's for these block sizes."""
    flat = out.reshape(-1)
    for i in range(flat.size):
        flat[i] = gen.standard_normal()


def _detection_threshold(p: float) -> float:
    """``Phi^-1(p)``: a standard normal is below it with probability ``p``."""
    if p >= 1.0:
        return math.inf
    if p <= 0.0:
        return -math.inf
    return NormalDist().inv_cdf(p)


def tracker_sigma(config: NoiseConfig, reference_range: np.ndarray | float) -> np.ndarray:
    """Isotropic measurement sigma the tracker is given (m), see the module docstring.

    Parameters
    ----------
    config : NoiseConfig
    reference_range : float or ndarray
        Range at which the bearing noise is converted to metres (m).

    Returns
    -------
    ndarray
        ``max(sqrt(position_sigma^2 + max(range_sigma, r_ref bearing_sigma)^2),
        MIN_TRACKER_SIGMA)``, of the shape of ``reference_range``.
    """
    r_ref = np.asarray(reference_range, dtype=float)
    polar = np.maximum(config.range_sigma, r_ref * config.bearing_sigma)
    return np.maximum(np.sqrt(config.position_sigma**2 + polar**2), MIN_TRACKER_SIGMA)


def measure(
    rover_xy: np.ndarray, truth: np.ndarray, draws: np.ndarray, config: NoiseConfig
) -> np.ndarray:
    """Position measurements of one step (the measurement model of the module docstring).

    Parameters
    ----------
    rover_xy : ndarray, shape (B, 2)
        True rover positions (m).
    truth : ndarray, shape (B, M, 2) or (B, M, 4)
        True obstacle positions (m) (velocities, if present, are ignored).
    draws : ndarray, shape (B, M, 5)
        Standard normals (detection, range, bearing, x, y).
    config : NoiseConfig

    Returns
    -------
    ndarray, shape (B, M, 2)
        Measured positions (m); NaN where the obstacle was not detected.
    """
    z = np.empty((*truth.shape[:2], 2))
    measure_batch(
        np.ascontiguousarray(rover_xy, dtype=float),
        np.ascontiguousarray(truth, dtype=float),
        np.ascontiguousarray(draws, dtype=float),
        noise_numbers(config),
        z,
    )
    return z


def noise_numbers(config: NoiseConfig) -> tuple[float, float, float, float, float]:
    """``(Phi^-1(detection_probability), range_sigma, bearing_sigma, position_sigma,
    detection_range)`` (-, m, rad, m, m): the measurement model as the compiled code takes it
    (:func:`avo_verify.measurement.measure_xy`)."""
    return (
        _detection_threshold(config.detection_probability),
        float(config.range_sigma),
        float(config.bearing_sigma),
        float(config.position_sigma),
        float(config.detection_range),
    )


class NoisySensor:
    """Noisy measurements through a batched CV Kalman tracker (the ``Sensor`` protocol).

    Parameters
    ----------
    config : NoiseConfig
        Measurement model and tracker parameters.
    seed : int
        Campaign seed. Episode ``e``'s noise comes from :func:`sensor_seed_sequence`
        ``(seed, e)``.
    inputs : ndarray, shape (B, T, M, 5), optional
        The standard normals themselves, per batch row, step, obstacle and draw (rare-event
        estimation chooses them, :mod:`avo_verify.estimate.inputs`); replaces the seeded
        streams, ``seed`` and ``seeds`` are then ignored. ``T`` must cover every step run.

    Notes
    -----
    ``simulate(..., sensor=NoisySensor(cfg, seed), seeds=episodes)`` passes the episode
    indices: ``seeds[b]`` is the campaign episode index of batch row ``b`` (``None`` means
    ``0 .. B-1``). :meth:`observe` must be called once per step, in order, from ``t = 0``
    (what :func:`avo_verify.simulator.simulate` does).
    """

    def __init__(
        self, config: NoiseConfig, seed: int = 0, inputs: np.ndarray | None = None
    ) -> None:
        self.config = config
        self.seed = int(seed)
        self.inputs = None if inputs is None else np.asarray(inputs, dtype=float)
        self._bank: TrackBank | None = None
        self._gens: list[np.random.Generator] = []
        self._buf = np.empty((0, 1, 0, DRAWS_PER_OBSTACLE))
        self._block = 1
        self._k = 0
        self._dt = 1.0

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        """Prepare for a batch; ``seeds`` are the episodes' campaign indices (or None)."""
        b, m = batch.size, batch.n_obstacles
        episodes = np.arange(b) if seeds is None else np.asarray(seeds, dtype=np.int64)
        if episodes.shape != (b,):
            raise ValueError(f"seeds must have shape ({b},), got {episodes.shape}")
        self._k = 0
        self._dt = batch.dt
        self._tracks = batch.n_tracks > 0
        if self.config.is_perfect:
            self._cov = np.zeros((b, m, 4, 4))
            self._visible = np.ones((b, m), dtype=bool)
            self._cov.flags.writeable = False
            self._visible.flags.writeable = False
            return
        if self.inputs is not None:
            if self.inputs.shape[0] != b or self.inputs.shape[2:] != (m, DRAWS_PER_OBSTACLE):
                raise ValueError(
                    f"inputs must have shape ({b}, T, {m}, {DRAWS_PER_OBSTACLE}), "
                    f"got {self.inputs.shape}"
                )
            self._gens = []
            self._block = self.inputs.shape[1]
            self._buf = self.inputs
        else:
            self._gens = [
                np.random.Generator(np.random.PCG64(sensor_seed_sequence(self.seed, int(e))))
                for e in episodes
            ]
            self._block = block_steps(b, m)
            self._buf = np.empty((b, self._block, m, DRAWS_PER_OBSTACLE))
        if m:
            d0 = batch.obstacles0[..., :2] - batch.rover0[:, None, :2]
            d0 = np.hypot(d0[..., 0], d0[..., 1])  # NaN: a track absent at t = 0
            r0 = np.where(np.isnan(d0), 0.0, d0).max(axis=1, keepdims=True)
            r_ref = np.minimum(r0, self.config.detection_range)
        else:
            r_ref = np.zeros((b, 1))
        self._bank = TrackBank(
            (b, m),
            batch.dt,
            meas_sigma=tracker_sigma(self.config, r_ref),
            accel_sigma=self.config.accel_sigma,
            init_vel_sigma=self.config.init_velocity_sigma,
        )

    def observe(
        self, t: float, rover: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Estimates ``(B, M, 4)``, covariances ``(B, M, 4, 4)`` and ``visible`` ``(B, M)``.

        Parameters
        ----------
        t : float
            Time (s); must be the next step's time ``k dt``.
        rover : ndarray, shape (B, 3)
            True rover states (m, m, rad).
        obstacles : ndarray, shape (B, M, 4)
            True obstacle states (m, m/s).
        """
        if abs(t - self._k * self._dt) > 1e-9 * max(1.0, abs(t)):
            raise RuntimeError(
                f"NoisySensor.observe called at t = {t!r}, expected step {self._k} "
                f"(t = {self._k * self._dt!r}); call reset() and step in order"
            )
        self._k += 1
        absent = np.isnan(obstacles[..., 0]) if self._tracks else None
        if self.config.is_perfect:
            if absent is not None:
                return obstacles, self._cov, ~absent
            return obstacles, self._cov, self._visible
        assert self._bank is not None, "reset() first"
        if self.inputs is not None:
            self._check_inputs_cover(self._k)
            j = self._k - 1
        else:
            j = (self._k - 1) % self._block
        if j == 0 and self._gens:
            for b, g in enumerate(self._gens):
                _fill_normals(g, self._buf[b])
        z = measure(rover[:, :2], obstacles, self._buf[:, j], self.config)
        if absent is not None and absent.any():
            self._bank.drop(absent)
        return self._bank.step(z)

    def fused_feed(self) -> SensorFeed | None:
        """This sensor for the fused episode loop (:mod:`avo_verify.fused`), after
        :meth:`reset`; None for a subclass that changes :meth:`observe`."""
        if type(self).observe is not NoisySensor.observe:
            return None
        if self.config.is_perfect:
            return SensorFeed(perfect=True)
        bank = self._bank
        assert bank is not None, "reset() first"
        F, Q, R, P_init = bank.matrices()
        return SensorFeed(
            perfect=False,
            noise=noise_numbers(self.config),
            F=F,
            Q=Q,
            R=R,
            P_init=P_init,
            block=self._block,
            draws=self._draws,
        )

    def _check_inputs_cover(self, steps: int) -> None:
        """The error of both loops when the given input vector is shorter than ``steps``."""
        if steps > self._block:
            raise RuntimeError(f"NoisySensor inputs cover {self._block} steps, not more")

    def _draws(self, k0: int, active: np.ndarray) -> np.ndarray:
        """The normals of steps ``k0 ..`` for the fused loop (only the active rows drawn)."""
        if self.inputs is not None:
            self._check_inputs_cover(k0 + 1)
            return self._buf
        for b in np.flatnonzero(active):
            _fill_normals(self._gens[b], self._buf[b])
        return self._buf
