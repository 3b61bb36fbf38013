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

Rays are clipped as the OpenCV path clips them: to the box one cell beyond the grid (the
mapper's Liang-Barsky clip, the same floating-point operations), floored to cells, then to
the grid by :func:`clip_line`, a copy of ``cv::clipLine`` (Cohen-Sutherland, rows first,
truncating its double arithmetic). ``tests/test_mapping.py`` checks the kernel against
``cv2.line`` / ``cv2.polylines`` and :func:`clip_line` against ``cv2.clipLine``.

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

    @numba.njit(cache=True)
    def _walk(grid, keep, ax, ay, bx, by):
        """``cv::LineIterator`` (8-connected, ``leftToRight``) from ``(ax, ay)`` to ``(bx, by)``,
        both on the grid: each pixel takes the keep mask's value."""
        if bx < ax:  # leftToRight
            ax, bx = bx, ax
            ay, by = by, ay
        dx = bx - ax
        dy = by - ay
        step = 1
        if dy < 0:
            dy = -dy
            step = -1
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
                y += step
        else:
            err = dx - (dy + dy)
            plus, minus = dx + dx, -(dy + dy)
            for _ in range(dx + 1):
                grid[y, x] = keep[y, x]
                if err < 0:
                    y += step
                    err += minus + plus
                else:
                    err += minus
                x += 1

    @numba.njit(cache=True)
    def clip_line(w, h, x1, y1, x2, y2):
        """``cv::clipLine`` of the integer segment to the ``w`` x ``h`` image, as OpenCV does it
        (Cohen-Sutherland on rows first, truncating double arithmetic): ``(inside, x1, y1, x2, y2)``."""
        right, bottom = w - 1, h - 1
        c1 = (x1 < 0) + (x1 > right) * 2 + (y1 < 0) * 4 + (y1 > bottom) * 8
        c2 = (x2 < 0) + (x2 > right) * 2 + (y2 < 0) * 4 + (y2 > bottom) * 8
        if (c1 & c2) == 0 and (c1 | c2) != 0:
            if c1 & 12:
                a = 0 if c1 < 8 else bottom
                x1 += int(float(a - y1) * float(x2 - x1) / float(y2 - y1))
                y1 = a
                c1 = (x1 < 0) + (x1 > right) * 2
            if c2 & 12:
                a = 0 if c2 < 8 else bottom
                x2 += int(float(a - y2) * float(x2 - x1) / float(y2 - y1))
                y2 = a
                c2 = (x2 < 0) + (x2 > right) * 2
            if (c1 & c2) == 0 and (c1 | c2) != 0:
                if c1:
                    a = 0 if c1 == 1 else right
                    y1 += int(float(a - x1) * float(y2 - y1) / float(x2 - x1))
                    x1 = a
                    c1 = 0
                if c2:
                    a = 0 if c2 == 1 else right
                    y2 += int(float(a - x2) * float(y2 - y1) / float(x2 - x1))
                    x2 = a
                    c2 = 0
        return (c1 | c2) == 0, x1, y1, x2, y2

    @numba.njit(cache=True)
    def _clip_to_box(p0x, p0y, p1x, p1y, lox, loy, hix, hiy):
        """One segment of :func:`.occupancy_grid._clip_segments` (Liang-Barsky, the same IEEE
        operations in the same order): ``(touches, c0x, c0y, c1x, c1y)``."""
        dx = p1x - p0x
        dy = p1y - p0y
        t0, t1 = 0.0, 1.0
        keep = True
        for axis in range(2):
            d = dx if axis == 0 else dy
            p0 = p0x if axis == 0 else p0y
            lo = lox if axis == 0 else loy
            hi = hix if axis == 0 else hiy
            for side in range(2):
                q = p0 - lo if side == 0 else hi - p0
                p = -1.0 * d if side == 0 else 1.0 * d
                if p == 0:
                    if q < 0:
                        keep = False
                    continue
                r = q / p
                if p < 0:
                    t0 = max(t0, r)
                else:
                    t1 = min(t1, r)
        keep = keep and t0 <= t1
        c0x, c0y = (p0x + t0 * dx, p0y + t0 * dy) if t0 > 0 else (p0x, p0y)
        c1x, c1y = (p0x + t1 * dx, p0y + t1 * dy) if t1 < 1 else (p1x, p1y)
        return keep, c0x, c0y, c1x, c1y

    @numba.njit([numba.void(_u8, _u8, _f8, _f8, _f8[:, ::1], numba.boolean[::1], numba.intp)], cache=True)
    def draw_scan(grid, keep, sx, sy, ends, hit, hit_width):
        """Draw one scan into ``grid`` and ``keep`` (both ``(h, w)`` uint8) in place.

        Each ray is clipped as the OpenCV path clips it: to the box one cell beyond the grid
        (:func:`.occupancy_grid._clip_segments`, whose in-box segments come back unchanged),
        floored to cells, then to the grid by :func:`clip_line`.

        Args:
            grid: the occupancy grid (0 / 127 / 255).
            keep: the binding mask, 0 where occupied and 255 elsewhere.
            sx, sy: the ray origin in continuous cell coordinates (column, row).
            ends: ``(n, 2)`` ray end points in continuous cell coordinates.
            hit: ``(n,)`` which rays ended on an obstacle.
            hit_width: side of the occupied block around each hit, in cells.
        """
        h, w = grid.shape
        lox, loy, hix, hiy = -1.0, -1.0, w + 1.0, h + 1.0
        n = ends.shape[0]
        for i in range(n):
            touches, c0x, c0y, c1x, c1y = _clip_to_box(sx, sy, ends[i, 0], ends[i, 1], lox, loy, hix, hiy)
            if not touches:
                continue
            ax, ay = math.floor(c0x), math.floor(c0y)
            bx, by = math.floor(c1x), math.floor(c1y)
            if not (0 <= ax < w and 0 <= ay < h and 0 <= bx < w and 0 <= by < h):
                inside, ax, ay, bx, by = clip_line(w, h, ax, ay, bx, by)
                if not inside:
                    continue
            _walk(grid, keep, ax, ay, bx, by)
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

    __all__ += ["draw_scan", "clip_line"]
