"""A kinematic stand-in for the world: a unicycle among point landmarks, range-bearing sensing.

It exists to exercise the filter on an odometry + range-bearing stream with known ground
truth and no physics: the true pose follows the commanded ``(v, w)`` exactly (integrated on
the arc, so the filter's Euler model carries a small, honest discretisation error), the
odometry is the command (times ``odometry_gain``, a scale error) plus Gaussian noise of
variance ``sim_q``, and every landmark within
``max_range`` is observed with Gaussian range and bearing noise of variance ``sim_r``. There
is no occlusion and no collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import wrap_angle
from ..noise import THESIS, NoiseProfile, get_profile

__all__ = ["KinematicStream", "KinematicFrame", "arc_step", "two_rings"]


@dataclass(frozen=True)
class KinematicFrame:
    """One tick of the stream; attribute names follow the world's ``SensorFrame``."""

    tick: int
    pose_true: np.ndarray
    odometry: np.ndarray
    landmark_ids: np.ndarray
    landmark_ranges: np.ndarray
    landmark_bearings: np.ndarray

    @property
    def observations(self) -> np.ndarray:
        return np.stack([self.landmark_ranges, self.landmark_bearings], axis=-1)


def two_rings(n: int = 30) -> np.ndarray:
    """``n`` landmarks on two staggered rings (radii 0.55 m and 1.45 m) around ``(0, 1)``:
    a robot circling between them sees a handful at a time, densely enough to stress
    association."""
    a = np.linspace(0, 2 * np.pi, n // 2, endpoint=False)
    inner = np.stack([0.55 * np.cos(a), 1 + 0.55 * np.sin(a)], axis=1)
    b = a + np.pi / (n // 2)
    outer = np.stack([1.45 * np.cos(b), 1 + 1.45 * np.sin(b)], axis=1)
    return np.vstack([inner, outer])


def arc_step(pose, u, dt: float) -> np.ndarray:
    """Exact unicycle motion over ``dt`` at constant ``(v, w)``."""
    x, y, th = pose
    v, w = u
    if abs(w) < 1e-9:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    th2 = th + w * dt
    return np.array([x + v / w * (math.sin(th2) - math.sin(th)),
                     y - v / w * (math.cos(th2) - math.cos(th)),
                     float(wrap_angle(th2))])


class KinematicStream:
    """Simulated robot and landmark detector.

    Args:
        landmarks: ``(L, 2)`` true landmark positions.
        noise: profile whose ``sim_q`` / ``sim_r`` are injected.
        dt: tick length.
        max_range: detection range.
        x0: true start pose.
        seed: seed of the stream's own generator.
        odometry_gain: ``(g_v, g_w)``: the odometry reports ``(g_v v, g_w w)`` (plus noise)
            for the true ``(v, w)``; ``(1, 1.02)`` over-reads the turn rate by 2 %, which a
            filter corrects with ``odometry_scale=(1, 1 / 1.02)``. Default: no scale error.
    """

    def __init__(self, landmarks, *, noise: str | NoiseProfile = THESIS, dt: float = 0.1,
                 max_range: float = 0.6, x0=(0.0, 0.0, 0.0), seed: int = 0, odometry_gain=(1.0, 1.0)) -> None:
        self.landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        self.profile = get_profile(noise)
        self.dt = float(dt)
        self.max_range = float(max_range)
        self.x0 = np.asarray(x0, dtype=float)
        self.rng = np.random.default_rng(seed)
        self.odometry_gain = np.asarray(odometry_gain, dtype=float).reshape(2)
        self.pose = self.x0.copy()
        self.tick = 0

    def _frame(self, odometry) -> KinematicFrame:
        d = self.landmarks - self.pose[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        ids = np.flatnonzero(r <= self.max_range)
        sr, sb = np.sqrt(self.profile.sim_r)
        ranges = r[ids] + sr * self.rng.standard_normal(ids.size)
        bearings = np.arctan2(d[ids, 1], d[ids, 0]) - self.pose[2] + sb * self.rng.standard_normal(ids.size)
        return KinematicFrame(self.tick, self.pose.copy(), np.asarray(odometry, float), ids,
                              np.abs(ranges), wrap_angle(bearings))

    def reset(self) -> KinematicFrame:
        """Tick 0: the start pose, zero odometry, the landmarks in range."""
        self.pose = self.x0.copy()
        self.tick = 0
        return self._frame(np.zeros(2))

    def step(self, u) -> KinematicFrame:
        """Move with command ``u = (v, w)`` for one tick; return the tick's sensing."""
        u = np.asarray(u, dtype=float)
        self.pose = arc_step(self.pose, u, self.dt)
        self.tick += 1
        odometry = u * self.odometry_gain + np.sqrt(self.profile.sim_q) * self.rng.standard_normal(2)
        return self._frame(odometry)
