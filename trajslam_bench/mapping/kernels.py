"""Numba-compiled kernel of the mapper's per-scan update (the free rays and the hit blocks).

:meth:`.OccupancyGridMapper.update` draws a scan's 120 free rays with ``cv2.polylines``
(about 7 ns a pixel: OpenCV's generic line loop) and then re-applies the binding occupied
mask over the rays' bounding box with ``cv2.bitwise_and``. :func:`draw_scan` does the same in
one pass and gives the same pixels:

* each ray is walked with OpenCV's own 8-connected Bresenham (``cv::LineIterator`` with
  ``leftToRight``, the iterator ``cv::line`` and ``cv::polylines`` draw with at thickness 1
  and ``shift = 0``): ``err = dx - 2 dy``, steps ``2 dx`` and ``-2 dy``, ``dx + 1`` pixels,
  from the left end point;
* a free pixel takes the value of the keep mask (255, or 0 where occupied), which is what
  drawing 255 and then AND-ing with the mask gives. Pixels the rays do not touch are left
  as they are: where the mask is 0 the grid is already 0 (the mapper writes both together),
  so the AND changes only drawn pixels;
* the hit blocks are then marked occupied in the grid and the mask, as before.

The kernel draws only a scan whose start and end cells all lie on the grid; it returns
``False`` without touching anything otherwise, and the caller clips the scan and draws it
with OpenCV (``cv::clipLine`` is not reproduced here). ``tests/test_mapping.py`` checks the
kernel against ``cv2.polylines`` on random segments and scans.

Like :mod:`trajslam_bench.estimation.kernels`, the kernel is compiled for an explicit
signature at import, with ``cache=True``; :data:`HAVE_NUMBA` is ``False`` where numba cannot
be imported and the mapper then draws with OpenCV only.
"""

from __future__ import annotations

import math

from trajslam_bench.compiled import HAVE_NUMBA, numba

__all__ = ["HAVE_NUMBA"]

if numba is not None:  # HAVE_NUMBA
    _u8 = numba.uint8[:, ::1]
    _f8 = numba.float64

    @numba.njit([numba.boolean(_u8, _u8, _f8, _f8, _f8[:, ::1], numba.boolean[::1], numba.intp)], cache=True)
    def draw_scan(grid, keep, sx, sy, ends, hit, hit_width):
        """Draw one scan into ``grid`` and ``keep`` (both ``(h, w)`` uint8) in place.

        Args:
            grid: the occupancy grid (0 / 127 / 255).
            keep: the binding mask, 0 where occupied and 255 elsewhere.
            sx, sy: the ray origin in continuous cell coordinates (column, row).
            ends: ``(n, 2)`` ray end points in continuous cell coordinates.
            hit: ``(n,)`` which rays ended on an obstacle.
            hit_width: side of the occupied block around each hit, in cells.

        Returns:
            ``True`` when the scan was drawn; ``False`` (nothing written) when the origin or
            an end point lies off the grid.
        """
        h, w = grid.shape
        x0 = math.floor(sx)
        y0 = math.floor(sy)
        if x0 < 0 or x0 >= w or y0 < 0 or y0 >= h:
            return False
        n = ends.shape[0]
        for i in range(n):
            ex = math.floor(ends[i, 0])
            ey = math.floor(ends[i, 1])
            if ex < 0 or ex >= w or ey < 0 or ey >= h:
                return False
        for i in range(n):
            ax, ay = x0, y0
            bx = math.floor(ends[i, 0])
            by = math.floor(ends[i, 1])
            if bx < ax:  # leftToRight
                ax, bx = bx, ax
                ay, by = by, ay
            dx = bx - ax
            dy = by - ay
            sy_step = 1
            if dy < 0:
                dy = -dy
                sy_step = -1
            x, y = ax, ay
            if dy > dx:
                # steep: y advances every pixel, x when the error allows
                err = dy - (dx + dx)
                plus, minus = dy + dy, -(dx + dx)
                for _ in range(dy + 1):
                    grid[y, x] = keep[y, x]
                    if err < 0:
                        x += 1
                        err += minus + plus
                    else:
                        err += minus
                    y += sy_step
            else:
                err = dx - (dy + dy)
                plus, minus = dx + dx, -(dy + dy)
                for _ in range(dx + 1):
                    grid[y, x] = keep[y, x]
                    if err < 0:
                        y += sy_step
                        err += minus + plus
                    else:
                        err += minus
                    x += 1
        half = 0.5 * hit_width
        for i in range(n):
            if not hit[i]:
                continue
            c0 = math.floor(ends[i, 0] - half + 0.5)
            r0 = math.floor(ends[i, 1] - half + 0.5)
            for dr in range(hit_width):
                r = r0 + dr
                if r < 0 or r >= h:
                    continue
                for dc in range(hit_width):
                    c = c0 + dc
                    if 0 <= c < w:
                        keep[r, c] = 0
                        grid[r, c] = 0
        return True

    __all__ += ["draw_scan"]
