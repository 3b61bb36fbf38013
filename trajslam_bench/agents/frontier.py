"""Frontier detection on the occupancy grid (Yamauchi 1997), as pure functions.

A *frontier cell* is an unknown cell with a free 4-neighbour: the border between what the
robot has seen and what it has not. Frontier cells are grouped 8-connected into
*frontiers*; small groups are dropped and the rest ranked as explore_lite does::

    cost = potential_scale * distance - gain_scale * size

with ``distance`` the Euclidean distance (m) from the robot to the frontier's closest cell
and ``size`` the frontier's length (m, cells times cell size).

The suite's grid (0.005 m/px, 3 deg LIDAR rays) is not a clean map at full resolution: far
from the robot neighbouring rays are up to 6 px apart, so the fan of free space is
fringed with unknown slivers, and a wall seen from afar is a dotted line of 2 x 2 px hits.
Every sliver would be a frontier. So the grid is first pooled to ``cell_size`` cells
(occupied if any pixel is occupied, else free if any pixel is free, else unknown), the free
mask is closed with a 3 x 3 kernel to fill the remaining gaps between rays, and unknown
cells touching an occupied cell are not frontiers (the unseen side of a dotted wall is no
place to explore). Pooling also makes the search fast: a 620 x 620 px grid becomes
155 x 155 cells at 0.02 m.

Conventions: grids are ``grid[row, col]``, uint8 0 occupied / 127 unknown / 255 free,
``col`` along x and ``row`` along y (:mod:`trajslam_bench.geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping.coarse import CoarseGrid, coarsen, pooled

__all__ = ["Frontier", "CoarseGrid", "coarsen", "pooled", "frontier_mask", "find_frontiers", "frontier_costs"]

_OCCUPIED, _UNKNOWN, _FREE = 0, 127, 255
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_SQUARE = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class Frontier:
    """One group of 8-connected frontier cells.

    Attributes:
        points: ``(k, 2)`` world-frame centres of the frontier's cells.
        size: length of the frontier, metres (``k * cell_size``).
        centroid: mean of ``points`` (may lie off the frontier, e.g. inside an arc).
        middle: the frontier cell closest to the centroid: a point *on* the frontier.
    """

    points: np.ndarray
    size: float
    centroid: np.ndarray
    middle: np.ndarray


def frontier_mask(coarse: CoarseGrid, close_gaps: bool = True, wall_clearance: int = 1) -> np.ndarray:
    """Frontier cells: unknown cells with a free 4-neighbour.

    Args:
        coarse: the pooled grid.
        close_gaps: close the free mask (3 x 3) first, filling unknown slivers between rays.
        wall_clearance: unknown cells within this many cells (Chebyshev) of an occupied cell
            are not frontiers (0 keeps them).
    """
    free: np.ndarray = coarse.free.astype(np.uint8)
    occupied = coarse.occupied
    if close_gaps:
        free = cv2.morphologyEx(free, cv2.MORPH_CLOSE, _SQUARE)
        free[occupied] = 0
    unknown = ~occupied & (free == 0)
    near_free = cv2.dilate(free, _CROSS).astype(bool)
    frontier = unknown & near_free
    if wall_clearance > 0 and occupied.any():
        k = 2 * int(wall_clearance) + 1
        near_wall = cv2.dilate(occupied.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        frontier &= ~near_wall
    return frontier


def find_frontiers(grid: np.ndarray, spec: GridSpec, cell_size: float = 0.02, min_size: float = 0.1,
                   close_gaps: bool = True, wall_clearance: int = 1,
                   coarse: CoarseGrid | None = None) -> list[Frontier]:
    """Frontiers of ``grid`` at least ``min_size`` metres long.

    Args:
        grid: uint8 occupancy grid (0 occupied / 127 unknown / 255 free).
        spec: its placement.
        cell_size: coarse cell size (m) the search works at; rounded to a whole number of
            grid pixels (at least one).
        min_size: frontiers shorter than this (m) are dropped (explore_lite: 0.5 m in a
            building; 0.1 m suits the suite's 3 m arenas and 0.6 m LIDAR).
        close_gaps, wall_clearance: see :func:`frontier_mask`.
        coarse: ``grid`` already pooled to ``cell_size`` (:func:`pooled`), for a caller that
            searches the same grid several ways in one decision.

    Returns:
        Frontiers in no particular order (rank them with :func:`frontier_costs`).
    """
    if coarse is None:
        coarse = pooled(grid, spec, cell_size)
    mask = frontier_mask(coarse, close_gaps, wall_clearance)
    if not mask.any():
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    cell = coarse.spec.resolution
    min_cells = max(1, int(np.ceil(min_size / cell - 1e-9)))
    keep = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_cells) + 1
    if keep.size == 0:
        return []
    rows, cols = np.nonzero(mask)
    lab = labels[rows, cols]
    # group the cells by label once instead of one mask pass per component
    order = np.argsort(lab, kind="stable")
    lab, rows, cols = lab[order], rows[order], cols[order]
    bounds = np.searchsorted(lab, np.arange(n + 1))
    frontiers = []
    for k in keep.tolist():
        sl = slice(bounds[k], bounds[k + 1])
        pts = coarse.spec.to_world(np.column_stack((cols[sl], rows[sl])))
        centroid = pts.mean(axis=0)
        middle = pts[np.argmin(np.sum((pts - centroid) ** 2, axis=1))]
        frontiers.append(Frontier(pts, float(len(pts) * cell), centroid, middle))
    return frontiers


def frontier_costs(frontiers: list[Frontier], position, potential_scale: float = 1e-3,
                   gain_scale: float = 1.0) -> np.ndarray:
    """explore_lite's cost ``potential_scale * distance - gain_scale * size`` of each frontier.

    ``distance`` is from ``position`` to the frontier's closest cell and ``size`` its length,
    both in metres; lower is better.
    """
    p = np.asarray(position, float).reshape(-1)[:2]
    cost = np.empty(len(frontiers))
    for i, fr in enumerate(frontiers):
        distance = float(np.sqrt(np.min(np.sum((fr.points - p) ** 2, axis=1))))
        cost[i] = potential_scale * distance - gain_scale * fr.size
    return cost
