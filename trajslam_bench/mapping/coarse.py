"""Occupancy grids pooled to coarse cells, for planners that search the map.

The suite's grid (0.005 m/px) is finer than any planner needs and, far from the robot,
fringed with unknown slivers between LIDAR rays. Pooling it to a few centimetres per cell
keeps thin walls (occupied wins), counts every block a ray crossed as seen (free beats
unknown) and makes searches over the map cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec

__all__ = ["CoarseGrid", "coarsen", "pooled"]

_OCCUPIED, _FREE = 0, 255


@dataclass(frozen=True)
class CoarseGrid:
    """Boolean class masks of a pooled grid.

    Attributes:
        occupied, free, unknown: ``(rows, cols)`` masks; exactly one is true per cell.
        spec: placement of the pooled grid in the world.
        factor: fine pixels per coarse cell along each axis.
    """

    occupied: np.ndarray
    free: np.ndarray
    unknown: np.ndarray
    spec: GridSpec
    factor: int



def coarsen(grid: np.ndarray, spec: GridSpec, factor: int) -> CoarseGrid:
    """Pool ``grid`` into ``factor`` x ``factor`` blocks: occupied > free > unknown.

    Occupied wins so that thin walls survive pooling; free wins over unknown so that a
    block a ray crossed counts as seen. The last row and column of blocks may be partial
    (the rest counts as unknown). A block's minimum and maximum come from one OpenCV
    erosion and dilation anchored at its corner, which is quicker than numpy's block
    reductions.
    """
    grid = np.asarray(grid)
    if grid.dtype != np.uint8 or grid.ndim != 2:
        raise ValueError(f"expected a 2-D uint8 grid, got {grid.dtype} {grid.shape}")
    if grid.shape != spec.shape:
        raise ValueError(f"grid shape {grid.shape} does not match its spec {spec.shape}")
    f = int(factor)
    if f < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    rows, cols = -(-grid.shape[0] // f), -(-grid.shape[1] // f)
    if f > 1:
        kernel = np.ones((f, f), np.uint8)
        # beyond the grid erosion reads 255 and dilation 0: neither adds occupied or free
        occupied = cv2.erode(grid, kernel, anchor=(0, 0))[::f, ::f] == _OCCUPIED
        free = (cv2.dilate(grid, kernel, anchor=(0, 0))[::f, ::f] == _FREE) & ~occupied
    else:
        occupied = grid == _OCCUPIED
        free = grid == _FREE
    unknown = ~(occupied | free)
    coarse_spec = GridSpec(spec.x0, spec.y0, spec.resolution * f, cols, rows)
    return CoarseGrid(occupied, free, unknown, coarse_spec, f)


def pooled(grid: np.ndarray, spec: GridSpec, cell_size: float) -> CoarseGrid:
    """``grid`` pooled to ``cell_size`` metres (rounded to a whole number of grid pixels, at least one)."""
    return coarsen(grid, spec, max(1, int(round(cell_size / spec.resolution))))
