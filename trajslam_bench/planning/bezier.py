"""Cubic Bezier trajectories of the low-level policy (thesis 4.4.2, eq. 4.13 to 4.17).

Control points::

    p1 = robot position                                  (4.14)
    p4 = sensing location                                (4.15)
    p2 = p1 + a1 * (cos theta, sin theta)                (4.16)
    p3 = p4 + (a2, a3)                                   (4.17)

``(a1, a2, a3)`` is the policy action in ``[-1, 1]^3`` times ``action_scale``
(:data:`ACTION_SCALE`, 0.5 in the thesis, so offsets in ``[-0.5, 0.5]`` m). Putting ``p2`` on the heading line fixes the
start tangent to the robot heading (``B'(0) = 3 a1 (cos theta, sin theta)``), so
successive trajectories join smoothly; ``a1 < 0`` puts ``p2`` behind the robot.
``p3`` is a world-frame offset from the sensing location, as in the thesis.
"""

from __future__ import annotations

import numpy as np

from trajslam_bench.planning.trajectory import (
    N_GOALS,
    Trajectory,
    goal_times,
    parse_action,
    parse_point,
    parse_pose,
)

__all__ = ["ACTION_SCALE", "bezier_control_points", "bezier_points", "bezier_trajectory"]

ACTION_SCALE: float = 0.5
"""Metres per unit of the low-level Bezier action (thesis 4.4.2: offsets in ``[-0.5, 0.5]`` m)."""


def bezier_control_points(pose, target, action, action_scale: float = ACTION_SCALE) -> np.ndarray:
    """The four control points ``(4, 2)`` of eq. 4.14 to 4.17.

    ``action`` is clipped to ``[-1, 1]^3`` before scaling; NaN raises ``ValueError``.
    """
    p = parse_pose(pose)
    s = parse_point(target)
    a = parse_action(action, 3) * float(action_scale)
    p1 = p[:2]
    p2 = p1 + a[0] * np.array([np.cos(p[2]), np.sin(p[2])])
    p3 = s + a[1:]
    return np.vstack((p1, p2, p3, s))


def bezier_points(control_points: np.ndarray, t) -> np.ndarray:
    """Evaluate the cubic Bezier of eq. 4.13 at parameters ``t`` -> ``(len(t), 2)``."""
    cp = np.asarray(control_points, dtype=float)
    if cp.shape != (4, 2):
        raise ValueError(f"control_points must have shape (4, 2), got {cp.shape}")
    t = np.asarray(t, dtype=float).reshape(-1, 1)
    u = 1.0 - t
    return (u ** 3) * cp[0] + 3 * (u ** 2) * t * cp[1] + 3 * u * (t ** 2) * cp[2] + (t ** 3) * cp[3]


def bezier_trajectory(pose, target, action, n_goals: int = N_GOALS,
                      action_scale: float = ACTION_SCALE) -> Trajectory:
    """Discretised Bezier trajectory from ``pose`` to ``target``.

    Args:
        pose: robot pose ``(x, y, theta)`` (the estimate, in the closed loop).
        target: sensing location ``(x, y)``.
        action: low-level action in ``[-1, 1]^3`` (clipped if outside; NaN -> ValueError).
        n_goals: number of short-term goals, at ``t = k / n_goals``, ``k = 1 .. n_goals``.
        action_scale: scale from the normalised action to metres.

    Returns:
        ``Trajectory(kind="bezier")`` with ``goals`` of shape ``(n_goals, 2)``, the last
        one exactly ``target``.
    """
    cp = bezier_control_points(pose, target, action, action_scale)
    t = goal_times(n_goals)
    goals = bezier_points(cp, t)
    goals[-1] = cp[3]  # exact, not 1e-17 off
    return Trajectory("bezier", goals, t, cp, parse_action(action, 3))
