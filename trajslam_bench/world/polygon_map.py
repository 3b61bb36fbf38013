"""Arenas from room polygons: HouseExpo-style JSON (``{"verts": [[x, y], ...], "bbox": ...}``).

``verts`` is the outline of a floor plan's free space in metres (the rooms and the doors
between them, one simple polygon); ``bbox`` and HouseExpo's other keys are ignored. One key of
the suite's own may be added: ``scale`` (default 1.0, as for ROS maps: see
:mod:`trajslam_bench.world.ros_map`), which the :func:`polygon_scenario` argument overrides.

The polygon is the boundary, exactly: its edges become thin ``boundary`` walls
(:func:`~trajslam_bench.world.layout.boundary_walls`, closed at every corner), the landmarks
are its corners (turns of more than :data:`~trajslam_bench.world.ros_map.CORNER_ANGLE`,
:data:`~trajslam_bench.world.ros_map.LANDMARK_SEPARATION` apart), and each seed draws a start
by the suite's spawn rule.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.layout import boundary_walls
from trajslam_bench.world.ros_map import CORNER_TOLERANCE, LANDMARK_SEPARATION, corner_landmarks, spawn
from trajslam_bench.world.scenario import Scenario

__all__ = ["POLYGON_SUFFIXES", "read_polygon", "load_polygon_arena", "polygon_scenario"]

POLYGON_SUFFIXES = (".json",)
"""File name endings read as room-polygon files wherever a scenario name is accepted."""


def read_polygon(path: str | Path, scale: float | None = None) -> tuple[np.ndarray, float]:
    """The checked, counter-clockwise outline ``(m, 2)`` in arena metres, and the scale used.

    Raises:
        ArenaError: the file is missing or not JSON, has no ``verts`` list of ``[x, y]`` pairs,
            fewer than 3 vertices, a value that is not finite, a polygon that is not simple,
            or a scale <= 0.
    """
    path = Path(path)
    if not path.is_file():
        raise ArenaError(f"room polygon file {str(path)!r} does not exist")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArenaError(f"{path}: not a valid JSON file: {exc}") from exc
    if not isinstance(doc, dict) or "verts" not in doc:
        raise ArenaError(f'{path}: a room polygon file needs "verts": [[x, y], ...] (the free space\'s outline)')
    try:
        pts = np.asarray(doc["verts"], float)
    except (TypeError, ValueError):
        pts = np.zeros((0,))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ArenaError(f'{path}: "verts" must be a list of [x, y] pairs')
    if not np.all(np.isfinite(pts)):
        raise ArenaError(f'{path}: "verts" holds a value that is not finite')
    if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]  # a closing repeat of the first vertex
    if len(pts) < 3:
        raise ArenaError(f'{path}: "verts" has {len(pts)} vertices; the outline needs at least 3')
    polygon = Polygon(pts)
    if not polygon.is_valid or polygon.area <= 0:
        raise ArenaError(f'{path}: "verts" is not a simple polygon ({explain_validity(polygon)})')
    if scale is None:
        scale = doc.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
        raise ArenaError(f"{path}: scale must be a number > 0, not {scale!r}")
    outline = orient(polygon.simplify(0), 1.0)  # collinear vertices would give zero-turn walls
    return np.asarray(outline.exterior.coords)[:-1] * float(scale), float(scale)


def load_polygon_arena(path: str | Path, rng: np.random.Generator | None = None, *, scale: float | None = None,
                       name: str | None = None) -> Arena:
    """The arena of a room-polygon JSON (see the module's docstring).

    Raises:
        ArenaError: a bad file (see :func:`read_polygon`) or no start pose where the robot fits.
    """
    boundary, _ = read_polygon(path, scale)
    landmarks = corner_landmarks(Polygon(boundary), CORNER_TOLERANCE, LANDMARK_SEPARATION)
    arena = Arena(name or Path(path).stem, None, boundary, boundary_walls(boundary), landmarks, np.zeros(3))
    return spawn(arena, rng, lambda message: ArenaError(f"{path}: {message}"))


def polygon_scenario(path: str | Path, *, scale: float | None = None, name: str | None = None, version: int = 1,
                     description: str = ""):
    """A :class:`~trajslam_bench.world.scenario.Scenario` of the room polygon ``path``, checked now."""
    _, scale = read_polygon(path, scale)
    load_polygon_arena(path, scale=scale, name=name)
    stem = name or Path(path).stem
    return Scenario(stem, functools.partial(load_polygon_arena, Path(path), scale=scale, name=stem), version,
                    randomized=True, description=description or f"room polygon {path} at scale {scale:g}")
