"""Small planar-geometry helpers shared by every layer of the tick.

Conventions used across the suite:

* poses are ``(x, y, theta)`` in metres and radians, world frame, theta counter-clockwise
  from +x;
* angles are wrapped to ``[-pi, pi)``;
* occupancy grids are indexed ``grid[row, col]`` with ``col`` growing with ``x`` and
  ``row`` growing with ``y`` (so an image of the grid is upside down; flip it to show it).
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

__all__ = ["wrap_angle", "wrap_angle_float", "GridSpec", "rotation"]


def wrap_angle(a):
    """Wrap an angle (scalar or array) to ``[-pi, pi)``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_float(a: float) -> float:
    """:func:`wrap_angle` of one Python float, the same bits (Python's float modulo and
    NumPy's agree), without NumPy's per-call cost: for code that runs every tick."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix of ``theta`` radians."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class GridSpec:
    """Placement of a metric occupancy grid in the world.

    Cell ``(row, col)`` covers ``x in [x0 + col*res, x0 + (col+1)*res)`` and
    ``y in [y0 + row*res, y0 + (row+1)*res)``.
    """

    x0: float
    y0: float
    resolution: float
    width: int  # number of columns (x)
    height: int  # number of rows (y)

    def __post_init__(self) -> None:
        if not self.resolution > 0:
            raise ValueError(f"grid resolution must be > 0, got {self.resolution}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"grid size must be positive, got {self.width} x {self.height}")

    @classmethod
    def covering(cls, xmin: float, ymin: float, xmax: float, ymax: float,
                 resolution: float = 0.005, margin: float = 0.05) -> GridSpec:
        """Smallest grid at ``resolution`` covering the box plus ``margin`` on every side."""
        x0, y0 = xmin - margin, ymin - margin
        width = int(np.ceil((xmax - xmin + 2 * margin) / resolution))
        height = int(np.ceil((ymax - ymin + 2 * margin) / resolution))
        return cls(float(x0), float(y0), float(resolution), width, height)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``, the numpy shape of the grid."""
        return (self.height, self.width)

    def to_cell(self, xy) -> np.ndarray:
        """World ``(..., 2)`` points to integer ``(..., 2)`` cells as ``(col, row)``."""
        xy = np.asarray(xy, dtype=float)
        cells = np.floor((xy - (self.x0, self.y0)) / self.resolution)
        return cells.astype(np.int64)

    def to_world(self, cells) -> np.ndarray:
        """Integer ``(..., 2)`` ``(col, row)`` cells to the world points at their centres."""
        cells = np.asarray(cells, dtype=float)
        return (cells + 0.5) * self.resolution + (self.x0, self.y0)


def ray_cast_segments(origin, angles, segments, max_range: float) -> np.ndarray:
    """Analytic 2D ray cast: distance along each ray to the nearest segment.

    Args:
        origin: ``(2,)`` ray origin.
        angles: ``(n,)`` world-frame ray directions.
        segments: ``(m, 2, 2)`` segments ``[[ax, ay], [bx, by]]``.
        max_range: reading of a ray that hits nothing within range.

    Returns:
        ``(n,)`` distances, ``max_range`` where nothing is hit.
    """
    o = np.asarray(origin, float)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)[:, None, :]  # (n, 1, 2)
    segs = np.asarray(segments, float).reshape(-1, 2, 2)
    if len(segs) == 0:
        return np.full(len(np.atleast_1d(angles)), float(max_range))
    a = segs[None, :, 0, :] - o  # (1, m, 2)
    e = segs[None, :, 1, :] - segs[None, :, 0, :]
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
    denom = cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(a, e) / denom  # distance along the ray
        s = cross(a, d) / denom  # position along the segment
    hit = (np.abs(denom) > 1e-12) & (t >= 0) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf).min(axis=1)
    return np.minimum(t, max_range)


def point_segment_distance(points, segments) -> np.ndarray:
    """Distances ``(n, m)`` from ``(n, 2)`` points to ``(m, 2, 2)`` segments."""
    p = np.asarray(points, float).reshape(-1, 1, 2)
    s = np.asarray(segments, float).reshape(1, -1, 2, 2)
    a, ab = s[..., 0, :], s[..., 1, :] - s[..., 0, :]
    denom = np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-300)
    t = np.clip(np.einsum("...i,...i->...", p - a, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def segment_distance(segments_a, segments_b) -> np.ndarray:
    """Distances ``(n, m)`` between two sets of 2D segments ``(n, 2, 2)`` and ``(m, 2, 2)``."""
    A = np.asarray(segments_a, float).reshape(-1, 2, 2)
    B = np.asarray(segments_b, float).reshape(-1, 2, 2)
    d = np.minimum(point_segment_distance(A[:, 0], B), point_segment_distance(A[:, 1], B))
    d = np.minimum(d, np.minimum(point_segment_distance(B[:, 0], A), point_segment_distance(B[:, 1], A)).T)
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
    a0, a1 = A[:, None, 0], A[:, None, 1]
    b0, b1 = B[None, :, 0], B[None, :, 1]
    d1, d2 = cross(a1 - a0, b0 - a0), cross(a1 - a0, b1 - a0)
    d3, d4 = cross(b1 - b0, a0 - b0), cross(b1 - b0, a1 - b0)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    return np.where(crossing, 0.0, d)
