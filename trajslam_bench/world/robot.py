"""The differential-drive robot: its dimensions, limits and wheel kinematics.

The geometry lives in ``mjcf/robot.xml``; this module reads the numbers the controller and
the odometry need from the compiled model, so the two cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

__all__ = ["RobotSpec", "ROBOT_RADIUS"]

ROBOT_RADIUS = 0.05
"""Chassis radius (m); the 0.1 m safety margin keeps sensing locations clear of it."""


@dataclass(frozen=True)
class RobotSpec:
    """Dimensions and limits of the differential-drive base.

    Attributes:
        wheel_radius: m.
        track: distance between the wheel contact points, m.
        max_wheel_speed: actuator limit, rad/s.
    """

    wheel_radius: float
    track: float
    max_wheel_speed: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, prefix: str) -> "RobotSpec":
        """Read the spec off a compiled model that contains the robot under ``prefix``."""
        left = model.geom(f"{prefix}wheel_left")
        lb, rb = model.body(f"{prefix}wheel_left"), model.body(f"{prefix}wheel_right")
        track = float(abs(lb.pos[1] - rb.pos[1]))
        act = model.actuator(f"{prefix}wheel_left")
        return cls(wheel_radius=float(left.size[0]), track=track, max_wheel_speed=float(act.ctrlrange[1]))

    @classmethod
    def default(cls) -> "RobotSpec":
        """The suite's base as ``mjcf/robot.xml`` defines it (compiled once, then cached)."""
        return _default_spec()

    @property
    def max_v(self) -> float:
        """Top forward speed (m/s), both wheels at their limit."""
        return self.wheel_radius * self.max_wheel_speed

    @property
    def max_w(self) -> float:
        """Top turn rate on the spot (rad/s)."""
        return 2 * self.wheel_radius * self.max_wheel_speed / self.track

    def wheel_speeds(self, v: float, w: float) -> np.ndarray:
        """Wheel angular speeds ``(left, right)`` for body velocities ``(v, w)``.

        When a wheel would exceed its limit both are scaled down together, so the robot
        keeps the commanded curvature instead of veering.
        """
        half = self.track / 2
        speeds = np.array([v - w * half, v + w * half]) / self.wheel_radius
        peak = np.max(np.abs(speeds))
        if peak > self.max_wheel_speed:
            speeds *= self.max_wheel_speed / peak
        return speeds

    def body_velocity(self, wheel_speeds) -> np.ndarray:
        """Body velocities ``(v, w)`` of wheel angular speeds ``(left, right)``."""
        left, right = wheel_speeds
        return np.array([self.wheel_radius * (left + right) / 2, self.wheel_radius * (right - left) / self.track])


@lru_cache(maxsize=1)
def _default_spec() -> RobotSpec:
    from trajslam_bench.world.mjcf_builder import MJCF_DIR

    return RobotSpec.from_model(mujoco.MjModel.from_xml_path(str(MJCF_DIR / "robot.xml")), "")
