"""Compose an :class:`~trajslam_bench.world.arena.Arena` and the robot into one MuJoCo model.

The hand-written assets live in ``mjcf/`` (``arena_base.xml``: options, floor, light,
materials; ``robot.xml``: the differential-drive base). MuJoCo's own model-editing API
(``mujoco.MjSpec``) adds one box geom per wall or obstacle and attaches the robot at the
start pose; ``MjSpec.to_xml`` gives an ordinary standalone MJCF that
``mujoco.MjModel.from_xml_path`` loads. (dm_control's ``mjcf`` module does the same job
an order of magnitude slower; the README's world section has the figures.)

Naming, relied on by :mod:`trajslam_bench.world.user_arena` to read a file back:
``boundary_<i>``, ``wall_<i>``, ``obstacle_<i>`` box geoms; ``landmark_<i>`` sites for
free landmarks; ``start`` site for the start pose (its z-rotation is the heading);
``sensing_<i>`` sites for fixed sensing locations; ``corner_<i>`` sites only decorate;
``<numeric name="boundary">`` holds the boundary polygon.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from trajslam_bench.world.arena import WALL_HEIGHT, Arena

__all__ = ["MJCF_DIR", "ROBOT_PREFIX", "OBSTACLE_GROUP", "build_spec", "compile_model"]

MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf"
"""Folder of the hand-written MJCF assets."""
ROBOT_PREFIX = "diffbot/"
"""Name prefix of every element of the attached robot."""
OBSTACLE_GROUP = 0
"""Geom group of walls and obstacles, the only group the LIDAR sees (floor 2, robot 3)."""

_MARKER_GROUP = 4
_GREEN = [0.1, 0.7, 0.2, 1.0]


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def build_spec(arena: Arena) -> mujoco.MjSpec:
    """The editable model of ``arena`` with the robot at its start pose."""
    spec = mujoco.MjSpec.from_file(str(MJCF_DIR / "arena_base.xml"))
    spec.modelname = f"{arena.name}-seed{arena.seed}" if arena.seed is not None else arena.name
    spec.add_numeric(name="boundary", data=arena.boundary.reshape(-1).tolist())
    world = spec.worldbody
    counters: dict[str, int] = {}
    for box in arena.boxes:
        i = counters.get(box.kind, 0)
        counters[box.kind] = i + 1
        geom = world.add_geom(name=f"{box.kind}_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, group=OBSTACLE_GROUP,
                              size=[box.half_size[0], box.half_size[1], WALL_HEIGHT / 2],
                              pos=[box.center[0], box.center[1], WALL_HEIGHT / 2], quat=_yaw_quat(box.yaw))
        geom.material = box.kind
    n_free = len(arena.free_landmarks)
    for i, p in enumerate(arena.free_landmarks):
        world.add_site(name=f"landmark_{i}", pos=[p[0], p[1], WALL_HEIGHT], size=[0.015, 0, 0], rgba=_GREEN,
                       group=_MARKER_GROUP)
    for i, p in enumerate(arena.landmarks[: len(arena.landmarks) - n_free]):
        world.add_site(name=f"corner_{i}", pos=[p[0], p[1], WALL_HEIGHT], size=[0.012, 0, 0], rgba=_GREEN,
                       group=_MARKER_GROUP)
    for i, p in enumerate(arena.sensing_locations):
        world.add_site(name=f"sensing_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[p[0], p[1], 0.002],
                       size=[0.015, 0.015, 0.002], quat=_yaw_quat(np.pi / 4), rgba=[0, 0, 0, 1], group=_MARKER_GROUP)
    x, y, theta = arena.start_pose
    world.add_site(name="start", pos=[x, y, 0.001], quat=_yaw_quat(theta), size=[0.01, 0, 0], rgba=[0.2, 0.4, 1.0, 0.6],
                   group=_MARKER_GROUP)
    robot = mujoco.MjSpec.from_file(str(MJCF_DIR / "robot.xml"))
    frame = world.add_frame(pos=[x, y, 0.0], quat=_yaw_quat(theta))
    spec.attach(robot, prefix=ROBOT_PREFIX, frame=frame)
    return spec


def compile_model(arena: Arena) -> tuple[mujoco.MjModel, mujoco.MjSpec]:
    """Build and compile ``arena``; returns the model and its spec (``spec.to_xml()`` is the MJCF)."""
    spec = build_spec(arena)
    return spec.compile(), spec
