"""Perception bugs for the falsification benchmark's mutants: sensors that wrap another one.

A mutant of :mod:`properties.falsify` is an unmodified registered controller that sees through
one of these wrappers (:attr:`properties.falsify.ControllerSpec.perception`), so the controller
code under test is the base's, and the bug sits where such bugs sit in a real stack: between
the sensor and the planner.

:class:`BlindSectorSensor`
    A dead zone in bearing relative to the rover's heading: detections whose bearing lies in
    ``[low, high]`` (deg, counter-clockwise positive, so a sector on the right is negative)
    are dropped (``visible`` False). It models a mis-mounted sensor, or the gap between two
    sensors' fields of view left by a wrong yaw offset in the extrinsic calibration. An
    obstacle on a collision course keeps a constant bearing, so one whose collision bearing
    falls in the sector is never seen; one whose bearing drifts out of the sector is seen
    late. Measured (``benchmarks/falsify_regions.py``) behind ``avo``: since ``avo`` turns as
    soon as it sees the obstacle, only near-exact collision courses fail, a slab thinner than
    10 s in timing (robustness +0.55 m at -5 s, -5.00 m at 0 s, +0.51 m at +5 s through one
    collision course of ``crossing-clear``), wide in angle and speed; no slope leads to it.

:class:`VelocityScaleSensor`
    Every estimated obstacle velocity multiplied by a constant: with ``1 / 3.6``, a planner
    that converts the tracker's velocities from km/h to m/s when they are already in m/s.
    Every obstacle looks 3.6 times slower; positions are right, so the planner corrects
    itself step by step. Measured behind ``avo``: it ends 0-5 cm inside ``C_s`` (or a few cm
    outside) over most encounters, failing at about a quarter of them.

Every wrapper calls its inner sensor at every step, in order, and changes only what its bug
says: where no obstacle is in the sector (or with ``scale = 1``) it hands over the inner
sensor's output exactly (``tests/test_perception_bugs.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avo_verify.simulator import Batch, PerfectSensor

__all__ = ["BlindSectorSensor", "SensorWrapper", "VelocityScaleSensor", "relative_bearing_deg"]


def relative_bearing_deg(rover: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Bearing of every obstacle relative to the rover's heading (deg, in ``(-180, 180]``,
    counter-clockwise positive: an obstacle on the right has a negative bearing).

    Parameters
    ----------
    rover : ndarray, shape (B, 3)
        ``(x, y, psi)`` (m, m, rad).
    obstacles : ndarray, shape (B, M, >= 2)
        Obstacle positions in the first two columns (m).

    Returns
    -------
    ndarray, shape (B, M)
    """
    dx = obstacles[..., 0] - rover[:, None, 0]
    dy = obstacles[..., 1] - rover[:, None, 1]
    rel = np.arctan2(dy, dx) - rover[:, None, 2]
    rel = np.arctan2(np.sin(rel), np.cos(rel))  # wrap to (-pi, pi]
    return np.degrees(rel)


class SensorWrapper:
    """What every sensor wrapper shares (these bugs, and
    :class:`properties.falsify.DelayedSensor`): the inner sensor runs at every step, in order;
    :meth:`change` edits its output."""

    def __init__(self, inner: Any = None) -> None:
        self.inner = inner if inner is not None else PerfectSensor()

    def reset(self, batch: Batch, seeds: np.ndarray | None) -> None:
        self.inner.reset(batch, seeds)

    def observe(
        self, t: float, rover: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        est, cov, vis = self.inner.observe(t, rover, obstacles)
        return self.change(est, cov, vis, rover, obstacles)

    def change(
        self, est: np.ndarray, cov: np.ndarray, vis: np.ndarray, rover: np.ndarray,
        obstacles: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """The inner sensor's ``(est, cov, vis)`` as the bug hands it on (true ``rover`` and
        ``obstacles`` states for bugs that depend on the geometry)."""
        raise NotImplementedError


class BlindSectorSensor(SensorWrapper):
    """A Sensor wrapper that drops detections in a bearing sector relative to the heading.

    The bearing is measured from the rover's true pose to the obstacle's true position (the
    sector is a property of where the sensor points, not of the estimate); where it lies in
    the closed interval ``[low_deg, high_deg]`` the obstacle is reported not visible and its
    estimate row is NaN (the :class:`~avo_verify.controller.Observation` contract: invisible
    rows carry no information). Everything else is the inner sensor's output unchanged.

    Parameters
    ----------
    inner : Sensor, optional
        The sensor whose detections are filtered (default :class:`PerfectSensor`).
    low_deg, high_deg : float
        The dead zone (deg, ``-180 <= low_deg <= high_deg <= 180``; negative: to the right).
    """

    def __init__(self, inner: Any = None, low_deg: float = -20.0, high_deg: float = -10.0):
        if not (-180.0 <= low_deg <= high_deg <= 180.0) or not math.isfinite(low_deg + high_deg):
            raise ValueError(
                f"blind sector needs -180 <= low <= high <= 180 deg, got [{low_deg}, {high_deg}]"
            )
        super().__init__(inner)
        self.low_deg, self.high_deg = float(low_deg), float(high_deg)

    def change(
        self, est: np.ndarray, cov: np.ndarray, vis: np.ndarray, rover: np.ndarray,
        obstacles: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        bearing = relative_bearing_deg(rover, obstacles)
        blind = (bearing >= self.low_deg) & (bearing <= self.high_deg)
        if not blind.any():
            return est, cov, vis
        est = np.array(est, dtype=float, copy=True)
        est[blind] = np.nan
        return est, cov, np.asarray(vis, dtype=bool) & ~blind


class VelocityScaleSensor(SensorWrapper):
    """A Sensor wrapper that multiplies every estimated obstacle velocity by ``scale``.

    It models a units bug between tracker and planner: ``scale = 1 / 3.6`` is a planner that
    converts the tracker's velocities from km/h to m/s when they are already in m/s, so every
    obstacle looks 3.6 times slower than it is. Positions and covariances are the inner
    sensor's.

    Parameters
    ----------
    inner : Sensor, optional
        The sensor whose estimates are changed (default :class:`PerfectSensor`).
    scale : float
        Factor on ``(vx, vy)`` (1: the inner sensor exactly).
    """

    def __init__(self, inner: Any = None, scale: float = 1.0 / 3.6) -> None:
        if not math.isfinite(scale):
            raise ValueError(f"scale must be finite, got {scale!r}")
        super().__init__(inner)
        self.scale = float(scale)

    def change(
        self, est: np.ndarray, cov: np.ndarray, vis: np.ndarray, rover: np.ndarray,
        obstacles: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        est = np.array(est, dtype=float, copy=True)
        est[..., 2:4] *= self.scale
        return est, cov, vis
