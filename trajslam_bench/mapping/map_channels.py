"""Map channels for a coverage policy: obstacles, explored space, where the robot is and has been.

The high-level policy of Active Neural SLAM (Chaplot et al., 2020) decides from a stack of
map channels, at the scale of the whole map and at a local scale, rather than from one
grey image. :func:`map_channels` builds that stack from the occupancy grid and the robot's
estimated path:

====  ==============================================  ==========================
 ch   what is 255                                     scale
====  ==============================================  ==========================
 0    occupied (the grid's 0 cells)                   arena: the whole map
 1    explored (free or occupied, i.e. not unknown)   arena
 2    the robot's footprint now (estimated pose)      arena
 3    the estimated path driven so far                arena
 4-7  the same four                                  local: ``local_m`` window
====  ==============================================  ==========================

With ``frame="robot"`` (``grid_view="maps"``) both scales are egocentric: the robot sits at
the centre, its heading points to row 0 and its left to column 0, as in the thesis's
egocentric view, so the policy's polar action (an angle relative to the heading) reads off
the picture directly. The arena-scale window then spans twice the grid's diagonal, so the
whole map is inside it wherever the robot is, and the map fills about a third of each side.

With ``frame="world"`` (``grid_view="world-maps"``) the arena scale is Active Neural SLAM's
allocentric map instead: the grid's square (:func:`world_window`) fills the picture,
column ``~ +x`` and row ``~ +y`` as in the grid itself, three times finer than the robot
frame's arena window; the local scale stays egocentric. Each channel is shrunk with an
any-pixel rule (a source pixel set anywhere in an output pixel sets it), so a one-pixel
wall or path never vanishes at the coarse scale.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec

__all__ = ["MAP_CHANNELS", "MAP_FRAMES", "map_channels", "arena_reach", "world_window"]

MAP_CHANNELS = ("occupied", "explored", "robot", "path", "local occupied", "local explored", "local robot",
                "local path")
"""Names of the channels :func:`map_channels` returns, in order."""

MAP_FRAMES = ("robot", "world")
"""Frames the arena-scale channels may be drawn in (the local ones are always the robot's)."""

_OCCUPIED, _UNKNOWN = 0, 127


def arena_reach(spec: GridSpec) -> float:
    """Half the side (m) of the arena-scale window: the grid's diagonal, so the whole map is in view."""
    return math.hypot(spec.width, spec.height) * spec.resolution


def world_window(spec: GridSpec) -> tuple[np.ndarray, float]:
    """The world frame's arena window: its centre ``(x, y)`` and half side (m).

    The square on the grid's centre whose side is the grid's longer side, so a non-square
    grid keeps its aspect ratio (as :meth:`~trajslam_bench.mapping.occupancy_grid.OccupancyGrid.arena_view`).
    """
    half = 0.5 * max(spec.width, spec.height) * spec.resolution
    centre = np.array([spec.x0 + 0.5 * spec.width * spec.resolution, spec.y0 + 0.5 * spec.height * spec.resolution])
    return centre, half


def _planes(grid: np.ndarray, spec: GridSpec, pose: np.ndarray, path: np.ndarray,
            robot_radius: float, factor: int, roi: tuple[int, int, int, int], whole: bool = False) -> np.ndarray:
    """The four planes over the cells ``roi = (c0, r0, c1, r1)``, shrunk ``factor`` times: (h, w, 4).

    ``whole`` keeps a last partial block (padded) instead of dropping it, so a wall on the
    grid's last cells stays in a window that shows the whole grid.
    """
    c0, r0, c1, r1 = roi
    blocks = (lambda n: -(-n // factor)) if whole else (lambda n: n // factor)  # noqa: E731
    h, w = max(1, blocks(r1 - r0)), max(1, blocks(c1 - c0))
    # any-pixel pooling (a block's max): a one-cell wall still sets its output pixel
    rows, cols = slice(r0, r0 + h * factor), slice(c0, c0 + w * factor)
    both = np.zeros((h * factor, w * factor, 2), np.float32)  # a grid smaller than one block is padded
    occ = grid[rows, cols] == _OCCUPIED
    both[: occ.shape[0], : occ.shape[1], 0] = occ
    both[: occ.shape[0], : occ.shape[1], 1] = grid[rows, cols] != _UNKNOWN
    # a block's mean is above 0 when any of its cells is set (float: no rounding to 0)
    pooled = cv2.resize(both, (w, h), interpolation=cv2.INTER_AREA) if factor > 1 else both
    out = np.zeros((h, w, 4), np.uint8)
    out[..., :2] = np.where(pooled > 0, 255, 0)
    # the robot and its path are drawn at the shrunk resolution, so they cost nothing at full size
    to_px = lambda xy: ((np.asarray(xy, float) - (spec.x0, spec.y0)) / spec.resolution  # noqa: E731
                        - (c0, r0)) / factor
    here, trail = np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)
    centre = np.floor(to_px(pose[:2])).astype(int)
    cv2.circle(here, (int(centre[0]), int(centre[1])), max(1, int(round(robot_radius / spec.resolution / factor))),
               255, -1)
    if len(path):
        cells = np.floor(to_px(np.vstack((path, pose[None, :2])))).astype(np.int32)
        cv2.polylines(trail, [cells.reshape(-1, 1, 2)], False, 255, 1, cv2.LINE_8)
    out[..., 2], out[..., 3] = here, trail
    return out


def _window(grid: np.ndarray, spec: GridSpec, pose: np.ndarray, path: np.ndarray,
            robot_radius: float, window_m: float, size: int, centre=None) -> np.ndarray:
    """The ``size`` x ``size`` x 4 window of ``window_m`` metres.

    Egocentric around ``pose`` when ``centre`` is None; otherwise on the world point
    ``centre``, unrotated (column ``~ +x``, row ``~ +y``).
    """
    metres_per_px = window_m / size
    factor = max(1, math.ceil(metres_per_px / spec.resolution))  # the warp then never skips a source pixel
    ego = centre is None
    middle = pose[:2] if ego else np.asarray(centre, float)
    # only the cells the window can reach: its circumscribed circle (rotated) or its square
    reach = int(math.ceil(0.5 * window_m * (math.sqrt(2.0) if ego else 1.0) / spec.resolution)) + factor
    cc, rc = (int(v) for v in spec.to_cell(middle))
    c0, r0 = max(0, cc - reach), max(0, rc - reach)
    c1, r1 = min(spec.width, cc + reach + 1), min(spec.height, rc + reach + 1)
    if c0 >= c1 or r0 >= r1:
        return np.zeros((size, size, 4), np.uint8)
    src = _planes(grid, spec, pose, path, robot_radius, factor, (c0, r0, c1, r1), whole=not ego)
    k = metres_per_px / (spec.resolution * factor)
    mid = 0.5 * (size - 1)
    col0 = ((middle[0] - spec.x0) / spec.resolution - c0) / factor - 0.5
    row0 = ((middle[1] - spec.y0) / spec.resolution - r0) / factor - 0.5
    if ego:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        # output pixel (u, v) -> robot frame (forward (mid - v), left (mid - u)) -> world -> source pixel
        m = np.array([[k * s, -k * c, col0 + k * mid * (c - s)],
                      [-k * c, -k * s, row0 + k * mid * (s + c)]])
    else:
        # output pixel (u, v) -> world (centre + (u - mid, v - mid) * metres_per_px) -> source pixel
        m = np.array([[k, 0.0, col0 - k * mid], [0.0, k, row0 - k * mid]])
    out = cv2.warpAffine(src, m, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    return np.where(out > 0, 255, 0).astype(np.uint8)


def map_channels(grid: np.ndarray, spec: GridSpec, pose, path, robot_radius: float,
                 size: int = 72, local_m: float = 1.44, frame: str = "robot") -> np.ndarray:
    """The ``(8, size, size)`` uint8 map stack of the table above.

    Args:
        grid: the occupancy grid (0 occupied, 127 unknown, 255 free), ``(H, W)``; the mapper
            keeps every cell a scan hit at 0, so its 0 cells are the binding occupied ones.
        spec: where the grid lies in the world.
        pose: the estimated pose ``(x, y, theta)``.
        path: ``(k, 2)`` estimated positions driven so far (``k`` may be 0).
        robot_radius: the footprint's radius (m), drawn at the current pose.
        size: output side in pixels; local_m: side of the local window in metres.
        frame: the arena scale's frame, ``"robot"`` (egocentric) or ``"world"`` (the grid's
            square, :func:`world_window`).

    Raises:
        ValueError: a non-finite pose, a grid and mask of different shapes, a size below 1,
            or an unknown frame.
    """
    pose = np.asarray(pose, float).reshape(-1)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"pose must be 3 finite numbers (x, y, theta), got {pose!r}")
    if grid.shape != (spec.height, spec.width):
        raise ValueError(f"grid {grid.shape} must be {(spec.height, spec.width)}, the spec's")
    if size < 1 or not local_m > 0:
        raise ValueError("size must be >= 1 and local_m > 0")
    if frame not in MAP_FRAMES:
        raise ValueError(f"frame must be one of {', '.join(map(repr, MAP_FRAMES))}, got {frame!r}")
    points = np.asarray(path, float).reshape(-1, 2)
    if frame == "world":
        centre, half = world_window(spec)
        arena = _window(grid, spec, pose, points, robot_radius, 2.0 * half, size, centre=centre)
    else:
        arena = _window(grid, spec, pose, points, robot_radius, 2.0 * arena_reach(spec), size)
    local = _window(grid, spec, pose, points, robot_radius, local_m, size)
    return np.concatenate((arena, local), axis=2).transpose(2, 0, 1).copy()
