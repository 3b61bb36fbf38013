"""Load an arena from an MJCF file: the way users bring their own worlds.

Conventions (the same names :mod:`trajslam_bench.world.mjcf_builder` writes):

* ``<geom type="box" name="boundary_...">``: walls enclosing the arena (no landmarks);
* ``<geom type="box" name="wall_...">``: thin walls, their two end points are landmarks;
* ``<geom type="box" name="obstacle_...">``: obstacles, their four corners are landmarks;
* ``<site name="landmark_...">``: free point landmarks;
* ``<site name="sensing_...">``: fixed sensing locations (optional, in name order);
* ``<site name="start">``: the start pose, its z-rotation the heading (optional: without
  it each seed draws a collision-free start that faces open space);
* ``<custom><numeric name="boundary" data="x1 y1 x2 y2 ..."/></custom>``: the boundary
  polygon (optional: without it the boundary is the box spanned by the inner faces of the
  ``boundary_*`` geoms).

Geoms may sit in bodies and use any MJCF orientation; the file is compiled by MuJoCo and
poses are read from the compiled model. Other geoms are ignored, and the robot is added by
the suite.
"""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np

from trajslam_bench.world.arena import Arena, Box
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.layout import START_CLEARANCE, LayoutError, sample_start_pose
from trajslam_bench.world.robot import ROBOT_RADIUS

__all__ = ["load_arena", "mjcf_scenario"]

_KINDS = ("boundary", "wall", "obstacle")


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _read(path: Path) -> tuple[np.ndarray, list[Box], np.ndarray, np.ndarray, np.ndarray | None]:
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise ArenaError(f"{path}: not a valid MJCF file: {exc}") from exc
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    boxes: list[Box] = []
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
        boxes.append(Box(kind, (float(pos[0]), float(pos[1])), (float(size[0]), float(size[1])), yaw))
    sites = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, s) or "": s for s in range(model.nsite)}

    def site_points(prefix: str) -> np.ndarray:
        names = sorted((n for n in sites if n.startswith(prefix)), key=_natural_key)
        return np.array([data.site_xpos[sites[n]][:2] for n in names]).reshape(-1, 2)

    start = None
    if "start" in sites:
        m = data.site_xmat[sites["start"]].reshape(3, 3)
        p = data.site_xpos[sites["start"]]
        start = np.array([p[0], p[1], np.arctan2(m[1, 0], m[0, 0])])
    numeric = [i for i in range(model.nnumeric)
               if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i) == "boundary"]
    boundary_geoms = [b for b in boxes if b.kind == "boundary"]
    if numeric:
        i = numeric[0]
        adr, size = model.numeric_adr[i], model.numeric_size[i]
        boundary = model.numeric_data[adr: adr + size].reshape(-1, 2)
    elif boundary_geoms:
        corners = np.concatenate([b.corners() for b in boundary_geoms])
        inset = min(min(b.half_size) for b in boundary_geoms) * 2
        lo, hi = corners.min(axis=0) + inset, corners.max(axis=0) - inset
        boundary = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
    else:
        raise ArenaError(f"{path}: no boundary: add box geoms named 'boundary_*' around the arena")
    if len(boundary) < 3:
        raise ArenaError(f"{path}: the boundary polygon needs at least 3 vertices")
    return boundary, boxes, site_points("landmark"), site_points("sensing"), start


def load_arena(path: str | Path, rng: np.random.Generator | None = None, name: str | None = None) -> Arena:
    """Read an arena from an MJCF file, validating it before any physics runs.

    Raises:
        ArenaError: the file is missing, malformed, has no boundary, or the robot cannot
            spawn (the start site collides or lies outside; no random start fits).
    """
    path = Path(path)
    if not path.is_file():
        raise ArenaError(f"arena file {str(path)!r} does not exist")
    boundary, boxes, landmarks, sensing, start = _read(path)
    arena = Arena(name or path.stem, None, boundary, boxes, landmarks, np.zeros(3) if start is None else start, sensing)
    if start is not None:
        if not arena.contains(start[:2]):
            raise ArenaError(f"{path}: the start site {start[:2].round(3).tolist()} lies outside the boundary")
        if arena.clearance(start[:2]) < ROBOT_RADIUS + 0.01:
            raise ArenaError(f"{path}: the robot cannot spawn at the start site {start[:2].round(3).tolist()}: "
                             f"it is {arena.clearance(start[:2]):.3f} m from a wall (needs {ROBOT_RADIUS + 0.01} m)")
    else:
        try:
            arena.start_pose = sample_start_pose(rng or np.random.default_rng(0), arena, clearance=START_CLEARANCE)
        except LayoutError as exc:
            raise ArenaError(f"{path}: the robot cannot spawn anywhere: {exc}") from exc
    return arena


def mjcf_scenario(path: str | Path, *, name: str | None = None, version: int = 1, description: str = ""):
    """A :class:`~trajslam_bench.world.scenarios.Scenario` reading ``path``.

    The file is parsed and validated now, so a bad file fails at registration. The arena
    is fixed when the file has a start site; otherwise each seed draws a start pose.
    """
    from trajslam_bench.world.scenarios import Scenario

    path = Path(path)
    load_arena(path)  # validate at registration, not at the first reset
    has_start = _read(path)[4] is not None
    return Scenario(name or path.stem, lambda rng: load_arena(path, rng, name or path.stem), version,
                    randomized=not has_start, description=description or f"arena file {path}")
