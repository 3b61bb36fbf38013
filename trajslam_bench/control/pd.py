"""PD path follower (thesis 4.6, gains of Table 5.1, with two corrections to the text).

Two independent PD loops turn the current short-term goal into ``u = (v, w)``::

    e_pos = |goal - (x, y)|
    dPhi  = wrap(atan2(gy - y, gx - x) - theta)             (4.22, 4.23; Delta Y = gy - y)
    v = Kp_v e_pos + Kd_v (e_pos - e_pos_prev) / dt
    w = Kp_w dPhi  + Kd_w (dPhi  - dPhi_prev)  / dt

Corrections to the thesis text: eq. 4.22 writes ``Delta Y = target_y - R_x`` (a typo), and
eq. 4.24 takes ``e / dt`` as the derivative; this follower differentiates the error
(difference of successive errors over ``dt``). The heading error is wrapped to
``[-pi, pi)`` before use, and so is its difference, so crossing the +-pi seam is no kick.

No derivative kick: on the first command after construction or :meth:`PDFollower.reset`
the previous errors are taken equal to the current ones, so the derivative terms start at
zero. Call ``reset()`` at the start of every trajectory (goal sequence). Within a sequence
the goal advances every tick and the errors carry over, as in the thesis.

Commands are saturated to ``|v| <= max_v``, ``|w| <= max_w``; pass the robot's real limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajslam_bench.geometry import wrap_angle, wrap_angle_float

__all__ = ["PDGains", "PDFollower", "pd_law", "pd_law_scalar", "MAX_V", "MAX_W"]

MAX_V = 0.5
"""The follower's default saturation of the forward speed, m/s."""
MAX_W = 4.0
"""The follower's default saturation of the turn rate, rad/s."""


@dataclass(frozen=True)
class PDGains:
    """PD gains; the defaults are thesis Table 5.1."""

    kp_v: float = 2.75
    kd_v: float = 0.15
    kp_w: float = 4.5
    kd_w: float = 0.28


def pd_law(gains: PDGains, e_pos, d_phi, prev_e, prev_phi, dt: float, max_v: float, max_w: float):
    """The two saturated PD loops on current and previous errors (scalars or arrays).

    ``v = Kp_v e + Kd_v (e - e_prev) / dt`` and ``w = Kp_w dPhi + Kd_w wrap(dPhi - dPhi_prev) / dt``,
    clipped to ``[-max_v, max_v]`` and ``[-max_w, max_w]``.
    """
    v = gains.kp_v * e_pos + gains.kd_v * (e_pos - prev_e) / dt
    w = gains.kp_w * d_phi + gains.kd_w * wrap_angle(d_phi - prev_phi) / dt
    return np.clip(v, -max_v, max_v), np.clip(w, -max_w, max_w)


def pd_law_scalar(gains: PDGains, e_pos: float, d_phi: float, prev_e: float, prev_phi: float, dt: float,
                  max_v: float, max_w: float) -> tuple[float, float]:
    """:func:`pd_law` on Python floats, bit for bit, for the one-robot loop's every tick.

    The same operations in the same order (:func:`~trajslam_bench.geometry.wrap_angle_float`
    for the wrap), and ``min(max(.))`` is :func:`numpy.clip` for any number, NaN included.
    """
    v = gains.kp_v * e_pos + gains.kd_v * (e_pos - prev_e) / dt
    w = gains.kp_w * d_phi + gains.kd_w * wrap_angle_float(d_phi - prev_phi) / dt
    return min(max(v, -max_v), max_v), min(max(w, -max_w), max_w)


class PDFollower:
    """Velocity and yaw-rate PD controllers tracking one short-term goal per tick.

    Args:
        gains: PD gains (Table 5.1 by default).
        dt: control period in seconds (0.1 s, one tick).
        max_v: speed limit (m/s); ``v`` is clipped to ``[-max_v, max_v]`` (the derivative
            term can ask for a little reverse after an overshoot).
        max_w: yaw-rate limit (rad/s); ``w`` is clipped to ``[-max_w, max_w]``.
        heading_scaling: if True, ``v *= max(cos dPhi, 0)``. The thesis does not scale
            (default False). On a real differential-drive base one may want it: without
            it the robot drives forward at full PD speed while still turning towards a goal
            behind or beside it, sweeping a wide arc (and into obstacles the sensing
            location was chosen to avoid); with it the robot turns roughly in place first
            and only speeds up once it faces the goal.
    """

    def __init__(self, gains: PDGains = PDGains(), dt: float = 0.1, max_v: float = MAX_V,
                 max_w: float = MAX_W, heading_scaling: bool = False) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        if not (max_v > 0 and max_w > 0):
            raise ValueError(f"max_v and max_w must be > 0, got {max_v}, {max_w}")
        self.gains = gains
        self.dt = float(dt)
        self.max_v = float(max_v)
        self.max_w = float(max_w)
        self.heading_scaling = bool(heading_scaling)
        self._prev: tuple[float, float] | None = None

    def reset(self) -> None:
        """Start a new goal sequence: the next command has no derivative term."""
        self._prev = None

    @staticmethod
    def errors(pose, goal) -> tuple[float, float]:
        """``(e_pos, dPhi)`` of ``pose`` ``(x, y, theta)`` with respect to ``goal`` ``(x, y)``."""
        dx = goal[0] - pose[0]
        dy = goal[1] - pose[1]
        e_pos = float(np.hypot(dx, dy))
        d_phi = float(wrap_angle(np.arctan2(dy, dx) - pose[2]))
        return e_pos, d_phi

    def command(self, pose, goal) -> tuple[float, float]:
        """Saturated ``(v, w)`` steering ``pose`` ``(x, y, theta)`` towards ``goal`` ``(x, y)``.

        Raises:
            ValueError: non-finite or wrongly shaped pose or goal.
        """
        p = np.asarray(pose, dtype=float).reshape(-1)
        g = np.asarray(goal, dtype=float).reshape(-1)
        if p.shape != (3,) or g.shape != (2,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(g))):
            raise ValueError(f"need a finite pose (x, y, theta) and goal (x, y), got {pose!r}, {goal!r}")
        e_pos, d_phi = self.errors(p, g)
        prev_e, prev_phi = self._prev if self._prev is not None else (e_pos, d_phi)
        self._prev = (e_pos, d_phi)

        v, w = pd_law(self.gains, e_pos, d_phi, prev_e, prev_phi, self.dt, self.max_v, self.max_w)
        if self.heading_scaling:
            v *= max(np.cos(d_phi), 0.0)
        return float(v), float(w)
