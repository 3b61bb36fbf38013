"""Arenas from real maps: a ROS ``map_server`` map (a YAML beside a PGM or PNG image).

The YAML holds the ROS keys ``image`` (relative to the YAML's folder, or absolute),
``resolution`` (m per pixel), ``origin`` (``[x, y, yaw]``: the pose of the image's
bottom-left corner), ``negate`` (0 or 1), ``occupied_thresh`` and ``free_thresh``, and
optionally ``mode`` (``trinary``, the default, ``scale`` or ``raw``). One key of the suite's
own may be added, which ROS tools ignore:

* ``scale``: a factor applied to every length (default 1.0: the map's metres stay metres).
  A building map is far larger than the robot's 0.6 m sensor; ``scale: 0.1`` turns a 20 m
  floor into a 2 m arena. The :func:`map_scenario` argument ``scale`` (the CLI's
  ``--scale``) overrides it. The default is 1.0, not a size chosen from the map, so that an
  arena never changes size behind the user's back when the map is edited.

Each pixel's occupancy probability is ``p = (255 - value) / 255`` (``value / 255`` with
``negate: 1``; in ``raw`` mode ``value / 100``, values above 100 unknown; a transparent
pixel is unknown); ``p > occupied_thresh`` is occupied, ``p < free_thresh`` free, anything
else unknown. Row 0 of the image is the top of the map.

The import:

* the free region is the largest 4-connected component of free pixels (unknown is not
  free); its outline (the outer edge of the region with its islands filled) is the arena's
  boundary polygon;
* every pixel of an island inside it (occupied, unknown or an unreachable free pocket), a
  ring of pixels around it, at least :data:`~trajslam_bench.world.arena.WALL_THICKNESS`
  thick, and every occupied piece of the map the ring touches (so thick walls stay whole)
  become upright boxes named ``boundary_*``: runs of pixels in one row merged with
  identical runs in the rows above (or the same by columns, whichever gives fewer boxes).
  Walls that are not there in the map (the region borders unknown space) are closed too,
  so the robot can never leave the mapped free space;
* the landmarks are the corners of the free region's outline, simplified by
  :data:`CORNER_TOLERANCE` and kept where it turns by more than :data:`CORNER_ANGLE`
  degrees, sharpest first, :data:`LANDMARK_SEPARATION` apart; they lie on the walls' faces,
  where the robot sees them;
* the start pose is drawn per seed by the suite's spawn rule
  (:func:`~trajslam_bench.world.layout.sample_start_pose`).

The arena is a pure function of the files and the seed. Every problem is an
:class:`~trajslam_bench.world.errors.ArenaError` naming the file.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from trajslam_bench.geometry import rotation
from trajslam_bench.world.arena import WALL_THICKNESS, Arena, Box
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.layout import START_CLEARANCE, LayoutError, sample_start_pose
from trajslam_bench.world.scenario import Scenario

__all__ = ["RosMap", "read_map", "map_occupancy", "load_map_arena", "map_scenario", "corner_landmarks",
           "spawn", "MAP_SUFFIXES",
           "CORNER_TOLERANCE", "CORNER_ANGLE", "LANDMARK_SEPARATION", "MAPS_DIR"]

MAPS_DIR = Path(__file__).parent / "maps"
"""Real maps shipped with the package (their sources and licences: ``maps/README.md``):
``turtlebot3_world.yaml``, ROBOTIS's TurtleBot3 World at scale 0.5."""
MAP_SUFFIXES = (".yaml", ".yml")
"""File name endings read as ROS map files wherever a scenario name is accepted."""
CORNER_TOLERANCE = 0.01
"""Douglas-Peucker tolerance (arena m, at least 1.5 pixels) of the outline whose corners
are landmarks: it irons out the pixel staircase of a diagonal wall."""
CORNER_ANGLE = 30.0
"""A vertex of the simplified outline is a corner where the outline turns by more (deg)."""
LANDMARK_SEPARATION = 0.1
"""Least distance (arena m) between two landmarks: the robot's diameter, so that one
pillar or one corner region gives one landmark and the filter can tell them apart."""

_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale", "raw")
FREE, OCCUPIED, UNKNOWN = 0, 1, -1


@dataclass(frozen=True)
class RosMap:
    """A ROS map's YAML, checked.

    Attributes:
        path: the YAML file.
        image: the image file it names.
        resolution: metres per pixel.
        origin: ``(x, y, yaw)`` of the image's bottom-left corner in the map frame.
        negate: whether white is occupied.
        occupied_thresh: occupancy probability above which a pixel is occupied.
        free_thresh: occupancy probability below which a pixel is free.
        mode: ``trinary``, ``scale`` or ``raw``.
        scale: the suite's length factor (map metres to arena metres).
    """

    path: Path
    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"
    scale: float = 1.0

    def error(self, message: str) -> ArenaError:
        return ArenaError(f"{self.path}: {message}")


def _number(path: Path, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArenaError(f"{path}: {key} must be a finite number, not {value!r}")
    return float(value)


def read_map(path: str | Path, scale: float | None = None) -> RosMap:
    """Read and check a ROS map YAML (not its image).

    Args:
        path: the YAML file.
        scale: overrides the YAML's ``scale`` (default 1.0).

    Raises:
        ArenaError: the file is missing or not YAML, a required key is missing, or a value is
            bad (resolution <= 0, thresholds outside [0, 1] or not ``free < occupied``, an
            origin that is not three numbers, an unknown mode, scale <= 0).
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ArenaError(f"map file {str(path)!r} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ArenaError(f"{path}: not a valid YAML file: {exc}") from exc
    if not isinstance(doc, dict):
        raise ArenaError(f"{path}: a ROS map YAML must be a mapping with the keys {', '.join(_REQUIRED)}")
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        raise ArenaError(f"{path}: missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(a ROS map YAML needs {', '.join(_REQUIRED)})")
    if not isinstance(doc["image"], str) or not doc["image"]:
        raise ArenaError(f"{path}: image must be the image file's name, not {doc['image']!r}")
    resolution = _number(path, "resolution", doc["resolution"])
    if resolution <= 0:
        raise ArenaError(f"{path}: resolution must be > 0 (metres per pixel), not {resolution:g}")
    origin = doc["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise ArenaError(f"{path}: origin must be [x, y, yaw], not {origin!r}")
    origin = tuple(_number(path, "origin", v) for v in origin)
    occ = _number(path, "occupied_thresh", doc["occupied_thresh"])
    free = _number(path, "free_thresh", doc["free_thresh"])
    for key, v in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= v <= 1.0:
            raise ArenaError(f"{path}: {key} must lie in [0, 1], not {v:g}")
    if not free < occ:
        raise ArenaError(f"{path}: free_thresh ({free:g}) must be below occupied_thresh ({occ:g})")
    negate = doc["negate"]
    if negate not in (0, 1):  # True and False compare equal to 1 and 0
        raise ArenaError(f"{path}: negate must be 0 or 1, not {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in _MODES:
        raise ArenaError(f"{path}: mode must be one of {', '.join(_MODES)}, not {mode!r}")
    if scale is None:
        scale = doc.get("scale", 1.0)
    scale = _number(path, "scale", scale)
    if scale <= 0:
        raise ArenaError(f"{path}: scale must be > 0, not {scale:g}")
    image = Path(doc["image"])
    image = image if image.is_absolute() else path.parent / image
    return RosMap(path, image, resolution, origin, bool(negate), occ, free, mode, scale)


def map_occupancy(m: RosMap) -> np.ndarray:
    """The map's cells ``(H, W)`` int8 as stored (row 0 the top): 0 free, 1 occupied, -1 unknown.

    Raises:
        ArenaError: the image is missing or cannot be read.
    """
    if not m.image.is_file():
        raise m.error(f"image {str(m.image)!r} does not exist")
    raw = cv2.imread(str(m.image), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.size == 0:
        raise m.error(f"image {str(m.image)!r} cannot be read (not a PGM/PNG image OpenCV reads)")
    alpha = None
    if raw.ndim == 3:
        if raw.shape[2] == 4:
            alpha = raw[..., 3]
        raw = raw[..., :3].mean(axis=2)
    value = raw.astype(float)
    if raw.dtype == np.uint16:
        value = value / 257.0
    if m.mode == "raw":
        p = value / 100.0
        unknown = value > 100
    else:
        p = value / 255.0 if m.negate else (255.0 - value) / 255.0
        unknown = np.zeros(value.shape, bool)
    cells = np.full(value.shape, UNKNOWN, np.int8)
    cells[p > m.occupied_thresh] = OCCUPIED
    cells[p < m.free_thresh] = FREE
    cells[unknown] = UNKNOWN
    if alpha is not None:
        cells[alpha == 0] = UNKNOWN
    return cells


# ---------------------------------------------------------------- pixels to rectangles
def _runs(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(i0, j0, i1, j1)`` (half-open, column i, row j) exactly tiling ``mask``.

    Runs of one row are merged with an identical run of the row below.
    """
    done: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}
    padded = np.zeros((mask.shape[0] + 1, mask.shape[1] + 2), np.int8)
    padded[:-1, 1:-1] = mask
    for j, row in enumerate(padded):
        edges = np.flatnonzero(np.diff(row))
        runs = set(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
        for run in [r for r in open_ if r not in runs]:
            done.append((run[0], open_.pop(run), run[1], j))
        for run in runs:
            open_.setdefault(run, j)
    return sorted(done, key=lambda r: (r[1], r[0]))


def _rectangles(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """The fewer of the row-wise and the column-wise tilings of ``mask``."""
    by_rows = _runs(mask)
    by_cols = [(j0, i0, j1, i1) for i0, j0, i1, j1 in _runs(mask.T)]
    return by_rows if len(by_rows) <= len(by_cols) else sorted(by_cols, key=lambda r: (r[1], r[0]))


def _union(rects) -> Polygon | MultiPolygon:
    return shapely.unary_union([shapely.box(*r) for r in rects])


# ---------------------------------------------------------------- the arena
@dataclass(frozen=True)
class _Static:
    """What does not depend on the seed: boundary, boxes, landmarks."""

    boundary: np.ndarray
    boxes: tuple[Box, ...]
    landmarks: np.ndarray


def _corners(region: Polygon, tolerance: float) -> list[tuple[float, np.ndarray]]:
    """``(turn, point)`` for each corner of each ring of ``region``'s simplified outline."""
    out = []
    for ring in [region.exterior, *region.interiors]:
        pts = np.asarray(Polygon(ring).simplify(tolerance).exterior.coords)[:-1]
        if len(pts) < 3:
            continue
        a, b = pts - np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0) - pts
        turn = np.degrees(np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], (a * b).sum(axis=1))))
        out += [(float(t), p) for t, p in zip(turn, pts, strict=True) if t > CORNER_ANGLE]
    return out


def corner_landmarks(region: Polygon, tolerance: float, separation: float) -> np.ndarray:
    """Landmarks ``(k, 2)`` at the corners of ``region``'s outline (its exterior and its holes).

    The outline is simplified by ``tolerance`` and a vertex is a corner where it turns by more
    than :data:`CORNER_ANGLE`; corners are taken sharpest first, ``separation`` apart, and
    each lies on ``region``'s edge (simplifying may cut a corner into a wall: it is moved to
    the nearest point of the region). Lengths are in ``region``'s units.
    """
    kept: list[np.ndarray] = []
    grown = region.buffer(1e-9)
    # sorted() is stable: equal turns keep the outline's order, so the result is deterministic
    for _, p in sorted(_corners(region, tolerance), key=lambda c: -c[0]):
        if not grown.covers(shapely.Point(p)):
            p = np.asarray(nearest_points(region, shapely.Point(p))[0].coords[0])
        if all(np.hypot(*(p - q)) >= separation for q in kept):
            kept.append(p)
    return np.array(kept).reshape(-1, 2)


def _build(m: RosMap) -> _Static:
    cells = map_occupancy(m)
    px = m.resolution * m.scale  # arena metres per pixel
    ring = max(1, math.ceil(WALL_THICKNESS / px - 1e-9))
    pad = ring + 1
    free = np.pad(cells[::-1] == FREE, pad)  # row j counts up from the bottom, as y does
    count, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=4)
    if count < 2:
        raise m.error(f"no free space: no pixel of {m.image.name} is free (occupancy probability below "
                      f"free_thresh {m.free_thresh:g}); check negate and the thresholds")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))  # ties: the first label, a fixed scan order
    region = labels == largest
    # islands inside the region are whatever the outside, flooded 4-connected, does not reach
    outside = (~region).astype(np.uint8)
    cv2.floodFill(outside, None, (0, 0), 2, flags=4)
    filled = outside != 2
    around = cv2.dilate(filled.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=ring).astype(bool) & ~filled
    blocked = (filled & ~region) | around
    # the map's own walls stay whole where they are thicker than the ring: every occupied
    # piece (8-connected) that the ring touches
    occupied = np.pad(cells[::-1] == OCCUPIED, pad).astype(np.uint8)
    _, pieces = cv2.connectedComponents(occupied, connectivity=8)
    touched = np.unique(pieces[around & (occupied > 0)])
    blocked |= np.isin(pieces, touched[touched > 0])
    shape = _union(_rectangles(filled))
    shape = max(getattr(shape, "geoms", [shape]), key=lambda g: g.area)
    # no holes: the outside, flooded 4-connected, reaches everything that filled does not enclose
    outline = Polygon(shape.exterior)
    free_shape = _union(_rectangles(region))
    free_shape = max(getattr(free_shape, "geoms", [free_shape]), key=lambda g: g.area)

    rot = rotation(m.origin[2])
    offset = np.asarray(m.origin[:2])

    def to_arena(p) -> np.ndarray:
        """Pixel-corner coordinates of the padded grid to arena metres."""
        local = (np.asarray(p, float) - pad) * m.resolution
        return m.scale * (local @ rot.T + offset)

    boxes = []
    for i0, j0, i1, j1 in _rectangles(blocked):
        c = to_arena([(i0 + i1) / 2, (j0 + j1) / 2])
        boxes.append(Box("boundary", (float(c[0]), float(c[1])), ((i1 - i0) * px / 2, (j1 - j0) * px / 2),
                         float(m.origin[2])))
    boundary = to_arena(np.asarray(orient(outline.simplify(0), 1.0).exterior.coords)[:-1])

    kept = corner_landmarks(free_shape, max(CORNER_TOLERANCE / px, 1.5), LANDMARK_SEPARATION / px)
    landmarks = to_arena(kept) if len(kept) else np.zeros((0, 2))
    return _Static(boundary, tuple(boxes), landmarks)


@functools.lru_cache(maxsize=16)
def _static(path: str, scale: float | None, stamp: tuple) -> _Static:
    return _build(read_map(path, scale))


def _stamp(m: RosMap) -> tuple:
    """What the cached import depends on beyond the path: the files' sizes and times."""
    return tuple((f.stat().st_mtime_ns, f.stat().st_size) if f.is_file() else None for f in (m.path, m.image))


def load_map_arena(path: str | Path, rng: np.random.Generator | None = None, *, scale: float | None = None,
                   name: str | None = None) -> Arena:
    """The arena of a ROS map YAML (see the module's docstring for what the import does).

    Args:
        path: the YAML file.
        rng: draws the start pose (default: seed 0's generator).
        scale: map metres to arena metres; overrides the YAML's ``scale`` (default 1.0).
        name: the arena's name (default: the file's stem).

    Raises:
        ArenaError: a missing or malformed YAML, a missing or unreadable image, a map without
            free space, or no start pose where the robot fits.
    """
    m = read_map(path, scale)
    static = _static(str(Path(path).resolve()), m.scale, _stamp(m))
    arena = Arena(name or Path(path).stem, None, static.boundary.copy(), list(static.boxes),
                  static.landmarks.copy(), np.zeros(3))
    return spawn(arena, rng, m.error)


def spawn(arena: Arena, rng: np.random.Generator | None, error) -> Arena:
    """``arena`` with a start pose drawn by the suite's spawn rule; ``error(message)`` makes the ArenaError."""
    x0, y0, x1, y1 = arena.bounds
    if min(x1 - x0, y1 - y0) <= 2 * START_CLEARANCE:
        raise error(f"the robot cannot spawn anywhere in the map's free space: it spans {x1 - x0:.3f} m x "
                    f"{y1 - y0:.3f} m, and a start keeps {START_CLEARANCE} m from every wall (a larger scale?)")
    try:
        arena.start_pose = sample_start_pose(rng or np.random.default_rng(0), arena, clearance=START_CLEARANCE)
    except LayoutError as exc:
        raise error(f"the robot cannot spawn anywhere in the map's free space: {exc}") from exc
    return arena


def map_scenario(path: str | Path, *, scale: float | None = None, name: str | None = None, version: int = 1,
                 description: str = ""):
    """A :class:`~trajslam_bench.world.scenario.Scenario` importing the ROS map ``path``.

    The map is read and checked now, so a bad map fails here; each seed draws a start pose.
    """
    m = read_map(path, scale)
    load_map_arena(path, scale=m.scale, name=name)  # validate now, not at the first reset
    stem = name or Path(path).stem
    # a partial, not a lambda, so a world built from a map pickles (process pools, Ray)
    return Scenario(stem, functools.partial(load_map_arena, Path(path), scale=m.scale, name=stem), version,
                    randomized=True, description=description or f"ROS map {path} at scale {m.scale:g}")
