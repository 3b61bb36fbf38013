"""Following a whole goal sequence: one goal per tick, turning on the spot when the path heads away.

The thesis's follower (4.6) chases one short-term goal per tick with two PD loops. A
differential drive that does so while the path heads far off its heading sweeps a wide
arc, forward and sideways at once, into the walls the sensing location was chosen to
avoid. :class:`GoalTracker` adds the rule of Nav2's Regulated Pure Pursuit
(``use_rotate_to_heading``): when the heading error to the path exceeds ``threshold``
(0.785 rad, Nav2's default), the robot turns on the spot (``v = 0``, the PD yaw loop on
that error) and the goal sequence waits for it, at most ``max_hold`` ticks per trajectory.
Below the threshold the Table 5.1 PD tracking is unchanged. A round base turning on the
spot never sweeps beyond its footprint, so the turn is always safe.

The path's heading is taken towards the first remaining goal at least ``lookahead``
metres away, not the current goal: the first goals of a trajectory lie millimetres from
the robot, and the direction to them is noise (a 1 cm correction of the estimate turns a
goal 2 mm ahead into one behind, and the thesis's PD spins the robot at full rate). So
while the current goal is nearer than ``lookahead`` the yaw loop steers along the path
too; the speed loop always tracks the current goal. Near the end (every remaining goal
within ``lookahead``) the tracker is the thesis's PD and never turns on the spot.

The tracker is vectorised over ``K`` sequences, so the closed loop (``K = 1``, a real robot
in between) and a planner that rolls out many candidate trajectories at once run the same
code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajslam_bench.control.pd import MAX_V, MAX_W, PDGains, pd_law, pd_law_scalar
from trajslam_bench.geometry import wrap_angle, wrap_angle_float

__all__ = ["RotateToHeading", "GoalTracker"]


def _norm(dx: float, dy: float) -> float:
    """``numpy.linalg.norm`` of ``(dx, dy)``: the root of the sum of the squares, as it computes it."""
    return math.sqrt(dx * dx + dy * dy)


@dataclass(frozen=True)
class RotateToHeading:
    """When and how long the robot turns on the spot before following.

    Attributes:
        threshold: heading error (rad) to the path above which the robot turns on the spot.
        lookahead: metres ahead along the goals where the path's heading is read.
        max_hold: ticks per trajectory the goal sequence may wait for a turn.
        turn_rate: the largest turn rate (rad/s) on the spot (``None``: the follower's).
    """

    threshold: float = float(np.pi / 4)
    lookahead: float = 0.05
    max_hold: int = 10
    turn_rate: float | None = None

    def __post_init__(self) -> None:
        if not (0 < self.threshold <= np.pi and self.lookahead >= 0 and self.max_hold >= 0):
            raise ValueError(f"need 0 < threshold <= pi, lookahead >= 0, max_hold >= 0, got {self}")


class GoalTracker:
    """PD tracking of ``K`` goal sequences, one goal per tick, with optional rotate-to-heading.

    Args:
        goals: ``(n, 2)`` or ``(K, n, 2)`` short-term goals.
        gains: PD gains (default: Table 5.1's, :class:`PDGains`).
        dt: control period (s).
        max_v, max_w: saturation of the commands (m/s, rad/s).
        rotate: :class:`RotateToHeading`, or ``None`` for the thesis's plain PD tracking.

    Call :meth:`command` with the current poses, apply the commands, then :meth:`advance`;
    :attr:`done` says when each sequence is over. There is no derivative kick: on the
    first command, and whenever a sequence switches between turning and tracking, the
    previous errors are taken equal to the current ones.

    Attributes:
        index: ``(K,)`` current goal of each sequence.
        held: ``(K,)`` ticks each sequence has waited for a turn.
        rotating: ``(K,)`` the last command turned on the spot.
        ticks: commands issued so far.
    """

    def __init__(self, goals, gains: PDGains | None = None, dt: float = 0.1, max_v: float = MAX_V,
                 max_w: float = MAX_W, rotate: RotateToHeading | None = None) -> None:
        g = np.asarray(goals, float)
        self.single = g.ndim == 2
        self.goals = g[None] if self.single else g
        if self.goals.ndim != 3 or self.goals.shape[2] != 2 or self.goals.shape[1] < 1:
            raise ValueError(f"goals must be (n, 2) or (K, n, 2), got {g.shape}")
        if not np.all(np.isfinite(self.goals)):
            raise ValueError("goals contain NaN or inf")
        if not (dt > 0 and max_v > 0 and max_w > 0):
            raise ValueError(f"need dt, max_v, max_w > 0, got {dt}, {max_v}, {max_w}")
        gains = PDGains() if gains is None else gains
        self.gains, self.dt, self.max_v, self.max_w, self.rotate = gains, float(dt), float(max_v), float(max_w), rotate
        k = len(self.goals)
        self.index = np.zeros(k, int)
        self.held = np.zeros(k, int)
        self.rotating = np.zeros(k, bool)
        self.ticks = 0
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._rows = np.arange(k)
        # one sequence's goals as floats, for the per-tick path of :meth:`command`
        self._goal_list: list[list[float]] = self.goals[0].tolist() if self.single else []

    @property
    def n_goals(self) -> int:
        return self.goals.shape[1]

    @property
    def done(self):
        """``(K,)`` bools (a bool for a single sequence): every goal has had its tick."""
        if self.single:
            return int(self.index[0]) >= self.n_goals
        return self.index >= self.n_goals

    def current_goals(self) -> np.ndarray:
        """``(K, 2)`` goal each sequence tracks now (the last one once done)."""
        return self.goals[self._rows, np.minimum(self.index, self.n_goals - 1)]

    def command(self, poses):
        """Commands ``(v, w)`` for ``poses`` ``(K, 3)`` (or ``(3,)``): floats for one sequence."""
        if self.single:
            return self._command_one(poses)
        p = np.asarray(poses, float).reshape(-1, 3)
        if len(p) != len(self.goals) or not np.all(np.isfinite(p)):
            raise ValueError(f"need {len(self.goals)} finite poses (x, y, theta), got {poses!r}")
        goal = self.current_goals()
        dx, dy = goal[:, 0] - p[:, 0], goal[:, 1] - p[:, 1]
        e_pos = np.hypot(dx, dy)
        d_phi = wrap_angle(np.arctan2(dy, dx) - p[:, 2])
        rotating = np.zeros(len(p), bool)
        if self.rotate is not None:
            dist = np.linalg.norm(self.goals - p[:, None, :2], axis=2)
            ahead = (np.arange(self.n_goals)[None] >= self.index[:, None]) & (dist >= self.rotate.lookahead)
            has = ahead.any(axis=1)
            point = self.goals[self._rows, np.argmax(ahead, axis=1)]
            heading = wrap_angle(np.arctan2(point[:, 1] - p[:, 1], point[:, 0] - p[:, 0]) - p[:, 2])
            rotating = has & (np.abs(heading) > self.rotate.threshold)
            # a goal millimetres away has no meaningful direction: steer along the path
            d_phi = np.where(rotating | (has & (e_pos < self.rotate.lookahead)), heading, d_phi)
        if self._prev is None:
            prev_e, prev_phi = e_pos, d_phi
        else:
            prev_e, prev_phi = self._prev
            switched = rotating != self.rotating
            prev_e, prev_phi = np.where(switched, e_pos, prev_e), np.where(switched, d_phi, prev_phi)
        v, w = pd_law(self.gains, e_pos, d_phi, prev_e, prev_phi, self.dt, self.max_v, self.max_w)
        v = np.where(rotating, 0.0, v)
        if self.rotate is not None and self.rotate.turn_rate is not None:
            w = np.where(rotating, np.clip(w, -self.rotate.turn_rate, self.rotate.turn_rate), w)
        self._prev = (e_pos, d_phi)
        self.rotating = rotating
        self.ticks += 1
        if self.single:
            return float(v[0]), float(w[0])
        return v, w

    def _command_one(self, pose) -> tuple[float, float]:
        """:meth:`command` of a single sequence on Python floats, bit for bit the same.

        The closed loop calls it every tick; on one pose the array version's cost is almost
        all NumPy call overhead. Arithmetic and ``sqrt`` are IEEE-exact either way; the
        transcendental functions stay NumPy's.
        """
        p = np.asarray(pose, float).reshape(-1)
        if p.shape != (3,) or not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
            raise ValueError(f"need 1 finite poses (x, y, theta), got {pose!r}")
        x, y, theta = p.tolist()
        goals = self._goal_list
        n, index = len(goals), int(self.index[0])
        gx, gy = goals[min(index, n - 1)]
        dx, dy = gx - x, gy - y
        e_pos = float(np.hypot(dx, dy))
        d_phi = wrap_angle_float(float(np.arctan2(dy, dx)) - theta)
        rotating = False
        rotate = self.rotate
        if rotate is not None:
            # the first remaining goal at least ``lookahead`` away (none: the last ones are all near)
            ahead = next((j for j in range(index, n) if _norm(goals[j][0] - x, goals[j][1] - y) >= rotate.lookahead),
                         None)
            if ahead is not None:
                px, py = goals[ahead]
                heading = wrap_angle_float(float(np.arctan2(py - y, px - x)) - theta)
                rotating = abs(heading) > rotate.threshold
                # a goal millimetres away has no meaningful direction: steer along the path
                if rotating or e_pos < rotate.lookahead:
                    d_phi = heading
        if self._prev is None or rotating != bool(self.rotating[0]):
            prev_e, prev_phi = e_pos, d_phi
        else:
            prev_e, prev_phi = float(self._prev[0][0]), float(self._prev[1][0])
        v, w = pd_law_scalar(self.gains, e_pos, d_phi, prev_e, prev_phi, self.dt, self.max_v, self.max_w)
        if rotating:
            v = 0.0
            if rotate is not None and rotate.turn_rate is not None:
                w = min(max(w, -rotate.turn_rate), rotate.turn_rate)
        self._prev = (np.array([e_pos]), np.array([d_phi]))
        self.rotating = np.array([rotating])
        self.ticks += 1
        return v, w

    def advance(self) -> None:
        """Move every sequence to its next goal, except those waiting for a turn."""
        max_hold = self.rotate.max_hold if self.rotate is not None else 0
        if self.single:  # the closed loop's every tick: plain integers
            if self.rotating[0] and self.held[0] < max_hold:
                self.held[0] += 1
            elif self.index[0] < self.n_goals:
                self.index[0] += 1
            return
        wait = self.rotating & (self.held < max_hold)
        self.held += wait
        self.index += ~wait & (self.index < self.n_goals)
