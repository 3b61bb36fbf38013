"""Euclidean distance transforms whose numbers do not depend on how many cores the machine has.

OpenCV's precise L2 distance transform (Felzenszwalb's algorithm, ``DIST_MASK_PRECISE``)
takes a sequential code path on one thread and a parallel one on two or more, and the two
differ in the last bits of some distances (about one float32 ulp, in tens of thousands of
pixels of a 500 x 500 grid); two, three, four, eight or sixteen threads all give the same
numbers. OpenCV starts with as many threads as the process may use CPUs, so on a one-CPU
machine (a small container, ``taskset -c 0``) it ran the sequential path, and since the
clearance maps and the path planner compare these distances with thresholds, about half of
a sample of the committed leaderboard's episodes re-scored to other numbers there.
:func:`distance_transform` always takes the parallel path, the one the leaderboard was
scored with. That path gives the exact Euclidean distance rounded once to float32 (the
tests check it against a brute-force computation), so the distances of a cell do not depend
on the box they are computed over, as long as the box holds every blocked cell near it.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["distance_transform"]

_PARALLEL = 2
"""The fewest OpenCV threads that take the parallel path (any more give the same numbers)."""


def distance_transform(free: np.ndarray) -> np.ndarray:
    """Pixels from each non-zero pixel of the uint8 image ``free`` to the nearest zero pixel (float32).

    ``cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)`` as OpenCV computes it
    on two or more threads. Where OpenCV is set to fewer, it is set to two for the call and
    back afterwards.
    """
    threads = cv2.getNumThreads()
    if threads >= _PARALLEL:
        return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    cv2.setNumThreads(_PARALLEL)
    try:
        return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    finally:
        cv2.setNumThreads(threads)
