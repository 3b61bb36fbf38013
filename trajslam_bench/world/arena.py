"""The arena: a planar description of everything static in the world.

An :class:`Arena` is pure data (numpy arrays and floats). The scenario generators build
one from a seed, :mod:`trajslam_bench.world.mjcf_builder` turns it into an MJCF model,
and the scorer reads its ground truth (landmarks, walls, occupancy grid) from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec, rotation

__all__ = ["Box", "Arena", "BoxKind", "WALL_HEIGHT", "WALL_THICKNESS"]

BoxKind = Literal["boundary", "wall", "obstacle"]
WALL_HEIGHT = 0.1
"""Height of every wall and obstacle (m); the LIDAR plane sits below it."""
WALL_THICKNESS = 0.02
"""Thickness of generated walls and boundary walls (m)."""


@dataclass(frozen=True)
class Box:
    """An upright box: a boundary wall, an inner wall or an obstacle.

    Attributes:
        kind: ``boundary`` walls enclose the arena and carry no landmarks; a ``wall``
            contributes its two end points as landmarks; an ``obstacle`` its four corners.
        center: ``(x, y)`` in metres.
        half_size: ``(half_length, half_width)`` along the box's own x and y axes.
        yaw: rotation of the box about z, radians.
    """

    kind: BoxKind
    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw: float = 0.0

    @classmethod
    def wall_between(cls, a, b, thickness: float = WALL_THICKNESS, kind: BoxKind = "wall") -> Box:
        """A thin wall whose centre line runs from point ``a`` to point ``b``."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        d = b - a
        length = float(np.hypot(*d))
        if length <= 0:
            raise ValueError("a wall needs two distinct end points")
        c = (a + b) / 2
        return cls(kind, (float(c[0]), float(c[1])), (length / 2, thickness / 2), float(np.arctan2(d[1], d[0])))

    def corners(self) -> np.ndarray:
        """The four corners ``(4, 2)``, counter-clockwise."""
        hx, hy = self.half_size
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        return local @ rotation(self.yaw).T + self.center

    def end_points(self) -> np.ndarray:
        """The two end points of the centre line along the box's long local axis ``(2, 2)``."""
        hx, _ = self.half_size
        axis = rotation(self.yaw)[:, 0] * hx
        c = np.asarray(self.center)
        return np.stack([c - axis, c + axis])

    def landmarks(self) -> np.ndarray:
        """Landmarks this box contributes ``(k, 2)``: none, two end points, or four corners."""
        if self.kind == "wall":
            return self.end_points()
        if self.kind == "obstacle":
            return self.corners()
        return np.zeros((0, 2))

    def distance(self, points) -> np.ndarray:
        """Distance from ``(..., 2)`` points to the box (0 inside)."""
        p = np.asarray(points, float) - self.center
        local = p @ rotation(self.yaw)
        q = np.abs(local) - self.half_size
        return np.hypot(np.maximum(q[..., 0], 0), np.maximum(q[..., 1], 0))


@dataclass
class Arena:
    """Everything static about one generated (or loaded) world.

    Attributes:
        name: scenario name (or file name for a user arena).
        seed: the seed it was generated from (``None`` for a fixed layout).
        boundary: vertices ``(m, 2)`` of the boundary polygon, counter-clockwise.
        boxes: every box in the world: boundary walls, inner walls and obstacles.
        free_landmarks: point landmarks not attached to a box ``(k, 2)``.
        start_pose: the robot's initial ``(x, y, theta)``.
        sensing_locations: fixed sensing locations ``(s, 2)`` for scenarios that prescribe
            them (empty otherwise).
        version: scenario version, bumped whenever the generator's output changes.
    """

    name: str
    seed: int | None
    boundary: np.ndarray
    boxes: list[Box]
    free_landmarks: np.ndarray
    start_pose: np.ndarray
    sensing_locations: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    version: int = 1

    def __post_init__(self) -> None:
        self.boundary = np.asarray(self.boundary, float).reshape(-1, 2)
        self.free_landmarks = np.asarray(self.free_landmarks, float).reshape(-1, 2)
        self.start_pose = np.asarray(self.start_pose, float).reshape(3)
        self.sensing_locations = np.asarray(self.sensing_locations, float).reshape(-1, 2)
        if len(self.boundary) < 3:
            raise ValueError(f"arena {self.name!r}: the boundary needs at least 3 vertices")
        self._landmarks: np.ndarray | None = None

    # --- ground truth -------------------------------------------------------------------
    @property
    def landmarks(self) -> np.ndarray:
        """All true landmarks ``(L, 2)``: box landmarks in box order, then free landmarks."""
        if self._landmarks is None:
            parts = [b.landmarks() for b in self.boxes] + [self.free_landmarks]
            self._landmarks = np.concatenate(parts, axis=0) if parts else np.zeros((0, 2))
        return self._landmarks

    @property
    def landmark_box(self) -> np.ndarray:
        """For each landmark, the index of the box it belongs to (-1 for free landmarks)."""
        ids = [np.full(len(b.landmarks()), i) for i, b in enumerate(self.boxes)]
        ids.append(np.full(len(self.free_landmarks), -1))
        return np.concatenate(ids).astype(int)

    @property
    def obstacles(self) -> list[Box]:
        """Inner walls and obstacles (everything but the boundary)."""
        return [b for b in self.boxes if b.kind != "boundary"]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the boundary polygon."""
        lo, hi = self.boundary.min(axis=0), self.boundary.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def grid_spec(self, resolution: float = 0.005, margin: float = 0.05) -> GridSpec:
        """The occupancy-grid placement that covers this arena."""
        return GridSpec.covering(*self.bounds, resolution=resolution, margin=margin)

    def ground_truth_grid(self, spec: GridSpec | None = None) -> np.ndarray:
        """Ground-truth occupancy ``uint8`` grid: 0 occupied or outside, 255 free."""
        spec = spec or self.grid_spec()
        grid = np.zeros(spec.shape, np.uint8)
        to_px = lambda pts: np.round((np.asarray(pts) - (spec.x0, spec.y0)) / spec.resolution - 0.5).astype(np.int32)  # noqa: E731
        cv2.fillPoly(grid, [to_px(self.boundary)], 255)
        for b in self.boxes:
            cv2.fillPoly(grid, [to_px(b.corners())], 0)
        return grid

    def segments(self) -> np.ndarray:
        """Every box edge as a segment ``(n, 2, 2)``: the geometry a ray or a scorer sees."""
        segs = []
        for b in self.boxes:
            c = b.corners()
            segs.append(np.stack([c, np.roll(c, -1, axis=0)], axis=1))
        return np.concatenate(segs, axis=0) if segs else np.zeros((0, 2, 2))

    def clearance(self, points) -> np.ndarray:
        """Distance from ``(..., 2)`` points to the nearest box (0 inside one)."""
        points = np.asarray(points, float)
        if not self.boxes:
            return np.full(points.shape[:-1], np.inf)
        return np.min([b.distance(points) for b in self.boxes], axis=0)

    def contains(self, points) -> np.ndarray:
        """Whether ``(..., 2)`` points lie inside the boundary polygon."""
        pts = np.asarray(points, float)
        poly = self.boundary
        x, y = pts[..., 0][..., None], pts[..., 1][..., None]
        x1, y1 = poly[:, 0], poly[:, 1]
        x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
        crosses = ((y1 > y) != (y2 > y)) & (x < (x2 - x1) * (y - y1) / np.where(y2 == y1, 1e-12, y2 - y1) + x1)
        return np.count_nonzero(crosses, axis=-1) % 2 == 1

    def area(self) -> float:
        """Area of the boundary polygon (m^2)."""
        x, y = self.boundary[:, 0], self.boundary[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
