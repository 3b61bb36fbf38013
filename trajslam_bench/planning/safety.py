"""The suite's one safety setting: how far the robot's *edge* keeps from obstacles.

The thesis (4.3.2) keeps sensing locations 0.1 m from every LIDAR hit, measured from the
robot's centre, for an 18 mm robot. The suite's base is 0.05 m in radius
(``mjcf/robot.xml``), so the same rule measured from the centre would leave it 5 cm of room,
less than a few ticks of localisation error: most collisions of the classic baselines on
wall arenas came from exactly that. Here the 0.1 m is the *clearance from the robot's
edge*, and every check that keeps the robot away from obstacles (valid region of the
sensing locations, the straight path to them, predicted collisions of trajectories, the
back-off manoeuvre) uses ``margin = robot_radius + clearance`` from the centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajslam_bench.world.robot import ROBOT_RADIUS

__all__ = ["SafetyConfig", "THESIS_CLEARANCE", "EXIT_ANGLE"]

THESIS_CLEARANCE = 0.1
"""The thesis's safety margin (4.3.2), m: the suite keeps it between the robot's edge and obstacles.

:func:`~trajslam_bench.planning.sensing.sensing_location` on its own (a point robot, as the
thesis's rule is written) keeps it from the robot's centre; the episodes pass
:attr:`SafetyConfig.margin` instead."""

EXIT_ANGLE = float(np.radians(60.0))
"""How far (radians) from straight away from the obstacles a robot inside the margin zone may leave."""


@dataclass(frozen=True)
class SafetyConfig:
    """How far the robot keeps from obstacles, for every planner of the suite.

    Attributes:
        clearance: metres between the robot's edge and any obstacle at a sensing location
            and along the straight path to it (0.1 m, the thesis's safety margin).
        robot_radius: the footprint's radius (read from ``mjcf/robot.xml``).
        exit_angle: a robot that starts *inside* the margin zone may only leave along a
            direction within this angle (radians) of straight away from every obstacle
            inside the zone, so it leaves the zone at once and never slides along a wall.
    """

    clearance: float = THESIS_CLEARANCE
    robot_radius: float = ROBOT_RADIUS
    exit_angle: float = EXIT_ANGLE

    def __post_init__(self) -> None:
        if not (self.clearance >= 0 and self.robot_radius >= 0):
            raise ValueError(f"clearance and robot_radius must be >= 0, got {self.clearance}, {self.robot_radius}")
        if not 0 < self.exit_angle <= np.pi / 2:
            raise ValueError(f"exit_angle must be in (0, pi/2], got {self.exit_angle}")

    @property
    def margin(self) -> float:
        """Distance (m) from the robot's *centre* to any obstacle: radius + clearance."""
        return self.robot_radius + self.clearance
