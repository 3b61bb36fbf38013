"""Map quality of an occupancy grid against a ground-truth grid of the same ``GridSpec``.

Ground-truth convention: uint8, 0 = occupied (walls, obstacles, everything outside the
arena boundary), 255 = free. Mapped grid convention: Table 4.1 as uint8 (0 / 127 / 255),
see :mod:`trajslam_bench.mapping.occupancy_grid`.

Scores (all floats):

* ``accuracy``: share of *known* mapped cells (mapped != 127) classified correctly.
  A mapped free cell is correct when the ground truth there is free. A mapped occupied
  cell is correct when a ground-truth occupied cell lies within ``occupied_tolerance_px``
  (Chebyshev distance, i.e. a square window). The default tolerance of 2 px covers the
  two ways a correct hit lands beside the rasterised wall: the mapper draws each hit as a
  2 x 2 block centred on the hit point (up to 1 px off the hit's own cell), and a hit on a
  wall's surface lies in the cell just outside the wall's rasterised cells half of the time
  (another 1 px).
* ``free_accuracy`` / ``occupied_accuracy``: the same split by mapped class (NaN-free:
  1.0 when the class is empty, there being nothing wrong).
* ``explored_area_m2``: mapped free cells x resolution^2 (what the robot believes it has
  seen as free, right or wrong).
* ``explored_share``: mapped free cells that are free in the ground truth, over all
  ground-truth free cells, in [0, 1].
* ``known_cells``, ``gt_free_area_m2``: the denominators, for reporting.
"""

from __future__ import annotations

import numpy as np
import cv2

from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping.occupancy_grid import FREE, OCCUPIED, UNKNOWN

__all__ = ["map_quality", "explored_share"]


def explored_share(mapped: np.ndarray, ground_truth: np.ndarray) -> float:
    """Share of the ground truth's free cells that the map holds as free (:func:`map_quality`'s
    ``explored_share``, without its other measures: the loop samples it after every trajectory)."""
    gt_free = np.asarray(ground_truth) >= 128  # the complement of map_quality's "anything dark is occupied"
    n_gt_free = int(np.count_nonzero(gt_free))
    if not n_gt_free:
        return 0.0
    return float(int(np.count_nonzero((np.asarray(mapped) == FREE) & gt_free))) / n_gt_free


def map_quality(mapped: np.ndarray, ground_truth: np.ndarray,
                resolution: float | GridSpec, occupied_tolerance_px: int = 2) -> dict[str, float]:
    """Score a mapped grid against the ground truth (see module docstring for definitions).

    Args:
        mapped: ``(H, W)`` uint8 grid, 0 occupied / 127 unknown / 255 free.
        ground_truth: ``(H, W)`` uint8 grid, 0 occupied / 255 free.
        resolution: metres per pixel, or the ``GridSpec`` both grids share.
        occupied_tolerance_px: distance within which a ground-truth occupied cell makes a
            mapped occupied cell correct (0 = exact cell).

    Returns:
        dict with ``accuracy``, ``free_accuracy``, ``occupied_accuracy``,
        ``explored_area_m2``, ``explored_share``, ``known_cells``, ``gt_free_area_m2``.
    """
    res = resolution.resolution if isinstance(resolution, GridSpec) else float(resolution)
    if not res > 0:
        raise ValueError(f"resolution must be > 0, got {res}")
    mapped = np.asarray(mapped)
    gt = np.asarray(ground_truth)
    if mapped.shape != gt.shape or mapped.ndim != 2:
        raise ValueError(f"grids must be 2-D and of equal shape, got {mapped.shape} and {gt.shape}")
    if isinstance(resolution, GridSpec) and mapped.shape != resolution.shape:
        raise ValueError(f"grid shape {mapped.shape} does not match spec shape {resolution.shape}")
    if occupied_tolerance_px < 0:
        raise ValueError("occupied_tolerance_px must be >= 0")

    gt_occ = gt < 128  # anything dark counts as occupied: robust to anti-aliased rasters
    gt_free = ~gt_occ
    map_free = mapped == FREE
    map_occ = mapped == OCCUPIED
    known = mapped != UNKNOWN

    k = 2 * int(occupied_tolerance_px) + 1
    gt_occ_near = cv2.dilate(gt_occ.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)

    free_ok = int(np.count_nonzero(map_free & gt_free))
    occ_ok = int(np.count_nonzero(map_occ & gt_occ_near))
    n_free, n_occ = int(np.count_nonzero(map_free)), int(np.count_nonzero(map_occ))
    n_known = int(np.count_nonzero(known))
    n_gt_free = int(np.count_nonzero(gt_free))

    def share(num: int, den: int) -> float:
        return float(num) / den if den else 1.0

    return {
        "accuracy": share(free_ok + occ_ok, n_free + n_occ),
        "free_accuracy": share(free_ok, n_free),
        "occupied_accuracy": share(occ_ok, n_occ),
        "explored_area_m2": n_free * res * res,
        "explored_share": explored_share(mapped, gt),
        "known_cells": float(n_known),
        "gt_free_area_m2": n_gt_free * res * res,
    }
