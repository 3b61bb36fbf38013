"""Cubic-polynomial trajectories of the low-level policy (thesis Appendix A.2, eq. A.1 to A.7).

::

    x(t) = a_x t^3 + b_x t^2 + c_x t + d_x,   y(t) likewise,   t in [0, 1]      (A.1)

Eight coefficients, five fixed by the constraints and three free (the action):

* start position = robot position:               ``d = R``                    (A.2)
* start velocity along the robot heading:        ``c = V0 = v0 (cos th, sin th)`` (A.3)
* end position = sensing location:               ``a + b + c + d = S``         (A.4)
* end velocity, free speed and orientation:      ``3a + 2b + c = V1 = v1 (cos psi, sin psi)`` (A.5)

Closed form (A.6, A.7)::

    a = 2 (R - S) + V0 + V1
    b = 3 (S - R) - 2 V0 - V1

Action scaling (the thesis leaves the ranges open; these are this suite's choice):

* ``v0 = speed_max * (a0 + 1) / 2`` in ``[0, speed_max]``: the start speed. Kept
  non-negative so the start tangent really is the heading (a negative speed would start
  the path backwards, which the PD follower cannot drive).
* ``psi = a1 * pi`` in ``[-pi, pi]``: end orientation, world frame as in A.5.
* ``v1 = speed_max * (a2 + 1) / 2`` in ``[0, speed_max]``: the end speed. Non-negative
  because a negative speed only repeats ``psi + pi``.

Speeds are in metres per unit ``t`` (one trajectory). ``speed_max = 1.0`` by default;
the Bezier's comparable start tangent ``3 * a1`` spans ``[-1.5, 1.5]``.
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

__all__ = ["cubic_coefficients", "cubic_points", "cubic_velocities", "cubic_trajectory"]


def cubic_coefficients(pose, target, action, speed_max: float = 1.0) -> np.ndarray:
    """Coefficients ``[a, b, c, d]`` (rows; columns x, y) of eq. A.1, solved by A.2 to A.7.

    ``action`` is clipped to ``[-1, 1]^3`` before scaling; NaN raises ``ValueError``.
    """
    if not speed_max > 0:
        raise ValueError(f"speed_max must be > 0, got {speed_max}")
    p = parse_pose(pose)
    s = parse_point(target)
    act = parse_action(action, 3)
    v0 = speed_max * 0.5 * (act[0] + 1.0)
    psi = act[1] * np.pi
    v1 = speed_max * 0.5 * (act[2] + 1.0)
    r = p[:2]
    vel0 = v0 * np.array([np.cos(p[2]), np.sin(p[2])])
    vel1 = v1 * np.array([np.cos(psi), np.sin(psi)])
    a = 2.0 * (r - s) + vel0 + vel1
    b = 3.0 * (s - r) - 2.0 * vel0 - vel1
    return np.vstack((a, b, vel0, r))


def cubic_points(coefficients: np.ndarray, t) -> np.ndarray:
    """Evaluate eq. A.1 at parameters ``t`` -> ``(len(t), 2)``."""
    c = np.asarray(coefficients, dtype=float)
    if c.shape != (4, 2):
        raise ValueError(f"coefficients must have shape (4, 2), got {c.shape}")
    t = np.asarray(t, dtype=float).reshape(-1, 1)
    return ((c[0] * t + c[1]) * t + c[2]) * t + c[3]


def cubic_velocities(coefficients: np.ndarray, t) -> np.ndarray:
    """First derivative ``d(x, y)/dt`` of eq. A.1 at parameters ``t`` -> ``(len(t), 2)``."""
    c = np.asarray(coefficients, dtype=float)
    t = np.asarray(t, dtype=float).reshape(-1, 1)
    return (3.0 * c[0] * t + 2.0 * c[1]) * t + c[2]


def cubic_trajectory(pose, target, action, n_goals: int = N_GOALS,
                     speed_max: float = 1.0) -> Trajectory:
    """Discretised cubic-polynomial trajectory from ``pose`` to ``target``.

    Args:
        pose: robot pose ``(x, y, theta)``; ``theta`` fixes the start orientation.
        target: sensing location ``(x, y)``.
        action: ``[start speed, end orientation, end speed]`` in ``[-1, 1]^3``
            (clipped if outside; NaN -> ValueError), scaled as in the module docstring.
        n_goals: number of short-term goals, at ``t = k / n_goals``, ``k = 1 .. n_goals``.
        speed_max: upper end of both speed ranges, metres per unit ``t``.

    Returns:
        ``Trajectory(kind="cubic")`` with ``goals`` ``(n_goals, 2)``, the last exactly ``target``.
    """
    coef = cubic_coefficients(pose, target, action, speed_max)
    t = goal_times(n_goals)
    goals = cubic_points(coef, t)
    goals[-1] = parse_point(target)
    return Trajectory("cubic", goals, t, coef, parse_action(action, 3))
