"""Compose an :class:`~trajslam_bench.world.arena.Arena` and the robot into one MJCF model.

The hand-written assets live in ``mjcf/`` (``arena_base.xml``: options, floor, light;
``robot.xml``: the differential-drive base). dm_control's ``mjcf`` module attaches the
robot and adds one box geom per wall or obstacle, so the generated file is an ordinary,
standalone MJCF that ``mujoco.MjModel.from_xml_path`` loads.

Naming, relied on by :mod:`trajslam_bench.world.user_arena` to read a file back:
``boundary_<i>``, ``wall_<i>``, ``obstacle_<i>`` box geoms; ``landmark_<i>`` sites for
free landmarks; ``start`` site for the start pose (its z-rotation is the heading);
``sensing_<i>`` sites for fixed sensing locations; ``corner_<i>`` sites only decorate.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from trajslam_bench.world.arena import WALL_HEIGHT, Arena

__all__ = ["MJCF_DIR", "build_mjcf", "to_xml_string", "compile_model", "ROBOT_PREFIX"]

MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf"
"""Folder of the hand-written MJCF assets."""
ROBOT_PREFIX = "diffbot/"
"""Name prefix dm_control gives to every element of the attached robot."""

# The LIDAR sees group 0 only: walls and obstacles. Floor is group 2, the robot group 3.
OBSTACLE_GROUP = 0


def build_mjcf(arena: Arena) -> mjcf.RootElement:
    """The dm_control MJCF tree of ``arena`` with the robot at its start pose."""
    root = mjcf.from_path(str(MJCF_DIR / "arena_base.xml"))
    root.model = f"{arena.name}-seed{arena.seed}" if arena.seed is not None else arena.name
    root.custom.add("numeric", name="boundary", data=arena.boundary.reshape(-1).tolist())
    counters: dict[str, int] = {}
    for box in arena.boxes:
        i = counters.get(box.kind, 0)
        counters[box.kind] = i + 1
        root.worldbody.add(
            "geom", name=f"{box.kind}_{i}", type="box", group=OBSTACLE_GROUP, material=box.kind,
            size=[box.half_size[0], box.half_size[1], WALL_HEIGHT / 2],
            pos=[box.center[0], box.center[1], WALL_HEIGHT / 2], euler=[0, 0, box.yaw],
        )
    for i, p in enumerate(arena.free_landmarks):
        root.worldbody.add("site", name=f"landmark_{i}", pos=[p[0], p[1], WALL_HEIGHT], size=[0.015],
                           rgba=[0.1, 0.7, 0.2, 1], group=4)
    n_free = len(arena.free_landmarks)
    for i, p in enumerate(arena.landmarks[: len(arena.landmarks) - n_free]):
        root.worldbody.add("site", name=f"corner_{i}", pos=[p[0], p[1], WALL_HEIGHT], size=[0.012],
                           rgba=[0.1, 0.7, 0.2, 1], group=4)
    for i, p in enumerate(arena.sensing_locations):
        root.worldbody.add("site", name=f"sensing_{i}", type="box", pos=[p[0], p[1], 0.002],
                           size=[0.015, 0.015, 0.002], euler=[0, 0, np.pi / 4], rgba=[0, 0, 0, 1], group=4)
    x, y, theta = arena.start_pose
    root.worldbody.add("site", name="start", pos=[x, y, 0.001], euler=[0, 0, theta], size=[0.01], group=4,
                       rgba=[0.2, 0.4, 1.0, 0.6])
    robot = mjcf.from_path(str(MJCF_DIR / "robot.xml"))
    frame = root.worldbody.attach(robot)
    frame.pos = [x, y, 0.0]
    frame.euler = [0, 0, theta]
    frame.add("freejoint", name="base")
    return root


def to_xml_string(root: mjcf.RootElement) -> str:
    """Standalone MJCF text of a built tree (no external assets are needed)."""
    return root.to_xml_string(precision=10)


def compile_model(arena: Arena) -> tuple[mujoco.MjModel, str]:
    """Build and compile ``arena``; returns the model and the MJCF text it came from."""
    xml = to_xml_string(build_mjcf(arena))
    return mujoco.MjModel.from_xml_string(xml), xml
