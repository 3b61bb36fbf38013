"""OpenCV occupancy-grid mapper (thesis section 4.2.4, Table 4.1).

Every LIDAR ray, cast from the *estimated* robot pose, is free space; every ray that hit
something marks its end point occupied. Pixel values follow Table 4.1, stored as uint8 so
the grid is an image OpenCV can draw into and a CNN can read:

==========  =====  ===========  ==========
meaning     uint8  float view   colour
==========  =====  ===========  ==========
occupied        0          0.0  black
unknown       127          0.5  grey
free          255          1.0  white
==========  =====  ===========  ==========

Occupied is binding: once a pixel is occupied it never returns to free or unknown. A thin
obstacle between two beams would otherwise be erased by the next pass of a neighbouring
beam (4.2.4). The mapper keeps an occupied mask and re-applies it after every
free-space drawing.

The grid is indexed ``grid[row, col]`` with ``col`` growing with x and ``row`` with y
(see :mod:`trajslam_bench.geometry`), which is exactly OpenCV's ``(x, y)`` point order, so
``GridSpec.to_cell`` output can be handed to OpenCV unchanged.
"""

from __future__ import annotations

import math
from types import ModuleType

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec

__all__ = [
    "OCCUPIED",
    "UNKNOWN",
    "FREE",
    "OccupancyGridMapper",
    "to_float_view",
    "downsample_keep_walls",
]

OCCUPIED: int = 0
UNKNOWN: int = 127
FREE: int = 255

_BACKENDS = ("kernel", "polylines", "lines")

_kernels: ModuleType | None = None


def _load_kernels() -> ModuleType:
    """:mod:`.kernels`, imported on first use: numba takes about 0.2 s to import, which a
    program that never draws a map should not pay (as the filter's kernels are loaded)."""
    global _kernels
    if _kernels is None:
        from trajslam_bench.mapping import kernels
        _kernels = kernels
    return _kernels

# uint8 -> Table 4.1 value; 127 must read as exactly 0.5, not 127/255.
_FLOAT_LUT = np.arange(256, dtype=np.float32) / 255.0
_FLOAT_LUT[UNKNOWN] = 0.5


def to_float_view(grid: np.ndarray) -> np.ndarray:
    """uint8 grid (0 / 127 / 255) to Table 4.1's float values (0 / 0.5 / 1), float32."""
    grid = np.asarray(grid)
    if grid.dtype != np.uint8:
        raise ValueError(f"expected a uint8 grid, got dtype {grid.dtype}")
    return _FLOAT_LUT[grid]


def downsample_keep_walls(image: np.ndarray, size: int, keep_walls: bool = True) -> np.ndarray:
    """Resize a uint8 grid image to ``size`` x ``size`` with ``INTER_AREA``.

    Averaging alone turns a 2 px wall inside a 4 px block into mid grey, the same value as
    unknown. With ``keep_walls`` an output pixel is set occupied (0) whenever any occupied
    source pixel falls into it, so walls stay black; the rest keeps the average.
    """
    if image.shape == (size, size):
        return image.copy()
    interp = cv2.INTER_AREA if min(image.shape) >= size else cv2.INTER_NEAREST
    out = cv2.resize(image, (size, size), interpolation=interp)
    if keep_walls:
        occ = cv2.resize(np.where(image == OCCUPIED, 255, 0).astype(np.uint8), (size, size),
                         interpolation=interp)
        out[occ > 0] = OCCUPIED
    return out


def _clip_segments(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Liang-Barsky clip of segments ``p0 -> p1`` (N, 2) to the box ``[lo, hi]``.

    Returns the clipped end points and a mask of the segments that touch the box. Segments
    already inside come back bit-identical, so clipping never changes an in-grid ray.
    """
    d = p1 - p0
    t0 = np.zeros(len(p0))
    t1 = np.ones(len(p0))
    keep = np.ones(len(p0), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in range(2):
            for q, sign in ((p0[:, axis] - lo[axis], -1.0), (hi[axis] - p0[:, axis], 1.0)):
                p = sign * d[:, axis]
                parallel = p == 0
                keep &= ~(parallel & (q < 0))
                r = q / p
                entering = (p < 0) & ~parallel
                leaving = (p > 0) & ~parallel
                t0 = np.where(entering, np.maximum(t0, r), t0)
                t1 = np.where(leaving, np.minimum(t1, r), t1)
    keep &= t0 <= t1
    c0 = np.where((t0 > 0)[:, None], p0 + t0[:, None] * d, p0)
    c1 = np.where((t1 < 1)[:, None], p0 + t1[:, None] * d, p1)
    return c0, c1, keep


class OccupancyGridMapper:
    """Occupancy grid built from LIDAR scans at estimated poses.

    Args:
        spec: placement and size of the grid (default resolution of the suite is
            0.005 m/px, the thesis' ``c_image``).
        hit_width_px: side of the square block marked occupied around each hit
            (the thesis draws obstacles 2 px wide).
        backend: ``"kernel"`` (the default) draws with the compiled
            :func:`.kernels.draw_scan` (``"polylines"`` where numba is missing);
            ``"polylines"`` draws all free rays in one ``cv2.polylines`` call (quicker than
            a loop, see ``tests/benchmarks/test_speed_mapper.py``); ``"lines"`` calls
            ``cv2.line`` per ray. All three give the same pixels.

    Attributes:
        grid: ``(height, width)`` uint8 array, 0 occupied / 127 unknown / 255 free.
        occupied: ``(height, width)`` bool mask of binding occupied pixels (a fresh array
            on each access).
    """

    def __init__(self, spec: GridSpec, hit_width_px: int = 2, backend: str = "kernel") -> None:
        if hit_width_px < 1:
            raise ValueError(f"hit_width_px must be >= 1, got {hit_width_px}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, _BACKENDS))}, got {backend!r}")
        self.spec = spec
        self.hit_width_px = int(hit_width_px)
        self.backend = backend
        self._kernel = backend == "kernel" and _load_kernels().HAVE_NUMBA
        self.grid = np.full(spec.shape, UNKNOWN, dtype=np.uint8)
        # 0 where occupied, 255 elsewhere: a bitwise AND with it re-applies the binding
        # occupied pixels in one OpenCV call.
        self._keep = np.full(spec.shape, 255, dtype=np.uint8)
        # Clip box in continuous cell coordinates, one cell beyond the grid so that
        # cv2 still sees (and clips) the border crossing itself.
        self._clip_box = (-1.0, -1.0, spec.width + 1.0, spec.height + 1.0)  # floats for the usual case's test
        self._clip_lo, self._clip_hi = np.array(self._clip_box[:2]), np.array(self._clip_box[2:])
        offs = np.arange(self.hit_width_px)
        self._block = np.stack(np.meshgrid(offs, offs), axis=-1).reshape(-1, 2)  # (w*w, 2) col, row

    @property
    def occupied(self) -> np.ndarray:
        """``(height, width)`` bool mask of the binding occupied pixels (a fresh array)."""
        return self._keep == 0

    def reset(self) -> None:
        """Forget everything: the whole grid becomes unknown."""
        self.grid.fill(UNKNOWN)
        self._keep.fill(255)

    # ------------------------------------------------------------------ update
    def update(self, pose_est, scan_angles, scan_ranges, max_range: float,
               eps: float = 1e-6) -> None:
        """Integrate one LIDAR scan taken at the estimated pose.

        Args:
            pose_est: estimated robot pose ``(x, y, theta)`` (world frame).
            scan_angles: ``(N,)`` ray bearings in the robot frame, radians.
            scan_ranges: ``(N,)`` measured ranges in metres. ``+inf`` or anything
                ``>= max_range - eps`` is a ray without a hit; it is drawn as free space
                up to ``max_range`` (thesis: no echo -> max range end point).
            max_range: LIDAR maximum range, metres.
            eps: tolerance below ``max_range`` under which a range counts as a hit.

        Rays leaving the grid are clipped to it; hits outside the grid are dropped.

        Raises:
            ValueError: on a non-finite pose, NaN or negative ranges, mismatched shapes
                or a non-positive ``max_range``.
        """
        pose = np.asarray(pose_est, dtype=float).reshape(-1)
        angles = np.asarray(scan_angles, dtype=float).reshape(-1)
        ranges = np.asarray(scan_ranges, dtype=float).reshape(-1)
        if pose.shape != (3,) or not all(math.isfinite(v) for v in pose.tolist()):
            raise ValueError(f"pose_est must be 3 finite numbers (x, y, theta), got {pose_est!r}")
        if angles.shape != ranges.shape:
            raise ValueError(f"scan_angles {angles.shape} and scan_ranges {ranges.shape} differ")
        # one reduction each: a NaN or infinity makes the sum non-finite, and the minimum is
        # NaN when any range is; a non-finite sum of finite angles (overflow) is looked at again
        if angles.size and not math.isfinite(angles.sum()) and not np.isfinite(angles).all():
            raise ValueError("scan_angles contain NaN or inf")
        if angles.size and not ranges.min() >= 0:
            raise ValueError("scan_ranges must be >= 0 and not NaN")
        if not (math.isfinite(max_range) and max_range > 0):
            raise ValueError(f"max_range must be finite and > 0, got {max_range}")
        if angles.size == 0:
            return

        spec = self.spec
        hit = ranges < max_range - eps
        # Continuous cell coordinates (floor of these is GridSpec.to_cell).
        world = pose[2] + angles
        r_c = np.minimum(ranges, max_range) / spec.resolution
        x, y = float(pose[0]), float(pose[1])
        sx, sy = (x - spec.x0) / spec.resolution, (y - spec.y0) / spec.resolution
        start_c = np.array([sx, sy])
        ends_c = np.empty((angles.size, 2))
        np.multiply(r_c, np.cos(world), out=ends_c[:, 0])
        np.multiply(r_c, np.sin(world), out=ends_c[:, 1])
        ends_c += start_c
        if self._kernel:
            _load_kernels().draw_scan(self.grid, self._keep, sx, sy, ends_c, hit, self.hit_width_px)
            return

        (lo_x, lo_y), (hi_x, hi_y) = ends_c.min(axis=0).tolist(), ends_c.max(axis=0).tolist()
        a_x, a_y, b_x, b_y = self._clip_box
        if a_x <= min(lo_x, sx) and a_y <= min(lo_y, sy) and max(hi_x, sx) <= b_x and max(hi_y, sy) <= b_y:
            # the usual case: the whole scan lies on the grid. The floor is monotonic, so
            # the box of the floored end points is the floor of the box of the scan.
            c1 = ends_c
            first: tuple[int, int] | np.ndarray = (math.floor(sx), math.floor(sy))
            box = (math.floor(min(lo_x, sx)), math.floor(min(lo_y, sy)),
                   math.floor(max(hi_x, sx)), math.floor(max(hi_y, sy)))
        else:
            c0, c1, keep = _clip_segments(np.broadcast_to(start_c, ends_c.shape), ends_c,
                                          self._clip_lo, self._clip_hi)
            c0, c1 = c0[keep], c1[keep]
            first = np.floor(c0)
            box = None
        if len(c1):
            segs = np.empty((len(c1), 2, 2), dtype=np.int32)
            segs[:, 0] = first
            segs[:, 1] = np.floor(c1)
            self._draw_free(segs)
            # Binding occupied: the free rays may have crossed earlier obstacles. Only the
            # rays' bounding box can have changed, so re-apply the mask there.
            if box is None:
                flat = segs.reshape(-1, 2)
                box = (*flat.min(axis=0).tolist(), *flat.max(axis=0).tolist())
            roi = (slice(max(box[1], 0), box[3] + 1), slice(max(box[0], 0), box[2] + 1))
            cv2.bitwise_and(self.grid[roi], self._keep[roi], dst=self.grid[roi])

        if hit.any():
            self._mark_hits(ends_c[hit])

    def _draw_free(self, segs: np.ndarray) -> None:
        if self.backend != "lines":
            # A (N, 2, 2) int32 array is N two-point polylines: one C call for all rays.
            # cv2's stub wants a sequence of point arrays; an (N, 2, 2) array is N of them
            cv2.polylines(self.grid, segs, False, FREE, 1, cv2.LINE_8)  # type: ignore[call-overload]
        else:
            for (a, b) in segs.tolist():
                cv2.line(self.grid, a, b, FREE, 1, cv2.LINE_8)

    def _mark_hits(self, hits_c: np.ndarray) -> None:
        # The hit_width x hit_width block of cells whose centres surround the hit point,
        # so the block is centred on the point rather than growing towards +x/+y.
        first = np.floor(hits_c - 0.5 * self.hit_width_px + 0.5).astype(np.int64)
        cells = (first[:, None, :] + self._block[None, :, :]).reshape(-1, 2)
        cols, rows = cells[:, 0], cells[:, 1]
        inside = (cols >= 0) & (cols < self.spec.width) & (rows >= 0) & (rows < self.spec.height)
        idx = rows[inside] * self.spec.width + cols[inside]
        self._keep.reshape(-1)[idx] = 0
        self.grid.reshape(-1)[idx] = OCCUPIED

    # ------------------------------------------------------------------ views
    def float_view(self) -> np.ndarray:
        """The grid as Table 4.1's float values 0 / 0.5 / 1 (float32 copy)."""
        return to_float_view(self.grid)

    def median_view(self, ksize: int = 3) -> np.ndarray:
        """``cv2.medianBlur`` of the grid (3x3 by default, as in thesis Fig. 4.3).

        The median of 0/127/255 pixels is one of them, so the result keeps the three levels;
        it fills single grey pixels between beams and removes isolated specks.
        """
        return cv2.medianBlur(self.grid, ksize)

    def egocentric_view(self, pose, size: int = 72, window_m: float = 1.44,
                        rotate: bool = True, blur: bool = True,
                        keep_walls: bool = True) -> np.ndarray:
        """A ``window_m`` x ``window_m`` window centred on the robot, resized to ``size``.

        With ``rotate=True`` the window turns with the robot: its heading points to row 0
        ("up" when shown as an image) and the robot's left points to column 0, a top-down,
        non-mirrored view. With ``rotate=False`` the window is axis-aligned in the grid's
        own orientation (``col`` ~ +x, ``row`` ~ +y), i.e. a plain crop of the grid.
        Pixels beyond the grid read as unknown (127).

        The window is sampled at full resolution (nearest neighbour, so no new grey levels)
        and then reduced with ``INTER_AREA``, which averages, so values are 0/127/255-ish.
        The default 1.44 m window covers the 0.6 m LIDAR range plus margin at 2 cm/px.
        See :meth:`policy_source` and :func:`downsample_keep_walls` for ``blur`` and
        ``keep_walls``.
        """
        pose = np.asarray(pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 3 finite numbers (x, y, theta), got {pose!r}")
        if size < 1 or not window_m > 0:
            raise ValueError("size must be >= 1 and window_m > 0")
        spec = self.spec
        n = max(int(round(window_m / spec.resolution)), size)
        h = 0.5 * (n - 1)
        if rotate:
            c, s = np.cos(pose[2]), np.sin(pose[2])
            # Output offset (du, dv) px -> robot frame (forward = -dv, left = -du) -> world.
            m2 = np.array([[c, -s], [s, c]]) @ np.array([[0.0, -1.0], [-1.0, 0.0]])
        else:
            m2 = np.eye(2)
        # cv2 pixel centres sit on integers, so subtract half a cell from the cell coordinate.
        centre = (pose[:2] - (spec.x0, spec.y0)) / spec.resolution - 0.5
        # Blur only the part of the grid the window can touch (its circumscribed square
        # plus the filter's reach), not the whole arena.
        reach = int(np.ceil(h * np.sqrt(2.0))) + 3
        c0, r0 = (np.floor(centre) - reach).astype(int)
        c1, r1 = (np.floor(centre) + reach + 1).astype(int)
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, spec.width), min(r1, spec.height)
        if c0 >= c1 or r0 >= r1:
            return np.full((size, size), UNKNOWN, dtype=np.uint8)
        src = self.policy_source(blur, keep_walls, roi=(slice(r0, r1), slice(c0, c1)))
        b = centre - (c0, r0) - m2 @ np.array([h, h])
        m = np.hstack((m2, b[:, None])).astype(np.float64)
        window = cv2.warpAffine(src, m, (n, n), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=UNKNOWN)
        return downsample_keep_walls(window, size, keep_walls)

    def arena_view(self, size: int = 72, blur: bool = True, keep_walls: bool = True) -> np.ndarray:
        """The whole grid resized to ``size`` x ``size`` (``INTER_AREA``).

        A non-square grid is first padded with unknown (127) to a square, centred, so the
        view keeps the arena's aspect ratio; orientation is the grid's (row ~ +y).
        """
        if size < 1:
            raise ValueError("size must be >= 1")
        src = self.policy_source(blur, keep_walls)
        rows, cols = src.shape
        side = max(rows, cols)
        top, left = (side - rows) // 2, (side - cols) // 2
        square = cv2.copyMakeBorder(src, top, side - rows - top, left, side - cols - left,
                                    cv2.BORDER_CONSTANT, value=UNKNOWN)
        return downsample_keep_walls(square, size, keep_walls)

    def policy_source(self, blur: bool = True, keep_walls: bool = True,
                      roi: tuple[slice, slice] | None = None) -> np.ndarray:
        """The full-resolution image the policy views are cut from (``roi``: a sub-grid).

        ``blur`` applies the 3x3 median of thesis Fig. 4.3. ``keep_walls`` then re-applies
        the binding occupied mask: with the suite's 3 deg LIDAR (the thesis used 1 deg)
        hits farther than about 0.2 m are isolated 2 x 2 blocks, and a 3x3 median erases
        an isolated 2 x 2 block (4 dark of 9), so far walls would vanish from the view.
        """
        roi = roi if roi is not None else (slice(None), slice(None))
        grid = self.grid[roi]
        src = cv2.medianBlur(grid, 3) if blur else grid.copy()
        if keep_walls:
            cv2.bitwise_and(src, self._keep[roi], dst=src)
        return src

    def policy_view(self, pose=None, size: int = 72, window_m: float = 1.44,
                    mode: str = "egocentric", rotate: bool = True, blur: bool = True,
                    keep_walls: bool = True) -> np.ndarray:
        """The fixed ``size`` x ``size`` uint8 map the high-level policy observes.

        ``mode="egocentric"`` returns :meth:`egocentric_view` (needs ``pose``),
        ``mode="arena"`` returns :meth:`arena_view`. Both start from the 3x3 median view
        unless ``blur=False``, and keep every occupied pixel visible unless
        ``keep_walls=False``. Output shape ``(size, size)``, dtype uint8.
        """
        if mode == "egocentric":
            if pose is None:
                raise ValueError("mode='egocentric' needs the robot pose")
            return self.egocentric_view(pose, size=size, window_m=window_m, rotate=rotate,
                                        blur=blur, keep_walls=keep_walls)
        if mode == "arena":
            return self.arena_view(size=size, blur=blur, keep_walls=keep_walls)
        raise ValueError(f"mode must be 'egocentric' or 'arena', got {mode!r}")
