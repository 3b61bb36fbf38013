"""Shortest paths through the mapped free space (the global planner of a navigation stack).

A sensing location lies at most half a metre away, in the LIDAR's valid region; a place
worth exploring (a frontier) may lie behind a wall. :class:`FreeSpacePaths` finds the
shortest path from the robot to any point through the *known free* cells of the occupancy
grid, pooled to ``cell_size`` cells (occupied beats free beats unknown,
:func:`~trajslam_bench.mapping.coarse.coarsen`), with SciPy's Dijkstra on the 8-connected
cell graph. Cells closer than the safety margin to an occupied cell stay passable, at
``zone_cost`` times the length, so that a path squeezes past a wall only where there is no
other way and never through a gap narrower than the robot (``robot_radius``).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping.coarse import CoarseGrid, pooled
from trajslam_bench.planning.distance import distance_transform

__all__ = ["FreeSpacePaths"]

# Each node's edges to its right, lower-left, lower and lower-right neighbours: with node ids
# numbered row by row these lead to ever larger ids, so the rows of the graph come out sorted.
_STEPS = [(0, 1, 1.0), (1, -1, np.sqrt(2.0)), (1, 0, 1.0), (1, 1, np.sqrt(2.0))]


def _edges(ids: np.ndarray, passable: np.ndarray, weight: np.ndarray,
           cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(data, indices, indptr)`` of the 8-connected graph over the passable cells, in
    canonical CSR order (each row's columns sorted), built without a sort.

    An edge costs its length times the mean of its two cells' weights.
    """
    rows, cols = ids.shape
    # node ids and weights with a border of "no node", read through flat offsets per step
    flat_ids = np.pad(ids, 1, constant_values=-1).ravel()
    flat_weight = np.pad(weight, 1).ravel()
    r, c = np.nonzero(passable)  # node ids count the passable cells in this order
    at = (r + 1) * (cols + 2) + (c + 1)
    own = weight[r, c]
    out = np.empty((len(at), len(_STEPS)), np.int64)
    cost = np.empty((len(at), len(_STEPS)))
    for j, (dr, dc, length) in enumerate(_STEPS):
        there = at + (dr * (cols + 2) + dc)
        out[:, j] = flat_ids[there]
        cost[:, j] = length * cell * 0.5 * (own + flat_weight[there])
    ok = out >= 0
    indptr = np.zeros(len(out) + 1, np.int32)
    np.cumsum(ok.sum(axis=1), out=indptr[1:])
    return cost[ok], out[ok].astype(np.int32), indptr


class FreeSpacePaths:
    """Shortest paths from ``start`` through the known free space of a grid.

    Args:
        grid: uint8 occupancy grid (0 occupied, 127 unknown, 255 free).
        spec: its placement.
        start: world point the paths start from (the robot).
        margin: distance (m) from obstacles below which a cell costs ``zone_cost`` times more.
        robot_radius: cells closer than this to an occupied cell are impassable.
        cell_size: metres per planning cell (a whole number of grid pixels).
        zone_cost: cost multiplier inside the margin.
        coarse: ``grid`` already pooled to ``cell_size`` (a caller that pools it once per decision).

    Attributes:
        distance: ``(rows, cols)`` path cost (m, weighted) from ``start`` to each cell;
            ``inf`` where no path exists.
    """

    def __init__(self, grid: np.ndarray, spec: GridSpec, start, margin: float, robot_radius: float,
                 cell_size: float = 0.02, zone_cost: float = 5.0, coarse: CoarseGrid | None = None) -> None:
        grid = np.asarray(grid)
        if grid.dtype != np.uint8 or grid.shape != spec.shape:
            raise ValueError(f"need a uint8 grid of shape {spec.shape}, got {grid.dtype} {grid.shape}")
        if not (margin >= robot_radius >= 0 and cell_size > 0 and zone_cost >= 1):
            raise ValueError("need margin >= robot_radius >= 0, cell_size > 0 and zone_cost >= 1")
        if coarse is None:
            coarse = pooled(grid, spec, cell_size)
        occupied, free = coarse.occupied, coarse.free
        rows, cols = occupied.shape
        # fill the slivers of unknown between far LIDAR rays, never across a wall
        free = cv2.morphologyEx(free.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
        free &= ~occupied
        self.spec = coarse.spec
        cell = self.spec.resolution
        if occupied.any():
            gap = distance_transform((~occupied).astype(np.uint8)) * cell
        else:
            gap = np.full(occupied.shape, np.inf, np.float32)
        passable = free & (gap >= robot_radius)
        self.start_cell = self._cell(start)
        c, r = self.start_cell
        passable[r, c] = True  # the robot stands where it stands
        weight = np.where(gap < margin, float(zone_cost), 1.0)
        ids = -np.ones(occupied.shape, np.int64)
        ids[passable] = np.arange(int(passable.sum()))
        n = int(passable.sum())
        graph = csr_matrix(_edges(ids, passable, weight, cell), shape=(n, n))
        dist, pred = dijkstra(graph, directed=False, indices=int(ids[r, c]), return_predecessors=True)
        self.distance: np.ndarray = np.full(occupied.shape, np.inf)
        self.distance[passable] = dist
        self._ids, self._pred = ids, pred
        self._cells = np.argwhere(passable)  # (row, col) per node id
        self._padded: np.ndarray | None = None  # distance with an inf border, for distance_to

    def _cell(self, point) -> tuple[int, int]:
        c, r = self.spec.to_cell(np.asarray(point, float)[:2])
        return int(np.clip(c, 0, self.spec.width - 1)), int(np.clip(r, 0, self.spec.height - 1))

    def distance_to(self, points) -> np.ndarray:
        """Path cost (m) from the start to the cells of ``points`` ``(k, 2)`` (``inf``: unreachable).

        A point on an unknown cell (a frontier) takes the cost of its best passable
        8-neighbour plus the step to it.
        """
        pts = np.asarray(points, float).reshape(-1, 2)
        cells = self.spec.to_cell(pts)
        rows, cols = self.distance.shape
        if self._padded is None:
            self._padded = np.pad(self.distance, 1, constant_values=np.inf)
        padded = self._padded
        best = np.full(len(pts), np.inf)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = cells[:, 1] + dr + 1, cells[:, 0] + dc + 1
                ok = (r >= 0) & (r < rows + 2) & (c >= 0) & (c < cols + 2)
                step = np.hypot(dr, dc) * self.spec.resolution
                best[ok] = np.minimum(best[ok], padded[r[ok], c[ok]] + step)
        return best

    def path_to(self, point) -> np.ndarray:
        """World polyline ``(m, 2)`` of cell centres from the start to ``point`` (empty: unreachable)."""
        c, r = self._cell(point)
        node = self._ids[r, c]
        if node < 0 or not np.isfinite(self.distance[r, c]):
            # an unknown target: go to its best passable neighbour
            best, node = np.inf, -1
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < self.distance.shape[0] and 0 <= cc < self.distance.shape[1] \
                            and self._ids[rr, cc] >= 0 and self.distance[rr, cc] < best:
                        best, node = self.distance[rr, cc], self._ids[rr, cc]
            if node < 0:
                return np.zeros((0, 2))
        chain = []
        while node >= 0:
            chain.append(node)
            node = self._pred[node]
        cells = self._cells[np.array(chain[::-1])]
        return self.spec.to_world(cells[:, ::-1])
