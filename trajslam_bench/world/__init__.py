"""Everything true: arenas, scenarios, the MuJoCo robot and its sensors.

>>> from trajslam_bench.world import World
>>> world = World("walls-15")
>>> frame = world.reset(seed=12)
>>> frame = world.step((0.2, 0.0))   # (v [m/s], w [rad/s]) for one 0.1 s tick
"""

from trajslam_bench.world.arena import Arena, Box
from trajslam_bench.world.errors import ArenaError, PhysicsError
from trajslam_bench.world.frame import SensorFrame
from trajslam_bench.world.layout import LayoutError
from trajslam_bench.world.mujoco_log import route_mujoco_warnings
from trajslam_bench.world.robot import ROBOT_RADIUS, RobotSpec
from trajslam_bench.world.scenarios import (
    TEST_SEEDS, Scenario, get_scenario, make_arena, register, register_map, register_mjcf, scenario_names,
)
from trajslam_bench.world.sensors import LidarConfig
from trajslam_bench.world.world import CONTROL_DT, World

__all__ = [
    "Arena", "Box", "ArenaError", "PhysicsError", "LayoutError", "SensorFrame", "RobotSpec", "ROBOT_RADIUS",
    "TEST_SEEDS", "Scenario", "get_scenario", "make_arena", "register", "register_map", "register_mjcf",
    "scenario_names",
    "LidarConfig", "World", "CONTROL_DT",
]

route_mujoco_warnings()  # MuJoCo's warnings into logging, not MUJOCO_LOG.TXT in the working directory
