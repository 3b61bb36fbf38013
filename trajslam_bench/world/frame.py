"""What the world hands to the rest of the suite every control tick."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SensorFrame"]


@dataclass(frozen=True)
class SensorFrame:
    """The sensor stream of one control tick (after the tick's physics).

    Attributes:
        tick: index of the tick (0 right after ``reset``; ``reset`` itself returns tick 0
            with zero odometry).
        pose_true: true planar pose ``(x, y, theta)`` of the robot, for scoring only.
        odometry: noisy wheel-encoder velocities ``(v, w)`` averaged over the last tick;
            the input of the filter's predict.
        scan_angles: ray bearings in the robot frame, radians (constant for a world).
        scan_ranges: measured ranges; a ray that hits nothing reads ``max_range``.
        landmark_ids: true indices (into ``Arena.landmarks``) of the landmarks observed this
            tick, for the known-correspondence mode and for scoring.
        landmark_ranges: noisy ranges of those landmarks.
        landmark_bearings: noisy bearings, robot frame, wrapped to ``[-pi, pi)``.
        collided: the robot touched a wall or obstacle during this tick (MuJoCo contacts).
        command: the ``(v, w)`` command that was applied during the tick.
    """

    tick: int
    pose_true: np.ndarray
    odometry: np.ndarray
    scan_angles: np.ndarray
    scan_ranges: np.ndarray
    landmark_ids: np.ndarray
    landmark_ranges: np.ndarray
    landmark_bearings: np.ndarray
    collided: bool
    command: np.ndarray

    @property
    def observations(self) -> np.ndarray:
        """Observed landmarks as a ``(k, 2)`` array of ``(range, bearing)``."""
        return np.stack([self.landmark_ranges, self.landmark_bearings], axis=-1)
