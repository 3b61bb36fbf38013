"""Load an arena from an MJCF file (``.xml`` or ``.mjcf``): the way users bring their own worlds.

Conventions (the same names :mod:`trajslam_bench.world.mjcf_builder` writes):

* ``<geom type="box" name="boundary_...">``: walls enclosing the arena (no landmarks);
* ``<geom type="box" name="wall_...">``: thin walls, their two end points are landmarks;
* ``<geom type="box" name="obstacle_...">``: obstacles, their four corners are landmarks;
* ``<site name="landmark_...">``: free point landmarks;
* ``<site name="sensing_...">``: fixed sensing locations (optional, in name order);
* ``<site name="start">``: the start pose, its z-rotation the heading (optional: without
  it each seed draws a collision-free start that faces open space);
* ``<custom><numeric name="boundary" data="x1 y1 x2 y2 ..."/></custom>``: the boundary
  polygon (optional: without it the boundary is the room the ``boundary_*`` boxes enclose,
  the inner face of their union, whatever its shape).

Geoms may sit in bodies and use any MJCF orientation; the file is compiled by MuJoCo and
poses are read from the compiled model. Other geoms are ignored, and the robot is added by
the suite.

A file is checked before any physics runs, and every problem is an :class:`ArenaError`
naming the file, the element and what is wrong:

* the boxes must enclose the boundary polygon (no gap wider than :data:`GAP_TOLERANCE`
  through which the robot could leave), and the room they enclose must not reach more than
  the robot's radius beyond the polygon (the robot could drive outside it);
* without the numeric, the ``boundary_*`` boxes must enclose exactly one room;
* the numeric holds an even number of values, at least 3 finite vertices, and a simple
  (not self-intersecting) polygon;
* every landmark (site, wall end or obstacle corner) lies inside the boundary;
* every sensing site lies inside the boundary, where the robot fits;
* the start site lies inside the boundary and the robot fits there.
"""

from __future__ import annotations

import functools

import re
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import mujoco
import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from trajslam_bench.world.arena import Arena, Box, BoxKind
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.layout import START_CLEARANCE, LayoutError, sample_start_pose
from trajslam_bench.world.robot import ROBOT_RADIUS
from trajslam_bench.world.scenario import Scenario

__all__ = ["load_arena", "mjcf_scenario", "GAP_TOLERANCE", "MJCF_SUFFIXES"]

_KINDS = ("boundary", "wall", "obstacle")
MJCF_SUFFIXES = (".xml", ".mjcf")
"""File name endings read as MJCF arena files wherever a scenario name is accepted."""
GAP_TOLERANCE = 1e-3
"""Widest gap (m) between boxes that still counts as closed: hand-written coordinates that
almost meet. Far below the robot's diameter, so the robot cannot pass one."""
_SPAWN_MARGIN = 0.01
"""Clearance (m) beyond the robot's radius that a start site needs from every box."""


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _fmt(point) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in np.asarray(point, float)[:2]) + ")"


@dataclass
class _ArenaFile:
    """What an MJCF arena file holds, element by element, before any checks on the layout."""

    path: Path
    boxes: list[tuple[str, Box]]
    landmarks: list[tuple[str, np.ndarray]]
    sensing: list[tuple[str, np.ndarray]]
    start: np.ndarray | None
    numeric: np.ndarray | None

    def error(self, message: str) -> ArenaError:
        return ArenaError(f"{self.path}: {message}")


def _read(path: Path) -> _ArenaFile:
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise ArenaError(f"{path}: not a valid MJCF file: {exc}") from exc
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    boxes: list[tuple[str, Box]] = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        kind = name.split("_")[0]
        if kind not in _KINDS:
            continue
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            raise ArenaError(f"{path}: geom {name!r} must be a box to be a {kind}")
        xmat = data.geom_xmat[g].reshape(3, 3)
        if abs(xmat[2, 2]) < 0.999:
            raise ArenaError(f"{path}: geom {name!r} is not upright; arena boxes may only turn about z")
        yaw = float(np.arctan2(xmat[1, 0], xmat[0, 0]))
        pos, size = data.geom_xpos[g], model.geom_size[g]
        box_kind = cast(BoxKind, kind)  # one of _KINDS, checked above
        boxes.append((name, Box(box_kind, (float(pos[0]), float(pos[1])), (float(size[0]), float(size[1])), yaw)))
    sites = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, s) or "": s for s in range(model.nsite)}

    def named_points(prefix: str) -> list[tuple[str, np.ndarray]]:
        names = sorted((n for n in sites if n.startswith(prefix)), key=_natural_key)
        return [(n, data.site_xpos[sites[n]][:2].copy()) for n in names]

    start = None
    if "start" in sites:
        m = data.site_xmat[sites["start"]].reshape(3, 3)
        p = data.site_xpos[sites["start"]]
        start = np.array([p[0], p[1], np.arctan2(m[1, 0], m[0, 0])])
    numeric = None
    for i in range(model.nnumeric):
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i) == "boundary":
            adr, size = model.numeric_adr[i], model.numeric_size[i]
            numeric = model.numeric_data[adr: adr + size].copy()
            break
    return _ArenaFile(path, boxes, named_points("landmark"), named_points("sensing"), start, numeric)


# ---------------------------------------------------------------- the boundary polygon
def _union(boxes: list[Box]):
    return shapely.unary_union([Polygon(b.corners()) for b in boxes])


def _closed(union):
    """``union`` with hairline gaps (up to :data:`GAP_TOLERANCE`) between boxes closed."""
    return union.buffer(GAP_TOLERANCE / 2, join_style="mitre")


def _rooms(union, reopen: bool) -> list[Polygon]:
    """The regions ``union`` encloses (its holes), largest first.

    With ``reopen`` the union was grown by :func:`_closed`, and each hole is grown back by
    the same amount so its edges lie on the boxes' faces again.
    """
    rooms = [Polygon(ring) for part in getattr(union, "geoms", [union]) for ring in part.interiors]
    if reopen:
        rooms = [r.buffer(GAP_TOLERANCE / 2, join_style="mitre") for r in rooms]
    return sorted(rooms, key=lambda r: -r.area)


def _vertices(polygon: Polygon) -> np.ndarray:
    """Counter-clockwise vertices ``(m, 2)`` without the closing repeat or collinear points."""
    ring = orient(polygon.simplify(1e-9), sign=1.0).exterior
    return np.asarray(ring.coords)[:-1]


def _derived_boundary(f: _ArenaFile) -> np.ndarray:
    """The room the ``boundary_*`` boxes enclose: the inner face of their union."""
    walls = [b for name, b in f.boxes if b.kind == "boundary"]
    if not walls:
        raise f.error("no boundary: add box geoms named 'boundary_*' around the arena "
                      "(or <numeric name=\"boundary\"> with the polygon, inside walls of any name)")
    union = _union(walls)

    def rooms_of(geometry, reopen: bool) -> list[Polygon]:
        # slivers between overlapping boxes are not rooms: far too small for the robot
        return [r for r in _rooms(geometry, reopen) if r.area > (2 * ROBOT_RADIUS) ** 2]

    # walls that almost meet: close hairline gaps, then try again
    rooms = rooms_of(union, reopen=False) or rooms_of(_closed(union), reopen=True)
    if not rooms:
        hint = _gap_hint(f)
        raise f.error("the boundary_* boxes do not enclose a room: the walls must close into a ring "
                      f"(gaps up to {GAP_TOLERANCE * 1000:g} mm count as closed){hint}")
    if len(rooms) > 1:
        areas = ", ".join(f"{r.area:.3g}" for r in rooms)
        raise f.error(f"the boundary_* boxes enclose {len(rooms)} separate rooms (areas {areas} m^2); "
                      "say which is the arena with <custom><numeric name=\"boundary\" data=\"x1 y1 x2 y2 ...\"/>"
                      "</custom> listing its corners")
    return _vertices(rooms[0])


def _gap_hint(f: _ArenaFile) -> str:
    """Which ``boundary_*`` box ends short of every other one: where the ring is open."""
    walls = [(name, b) for name, b in f.boxes if b.kind == "boundary"]
    for name, b in walls:
        hx, hy = b.half_size
        axis = np.array([np.cos(b.yaw), np.sin(b.yaw)])
        if hy > hx:
            axis, hx = np.array([-axis[1], axis[0]]), hy
        for end in (np.asarray(b.center) - hx * axis, np.asarray(b.center) + hx * axis):
            if all(o.distance(end) > GAP_TOLERANCE for other, o in walls if other != name):
                return f"; geom {name!r} ends at {_fmt(end)} without meeting another boundary_* box"
    return ""


def _numeric_boundary(f: _ArenaFile, data: np.ndarray) -> np.ndarray:
    """The polygon of ``<numeric name="boundary">`` (``data``, the file's values), checked and counter-clockwise."""
    element = '<numeric name="boundary">'
    if data.size % 2:
        raise f.error(f"{element} holds {data.size} values; it needs x y pairs (an even count)")
    if not np.all(np.isfinite(data)):
        raise f.error(f"{element} holds a value that is not finite")
    pts = data.reshape(-1, 2)
    if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]  # a closing repeat of the first vertex
    if len(pts) < 3:
        raise f.error(f"{element} has {len(pts)} vertices; the boundary polygon needs at least 3")
    polygon = Polygon(pts)
    if not polygon.is_valid or polygon.area <= 0:
        raise f.error(f"{element} is not a simple polygon ({explain_validity(polygon)}); "
                      "list its corners in order around the arena")
    return pts if polygon.exterior.is_ccw else pts[::-1]


def _check_enclosed(f: _ArenaFile, boundary: np.ndarray) -> None:
    """The boxes must close around the polygon, and the room they close must not exceed it."""
    polygon = Polygon(boundary)
    boxes = [b for _, b in f.boxes]
    if not boxes:
        raise f.error("no walls: add box geoms named 'boundary_*' around the boundary polygon")
    closed = _closed(_union(boxes))
    filled = shapely.unary_union([Polygon(part.exterior) for part in getattr(closed, "geoms", [closed])])
    outside = polygon.difference(filled)
    if outside.area > GAP_TOLERANCE ** 2:
        raise f.error("the boxes do not enclose the boundary polygon: the walls must close into a ring around "
                      f"it (gaps up to {GAP_TOLERANCE * 1000:g} mm count as closed), or the robot can drive out"
                      f"{_gap_hint(f)}")
    # The robot's centre keeps its radius from every wall; where it can go must stay inside.
    allowed = polygon.buffer(GAP_TOLERANCE, join_style="mitre")
    for room in _rooms(closed, reopen=True):
        if not room.intersects(polygon):
            continue
        beyond = room.buffer(-ROBOT_RADIUS, join_style="mitre").difference(allowed)
        if beyond.area > GAP_TOLERANCE ** 2:
            where = _fmt(beyond.representative_point().coords[0])
            raise f.error(f'<numeric name="boundary"> leaves out part of the room the walls enclose: the robot '
                          f"can drive to {where}, outside the polygon; list the room's corners")


# ---------------------------------------------------------------- sites and landmarks
def _check_points(f: _ArenaFile, arena: Arena) -> None:
    region = Polygon(arena.boundary).buffer(GAP_TOLERANCE, join_style="mitre")

    def inside(p) -> bool:
        return region.covers(Point(p))

    for name, p in f.landmarks:
        if not inside(p):
            raise f.error(f"site {name!r} at {_fmt(p)} lies outside the boundary polygon; "
                          "a landmark must lie inside the arena")
    for name, box in f.boxes:
        if box.kind == "boundary":
            continue
        what = "end point" if box.kind == "wall" else "corner"
        for p in box.landmarks():
            if not inside(p):
                raise f.error(f"geom {name!r} has its {what} {_fmt(p)} outside the boundary polygon; "
                              f"its {what}s are landmarks and must lie inside the arena")
    for name, p in f.sensing:
        if not inside(p):
            raise f.error(f"site {name!r} at {_fmt(p)} lies outside the boundary polygon; "
                          "a sensing location must lie inside the arena")
        gap, nearest = _nearest_box(f, p)
        if gap < ROBOT_RADIUS:
            where = "lies inside" if gap == 0 else f"is {gap:.3f} m from"
            raise f.error(f"site {name!r} at {_fmt(p)} {where} geom {nearest!r}: the robot "
                          f"(radius {ROBOT_RADIUS} m) cannot reach this sensing location")


def _nearest_box(f: _ArenaFile, p) -> tuple[float, str]:
    gaps = [float(b.distance(p)) for _, b in f.boxes]
    i = int(np.argmin(gaps))
    return gaps[i], f.boxes[i][0]


def _check_start(f: _ArenaFile, start: np.ndarray, arena: Arena) -> None:
    p = start[:2]
    if not Polygon(arena.boundary).contains(Point(p)):
        raise f.error(f"the robot cannot spawn at site 'start' {_fmt(p)}: it lies outside the boundary polygon")
    gap, box = _nearest_box(f, p)
    need = ROBOT_RADIUS + _SPAWN_MARGIN
    if gap < need:
        where = "inside" if gap == 0 else f"{gap:.3f} m from"
        raise f.error(f"the robot cannot spawn at site 'start' {_fmt(p)}: it is {where} geom {box!r} "
                      f"(the robot needs {need:.3f} m)")


# ---------------------------------------------------------------- public API
def _arena(f: _ArenaFile, name: str) -> Arena:
    """The file's arena with every check passed; the start pose is zero when the file has none."""
    boundary = _numeric_boundary(f, f.numeric) if f.numeric is not None else _derived_boundary(f)
    _check_enclosed(f, boundary)
    landmarks = np.array([p for _, p in f.landmarks]).reshape(-1, 2)
    sensing = np.array([p for _, p in f.sensing]).reshape(-1, 2)
    arena = Arena(name, None, boundary, [b for _, b in f.boxes], landmarks,
                  np.zeros(3) if f.start is None else f.start, sensing)
    _check_points(f, arena)
    if f.start is not None:
        _check_start(f, f.start, arena)
    return arena


def _with_start(f: _ArenaFile, arena: Arena, rng: np.random.Generator | None) -> Arena:
    if f.start is None:
        try:
            arena.start_pose = sample_start_pose(rng or np.random.default_rng(0), arena, clearance=START_CLEARANCE)
        except LayoutError as exc:
            raise f.error(f"the robot cannot spawn anywhere: {exc}") from exc
    return arena


def load_arena(path: str | Path, rng: np.random.Generator | None = None, name: str | None = None) -> Arena:
    """Read an arena from an MJCF file, validating it before any physics runs.

    Args:
        path: the ``.xml`` / ``.mjcf`` file.
        rng: draws the start pose when the file has no ``start`` site.
        name: the arena's name (default: the file's stem).

    Raises:
        ArenaError: the file is missing or malformed, its boundary is open, ambiguous or not
            a simple polygon, a landmark or sensing site lies outside it, or the robot
            cannot spawn (the start site is outside or in a wall; no random start fits).
    """
    path = Path(path)
    if not path.is_file():
        raise ArenaError(f"arena file {str(path)!r} does not exist")
    f = _read(path)
    return _with_start(f, _arena(f, name or path.stem), rng)


def mjcf_scenario(path: str | Path, *, name: str | None = None, version: int = 1, description: str = ""):
    """A :class:`~trajslam_bench.world.scenario.Scenario` reading ``path``.

    The file is parsed and validated now, so a bad file fails at registration. The arena
    is fixed when the file has a start site; otherwise each seed draws a start pose.
    """
    path = Path(path)
    if not path.is_file():
        raise ArenaError(f"arena file {str(path)!r} does not exist")
    f = _read(path)
    _with_start(f, _arena(f, name or path.stem), None)  # validate at registration, not at the first reset
    # a partial, not a lambda, so a world built from a file pickles (process pools, Ray)
    return Scenario(name or path.stem, functools.partial(load_arena, path, name=name or path.stem), version,
                    randomized=f.start is None, description=description or f"arena file {path}")
