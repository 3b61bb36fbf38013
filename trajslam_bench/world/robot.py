"""The differential-drive robot: its dimensions, limits and wheel kinematics.

The geometry lives in ``mjcf/robot.xml``; this module reads the numbers the controller and
the odometry need from the compiled model, so the two cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math

import mujoco
import numpy as np

__all__ = ["RobotSpec", "ROBOT_RADIUS"]



@dataclass(frozen=True)
class RobotSpec:
    """Dimensions and limits of the differential-drive base.

    Attributes:
        wheel_radius: m.
        track: distance between the wheel contact points, m.
        max_wheel_speed: actuator limit, rad/s.
        radius: radius of the round footprint (the chassis cylinder), m. The wheels sit
            inside it, so a turn on the spot never sweeps beyond it.
    """

    wheel_radius: float
    track: float
    max_wheel_speed: float
    radius: float = 0.05

    @classmethod
    def from_model(cls, model: mujoco.MjModel, prefix: str) -> RobotSpec:
        """Read the spec off a compiled model that contains the robot under ``prefix``."""
        left = model.geom(f"{prefix}wheel_left")
        lb, rb = model.body(f"{prefix}wheel_left"), model.body(f"{prefix}wheel_right")
        track = float(abs(lb.pos[1] - rb.pos[1]))
        act = model.actuator(f"{prefix}wheel_left")
        return cls(wheel_radius=float(left.size[0]), track=track, max_wheel_speed=float(act.ctrlrange[1]),
                   radius=float(model.geom(f"{prefix}chassis").size[0]))

    @classmethod
    def default(cls) -> RobotSpec:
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
        # scalar maths (called every tick): the same IEEE operations as on a 2-array
        left, right = (v - w * half) / self.wheel_radius, (v + w * half) / self.wheel_radius
        if math.isnan(left) or math.isnan(right):
            return np.array([left, right])  # a NaN peak scales nothing
        peak = max(abs(left), abs(right))
        if peak > self.max_wheel_speed:
            scale = self.max_wheel_speed / peak
            left, right = left * scale, right * scale
        return np.array([left, right])

    def saturate(self, v, w):
        """The body velocities ``(v, w)`` the base really drives for commands ``(v, w)``.

        Scalars or arrays; the same scaling as :meth:`wheel_speeds` (both wheels down
        together when one would exceed its limit, keeping the curvature).
        """
        v, w = np.asarray(v, float), np.asarray(w, float)
        half = self.track / 2
        peak = np.maximum(np.abs(v - w * half), np.abs(v + w * half)) / self.wheel_radius
        scale = np.where(peak > self.max_wheel_speed, self.max_wheel_speed / np.maximum(peak, 1e-300), 1.0)
        return v * scale, w * scale

    def body_velocity(self, wheel_speeds) -> np.ndarray:
        """Body velocities ``(v, w)`` of wheel angular speeds ``(left, right)``."""
        left, right = wheel_speeds
        return np.array([self.wheel_radius * (left + right) / 2, self.wheel_radius * (right - left) / self.track])


@lru_cache(maxsize=1)
def _default_spec() -> RobotSpec:
    from trajslam_bench.world.mjcf_builder import MJCF_DIR

    return RobotSpec.from_model(mujoco.MjModel.from_xml_path(str(MJCF_DIR / "robot.xml")), "")


ROBOT_RADIUS: float = RobotSpec.default().radius
"""Chassis radius (m) of the suite's base, read from ``mjcf/robot.xml``."""
