"""Planning: sensing locations (high-level action space) and trajectories to them (low level)."""

from trajslam_bench.planning.bezier import ACTION_SCALE, bezier_control_points, bezier_points, bezier_trajectory
from trajslam_bench.planning.cubic import (
    cubic_coefficients,
    cubic_points,
    cubic_trajectory,
    cubic_velocities,
)
from trajslam_bench.planning.factory import TRAJECTORY_KINDS, make_trajectory
from trajslam_bench.planning.sensing import (
    NoValidSensingLocation,
    SensingLocation,
    action_to_polar,
    sensing_location,
)
from trajslam_bench.planning.trajectory import N_GOALS, Trajectory, goal_times

__all__ = [
    "N_GOALS",
    "ACTION_SCALE",
    "Trajectory",
    "goal_times",
    "TRAJECTORY_KINDS",
    "make_trajectory",
    "bezier_control_points",
    "bezier_points",
    "bezier_trajectory",
    "cubic_coefficients",
    "cubic_points",
    "cubic_velocities",
    "cubic_trajectory",
    "NoValidSensingLocation",
    "SensingLocation",
    "action_to_polar",
    "sensing_location",
]
