"""Classic low-level baselines: how to get to the sensing location.

Every agent here returns the trajectory action ``(a1, a2, a3)`` in ``[-1, 1]^3`` of
:mod:`trajslam_bench.planning.bezier` (or of the cubic polynomial, for
``context.trajectory_kind == "cubic"``). For the Bezier, with ``s = context.action_scale``,
``p2 = p1 + a1 s (cos theta, sin theta)`` and ``p3 = p4 + s (a2, a3)``.

Registered names (``make_agent("low", name)``):

* ``random``: a uniform random action (the thesis's baseline, Tables 5.4 and 5.6).
* ``shortest-path``: ``(0, 0, 0)``; for the Bezier ``p2 = p1`` and ``p3 = p4``, the straight
  segment to the sensing location.
* ``greedy-uncertainty``: Kollar & Roy (2008)'s idea as a one-step search: simulate the
  filter along a set of candidate trajectories and keep the one that leaves the least
  uncertainty (the R_c2 reward).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from trajslam_bench.agents.base import Agent, DecisionContext, register_agent
from trajslam_bench.control import PDFollower
from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.estimation.models import motion_model
from trajslam_bench.geometry import wrap_angle
from trajslam_bench.planning import make_trajectory
from trajslam_bench.world.robot import ROBOT_RADIUS, RobotSpec

__all__ = ["RandomTrajectory", "ShortestPath", "GreedyUncertainty", "STRAIGHT"]

STRAIGHT = np.zeros(3)
"""The action of the straight Bezier segment (p2 = p1, p3 = p4)."""

SUITE_ROBOT = RobotSpec(wheel_radius=0.02, track=0.08, max_wheel_speed=25.0)
"""The suite's differential-drive base (``mjcf/robot.xml``, as ``World.robot`` reads it)."""


def _require_target(context: DecisionContext | None, who: str) -> DecisionContext:
    if context is None or context.target is None:
        raise ValueError(f"the {who!r} agent needs a DecisionContext with the sensing location (target)")
    return context


class RandomTrajectory(Agent):
    """Uniform random trajectory parameters: ``(a1, a2, a3) ~ U[-1, 1]^3`` from ``self.rng``."""

    level = "low"
    name = "random"

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """A fresh uniform action; ``observation`` and ``context`` are ignored."""
        return self.rng.uniform(-1.0, 1.0, 3)


class ShortestPath(Agent):
    """The straight line to the sensing location: always ``(0, 0, 0)``.

    For the Bezier the control points collapse to ``p1 = p2``, ``p3 = p4``, a straight
    segment (with goals bunched towards its ends). For the cubic polynomial ``(0, 0, 0)``
    is that parameterisation's neutral action, which is not in general a straight line.
    """

    level = "low"
    name = "shortest-path"

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """``(0, 0, 0)``."""
        return STRAIGHT.copy()


class GreedyUncertainty(Agent):
    """Pick, among candidate trajectories, the one the filter expects to end most certain.

    Per decision:

    1. Candidates: the straight line ``(0, 0, 0)`` and ``n_candidates`` uniform random
       actions from ``self.rng``.
    2. Each becomes a trajectory (``make_trajectory`` with the context's kind, goals and
       scale). Candidates that pass within ``clearance`` of an occupied cell of
       ``context.grid``, or leave the grid, are dropped. The path is checked densely
       (the robot's start, the goals and points between them every grid cell), not only
       at the goals, and so is the path the follower is expected to drive (step 3's
       rollout), which leaves the curve when a goal lies behind the robot. A robot already
       closer than ``clearance`` to an obstacle may not get any closer. Unknown cells
       count as passable.
    3. For each remaining candidate the filter is simulated along it. The mean motion is
       the closed loop's with noise-free odometry: ``motion="pd"`` runs the suite's
       :class:`~trajslam_bench.control.PDFollower` (Table 5.1 gains, the robot's speed
       limits) on the predicted pose, one goal per tick, saturates the wheels as the base
       does, and integrates :func:`~trajslam_bench.estimation.models.motion_model`;
       ``motion="direct"`` instead turns to face each goal and moves to its foot on the
       heading line in one tick (``w = dPhi / dt``, ``v = e cos(dPhi) / dt``). The
       covariance runs through a copy of the real :class:`EKFSLAM`: ``predict(u)``, then for
       every *estimated* landmark within ``context.sensing.max_range`` of the predicted
       pose, ``observe(h(x), slot=j)``. An observation equal to its prediction has zero
       innovation, so the mean stays put while ``P`` shrinks exactly as a real update
       would shrink it (the EKF covariance update does not depend on ``z``). Line of
       sight is not checked, and landmarks not yet in the map are unknown to the
       simulation.
    4. Score: ``score="sum"``: the sum over the ticks of ``trace(P)`` after the tick (the
       negated R_c2 reward, eq. 4.18); ``score="final"``: ``trace(P)`` at the end. The
       lowest score wins and the straight line wins ties. When every candidate is blocked,
       the one keeping farthest from obstacles is returned.

    Args:
        n_candidates: random candidates besides the straight line.
        clearance: metres a path must keep from occupied cells (default: the robot
            radius 0.05 m plus 0.01 m).
        motion: ``"pd"`` or ``"direct"`` (see above).
        score: ``"sum"`` or ``"final"``.
        update_stride: apply the simulated observations only every ``update_stride``-th
            tick (counted back from the last); every tick still predicts and is scored.
            The default 2 halves the cost (about 85 ms instead of 110 to 150 ms per
            decision with 30 landmarks on one core) and picked the same candidate as the
            exact ``1`` in 26 of 28 recorded decisions.
        robot: the base whose limits and wheel saturation the ``"pd"`` rollout applies.

    Attributes:
        last_candidates: ``(K + 1, 3)`` actions of the last decision (row 0 the straight line).
        last_scores: ``(K + 1,)`` their scores (``inf`` for blocked candidates).
        last_choice: index of the chosen candidate.
        last_clearance: ``(K + 1,)`` smallest distance (m) to an occupied cell along each
            candidate's paths (``-inf``: leaves the grid).
    """

    level = "low"
    name = "greedy-uncertainty"

    def __init__(self, n_candidates: int = 16, clearance: float | None = None, motion: str = "pd",
                 score: str = "sum", update_stride: int = 2, robot: RobotSpec = SUITE_ROBOT,
                 slip: tuple[float, float] | None = (0.55, 0.33), turn_cost: float = 0.0,
                 gain_threshold: float = 0.0) -> None:
        super().__init__()
        if int(n_candidates) != n_candidates or n_candidates < 0:
            raise ValueError(f"n_candidates must be a non-negative integer, got {n_candidates}")
        if motion not in ("pd", "direct"):
            raise ValueError(f"motion must be 'pd' or 'direct', got {motion!r}")
        if score not in ("sum", "final"):
            raise ValueError(f"score must be 'sum' or 'final', got {score!r}")
        self.n_candidates = int(n_candidates)
        self.clearance = ROBOT_RADIUS + 0.01 if clearance is None else float(clearance)
        self.motion = motion
        self.score = score
        if int(update_stride) != update_stride or update_stride < 1:
            raise ValueError(f"update_stride must be a positive integer, got {update_stride}")
        self.update_stride = int(update_stride)
        self.robot = robot
        self.slip = None if slip is None else (float(slip[0]), float(slip[1]))
        self.turn_cost = float(turn_cost)
        self.gain_threshold = float(gain_threshold)
        self.last_candidates = np.zeros((0, 3))
        self.last_scores = np.zeros(0)
        self.last_choice = 0
        self.last_clearance = np.zeros(0)

    # ------------------------------------------------------------------ pieces (public for tests)
    def candidates(self) -> np.ndarray:
        """``(n_candidates + 1, 3)`` actions: the straight line first, then random ones."""
        return np.vstack((STRAIGHT, self.rng.uniform(-1.0, 1.0, (self.n_candidates, 3))))

    def trajectory(self, context: DecisionContext, action) -> np.ndarray:
        """Short-term goals ``(n_goals, 2)`` of ``action`` in ``context``."""
        return make_trajectory(context.trajectory_kind, context.pose, context.target, action,
                               n_goals=context.n_goals, action_scale=context.action_scale).goals

    def path_points(self, context: DecisionContext, points: np.ndarray) -> np.ndarray:
        """The polyline robot -> ``points`` ``(k, 2)`` sampled at least every grid cell ``(m, 2)``."""
        pts = np.vstack((np.asarray(context.pose, float)[:2], np.asarray(points, float)[:, :2]))
        seg = np.diff(pts, axis=0)
        n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / context.grid_spec.resolution)).astype(int)
        t = np.concatenate([np.arange(k) / k for k in n])
        start = np.repeat(pts[:-1], n, axis=0)
        return np.vstack((start + t[:, None] * np.repeat(seg, n, axis=0), pts[-1:]))

    def path_clearance(self, context: DecisionContext, paths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) to the nearest occupied cell along each path, and at its start.

        Args:
            paths: ``(m, 2)`` point sequences, each starting at the robot.

        Returns:
            ``(min_clearance, start_clearance)``, each ``(len(paths),)``; ``-inf`` for a path
            that leaves the grid. Distances beyond ``clearance`` plus a cell are reported
            as that bound (the search only looks that far).
        """
        spec, grid = context.grid_spec, np.asarray(context.grid)
        pad = int(math.ceil(self.clearance / spec.resolution)) + 1
        horizon = pad * spec.resolution
        cells = [spec.to_cell(p) for p in paths]
        inside = np.array([bool(np.all((c[:, 0] >= 0) & (c[:, 0] < spec.width) & (c[:, 1] >= 0)
                                       & (c[:, 1] < spec.height))) for c in cells])
        low, first = np.full(len(paths), -np.inf), np.full(len(paths), -np.inf)
        if not inside.any():
            return low, first
        # distance to the nearest occupied pixel, only over the box the paths can reach
        every = np.vstack([c for c, k in zip(cells, inside) if k])
        c0, r0 = np.maximum(every.min(axis=0) - pad, 0)
        c1, r1 = np.minimum(every.max(axis=0) + pad + 1, (spec.width, spec.height))
        roi = grid[r0:r1, c0:c1]
        if (roi == 0).any():
            dist = np.minimum(cv2.distanceTransform((roi != 0).astype(np.uint8), cv2.DIST_L2, 5)
                              * spec.resolution, horizon)
        else:
            dist = np.full(roi.shape, horizon, np.float32)
        for i, c in enumerate(cells):
            if inside[i]:
                d = dist[c[:, 1] - r0, c[:, 0] - c0]
                low[i], first[i] = float(d.min()), float(d[0])
        return low, first

    def rollout(self, context: DecisionContext, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free mean motion along ``goals``: commands ``(n, 2)`` and poses after each tick ``(n, 3)``."""
        pose = np.asarray(context.pose, float).copy()
        dt = float(context.dt)
        robot = self.robot
        follower = PDFollower(dt=dt, max_v=robot.max_v, max_w=robot.max_w) if self.motion == "pd" else None
        commands, poses = np.empty((len(goals), 2)), np.empty((len(goals), 3))
        for k, goal in enumerate(goals):
            if follower is not None:
                # the base scales both wheels down together when one saturates, which is
                # what the odometry (and so the filter's predict) then reports
                u = robot.body_velocity(robot.wheel_speeds(*follower.command(pose, goal)))
            else:
                e_pos, d_phi = PDFollower.errors(pose, goal)
                u = (e_pos * math.cos(d_phi) / dt, d_phi / dt)
            pose = motion_model(pose, u, dt)
            commands[k], poses[k] = u, pose
        return commands, poses

    def scratch_filter(self, context: DecisionContext) -> EKFSLAM:
        """A filter with the context's noise model, for :meth:`uncertainty` to overwrite."""
        # pd_check="none": every simulated update still checks its innovation covariance
        return EKFSLAM(np.asarray(context.pose, float), noise=None, Q=context.Q, R=context.R, Cx=context.Cx,
                       dt=context.dt, pd_check="none")

    def uncertainty(self, context: DecisionContext, commands: np.ndarray, poses: np.ndarray,
                    ekf: EKFSLAM | None = None) -> float:
        """Score (lower is better) of driving ``commands`` through the mean ``poses``.

        ``ekf`` is a scratch filter to reuse (its estimate is overwritten).
        """
        ekf = ekf if ekf is not None else self.scratch_filter(context)
        ekf.set_state(context.state, context.covariance)
        landmarks = np.asarray(context.state, float)[3:].reshape(-1, 2)
        r_max = float(context.sensing.max_range)
        # zero-innovation updates leave the mean alone, so every expected observation is
        # known up front: ranges and bearings of all landmarks from all predicted poses
        dx = landmarks[None, :, 0] - poses[:, None, 0]
        dy = landmarks[None, :, 1] - poses[:, None, 1]
        ranges = np.hypot(dx, dy)
        bearings = wrap_angle(np.arctan2(dy, dx) - poses[:, None, 2])
        seen = (ranges <= r_max) & (ranges > 1e-6)
        # the last tick always updates, so "final" scores see the sensing location
        seen[(np.arange(len(poses)) - (len(poses) - 1)) % self.update_stride != 0] = False
        total = 0.0
        Q0 = np.asarray(context.Q, float)
        for k in range(len(poses)):
            if self.slip is not None:
                Qk = Q0.copy()
                Qk[1, 1] = Q0[1, 1] * (self.slip[0] + self.slip[1] * abs(commands[k, 1]))
                ekf.control_noise = Qk
            ekf.predict(commands[k])
            for j in np.flatnonzero(seen[k]).tolist():
                ekf.observe((ranges[k, j], bearings[k, j]), slot=j)
            total += ekf.trace_P
        return total if self.score == "sum" else ekf.trace_P

    def simulate(self, context: DecisionContext, action, ekf: EKFSLAM | None = None) -> float:
        """Score of ``action`` (lower is better): the filter simulated along its trajectory."""
        context = _require_target(context, self.name)
        commands, poses = self.rollout(context, self.trajectory(context, action))
        return self.uncertainty(context, commands, poses, ekf)

    # ------------------------------------------------------------------ decision
    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """The candidate with the lowest simulated uncertainty (see the class docstring)."""
        context = _require_target(context, self.name)
        actions = self.candidates()
        plans = []
        paths = []
        for a in actions:
            goals = self.trajectory(context, a)
            commands, poses = self.rollout(context, goals)
            plans.append((commands, poses))
            # both the planned curve and where the follower is expected to drive must be clear:
            # a goal behind the robot makes the PD follower sweep a wide arc off the curve
            paths.append(np.vstack((self.path_points(context, goals), self.path_points(context, poses))))
        low, first = self.path_clearance(context, paths)
        # a robot already closer than the clearance may stay that close (it has to leave
        # somehow), but no path may take it closer still
        ok = low >= np.minimum(self.clearance, first) - 1e-9
        scores = np.full(len(actions), np.inf)
        ekf = self.scratch_filter(context)
        for i in np.flatnonzero(ok).tolist():
            scores[i] = self.uncertainty(context, *plans[i], ekf)
        turning = np.array([float(np.sum(np.abs(c[:, 1]))) * float(context.dt) for c, _ in plans])
        self.last_turning = turning
        raw = scores.copy()
        if np.isfinite(scores[0]) and scores[0] > 0:
            scores = scores / scores[0] + self.turn_cost * (turning - turning[0])
            scores[1:] += self.gain_threshold
        if np.isfinite(scores).any():
            best = int(np.argmin(scores))
            # the straight line keeps ties (up to round-off)
            if np.isfinite(scores[0]) and scores[0] <= scores[best] + 1e-9 * max(1.0, abs(scores[best])):
                best = 0
        else:
            best = int(np.argmax(low))  # all blocked: the one that keeps farthest away (first on ties)
        self.last_candidates, self.last_scores, self.last_choice = actions, scores, best
        self.last_clearance = low
        return actions[best].copy()


register_agent("low", "random", RandomTrajectory)
register_agent("low", "shortest-path", ShortestPath)
register_agent("low", "greedy-uncertainty", GreedyUncertainty)
