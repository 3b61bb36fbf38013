"""One entry point for both trajectory parameterisations of the low-level policy."""

from __future__ import annotations

from trajslam_bench.planning.bezier import ACTION_SCALE, bezier_trajectory
from trajslam_bench.planning.cubic import cubic_trajectory
from trajslam_bench.planning.trajectory import N_GOALS, Trajectory

__all__ = ["TRAJECTORY_KINDS", "make_trajectory"]

TRAJECTORY_KINDS = ("bezier", "cubic")


def make_trajectory(kind: str, pose, target, action, n_goals: int = N_GOALS,
                    action_scale: float = ACTION_SCALE, speed_max: float = 1.0) -> Trajectory:
    """Build a discretised trajectory of ``kind`` (``"bezier"`` or ``"cubic"``).

    ``action_scale`` applies to the Bezier (metres per unit action), ``speed_max`` to the
    cubic polynomial (metres per unit ``t``); each ignores the other's parameter.
    """
    if kind == "bezier":
        return bezier_trajectory(pose, target, action, n_goals=n_goals, action_scale=action_scale)
    if kind == "cubic":
        return cubic_trajectory(pose, target, action, n_goals=n_goals, speed_max=speed_max)
    raise ValueError(f"kind must be one of {TRAJECTORY_KINDS}, got {kind!r}")
