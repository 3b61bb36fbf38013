"""Predicted collisions: the robot's round footprint swept along a path over the occupancy grid.

A :class:`ClearanceMap` answers "how far is this point from the nearest occupied cell, and
from the nearest unknown one?" for an occupancy grid (uint8: 0 occupied, 127 unknown, 255
free), from OpenCV distance transforms computed lazily over the part of the grid that is
asked about. :func:`sweep_footprint` samples a path at least once per grid cell and reports
the first sample whose disc of radius ``radius`` reaches an occupied cell, an unknown cell
or leaves the grid.

Distances are conservative: a cell counts from its nearest corner, not its centre, so a
reported clearance never exceeds the true one by more than round-off.

Free space between LIDAR rays: far from the robot the rays of one scan are a few cells
apart, and the cells between them stay unknown although the scan saw through them. Before
looking for unknown cells the free area is closed with a disc of ``gap_px`` cells, which
fills such slits (never across an occupied cell); without it every long path would
"touch unknown space".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec
from trajslam_bench.planning.distance import distance_transform

__all__ = ["ClearanceMap", "BorrowedClearanceMap", "FootprintSweep", "sweep_footprint", "densify_path"]

_OCCUPIED, _FREE = 0, 255


def densify_path(points, step: float) -> np.ndarray:
    """The polyline through ``points`` ``(k, 2)`` sampled at least every ``step`` metres."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) < 2:
        return pts.copy()
    seg = np.diff(pts, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step)).astype(int)
    # i / n_j for i < n_j of every segment j, without a Python loop over the segments
    first = np.repeat(np.cumsum(n) - n, n)
    per = np.repeat(n, n)
    t = (np.arange(per.size) - first) / per
    start = np.repeat(pts[:-1], n, axis=0)
    return np.vstack((start + t[:, None] * np.repeat(seg, n, axis=0), pts[-1:]))


class ClearanceMap:
    """Distances from world points to the nearest occupied and unknown cells of a grid.

    Args:
        grid: uint8 occupancy grid (0 occupied, 127 unknown, 255 free); it is copied.
        spec: where the grid lies in the world.
        horizon: distances are computed up to this many metres; farther ones read as
            ``horizon`` ("at least"). Keeps the distance transforms to the part of the grid
            around the queried points.
        gap_px: closing radius (cells) that fills slits of unknown between LIDAR rays.
        reach: the first query computes the distances this far (m) around the queried
            points too, so that the queries of one decision share one transform.
        around: ``(x, y, radius)``, the disc (world frame, metres) the queries of a decision
            will lie in (an episode's: the robot and its farthest sensing location); the first
            query then computes the distances over the disc's square and the queried points,
            not ``reach`` around them. Queries outside it still work: they grow the box.

    The distances are the same whatever the box: OpenCV's precise transform on two or more
    threads (:func:`~trajslam_bench.planning.distance.distance_transform`) rounds the exact
    Euclidean distance once, and a box reaches ``horizon`` (plus the closing radius) past
    every queried cell, so each looked-up value sees every cell it depends on.
    """

    def __init__(self, grid: np.ndarray, spec: GridSpec, horizon: float = 0.3, gap_px: int = 3,
                 reach: float = 0.8, around: tuple[float, float, float] | None = None) -> None:
        grid = np.asarray(grid)
        if grid.dtype != np.uint8 or grid.shape != spec.shape:
            raise ValueError(f"need a uint8 grid of shape {spec.shape}, got {grid.dtype} {grid.shape}")
        if not horizon > 0 or gap_px < 0:
            raise ValueError(f"need horizon > 0 and gap_px >= 0, got {horizon}, {gap_px}")
        self.grid = grid.copy()
        self.spec = spec
        self.horizon = float(horizon)
        self.gap_px = int(gap_px)
        self.reach = float(reach)
        if around is not None:
            x, y, radius = (float(v) for v in around)
            if not (np.isfinite([x, y, radius]).all() and radius >= 0):
                raise ValueError(f"around must be a finite (x, y, radius >= 0), got {around!r}")
            around = (x, y, radius)
        self.around = around
        self._roi: tuple[int, int, int, int] | None = None  # c0, r0, c1, r1
        self._occupied: np.ndarray | None = None
        self._unknown: np.ndarray | None = None

    def _ensure(self, cells: np.ndarray) -> None:
        """Distance transforms over a box covering ``cells`` plus the horizon."""
        spec = self.spec
        pad = int(np.ceil(self.horizon / spec.resolution)) + self.gap_px + 2
        c0, r0 = np.maximum(cells.min(axis=0) - pad, 0)
        c1, r1 = np.minimum(cells.max(axis=0) + pad + 1, (spec.width, spec.height))
        if self._roi is not None:
            a0, b0, a1, b1 = self._roi
            if a0 <= c0 and b0 <= r0 and c1 <= a1 and r1 <= b1:
                return
            c0, r0, c1, r1 = min(a0, c0), min(b0, r0), max(a1, c1), max(b1, r1)
        elif self.around is not None:
            x, y, radius = self.around
            corners = spec.to_cell(np.array([[x - radius, y - radius], [x + radius, y + radius]]))
            c0, r0 = np.maximum(np.minimum(corners.min(axis=0) - pad, (c0, r0)), 0)
            c1, r1 = np.minimum(np.maximum(corners.max(axis=0) + pad + 1, (c1, r1)), (spec.width, spec.height))
        else:
            extra = int(np.ceil(self.reach / spec.resolution))
            c0, r0 = max(c0 - extra, 0), max(r0 - extra, 0)
            c1, r1 = min(c1 + extra, spec.width), min(r1 + extra, spec.height)
        self._compute(int(c0), int(r0), int(c1), int(r1))

    def _compute(self, c0: int, r0: int, c1: int, r1: int) -> None:
        roi = self.grid[r0:r1, c0:c1]
        self._occupied = self._distance(roi == _OCCUPIED)
        self._unknown = None  # computed on the first unknown query: most queries ask for walls only
        self._roi = (c0, r0, c1, r1)

    @property
    def region(self) -> tuple[int, int, int, int] | None:
        """The grid box ``(c0, r0, c1, r1)`` (columns, rows; end exclusive) the distance tables
        cover now; ``None`` before the first query."""
        return self._roi

    def cover(self, region) -> None:
        """Compute the distance tables over ``region`` too (the :attr:`region` of a copy of this map).

        The tables over a box depend only on the grid and the box, so a copy queried
        elsewhere (in an agent's process) and this map give the same numbers afterwards.
        A malformed box, or one outside the grid, is ignored.
        """
        try:
            c0, r0, c1, r1 = (int(v) for v in region)
        except (TypeError, ValueError):
            return
        if not (0 <= c0 < c1 <= self.spec.width and 0 <= r0 < r1 <= self.spec.height):
            return
        if self._roi is not None:
            a0, b0, a1, b1 = self._roi
            if a0 <= c0 and b0 <= r0 and c1 <= a1 and r1 <= b1:
                return
            c0, r0, c1, r1 = min(a0, c0), min(b0, r0), max(a1, c1), max(b1, r1)
        self._compute(c0, r0, c1, r1)

    def tables(self, unknown: bool = False) -> tuple[tuple[int, int, int, int], np.ndarray]:
        """The box :attr:`region` and the distance table over it (read-only view).

        Args:
            unknown: the distances to unknown cells (computed now if no query asked for
                them yet) instead of those to occupied cells.

        Raises:
            RuntimeError: no query (or :meth:`cover`) computed a table yet.
        """
        roi, occupied = self._region()
        table = self._unknown_table() if unknown else occupied
        view = table.view()
        view.flags.writeable = False
        return roi, view

    def _distance(self, blocked: np.ndarray) -> np.ndarray:
        """Conservative metres from each cell to the nearest ``blocked`` cell, capped past the horizon."""
        cell = self.spec.resolution
        cap = self.horizon + cell
        if not blocked.any():
            return np.full(blocked.shape, cap, np.float32)
        d = distance_transform(np.logical_not(blocked).view(np.uint8))
        # from a cell's centre to its corner, so a point anywhere in the cell is not closer;
        # the offset (a float64 scalar) makes the rest float64: the clamps work in that one
        # buffer rather than in a temporary each
        m = np.subtract(d * cell, cell * np.sqrt(0.5), dtype=np.float64)
        np.maximum(m, 0.0, out=m)
        np.minimum(m, cap, out=m)
        return m.astype(np.float32)

    def _region(self) -> tuple[tuple[int, int, int, int], np.ndarray]:
        # _ensure() sets both together
        if self._roi is None or self._occupied is None:
            raise RuntimeError("no distance tables yet: _ensure() comes first")
        return self._roi, self._occupied

    def _unknown_table(self) -> np.ndarray:
        if self._unknown is None:
            (c0, r0, c1, r1), _ = self._region()
            roi = self.grid[r0:r1, c0:c1]
            occupied, free = roi == _OCCUPIED, roi == _FREE
            if self.gap_px:
                kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.gap_px + 1,) * 2)
                # 0 / 1 images both ways: the bool mask's bytes in, the closed bytes out
                free = cv2.morphologyEx(free.view(np.uint8), cv2.MORPH_CLOSE, kernel).view(bool)
            self._unknown = self._distance(np.logical_not(free | occupied))
        return self._unknown

    def _lookup(self, points, which: str) -> np.ndarray:
        pts = np.asarray(points, float).reshape(-1, 2)
        cells = self.spec.to_cell(pts)
        inside = ((cells[:, 0] >= 0) & (cells[:, 0] < self.spec.width)
                  & (cells[:, 1] >= 0) & (cells[:, 1] < self.spec.height))
        out = np.zeros(len(pts))
        if inside.any():
            self._ensure(cells[inside])
            (c0, r0, _, _), occupied = self._region()
            table = occupied if which == "occupied" else self._unknown_table()
            c = cells[inside]
            out[inside] = table[c[:, 1] - r0, c[:, 0] - c0]
        return out

    def clearance(self, points) -> np.ndarray:
        """Metres from each point ``(..., 2)`` to the nearest occupied cell (0 outside the grid)."""
        return self._lookup(points, "occupied")

    def unknown_clearance(self, points) -> np.ndarray:
        """Metres from each point to the nearest unknown cell (0 outside the grid)."""
        return self._lookup(points, "unknown")


class BorrowedClearanceMap(ClearanceMap):
    """A copy of a :class:`ClearanceMap` whose distance tables the original computes.

    An agent in a process of its own gets one: every table its queries need is computed
    by the episode's own map (``fetch``) and sent over, so the episode holds the same tables
    afterwards as if the agent had queried it in place, the tables are computed once, and
    nothing the agent sends back is taken for a table. The boxes are chosen here as the
    original would choose them, from the same region, so the numbers are the same.

    Args:
        grid, spec, horizon, gap_px, reach, around: as :class:`ClearanceMap` (the original's).
        region: the original's :attr:`region` when the copy was made.
        fetch: ``fetch(request, box)`` asks the original: ``"cover"`` with a box (compute
            over it too), ``"occupied"`` or ``"unknown"`` (``box`` ``None``); it returns the
            original's :meth:`tables` ``(region, table)`` afterwards.
    """

    def __init__(self, grid: np.ndarray, spec: GridSpec, horizon: float, gap_px: int, reach: float,
                 region: tuple[int, int, int, int] | None, fetch,
                 around: tuple[float, float, float] | None = None) -> None:
        super().__init__(grid, spec, horizon, gap_px, reach, around)
        self._roi = None if region is None else tuple(int(v) for v in region)  # type: ignore[assignment]
        self._fetch = fetch

    def release(self) -> None:
        """Stop asking the original (its decision is over): later tables are computed here,
        from this copy's grid, to the same numbers."""
        self._fetch = None

    def _take(self, request: str, box=None) -> np.ndarray:
        region, table = self._fetch(request, box)
        if region is None or tuple(region) != self._roi:
            raise RuntimeError(f"the clearance map answered for box {region}, not {self._roi}")
        return np.asarray(table, np.float32)

    def _compute(self, c0: int, r0: int, c1: int, r1: int) -> None:
        if self._fetch is None:
            super()._compute(c0, r0, c1, r1)
            return
        self._roi, self._unknown = (c0, r0, c1, r1), None
        self._occupied = self._take("cover", [c0, r0, c1, r1])

    def _region(self) -> tuple[tuple[int, int, int, int], np.ndarray]:
        if self._roi is not None and self._occupied is None:  # the original's box, its table not here yet
            if self._fetch is None:
                super()._compute(*self._roi)
            else:
                self._occupied = self._take("occupied")
        return super()._region()

    def _unknown_table(self) -> np.ndarray:
        if self._unknown is None and self._fetch is not None:
            self._region()
            self._unknown = self._take("unknown")
        return super()._unknown_table()


@dataclass(frozen=True)
class FootprintSweep:
    """Where a round footprint swept along a path would touch something.

    Attributes:
        collides: the footprint reaches an occupied cell, an unknown cell (when those
            count) or leaves the grid somewhere along the path.
        index: first sample of :attr:`points` where it does (``None``: it never does).
        point: that sample, world frame (``None``: it never does).
        cause: ``"occupied"``, ``"unknown"`` or ``"outside"`` (``None``: no contact).
        clearance: the smallest gap (m) between the footprint's edge and an occupied cell
            along the path (negative: overlap; capped at the map's horizon).
        start_clearance: that gap at the path's first point.
        points: the sampled path ``(m, 2)``.
    """

    collides: bool
    index: int | None
    point: np.ndarray | None
    cause: str | None
    clearance: float
    start_clearance: float
    points: np.ndarray = field(repr=False)

    def as_dict(self) -> dict:
        """Plain JSON types (for ``info`` dictionaries and logs)."""
        return {"collides": self.collides, "index": self.index,
                "point": None if self.point is None else [float(v) for v in self.point],
                "cause": self.cause, "clearance": float(self.clearance)}


def sweep_footprint(clearance_map: ClearanceMap, path, radius: float, *, unknown_blocks: bool = True,
                    step: float | None = None) -> FootprintSweep:
    """Sweep a disc of ``radius`` along ``path`` over the map and find its first contact.

    Args:
        clearance_map: the occupancy grid's distances.
        path: ``(k, 2)`` world points (usually the robot's position, then the trajectory's
            goals or a predicted driven path); the polyline between them is checked.
        radius: footprint radius (m).
        unknown_blocks: unknown cells count as contacts (a path into unmapped space).
        step: sampling step (m); default one grid cell.

    Returns:
        :class:`FootprintSweep`.
    """
    if not radius >= 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    pts = densify_path(path, step or clearance_map.spec.resolution)
    if not np.all(np.isfinite(pts)):
        raise ValueError("path contains NaN or inf")
    spec = clearance_map.spec
    cells = spec.to_cell(pts)
    outside = ~((cells[:, 0] >= 0) & (cells[:, 0] < spec.width) & (cells[:, 1] >= 0) & (cells[:, 1] < spec.height))
    occ = clearance_map.clearance(pts)
    hits = {"outside": outside, "occupied": ~outside & (occ < radius)}
    if unknown_blocks:
        hits["unknown"] = ~outside & (clearance_map.unknown_clearance(pts) < radius)
    first = {cause: int(np.argmax(m)) for cause, m in hits.items() if m.any()}
    gaps = np.where(outside, -radius, occ - radius)
    gap, start = float(gaps.min()), float(gaps[0])
    if not first:
        return FootprintSweep(False, None, None, None, gap, start, pts)
    cause = min(first, key=lambda c: (first[c], ("outside", "occupied", "unknown").index(c)))
    i = first[cause]
    return FootprintSweep(True, i, pts[i].copy(), cause, gap, start, pts)
