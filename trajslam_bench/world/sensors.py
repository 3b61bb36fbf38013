"""The robot's sensors: a planar LIDAR fan, wheel odometry and a landmark detector.

Both the LIDAR and the landmark detector cast their rays with one batched
``mujoco.mj_multiRay`` call per control tick (not ``<rangefinder>`` sensors, which would be
evaluated on every physics substep). Rays see only geom group 0, the arena's static walls
and obstacles, so the robot never sees itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from trajslam_bench.geometry import wrap_angle

__all__ = ["LidarConfig", "Lidar", "LandmarkDetector", "OBSTACLE_GEOMGROUP"]

OBSTACLE_GEOMGROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
"""``geomgroup`` mask of the rays: group 0 (walls and obstacles) only."""


@dataclass(frozen=True)
class LidarConfig:
    """A planar rangefinder fan.

    The rays are centred on the robot's heading: ray ``i`` points at
    ``(i - (n_rays - 1) / 2) * resolution`` in the robot frame. The default, 120 rays at
    3 degrees, covers the full circle.

    Attributes:
        n_rays: number of rays (> 0).
        resolution: angle between neighbouring rays, radians (> 0).
        max_range: reading of a ray that hits nothing, metres (> 0).
        range_noise_std: optional Gaussian range noise (m); 0 by default.
    """

    n_rays: int = 120
    resolution: float = float(np.radians(3.0))
    max_range: float = 0.6
    range_noise_std: float = 0.0

    def __post_init__(self) -> None:
        if int(self.n_rays) != self.n_rays or self.n_rays <= 0:
            raise ValueError(f"LIDAR n_rays must be a positive integer, got {self.n_rays}")
        if not np.isfinite(self.resolution) or self.resolution <= 0:
            raise ValueError(f"LIDAR resolution must be > 0 rad, got {self.resolution}")
        if (self.n_rays - 1) * self.resolution >= 2 * np.pi - 1e-9:
            raise ValueError(f"{self.n_rays} rays at {np.degrees(self.resolution):.3g} deg overlap the full circle")
        if not np.isfinite(self.max_range) or self.max_range <= 0:
            raise ValueError(f"LIDAR max_range must be > 0 m, got {self.max_range}")
        if self.range_noise_std < 0:
            raise ValueError(f"LIDAR range_noise_std must be >= 0, got {self.range_noise_std}")

    @property
    def angles(self) -> np.ndarray:
        """Ray bearings in the robot frame ``(n_rays,)``."""
        return (np.arange(self.n_rays) - (self.n_rays - 1) / 2) * self.resolution


class Lidar:
    """Casts the LIDAR fan on a compiled model with one ``mj_multiRay`` per call."""

    def __init__(self, model: mujoco.MjModel, config: LidarConfig, exclude_body: int = -1) -> None:
        self.model = model
        self.config = config
        self.angles = config.angles
        self._exclude = int(exclude_body)
        n = config.n_rays
        self._vec = np.zeros((n, 3))
        self._dist = np.zeros(n)
        self._geomid = np.zeros(n, dtype=np.int32)

    def scan(self, data: mujoco.MjData, origin: np.ndarray, heading: float,
             rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges of the fan from ``origin`` (3,) with the robot facing ``heading``."""
        a = self.angles + heading
        self._vec[:, 0] = np.cos(a)
        self._vec[:, 1] = np.sin(a)
        r = self.config.max_range
        mujoco.mj_multiRay(self.model, data, origin, self._vec.reshape(-1), OBSTACLE_GEOMGROUP, 1,
                           self._exclude, self._geomid, self._dist, None, self.config.n_rays, r)
        # mj_multiRay returns -1 for no hit and does not clip to the cutoff
        ranges = np.where(self._dist < 0, r, np.minimum(self._dist, r))
        if self.config.range_noise_std > 0 and rng is not None:
            ranges = np.clip(ranges + rng.normal(0, self.config.range_noise_std, ranges.shape), 0, r)
        return ranges


class LandmarkDetector:
    """Range-bearing observations of the landmarks in range and in line of sight.

    A landmark is visible when a ray from the sensor towards it hits nothing before
    reaching it (within ``tolerance``, so that the corner a landmark marks, and the end
    face of a thin wall, do not hide their own landmark).
    """

    def __init__(self, model: mujoco.MjModel, landmarks: np.ndarray, max_range: float,
                 tolerance: float = 0.03, exclude_body: int = -1) -> None:
        self.model = model
        self.landmarks = np.asarray(landmarks, float).reshape(-1, 2)
        self.max_range = float(max_range)
        self.tolerance = float(tolerance)
        self._exclude = int(exclude_body)
        n = len(self.landmarks)
        self._vec = np.zeros((n, 3))
        self._dist = np.zeros(n)
        self._geomid = np.zeros(n, dtype=np.int32)

    def visible(self, data: mujoco.MjData, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices, true ranges and world-frame directions of the visible landmarks."""
        delta = self.landmarks - origin[:2]
        dist = np.hypot(delta[:, 0], delta[:, 1])
        near = np.flatnonzero((dist <= self.max_range) & (dist > 1e-9))
        if len(near) == 0:
            return near, dist[near], np.zeros(0)
        k = len(near)
        dist_near = dist[near]
        vec = self._vec[:k]
        vec[:, :2] = delta[near] / dist_near[:, None]
        hit = self._dist[:k]
        mujoco.mj_multiRay(self.model, data, origin, vec.reshape(-1), OBSTACLE_GEOMGROUP, 1, self._exclude,
                           self._geomid[:k], hit, None, k, self.max_range + 1.0)
        clear = (hit < 0) | (hit >= dist_near - self.tolerance)
        ids = near[clear]
        return ids, dist[ids], np.arctan2(delta[ids, 1], delta[ids, 0])

    def observe(self, data: mujoco.MjData, origin: np.ndarray, heading: float,
                r_std: np.ndarray | tuple[float, float],
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy ``(ids, ranges, bearings)``; bearings in the robot frame, wrapped.

        ``r_std`` holds the standard deviations of range and bearing noise.
        """
        ids, rng_true, direction = self.visible(data, origin)
        ranges = rng_true + rng.normal(0.0, r_std[0], len(ids))
        bearings = wrap_angle(direction - heading + rng.normal(0.0, r_std[1], len(ids)))
        return ids, np.abs(ranges), bearings
